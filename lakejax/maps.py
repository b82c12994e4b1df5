"""FrozenLake maps: tile codes, named maps, parsing and gymnasium-equivalent random maps.

A map is an int32 array `tiles: [nrow, ncol]` of the tile codes below. gymnasium writes a map as
a list of strings (`desc`); `parse_desc` and `to_desc` convert between the two.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

# Tile codes. The reward schedule is indexed (goal, hole, frozen); START counts as frozen.
START = 0
FROZEN = 1
HOLE = 2
GOAL = 3

LETTERS = "SFHG"  # LETTERS[code] is the gymnasium letter of a tile code.

MAPS: dict[str, tuple[str, ...]] = {
    "4x4": ("SFFF", "FHFH", "FFFH", "HFFG"),
    "8x8": (
        "SFFFFFFF",
        "FFFFFFFF",
        "FFFHFFFF",
        "FFFFFHFF",
        "FFFHFFFF",
        "FHHFFFHF",
        "FHFFHFHF",
        "FFFHFFFG",
    ),
}

DEFAULT_MAX_ATTEMPTS = 10_000


def named_map(map_name: str) -> tuple[str, ...]:
  """The gymnasium map called `map_name` ("4x4" or "8x8") as a tuple of strings."""
  if map_name not in MAPS:
    raise ValueError(f"map_name must be one of {sorted(MAPS)}, got {map_name!r}")
  return MAPS[map_name]


def parse_desc(desc) -> np.ndarray:
  """Validates a gymnasium `desc` and returns its tiles as an int32 NumPy array `[nrow, ncol]`.

  Accepts a sequence of equal-length strings (or of sequences of one-letter strings / bytes), as
  gymnasium does, or an integer array of tile codes. Raises `ValueError` naming the problem.
  """
  if isinstance(desc, (np.ndarray, jax.Array)) and np.asarray(desc).dtype.kind in "iu":
    tiles = np.asarray(desc)
    if tiles.ndim != 2 or tiles.shape[0] < 1 or tiles.shape[1] < 1:
      raise ValueError("desc as a tile-code array must be 2-D and non-empty, "
                       f"got shape {tiles.shape}")
    bad = ~np.isin(tiles, [START, FROZEN, HOLE, GOAL])
    if bad.any():
      raise ValueError(
          "desc tile codes must be in {0: S, 1: F, 2: H, 3: G}, "
          f"got {sorted(set(tiles[bad].tolist()))}")
    tiles = tiles.astype(np.int32)
  else:
    if isinstance(desc, (str, bytes)) or not isinstance(desc, (Sequence, np.ndarray)):
      raise ValueError("desc must be a list of strings such as ['SFFF', 'FHFH', ...], "
                       f"got {desc!r}")
    rows = []
    for i, row in enumerate(desc):
      if isinstance(row, bytes):
        row = row.decode("ascii", errors="replace")
      elif isinstance(row, np.ndarray):
        row = "".join(x.decode() if isinstance(x, bytes) else str(x) for x in row.ravel())
      elif not isinstance(row, str):
        try:
          row = "".join(x.decode() if isinstance(x, bytes) else str(x) for x in row)
        except TypeError:
          raise ValueError(f"desc row {i} must be a string, got {row!r}") from None
      rows.append(row)
    if not rows or any(len(r) == 0 for r in rows):
      raise ValueError("desc must be non-empty: at least one row of at least one tile")
    widths = {len(r) for r in rows}
    if len(widths) != 1:
      raise ValueError(f"desc must be rectangular: rows have lengths {[len(r) for r in rows]}")
    unknown = sorted({ch for r in rows for ch in r} - set(LETTERS))
    if unknown:
      raise ValueError(f"desc tiles must be letters from 'SFHG', got unknown letters {unknown}")
    tiles = np.array([[LETTERS.index(ch) for ch in r] for r in rows], dtype=np.int32)
  if not (tiles == START).any():
    raise ValueError("desc must contain at least one start tile 'S'")
  if not (tiles == GOAL).any():
    raise ValueError("desc must contain at least one goal tile 'G'")
  return tiles


def tiles_to_desc(tiles) -> list[str]:
  """Tile codes `[nrow, ncol]` back to gymnasium's list of strings."""
  tiles = np.asarray(tiles)
  return ["".join(LETTERS[int(c)] for c in row) for row in tiles]


def _reaches_goal(tiles: jax.Array) -> jax.Array:
  """True iff a 4-neighbour path of non-hole tiles joins (0, 0) to a goal tile. `tiles: [n, n]`."""
  n_row, n_col = tiles.shape
  passable = tiles != HOLE
  reach0 = jnp.zeros_like(passable).at[0, 0].set(True)

  def dilate(reach):
    grown = reach
    grown = grown.at[1:, :].max(reach[:-1, :])
    grown = grown.at[:-1, :].max(reach[1:, :])
    grown = grown.at[:, 1:].max(reach[:, :-1])
    grown = grown.at[:, :-1].max(reach[:, 1:])
    return grown & passable

  # A simple path visits each tile at most once, so n_row * n_col dilations reach everything.
  def cond(carry):
    reach, prev_count, i = carry
    return (i < n_row * n_col) & (reach.sum() != prev_count)

  def body(carry):
    reach, _, i = carry
    return dilate(reach), reach.sum(), i + 1

  reach, _, _ = jax.lax.while_loop(cond, body, (reach0, jnp.int32(-1), jnp.int32(0)))
  return jnp.any(reach & (tiles == GOAL))


def random_map(key: jax.Array, size: int = 8, p=0.8, max_attempts: int = DEFAULT_MAX_ATTEMPTS):
  """A random valid map with the distribution of gymnasium's `generate_random_map`.

  Each tile is frozen with probability `p` (else a hole), `S` is put top-left and `G`
  bottom-right, and the board is redrawn until a 4-neighbour path of non-hole tiles joins them.
  Unlike gymnasium, the number of draws is bounded by `max_attempts` (static).

  Args:
    key: a `jax.random` key.
    size: side of the square board (static Python int, >= 2).
    p: probability that a tile is frozen, in [0, 1]; may be traced (vmap over it).
    max_attempts: most boards drawn before giving up (static Python int, >= 1).

  Returns:
    `(tiles, valid)`: `tiles: [size, size] int32` tile codes and `valid: [] bool`. When no valid
    board was found within `max_attempts`, `valid` is False and `tiles` is the last (invalid)
    draw. Jittable and vmappable over `key` and `p`.
  """
  _check_random_map_args(size, p, max_attempts)
  p = jnp.minimum(jnp.asarray(p, jnp.float32), 1.0)

  def draw(attempt):
    attempt_key = jax.random.fold_in(key, attempt)
    frozen = jax.random.uniform(attempt_key, (size, size)) < p
    tiles = jnp.where(frozen, FROZEN, HOLE).astype(jnp.int32)
    tiles = tiles.at[0, 0].set(START).at[-1, -1].set(GOAL)
    return tiles

  def cond(carry):
    _, valid, attempt = carry
    return (~valid) & (attempt < max_attempts)

  def body(carry):
    _, _, attempt = carry
    tiles = draw(attempt)
    return tiles, _reaches_goal(tiles), attempt + 1

  tiles0 = draw(jnp.int32(0))
  init = (tiles0, _reaches_goal(tiles0), jnp.int32(1))
  tiles, valid, _ = jax.lax.while_loop(cond, body, init)
  return tiles, valid


def generate_random_map(key: jax.Array, size: int = 8, p: float = 0.8,
                        max_attempts: int = DEFAULT_MAX_ATTEMPTS) -> list[str]:
  """Eager wrapper of `random_map`: gymnasium's list of strings, or `ValueError` if none found."""
  _check_random_map_args(size, p, max_attempts)
  # Jitted with static shape arguments, so repeated calls reuse one compilation.
  tiles, valid = _random_map_jit(key, size, p, max_attempts)
  if not bool(valid):
    raise ValueError(
        f"random_map found no valid {size}x{size} map with p={p} in max_attempts={max_attempts} "
        "draws; raise p or max_attempts")
  return tiles_to_desc(tiles)


_random_map_jit = jax.jit(random_map, static_argnums=(1, 3))


def _check_random_map_args(size, p, max_attempts):
  if not isinstance(size, (int, np.integer)) or isinstance(size, bool) or size < 2:
    raise ValueError(f"size must be an int >= 2, got {size!r}")
  if not isinstance(max_attempts, (int, np.integer)) or max_attempts < 1:
    raise ValueError(f"max_attempts must be an int >= 1, got {max_attempts!r}")
  if not isinstance(p, jax.core.Tracer):
    try:
      p_arr = np.asarray(p, dtype=np.float64)
    except (TypeError, ValueError):
      raise ValueError(f"p must be a number in [0, 1], got {p!r}") from None
    if p_arr.ndim != 0 or not np.isfinite(p_arr) or not 0.0 <= float(p_arr) <= 1.0:
      raise ValueError(f"p must be a number in [0, 1], got {p!r}")
