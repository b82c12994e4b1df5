"""lakejax's FrozenLake behind gymnasium's `Env` and `VectorEnv` APIs.

`import lakejax` registers `lakejax/FrozenLake-v1` (4x4, `TimeLimit(100)`) and
`lakejax/FrozenLake8x8-v1` (8x8, `TimeLimit(200)`), with gymnasium's own FrozenLake keyword
arguments and defaults (`desc`, `map_name`, `is_slippery`, `success_rate`, `reward_schedule`,
`render_mode`; `max_episode_steps` goes to `gymnasium.make`):

  env = gymnasium.make("lakejax/FrozenLake-v1", is_slippery=True)
  envs = gymnasium.make_vec("lakejax/FrozenLake-v1", num_envs=64,
                            vectorization_mode="vector_entry_point")

The single env is stepped by `lakejax.reset` / `lakejax.step` inside one jitted call per step
and returns what gymnasium's FrozenLake returns: Python ints as observations, `info =
{"prob": p}` with `p` the probability of the slip outcome taken (gymnasium's `P[s][a][i][0]`,
not summed over outcomes landing on the same tile), the time limit from gymnasium's own
`TimeLimit` wrapper (so both flags are set when the last allowed step also terminates).

Randomness: `reset(seed=s)` seeds `np_random` (as every gymnasium env does) and sets the JAX
key to `PRNGKey(np_random.integers(2**32))`; each later `reset` and `step` splits the key once,
`key, sub = jax.random.split(key)`, and passes `sub` to `lakejax.reset` / `lakejax.step`.

gymnasium's own functional-JAX base (`gymnasium.envs.functional_jax_env.FunctionalJaxEnv`) is
not used: it returns JAX arrays as observations (which `check_env` rejects for a `Discrete`
space; gymnasium registers its JAX tabular envs with `disable_env_checker=True`), its
`transition_info` gets no key (so it cannot tell which slip was taken, as `prob` needs), and
it dispatches one jitted function per part of a step.
"""

from __future__ import annotations

from contextlib import closing
from io import StringIO

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.utils import colorize
from gymnasium.vector import AutoresetMode

from lakejax import env as env_lib
from lakejax import maps
from lakejax.rng import random_words

ENV_IDS = {"lakejax/FrozenLake-v1": "FrozenLake-v1",
           "lakejax/FrozenLake8x8-v1": "FrozenLake8x8-v1"}
RENDER_MODES = ("ansi",)
_ACTION_NAMES = ("Left", "Down", "Right", "Up")


def _make_lake(desc, map_name, is_slippery, success_rate, reward_schedule,
               max_episode_steps) -> env_lib.FrozenLake:
  if desc is None and map_name is None:  # gymnasium draws a random 8x8 map then
    seed = int(np.random.default_rng().integers(2**32))
    desc = maps.generate_random_map(jax.random.PRNGKey(seed))
  return env_lib.make("FrozenLake-v1", desc=desc, map_name=map_name, is_slippery=is_slippery,
                      success_rate=success_rate, reward_schedule=reward_schedule,
                      max_episode_steps=max_episode_steps)


def _check_render_mode(render_mode):
  if render_mode is not None and render_mode not in RENDER_MODES:
    raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got "
                     f"{render_mode!r}")


def _slipped(key: jax.Array, state: env_lib.EnvState, action: jax.Array,
             lake: env_lib.FrozenLake) -> jax.Array:
  """`[] bool`, whether `lakejax.step(key, state, action, lake)` slipped sideways.

  Reads the same random word as `lakejax.step` (`random_words(key, 1)[0]`).
  """
  u = env_lib.uniform_from_bits(random_words(key, 1)[0])
  return env_lib.slip_direction(lake, action, u) != action


@jax.jit
def _reset(key, lake):
  """Returns `uint32 [4]`: the next key (2 words), the start position, 0 (the time)."""
  key, sub = jax.random.split(key)
  _, state = env_lib.reset(sub, lake)
  return jnp.concatenate([key, jnp.stack([state.pos, state.time]).astype(jnp.uint32)])


@jax.jit
def _step(key, pos, time, action, lake):
  """One step from host-side values, packed into one `uint32 [7]` array (one transfer back).

  Returns: the next key (2 words), position, time, terminated, the outcome (0 the intended
  move, 1 a slip sideways, 2 a step from a terminal tile, where gymnasium's `prob` is 1), the
  reward's float32 bits.
  """
  key, sub = jax.random.split(key)
  state = env_lib.EnvState(pos=pos, time=time)
  _, next_state, reward, terminated, _ = env_lib.step(sub, state, action, lake)
  outcome = jnp.where(env_lib.terminal_mask(lake)[pos], 2,
                      _slipped(sub, state, action, lake).astype(jnp.int32))
  words = jnp.stack([next_state.pos, next_state.time, terminated, outcome]).astype(jnp.uint32)
  reward_bits = jax.lax.bitcast_convert_type(reward.astype(jnp.float32), jnp.uint32)
  return jnp.concatenate([key, words, reward_bits[None]])


def _check_action(action, num_envs: int | None = None) -> np.ndarray:
  array = np.asarray(action)
  shape = () if num_envs is None else (num_envs,)
  if (array.shape != shape or not np.issubdtype(array.dtype, np.integer)
      or np.any((array < 0) | (array >= env_lib.NUM_ACTIONS))):
    raise ValueError(f"action must be {'an int' if num_envs is None else f'{num_envs} ints'} "
                     f"in 0..3 (left, down, right, up), got {action!r}")
  return array.astype(np.int32)


def _render_ansi(desc: list[str], pos: int, last_action: int | None) -> str:
  """gymnasium's FrozenLake text rendering of one state."""
  ncol = len(desc[0])
  grid = [list(row) for row in desc]
  row, col = pos // ncol, pos % ncol
  grid[row][col] = colorize(grid[row][col], "red", highlight=True)
  with closing(StringIO()) as out:
    out.write("\n" if last_action is None else f"  ({_ACTION_NAMES[last_action]})\n")
    out.write("\n".join("".join(line) for line in grid) + "\n")
    return out.getvalue()


class FrozenLakeEnv(gym.Env):
  """gymnasium's `FrozenLakeEnv` API, stepped by lakejax's pure `step`.

  Args (gymnasium's, with its defaults):
    render_mode: None or "ansi".
    desc: a map (list of strings); overrides `map_name`. With `desc` and `map_name` both None,
      a random 8x8 map (gymnasium's `generate_random_map` distribution) is drawn.
    map_name: "4x4" or "8x8".
    is_slippery, success_rate, reward_schedule: as in `lakejax.make`.
    max_episode_steps: only fills `lake.max_episode_steps` (for `lakejax.evaluate_policy`);
      the time limit itself is the `TimeLimit` wrapper that `gymnasium.make` adds.

  Attributes:
    lake: the `lakejax.FrozenLake` pytree, with the time limit of `spec` when made by
      `gymnasium.make`: pass it to `lakejax.transitions`, `evaluate_policy`, `optimal_success`.
  """

  metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

  def __init__(self, render_mode: str | None = None, desc=None, map_name: str | None = "4x4",
               is_slippery: bool = True, success_rate: float = 1.0 / 3.0,
               reward_schedule=(1, 0, 0), max_episode_steps: int = 100):
    _check_render_mode(render_mode)
    self._lake = _make_lake(desc, map_name, is_slippery, success_rate, reward_schedule,
                            max_episode_steps)
    self.render_mode = render_mode
    self.desc = env_lib.to_desc(self._lake)
    self.nrow, self.ncol = self._lake.nrow, self._lake.ncol
    self.observation_space = spaces.Discrete(self._lake.num_states)
    self.action_space = spaces.Discrete(env_lib.NUM_ACTIONS)
    self._success_rate = float(success_rate)
    self._is_slippery = bool(is_slippery)
    # The reward of each landing tile as the caller's Python numbers (gymnasium returns them
    # as given: int 1 with the default schedule); lakejax's float32 reward picks the entry.
    goal, hole, frozen = reward_schedule
    self._tile_rewards = {maps.GOAL: goal, maps.HOLE: hole, maps.FROZEN: frozen,
                          maps.START: frozen}
    self._tiles = np.asarray(self._lake.tiles).reshape(-1)
    self._key = None  # np.uint32 [2], a raw `jax.random.PRNGKey`
    self._time = None  # steps since reset (the wrapped `EnvState.time`)
    self.s = None
    self.lastaction = None

  @property
  def lake(self) -> env_lib.FrozenLake:
    limit = getattr(self.spec, "max_episode_steps", None)
    if limit is not None and limit != self._lake.max_episode_steps:
      return self._lake.replace(max_episode_steps=int(limit))
    return self._lake

  def reset(self, *, seed: int | None = None, options: dict | None = None):
    super().reset(seed=seed)
    if seed is not None or self._key is None:
      self._key = np.asarray(jax.random.PRNGKey(int(self.np_random.integers(2**32))))
    out = np.asarray(_reset(self._key, self._lake))
    self._key, self.s, self._time = out[:2], int(out[2]), int(out[3])
    self.lastaction = None
    return self.s, {"prob": 1}

  def step(self, action):
    if self.s is None:
      raise gym.error.ResetNeeded("Call reset() before step().")
    action = _check_action(action)
    out = np.asarray(_step(self._key, np.int32(self.s), np.int32(self._time), action,
                           self._lake))
    self._key, self.s, self._time = out[:2], int(out[2]), int(out[3])
    terminated, outcome = bool(out[4]), int(out[5])
    reward = 0 if outcome == 2 else self._tile_rewards[int(self._tiles[self.s])]
    assert np.float32(reward) == out[6:7].view(np.float32)[0]  # lakejax's own reward
    if outcome == 2 or not self._is_slippery:
      prob = 1.0
    else:
      prob = (1.0 - self._success_rate) / 2.0 if outcome == 1 else self._success_rate
    self.lastaction = int(action)
    # truncated=False: the time limit is gymnasium's `TimeLimit` wrapper, as for FrozenLake.
    return self.s, reward, terminated, False, {"prob": prob}

  def render(self):
    if self.render_mode is None:
      gym.logger.warn(
          "You are calling render method without specifying any render mode. You can specify "
          f'the render_mode at initialization, e.g. gym.make("{getattr(self.spec, "id", "")}",'
          ' render_mode="ansi")')
      return None
    return _render_ansi(self.desc, self.s, self.lastaction)


@jax.jit
def _vector_reset(key, lake, num_envs_array):
  key, sub = jax.random.split(key)
  keys = jax.random.split(sub, num_envs_array.shape[0])
  _, state = jax.vmap(env_lib.reset, in_axes=(0, None))(keys, lake)
  return key, state


@jax.jit
def _vector_step(key, state, done_tm1, actions, lake):
  key, sub = jax.random.split(key)
  keys = jax.random.split(sub, actions.shape[0])

  def one(key, state, done_tm1, action):
    _, next_state, reward, terminated, _ = env_lib.step(key, state, action, lake)
    truncated = next_state.time >= lake.max_episode_steps  # `TimeLimit`: also when terminated
    slipped = _slipped(key, state, action, lake)
    was_terminal = env_lib.terminal_mask(lake)[state.pos]
    # NEXT_STEP autoreset: an env that ended on the previous step is reset now, action ignored.
    _, reset_state = env_lib.reset(key, lake)
    next_state = jax.tree.map(lambda r, s: jnp.where(done_tm1, r, s), reset_state, next_state)
    reward = jnp.where(done_tm1, 0.0, reward)
    terminated = terminated & ~done_tm1
    truncated = truncated & ~done_tm1
    return next_state, reward, terminated, truncated, slipped & ~done_tm1, was_terminal | done_tm1

  return (key,) + jax.vmap(one)(keys, state, done_tm1, actions)


class FrozenLakeVectorEnv(gym.vector.VectorEnv):
  """`num_envs` FrozenLakes in one `vmap`, gymnasium's `VectorEnv` API (NEXT_STEP autoreset).

  Each env follows `FrozenLakeEnv` under `TimeLimit(max_episode_steps)`. As in gymnasium's
  `SyncVectorEnv` with its default autoreset mode, the step after an episode ended resets that
  env (its action is ignored) and returns its first observation with reward 0 and both flags
  False. Observations, rewards and flags are NumPy arrays; `info = {"prob": [N], "_prob": [N]}`.
  """

  metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4,
              "autoreset_mode": AutoresetMode.NEXT_STEP}

  def __init__(self, num_envs: int, render_mode: str | None = None, desc=None,
               map_name: str | None = "4x4", is_slippery: bool = True,
               success_rate: float = 1.0 / 3.0, reward_schedule=(1.0, 0.0, 0.0),
               max_episode_steps: int = 100):
    if (not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool)
        or num_envs < 1):
      raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
    _check_render_mode(render_mode)
    self.lake = _make_lake(desc, map_name, is_slippery, success_rate, reward_schedule,
                           max_episode_steps)
    self.num_envs = int(num_envs)
    self.render_mode = render_mode
    self.desc = env_lib.to_desc(self.lake)
    self.single_observation_space = spaces.Discrete(self.lake.num_states)
    self.single_action_space = spaces.Discrete(env_lib.NUM_ACTIONS)
    self.observation_space = gym.vector.utils.batch_space(self.single_observation_space,
                                                          self.num_envs)
    self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
    self._success_rate = float(success_rate)
    self._is_slippery = bool(is_slippery)
    self._key = None
    self._state = None
    self._done = np.zeros(self.num_envs, bool)

  def reset(self, *, seed: int | None = None, options: dict | None = None):
    super().reset(seed=seed)
    if seed is not None or self._key is None:
      self._key = jax.random.PRNGKey(int(self.np_random.integers(2**32)))
    self._key, self._state = _vector_reset(self._key, self.lake, jnp.zeros(self.num_envs))
    self._done = np.zeros(self.num_envs, bool)
    obs = np.asarray(self._state.pos, np.int64)
    return obs, {"prob": np.ones(self.num_envs), "_prob": np.ones(self.num_envs, bool)}

  def step(self, actions):
    if self._state is None:
      raise gym.error.ResetNeeded("Call reset() before step().")
    actions = _check_action(actions, self.num_envs)
    out = jax.device_get(_vector_step(self._key, self._state, self._done, actions, self.lake))
    self._key, self._state, reward, terminated, truncated, slipped, no_slip = out
    fail = (1.0 - self._success_rate) / 2.0
    prob = np.where(slipped, fail, self._success_rate) if self._is_slippery else np.ones(
        self.num_envs)
    prob = np.where(no_slip, 1.0, prob)
    self._done = terminated | truncated
    obs = np.asarray(self._state.pos, np.int64)
    info = {"prob": prob, "_prob": np.ones(self.num_envs, bool)}
    return obs, reward.astype(np.float64), terminated, truncated, info

  def render(self):
    if self.render_mode is None:
      gym.logger.warn("You are calling render method without specifying any render mode.")
      return None
    return tuple(_render_ansi(self.desc, int(p), None) for p in np.asarray(self._state.pos))


def register() -> None:
  """Registers the ids of `ENV_IDS` with gymnasium; does nothing for ids already there."""
  for env_id, base_id in ENV_IDS.items():
    if env_id in gym.registry:
      continue
    max_steps = env_lib.ENV_IDS[base_id]["max_episode_steps"]
    gym.register(
        id=env_id,
        entry_point="lakejax.gymnasium_adapter:FrozenLakeEnv",
        vector_entry_point="lakejax.gymnasium_adapter:FrozenLakeVectorEnv",
        kwargs={"map_name": env_lib.ENV_IDS[base_id]["map_name"]},
        max_episode_steps=max_steps,
        reward_threshold=0.70 if base_id == "FrozenLake-v1" else 0.85,  # gymnasium's values
    )
