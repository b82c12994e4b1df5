"""A fixed policy that never learns: a baseline, and a policy whose values DP knows exactly.

`fixed_policy(probs)` acts by `probs`, `[S, A]` (stationary) or `[T, S, A]` (row `t` at elapsed
time `t`) action probabilities, drawn by inverse CDF from one uniform word per step. Its exact
success is `solve.evaluate_policy(env, probs).success`, which makes it the reference of every
check that a sampled score (raw success, its control-variate twin) estimates the right mean.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax import rng
from lakejax.agents import base

__all__ = ("FixedPolicyState", "fixed_policy")


@chex.dataclass(frozen=True)
class FixedPolicyState:
  """Attributes:
    env_state: the real environment's state.
    stats: episode bookkeeping.
    params: no hyperparameters (`{}`).
    env: the environment.
  """

  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: dict
  env: env_lib.FrozenLake


def fixed_policy(probs: jax.Array, name: str = "fixed_policy") -> base.Agent:
  """An agent acting by `probs`, `[S, A]` or `[T, S, A]` action probabilities (rows sum to 1).

  Randomness: step `t`'s key gives three words: the action's uniform, the slip, the next start.
  The greedy policy is the argmax of the first row (`probs[0]` when time-dependent); the
  episode's policy (for exact regret) is `probs` itself.
  """
  probs = jnp.asarray(probs, jnp.float32)
  if probs.ndim not in (2, 3) or probs.shape[-1] != env_lib.NUM_ACTIONS:
    raise ValueError(f"probs must be [S, {env_lib.NUM_ACTIONS}] or [T, S, "
                     f"{env_lib.NUM_ACTIONS}] action probabilities, got shape {probs.shape}")

  def init(key: jax.Array, env: env_lib.FrozenLake) -> FixedPolicyState:
    _, env_state = env_lib.reset(key, env)
    return FixedPolicyState(env_state=env_state, stats=base.init_stats(), params={}, env=env)

  def update(state: FixedPolicyState, key: jax.Array) -> FixedPolicyState:
    bits = rng.random_words(key, 3)
    row = probs[state.env_state.time] if probs.ndim == 3 else probs
    u = env_lib.uniform_from_bits(bits[0])
    action = jnp.minimum(jnp.searchsorted(jnp.cumsum(row[state.env_state.pos]), u, side="right"),
                         env_lib.NUM_ACTIONS - 1).astype(jnp.int32)
    step = base.real_step(state.env, state.env_state, state.stats, action, bits[1:])
    return state.replace(env_state=step.next_env_state, stats=step.stats)

  first = probs[0] if probs.ndim == 3 else probs
  return base.Agent(init=init, update=update, name=name,
                    greedy_policy=lambda s: jnp.argmax(first, axis=-1).astype(jnp.int32),
                    episode_policy=lambda s: probs)
