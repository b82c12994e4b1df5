"""lakejax's FrozenLake behind gymnax's `Environment` API (gymnax >= 1.0.1; optional extra).

Imported on demand only (`lakejax.gymnax_env(...)` imports it): `import lakejax` never imports
gymnax.

  environment, params = lakejax.gymnax_env(lakejax.make("FrozenLake-v1"))
  obs, state = environment.reset(key, params)
  obs, state, reward, terminated, truncated, info = environment.step(key, state, action, params)

gymnax 1.x conventions, as its own environments: `step` auto-resets (the returned `obs` and
`state` start a new episode when the step ended one), returns `(obs, state, reward, terminated,
truncated, info)` with `info = {"prob", "terminated", "truncated", "final_observation"}`;
`truncated` is `state.time >= params.max_steps_in_episode` after the step, also when the same
step terminated (gymnax's and gymnasium's `TimeLimit` convention; `lakejax.step` reports that
step as terminated only).

The whole lakejax `FrozenLake` pytree is in `params.lake`, so `jax.vmap` over params runs many
maps (of one shape), slip rates, reward schedules and time limits at once; gymnax's own
FrozenLake fixes its map and slip rate on the `Environment` object.

Randomness, for bit-for-bit comparisons: `reset(key, params)` is `lakejax.reset(key, lake)`;
`step(key, ...)` is `lakejax.step_auto_reset(key, ...)` (the key is not split first: the slip
and the next start come from the two words of `random_words(key, 2)`), with the truncation
convention above.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnax  # first: a missing gymnax fails here, with gymnax's name
import jax
import jax.numpy as jnp
from flax import struct
from gymnax.environments import environment
from gymnax.environments import spaces
from gymnax.wrappers import purerl

from lakejax import env as env_lib
from lakejax.rng import random_words

del gymnax


@struct.dataclass
class LakeParams(environment.EnvParams):
  """gymnax params of a lakejax FrozenLake.

  Attributes:
    max_steps_in_episode: `[] int32`, the time limit (gymnax's field; traced, so it vmaps).
    lake: the `lakejax.FrozenLake` (its array leaves vmap; its static `max_episode_steps` is
      not used for stepping here, only `max_steps_in_episode` is).
  """

  lake: Any = None


class FrozenLake(environment.Environment[env_lib.EnvState, LakeParams]):
  """gymnax `Environment` over lakejax's pure FrozenLake step.

  The state is `lakejax.EnvState` (`pos: [] int32`, `time: [] int32`); the observation is `pos`.
  The object holds only a default lake (for `default_params`); everything else is in params.
  """

  def __init__(self, lake: env_lib.FrozenLake):
    super().__init__()
    self._default_lake = lake

  @property
  def default_params(self) -> LakeParams:
    return LakeParams(max_steps_in_episode=jnp.asarray(self._default_lake.max_episode_steps,
                                                       jnp.int32),
                      lake=self._default_lake)

  @property
  def name(self) -> str:
    return "lakejax/FrozenLake-v1"

  @property
  def num_actions(self) -> int:
    return env_lib.NUM_ACTIONS

  @partial(jax.jit, static_argnames=("self",))
  def step(self, key: jax.Array, state: env_lib.EnvState, action, params: LakeParams | None = None):
    """`lakejax.step_auto_reset(key, state, action, params.lake)`, gymnax's return tuple."""
    if params is None:
      params = self.default_params
    lake = params.lake
    bits = random_words(key, 2)
    obs_st, state_st, reward, terminated, _ = env_lib.step_from_bits(bits[0], state, action, lake)
    truncated = state_st.time >= params.max_steps_in_episode
    done = terminated | truncated
    obs_re, state_re = env_lib.reset_from_bits(bits[1], lake)
    info = {"prob": self._prob(bits[0], state, action, lake), "terminated": terminated,
            "truncated": truncated, "final_observation": obs_st}
    state = jax.tree.map(lambda r, s: jnp.where(done, r, s), state_re, state_st)
    obs = jnp.where(done, obs_re, obs_st)
    return obs, state, reward, terminated, truncated, info

  @staticmethod
  def _prob(bits, state, action, lake):
    """Probability of the slip outcome taken (gymnasium's `info["prob"]`)."""
    action = jnp.asarray(action, jnp.int32)
    direction = env_lib.slip_direction(lake, action, env_lib.uniform_from_bits(bits))
    fail = (1.0 - lake.success_rate) / 2.0
    prob = jnp.where(direction == action, lake.success_rate, fail)
    certain = ~lake.is_slippery | env_lib.terminal_mask(lake)[state.pos]
    return jnp.where(certain, jnp.ones_like(prob), prob)

  def step_env(self, key, state, action, params):
    """The raw transition (no time limit, no reset): `lakejax.step` with `key`."""
    prob = self._prob(random_words(key, 1)[0], state, action, params.lake)
    obs, state, reward, terminated, _ = env_lib.step(key, state, action, params.lake)
    return obs, state, reward, terminated, {"prob": prob}

  def reset_env(self, key, params):
    """`lakejax.reset(key, params.lake)`: the start is uniform over the `S` tiles."""
    return env_lib.reset(key, params.lake)

  def observe(self, key, state, action, params):
    del key, action, params
    return state.pos

  def is_terminated(self, state, params):
    return env_lib.terminal_mask(params.lake)[state.pos]

  def action_space(self, params: LakeParams | None = None) -> spaces.Discrete:
    del params
    return spaces.Discrete(env_lib.NUM_ACTIONS)

  def observation_space(self, params: LakeParams | None = None) -> spaces.Discrete:
    lake = (params or self.default_params).lake
    return spaces.Discrete(lake.num_states)

  def state_space(self, params: LakeParams | None = None) -> spaces.Dict:
    params = params or self.default_params
    return spaces.Dict({"pos": spaces.Discrete(params.lake.num_states),
                        "time": spaces.Discrete(int(params.max_steps_in_episode) + 1)})


def gymnax_env(lake: env_lib.FrozenLake) -> tuple[FrozenLake, LakeParams]:
  """`(environment, params)` of gymnax's API for an unbatched lakejax `FrozenLake`."""
  if not isinstance(lake, env_lib.FrozenLake):
    raise ValueError(f"env must be a lakejax.FrozenLake (lakejax.make(...)), got {type(lake)}")
  if lake.tiles.ndim != 2:
    raise ValueError(f"env must be unbatched (tiles of rank 2), got tiles of shape "
                     f"{lake.tiles.shape}; vmap over params instead")
  environment_ = FrozenLake(lake)
  return environment_, environment_.default_params


class OneHotObservation(purerl.GymnaxWrapper):
  """Observations as one-hot `[S] float32` vectors (for function approximators).

  Also one-hot: `info["final_observation"]`, and the observation space, a `Box(0, 1, [S])`.
  """

  def observation_space(self, params=None) -> spaces.Box:
    num_states = self._env.observation_space(params).n
    return spaces.Box(0.0, 1.0, (num_states,), jnp.float32)

  def _one_hot(self, obs, params):
    return jax.nn.one_hot(obs, self._env.observation_space(params).n, dtype=jnp.float32)

  @partial(jax.jit, static_argnames=("self",))
  def reset(self, key, params=None):
    obs, state = self._env.reset(key, params)
    return self._one_hot(obs, params), state

  @partial(jax.jit, static_argnames=("self",))
  def step(self, key, state, action, params=None):
    obs, state, reward, terminated, truncated, info = self._env.step(key, state, action, params)
    info = {**info, "final_observation": self._one_hot(info["final_observation"], params)}
    return self._one_hot(obs, params), state, reward, terminated, truncated, info
