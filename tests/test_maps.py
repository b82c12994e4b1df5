"""lakejax.maps: random maps in gymnasium's distribution, validity, parsing, bad input."""

from __future__ import annotations

import collections

import gymnasium as gym
import hypothesis
import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.envs.toy_text import frozen_lake as gym_frozen_lake

import lakejax
from helpers.stats import assert_agree
from helpers.stats import assert_close_in_se
from helpers.stats import mean_se
from lakejax import maps

NUM_MAPS = 2000
HYPOTHESIS = hypothesis.settings(max_examples=50, deadline=None)


def bfs_valid(desc) -> bool:
  """Independent check: a 4-neighbour path of non-hole tiles joins (0, 0) to a 'G' tile."""
  grid = [list(row) for row in desc]
  nrow, ncol = len(grid), len(grid[0])
  if grid[0][0] == "H":
    return False
  seen = {(0, 0)}
  queue = collections.deque([(0, 0)])
  while queue:
    r, c = queue.popleft()
    if grid[r][c] == "G":
      return True
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
      nr, nc = r + dr, c + dc
      if 0 <= nr < nrow and 0 <= nc < ncol and (nr, nc) not in seen and grid[nr][nc] != "H":
        seen.add((nr, nc))
        queue.append((nr, nc))
  return False


def test_bfs_reference():
  assert bfs_valid(["SF", "FG"])
  assert bfs_valid(["SH", "FG"])
  assert not bfs_valid(["SH", "HG"])
  assert not bfs_valid(["SFH", "HHF", "FFG"])
  assert bfs_valid(["SFH", "HFF", "HHG"])
  assert not bfs_valid(["SFFF", "HHHH", "FFFG"])
  # A path that must wind back up.
  assert bfs_valid(["SHFFF", "FHFHF", "FHFHF", "FFFHG"])


def _sample_lakejax(size, p, seed, max_attempts=maps.DEFAULT_MAX_ATTEMPTS):
  keys = jax.random.split(jax.random.PRNGKey(seed), NUM_MAPS)
  fn = jax.jit(jax.vmap(lambda k, p: maps.random_map(k, size, p, max_attempts),
                        in_axes=(0, None)))
  tiles, valid = fn(keys, p)
  return np.asarray(tiles), np.asarray(valid)


def _sample_gymnasium(size, p, seed):
  desc = [gym_frozen_lake.generate_random_map(size=size, p=p, seed=seed * NUM_MAPS + i)
          for i in range(NUM_MAPS)]
  return np.array([[[maps.LETTERS.index(ch) for ch in row] for row in d] for d in desc])


@pytest.mark.parametrize("size,p", [(8, 0.8), (4, 0.5), (5, 0.65)])
def test_random_map_matches_gymnasium_distribution(size, p):
  tiles, valid = _sample_lakejax(size, p, seed=size)
  ref = _sample_gymnasium(size, p, seed=size)
  assert valid.all()
  assert (tiles[:, 0, 0] == maps.START).all() and (tiles[:, -1, -1] == maps.GOAL).all()
  inner = np.ones((size, size), bool)
  inner[0, 0] = inner[-1, -1] = False
  assert np.isin(tiles[:, inner], [maps.FROZEN, maps.HOLE]).all()
  # Every map flagged valid is valid by an independent search.
  descs = [maps.tiles_to_desc(t) for t in tiles]
  assert all(bfs_valid(d) for d in descs)
  # Hole fraction, and the hole rates of the start's two neighbours (which conditioning on a
  # valid path lowers the most), agree with gymnasium's generator.
  hole_fraction = lambda t: (t[:, inner] == maps.HOLE).mean(axis=1)
  assert_agree(hole_fraction(tiles), hole_fraction(ref))
  for r, c in ((0, 1), (1, 0)):
    assert_agree(tiles[:, r, c] == maps.HOLE, ref[:, r, c] == maps.HOLE)
  # Not a trivial agreement: conditioning moves the hole fraction away from 1 - p.
  if p <= 0.5:
    assert hole_fraction(tiles).mean() < (1 - p) - 0.05


@pytest.mark.parametrize("size,p", [(4, 0.5), (6, 0.7)])
def test_single_draw_validity_flag_and_rate(size, p):
  # With one attempt, `valid` is the validity of an unconditioned draw.
  tiles, valid = _sample_lakejax(size, p, seed=10 + size, max_attempts=1)
  descs = [maps.tiles_to_desc(t) for t in tiles]
  np.testing.assert_array_equal(valid, [bfs_valid(d) for d in descs])
  assert 0 < valid.sum() < NUM_MAPS
  # The valid rate equals that of gymnasium's raw board draws under its own `is_valid`.
  rng = np.random.default_rng(size)
  ref_valid = []
  for _ in range(NUM_MAPS):
    board = rng.choice(["F", "H"], (size, size), p=[p, 1 - p])
    board[0][0], board[-1][-1] = "S", "G"
    ref_valid.append(gym_frozen_lake.is_valid(board, size))
  assert_agree(valid, ref_valid)
  # Single draws are unconditioned: hole fraction is 1 - p.
  inner = np.ones((size, size), bool)
  inner[0, 0] = inner[-1, -1] = False
  holes = (tiles[:, inner] == maps.HOLE).mean(axis=1)
  mean, se = mean_se(holes)
  assert_close_in_se(mean, 1 - p, se, "hole fraction")


def test_impossible_map_is_flagged_and_eager_wrapper_raises():
  tiles, valid = maps.random_map(jax.random.PRNGKey(0), 2, 0.0, max_attempts=50)
  assert not bool(valid)
  assert maps.tiles_to_desc(tiles) == ["SH", "HG"]
  tiles, valid = jax.jit(lambda k: maps.random_map(k, 2, 0.0))(jax.random.PRNGKey(1))
  assert not bool(valid)
  with pytest.raises(ValueError, match="valid"):
    lakejax.generate_random_map(jax.random.PRNGKey(0), size=2, p=0.0, max_attempts=50)


def test_p_one_is_all_frozen():
  desc = lakejax.generate_random_map(jax.random.PRNGKey(0), size=3, p=1.0)
  assert desc == ["SFF", "FFF", "FFG"]


def test_random_map_vmaps_over_p_and_is_deterministic():
  keys = jax.random.split(jax.random.PRNGKey(4), 400)
  ps = jnp.repeat(jnp.array([0.6, 0.95]), 200)
  fn = jax.jit(jax.vmap(lambda k, p: maps.random_map(k, 6, p)))
  tiles, valid = fn(keys, ps)
  assert bool(valid.all())
  holes = np.asarray((tiles == maps.HOLE).mean(axis=(1, 2)))
  assert holes[:200].mean() > holes[200:].mean() + 0.1
  tiles2, _ = fn(keys, ps)
  np.testing.assert_array_equal(tiles, tiles2)
  # Each key gives its own map.
  assert len({maps.tiles_to_desc(t).__repr__() for t in np.asarray(tiles[:200])}) > 150


@pytest.mark.parametrize("seed", range(5))
def test_to_desc_round_trips(seed):
  desc = lakejax.generate_random_map(jax.random.PRNGKey(seed), size=3 + seed, p=0.7)
  assert bfs_valid(desc)
  env = lakejax.make(desc=desc)
  assert lakejax.to_desc(env) == desc
  assert maps.tiles_to_desc(maps.parse_desc(desc)) == desc
  gym_desc = gym_frozen_lake.generate_random_map(size=3 + seed, seed=seed)
  assert lakejax.to_desc(lakejax.make(desc=gym_desc)) == gym_desc
  # gymnasium's own desc array (bytes) parses to the same map.
  gym_env = gym.make("FrozenLake-v1", desc=gym_desc)
  assert lakejax.to_desc(lakejax.make(desc=gym_env.unwrapped.desc)) == gym_desc


@pytest.mark.parametrize("name", ["4x4", "8x8"])
def test_named_maps_equal_gymnasium(name):
  assert list(lakejax.MAPS[name]) == gym_frozen_lake.MAPS[name]
  assert lakejax.to_desc(lakejax.make(map_name=name)) == gym_frozen_lake.MAPS[name]


def test_tile_code_array_desc():
  tiles = maps.parse_desc(maps.MAPS["4x4"])
  env = lakejax.make(desc=jnp.asarray(tiles))
  assert lakejax.to_desc(env) == list(maps.MAPS["4x4"])
  with pytest.raises(ValueError, match="desc"):
    lakejax.make(desc=np.array([[0, 1], [4, 3]]))


# ----------------------------------------------------------------------------------------------
# Bad input.


@HYPOTHESIS
@hypothesis.given(size=st.one_of(st.integers(max_value=1), st.sampled_from([2.0, "8", None, True])))
def test_bad_random_map_size(size):
  for fn in (maps.random_map, lakejax.generate_random_map):
    with pytest.raises(ValueError, match=r"^size"):
      fn(jax.random.PRNGKey(0), size, 0.8)


@HYPOTHESIS
@hypothesis.given(p=st.one_of(st.floats().filter(lambda x: not 0.0 <= x <= 1.0),
                              st.sampled_from([None, "half", [0.5, 0.6]])))
def test_bad_random_map_p(p):
  for fn in (maps.random_map, lakejax.generate_random_map):
    with pytest.raises(ValueError, match=r"^p must"):
      fn(jax.random.PRNGKey(0), 4, p)
