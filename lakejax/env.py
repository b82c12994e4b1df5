"""FrozenLake dynamics in pure `jax.numpy`, exactly as gymnasium's `FrozenLake-v1`.

Conventions (checked against gymnasium in `tests/test_env.py`; `key` first and the env an argument
as in gymnax, but `step` does not auto-reset: `step_auto_reset` does, see the README's gymnax
section):

* Actions: 0 = left, 1 = down, 2 = right, 3 = up (gymnasium's order).
* Observation: the flat position `row * ncol + col`, int32.
* Reset: the start tile is drawn uniformly over all `S` tiles.
* Slip: with `is_slippery`, the agent moves in the intended direction with probability
  `success_rate` and in each perpendicular direction with probability `(1 - success_rate) / 2`;
  never backwards. A move into a wall keeps the position.
* Reward: `reward_schedule = (goal, hole, frozen)` for the tile landed on; `S` counts as frozen.
* Holes and goals terminate (`terminated = True`). `truncated` is True when the step count reaches
  `max_episode_steps` and the step did not terminate. (gymnasium's `TimeLimit` wrapper sets
  `truncated` at the limit even when the same step terminated; lakejax reports such a step as
  terminated only, so that `terminated | truncated` is the same and exactly one flag ends it.)
* An action outside 0..3 passed eagerly as a Python int raises `ValueError`; inside `jit` it
  cannot raise, so it leaves the state unchanged and returns reward NaN, which every metric
  downstream propagates visibly instead of hiding.

Randomness: `step`, `reset` and `step_auto_reset` draw the random words they need from the key
they are given with `random_words` (Threefry in counter mode, one block per two words). The
`*_from_bits` variants take those bits directly, which lets a training loop draw the bits of many
steps with one counter-based call.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np

from lakejax import maps
from lakejax.rng import random_words

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
NUM_ACTIONS = 4

# Default time limits, as gymnasium registers them. `FrozenLake-v1` keeps 100 steps even with
# `map_name="8x8"`; only `FrozenLake8x8-v1` has 200.
ENV_IDS: dict[str, dict[str, Any]] = {
    "FrozenLake-v1": {"map_name": "4x4", "max_episode_steps": 100},
    "FrozenLake8x8-v1": {"map_name": "8x8", "max_episode_steps": 200},
}

# Largest time limit: the step counter `EnvState.time` is int32.
MAX_EPISODE_STEPS = 2**31 - 1

# Row and column offsets of the four actions.
_DROW = np.array([0, 1, 0, -1], np.int32)
_DCOL = np.array([-1, 0, 1, 0], np.int32)


@dataclasses.dataclass(frozen=True)
class FrozenLake:
  """An immutable FrozenLake: a pytree whose array fields can be traced and vmapped.

  Attributes:
    tiles: `[nrow, ncol] int32` tile codes (`lakejax.maps.START/FROZEN/HOLE/GOAL`).
    is_slippery: `[] bool`.
    success_rate: `[] float` (JAX's default float), probability of moving as intended when slippery,
      in [0, 1].
    reward_schedule: `[3] float`, rewards for landing on (goal, hole, frozen).
    max_episode_steps: static Python int, the time limit. Static on purpose: it fixes the length
      of buffers (an episode's path) and of exact DP recursions. Changing it recompiles.

  The grid shape is static through `tiles.shape`. Everything else is an array leaf, so
  `jax.vmap` works over maps of one shape, slip rates and reward schedules; build a batch with
  `jax.tree.map(lambda *x: jnp.stack(x), *envs)`.
  """

  tiles: jax.Array
  is_slippery: jax.Array
  success_rate: jax.Array
  reward_schedule: jax.Array
  max_episode_steps: int = dataclasses.field(metadata={"static": True})

  @property
  def nrow(self) -> int:
    return self.tiles.shape[-2]

  @property
  def ncol(self) -> int:
    return self.tiles.shape[-1]

  @property
  def num_states(self) -> int:
    return self.tiles.shape[-2] * self.tiles.shape[-1]

  @property
  def num_actions(self) -> int:
    return NUM_ACTIONS

  def replace(self, **changes) -> "FrozenLake":
    return dataclasses.replace(self, **changes)


jax.tree_util.register_dataclass(
    FrozenLake,
    data_fields=["tiles", "is_slippery", "success_rate", "reward_schedule"],
    meta_fields=["max_episode_steps"],
)


@chex.dataclass(frozen=True)
class EnvState:
  """State of one FrozenLake episode.

  Attributes:
    pos: `[] int32`, flat position `row * ncol + col`.
    time: `[] int32`, steps taken in this episode.
  """

  pos: jax.Array
  time: jax.Array


def make(env_id: str = "FrozenLake-v1", *, desc=None, map_name: str | None = None,
         is_slippery: bool = True, success_rate: float = 1.0 / 3.0,
         reward_schedule=(1.0, 0.0, 0.0), max_episode_steps: int | None = None) -> FrozenLake:
  """Makes a FrozenLake with gymnasium's arguments and per-id defaults.

  Args:
    env_id: "FrozenLake-v1" (map 4x4, 100 steps) or "FrozenLake8x8-v1" (map 8x8, 200 steps).
    desc: a map as gymnasium's list of strings (or an int array of tile codes); overrides
      `map_name`.
    map_name: "4x4" or "8x8"; default from `env_id`. With "FrozenLake-v1" and `map_name="8x8"`
      the time limit stays 100, as in gymnasium.
    is_slippery: whether moves slip.
    success_rate: probability of the intended move when slippery, in [0, 1].
    reward_schedule: three finite numbers, the rewards for landing on (goal, hole, frozen).
    max_episode_steps: time limit (>= 1); default from `env_id`.

  Returns:
    A `FrozenLake`. Raises `ValueError` naming the field for any invalid argument.
  """
  if not isinstance(env_id, str) or env_id not in ENV_IDS:
    raise ValueError(f"env_id must be one of {sorted(ENV_IDS)}, got {env_id!r}")
  defaults = ENV_IDS[env_id]
  if map_name is not None and not isinstance(map_name, str):
    raise ValueError(f"map_name must be a string such as '4x4' or '8x8', got {map_name!r}")
  if desc is None:
    desc = maps.named_map(defaults["map_name"] if map_name is None else map_name)
  tiles = maps.parse_desc(desc)
  if max_episode_steps is None:
    max_episode_steps = defaults["max_episode_steps"]
  if (not isinstance(max_episode_steps, (int, np.integer)) or isinstance(max_episode_steps, bool)
      or not 1 <= max_episode_steps <= MAX_EPISODE_STEPS):
    raise ValueError(
        f"max_episode_steps must be an int in [1, {MAX_EPISODE_STEPS}], got {max_episode_steps!r}")
  if not isinstance(is_slippery, (bool, np.bool_)):
    raise ValueError(f"is_slippery must be a bool, got {is_slippery!r}")
  try:
    rate = float(success_rate)
  except (TypeError, ValueError):
    raise ValueError(f"success_rate must be a number in [0, 1], got {success_rate!r}") from None
  if not 0.0 <= rate <= 1.0:  # also rejects NaN
    raise ValueError(f"success_rate must be a number in [0, 1], got {success_rate!r}")
  try:
    schedule = np.asarray(reward_schedule, dtype=np.float64)
  except (TypeError, ValueError):
    raise ValueError(
        "reward_schedule must be three finite numbers (goal, hole, frozen), "
        f"got {reward_schedule!r}") from None
  if schedule.shape != (3,) or not np.all(np.isfinite(schedule)):
    raise ValueError(
        "reward_schedule must be three finite numbers (goal, hole, frozen), "
        f"got {reward_schedule!r}")
  return FrozenLake(
      tiles=jnp.asarray(tiles, jnp.int32),
      is_slippery=jnp.asarray(bool(is_slippery)),
      # JAX's default float: float32, or float64 when x64 is enabled (for 6-digit exact DP).
      success_rate=jnp.asarray(rate, jnp.result_type(float)),
      reward_schedule=jnp.asarray(schedule, jnp.result_type(float)),
      max_episode_steps=int(max_episode_steps),
  )


def to_desc(env: FrozenLake) -> list[str]:
  """The map of an (unbatched, concrete) env as gymnasium's list of strings."""
  return maps.tiles_to_desc(env.tiles)


# ----------------------------------------------------------------------------------------------
# Random bits. One uint32 word gives a float in [0, 1) with 24 bits of resolution.


def uniform_from_bits(bits: jax.Array) -> jax.Array:
  """uint32 bits -> float32 uniform in [0, 1), exactly representable (24-bit resolution)."""
  return (bits >> jnp.uint32(8)).astype(jnp.float32) * jnp.float32(2.0**-24)


def choose_index(bits: jax.Array, mask: jax.Array) -> jax.Array:
  """Uniform index among the True entries of `mask` (last axis), from one uint32 word.

  Returns -1 when `mask` has no True entry.
  """
  count = mask.sum(axis=-1)
  u = uniform_from_bits(bits)
  rank = jnp.minimum((u * count).astype(jnp.int32), count - 1)  # in 0..count-1
  cum = jnp.cumsum(mask, axis=-1) - 1
  hit = mask & (cum == rank[..., None])
  return jnp.where(count > 0, jnp.argmax(hit, axis=-1), -1).astype(jnp.int32)


# ----------------------------------------------------------------------------------------------
# Dynamics.


def start_mask(env: FrozenLake) -> jax.Array:
  """`[S] bool`, the tiles a reset can start on."""
  return (env.tiles == maps.START).reshape(-1)


def terminal_mask(env: FrozenLake) -> jax.Array:
  """`[S] bool`, holes and goals."""
  flat = env.tiles.reshape(-1)
  return (flat == maps.HOLE) | (flat == maps.GOAL)


def reset_from_bits(bits: jax.Array, env: FrozenLake):
  """`reset` from one uint32 word of random bits. Returns `(obs, state)`."""
  pos = choose_index(bits, start_mask(env))
  state = EnvState(pos=pos, time=jnp.zeros((), jnp.int32))
  return pos, state


def tile_reward(env: FrozenLake, tile: jax.Array) -> jax.Array:
  """The reward of landing on `tile` (any shape of tile codes): `env.reward_schedule`'s goal,
  hole or frozen entry. Shared by the env's step, the exact solver and the model-based agents."""
  index = jnp.where(tile == maps.GOAL, 0, jnp.where(tile == maps.HOLE, 1, 2))
  return env.reward_schedule[index]


def move(env: FrozenLake, pos: jax.Array, direction: jax.Array) -> jax.Array:
  """The flat position one step from `pos` in `direction` (broadcast), clipped at the edges."""
  row, col = pos // env.ncol, pos % env.ncol
  row = jnp.clip(row + jnp.asarray(_DROW)[direction], 0, env.nrow - 1)
  col = jnp.clip(col + jnp.asarray(_DCOL)[direction], 0, env.ncol - 1)
  return row * env.ncol + col


def slip_direction(env: FrozenLake, action: jax.Array, u: jax.Array) -> jax.Array:
  """The direction actually moved, given a uniform `u` in [0, 1).

  gymnasium samples over `[(a - 1) % 4, a, (a + 1) % 4]` with probabilities
  `[fail, success_rate, fail]`; this inverts the same cumulative distribution.
  """
  fail = (1.0 - env.success_rate) / 2.0
  offset = jnp.where(u < fail, -1, jnp.where(u < fail + env.success_rate, 0, 1))
  offset = jnp.where(env.is_slippery, offset, 0)
  return (action + offset) % NUM_ACTIONS


def step_from_bits(bits: jax.Array, state: EnvState, action: jax.Array, env: FrozenLake):
  """`step` from one uint32 word of random bits (the slip draw)."""
  action = jnp.asarray(action, jnp.int32)
  valid_action = (action >= 0) & (action < NUM_ACTIONS)
  direction = slip_direction(env, jnp.clip(action, 0, NUM_ACTIONS - 1), uniform_from_bits(bits))
  new_pos = move(env, state.pos, direction)
  tile = env.tiles.reshape(-1)[new_pos]
  reward = tile_reward(env, tile)
  terminated = (tile == maps.HOLE) | (tile == maps.GOAL)
  # Holes and goals are absorbing: stepping from one stays put with reward 0 (gymnasium's P).
  already_done = terminal_mask(env)[state.pos]
  new_pos = jnp.where(already_done, state.pos, new_pos)
  reward = jnp.where(already_done, 0.0, reward)
  terminated = terminated | already_done
  time = state.time + 1
  # Invalid actions change nothing and flag themselves with a NaN reward.
  new_pos = jnp.where(valid_action, new_pos, state.pos)
  time = jnp.where(valid_action, time, state.time)
  reward = jnp.where(valid_action, reward, jnp.nan)
  terminated = terminated & valid_action
  truncated = (time >= env.max_episode_steps) & ~terminated & valid_action
  return new_pos, EnvState(pos=new_pos, time=time), reward, terminated, truncated


def reset(key: jax.Array, env: FrozenLake):
  """Starts an episode. Returns `(obs, state)`: `obs: [] int32`, `state: EnvState`.

  Unbatched; vmap over `key` (and `env`) for many episodes.
  """
  return reset_from_bits(random_words(key, 1)[0], env)


def _check_eager_action(action):
  if isinstance(action, (int, np.integer)) and not isinstance(action, bool):
    if not 0 <= int(action) < NUM_ACTIONS:
      raise ValueError(f"action must be in 0..3 (left, down, right, up), got {action}")


def step(key: jax.Array, state: EnvState, action, env: FrozenLake):
  """One environment step, gymnasium's `FrozenLake-v1` under its `TimeLimit`.

  Args:
    key: a `jax.random` key (one random word is drawn from it with `random_words`).
    state: the current `EnvState`.
    action: `[] int32` in 0..3 (left, down, right, up).
    env: a `FrozenLake`.

  Returns:
    `(obs, state, reward, terminated, truncated)` with `obs: [] int32`, `reward: [] float32`,
    `terminated, truncated: [] bool`. No auto-reset: see `step_auto_reset`.
  """
  _check_eager_action(action)
  return step_from_bits(random_words(key, 1)[0], state, action, env)


def step_auto_reset_from_bits(bits: jax.Array, state: EnvState, action, env: FrozenLake):
  """`step_auto_reset` from two uint32 words: `bits[0]` slips, `bits[1]` draws the next start."""
  obs, next_state, reward, terminated, truncated = step_from_bits(bits[0], state, action, env)
  reset_obs, reset_state = reset_from_bits(bits[1], env)
  done = terminated | truncated
  obs = jnp.where(done, reset_obs, obs)
  next_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, next_state)
  return obs, next_state, reward, terminated, truncated


def step_auto_reset(key: jax.Array, state: EnvState, action, env: FrozenLake):
  """`step`, then a fresh episode when it terminated or truncated (training loops).

  The returned `obs`/`state` are the new episode's start when the step ended an episode;
  `reward`, `terminated` and `truncated` describe the step that was taken.
  """
  _check_eager_action(action)
  return step_auto_reset_from_bits(random_words(key, 2), state, action, env)


# ----------------------------------------------------------------------------------------------
# The exact model.


@chex.dataclass(frozen=True)
class Transitions:
  """The exact model of a FrozenLake, equal to gymnasium's `env.unwrapped.P`.

  Attributes:
    probs: `[S, A, S']`, P(s' | s, a), duplicate outcomes summed. In the dtype of
      `env.success_rate`: float32 by default (the optimum is then good to ~5e-6, as 1/3 is not a
      float32), float64 when JAX's x64 mode is on.
    rewards: `[S, A, S']`, reward for landing on s' from s (0 from a terminal s).
    terminal: `[S] bool`, holes and goals (absorbing: `probs[s, a, s] = 1`).
    start: `[S] float32`, the reset distribution (uniform over `S` tiles).
    goal: `[S] bool`, goal tiles.
  """

  probs: jax.Array
  rewards: jax.Array
  terminal: jax.Array
  start: jax.Array
  goal: jax.Array


def transitions(env: FrozenLake) -> Transitions:
  """The exact transition tensor of `env` (jittable, vmappable over envs)."""
  num_states = env.num_states
  states = jnp.arange(num_states)
  fail = (1.0 - env.success_rate) / 2.0
  offsets = jnp.array([-1, 0, 1])
  offset_probs = jnp.where(env.is_slippery, jnp.stack([fail, env.success_rate, fail]),
                           jnp.array([0.0, 1.0, 0.0]))
  actions = jnp.arange(NUM_ACTIONS)
  directions = (actions[:, None] + offsets[None, :]) % NUM_ACTIONS  # [A, 3]
  landing = move(env, states[:, None, None], directions[None, :, :])  # [S, A, 3]
  dtype = jnp.result_type(env.success_rate, jnp.float32)
  one_hot = jax.nn.one_hot(landing, num_states, dtype=dtype)  # [S, A, 3, S']
  probs = jnp.einsum("sakt,k->sat", one_hot, offset_probs.astype(dtype))
  terminal = terminal_mask(env)
  stay = jnp.broadcast_to(jnp.eye(num_states, dtype=dtype)[:, None, :], probs.shape)
  probs = jnp.where(terminal[:, None, None], stay, probs)
  landing_reward = tile_reward(env, env.tiles.reshape(-1))  # [S']
  rewards = jnp.where(terminal[:, None, None], 0.0,
                      jnp.broadcast_to(landing_reward[None, None, :], probs.shape))
  start = start_mask(env).astype(dtype)
  return Transitions(probs=probs, rewards=rewards.astype(dtype), terminal=terminal,
                     start=start / start.sum(), goal=env.tiles.reshape(-1) == maps.GOAL)
