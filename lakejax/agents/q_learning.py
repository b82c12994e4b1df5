"""Tabular Q-learning with epsilon-greedy exploration (the paper's baseline).

What lakejax implements:

* `Q` starts at zero. Each real step from `s` picks a uniformly random action with probability
  `epsilon(episode)`, else `argmax_a Q(s, a)` with ties broken uniformly at random.
* TD target `r + gamma * max_a' Q(s', a')`, where the bootstrap is cut only when the step
  *terminated* (hole or goal); a time-limit truncation still bootstraps from `s'`, since the state
  itself is not terminal.
* Epsilon is a function of the number of completed episodes, given as an optax schedule or a
  constant. The default decays linearly from 1.0 to 0.01 over the first half of the run, then
  stays at 0.01. The paper does not give its schedule; this is lakejax's choice. "The run" is
  the one the agent is trained in: `lakejax.train` and `run_experiment` lay the default over
  their own `num_episodes` (`Agent.bind_run`). An agent built with `num_episodes=N` refuses a
  run of another length, and so does one whose `update` is traced outside a runner without
  `num_episodes`. A schedule you pass is used as you wrote it: its horizon is yours.
* Greedy policy: `argmax_a Q(s, a)`, ties to the lowest action index.
* Episode policy (for exact regret): the epsilon-greedy policy of `Q` as it is when the episode
  starts, `[S, A]` probabilities `epsilon / A + (1 - epsilon) / |ties| on the maximal actions`,
  with epsilon of the episode. Q-learning changes `Q` on every step, so this is the policy it
  commits to at the start, not exactly the one it follows through the episode.
"""

from __future__ import annotations

import functools
from typing import Callable

import chex
import jax
import jax.numpy as jnp
import optax

from lakejax import _checks
from lakejax import env as env_lib
from lakejax.agents import base


@chex.dataclass(frozen=True)
class QLearningParams:
  """Sweepable hyperparameters (pytree leaves).

  Attributes:
    alpha: `[]`, learning rate in (0, 1].
    gamma: `[]`, discount in [0, 1].
    epsilon: `[]`, the constant exploration rate; None (no leaf, so not sweepable) when epsilon
      follows a schedule.
  """

  alpha: jax.Array
  gamma: jax.Array
  epsilon: jax.Array | None


@chex.dataclass(frozen=True)
class QLearningState:
  """Attributes:
    q: `[S, A] float32` action values.
    env_state: the real environment's state.
    stats: episode bookkeeping.
    params: hyperparameters.
    env: the environment (carried so that vmap over maps is a vmap over states).
  """

  q: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: QLearningParams
  env: env_lib.FrozenLake


def default_epsilon_schedule(num_episodes: int) -> optax.Schedule:
  """Linear 1.0 -> 0.01 over the first half of `num_episodes` episodes, then held at 0.01."""
  return optax.linear_schedule(1.0, 0.01, transition_steps=max(1, num_episodes // 2))


def q_learning(alpha=0.1, gamma=0.99, epsilon: float | Callable | None = None,
               num_episodes: int | None = None) -> base.Agent:
  """Tabular Q-learning.

  Args:
    alpha: learning rate in (0, 1]; may be traced (vmap over it).
    gamma: discount in [0, 1]; may be traced.
    epsilon: an optax schedule `episode -> epsilon` (used as given), or a constant in [0, 1]
      (may be traced; the only case where `params.epsilon` exists and can be swept), or None for
      `default_epsilon_schedule` laid over the run.
    num_episodes: with `epsilon=None`, the run length the default decay is laid over (static);
      None (default): the length of the run the agent is trained in. Given, a run of another
      length is refused before anything compiles.

  Returns:
    An `Agent`; its state is a `QLearningState`.
  """
  _checks.check_real("alpha", alpha, 0, 1, low_open=True)
  _checks.check_real("gamma", gamma, 0, 1)
  _checks.check_int("num_episodes", num_episodes, 1, allow_none=True)
  if epsilon is None:
    if num_episodes is None:
      # Unbound until a runner lays it over its run; one agent per length, so jit caches hit.
      bind_run = functools.lru_cache(maxsize=None)(
          lambda n: _fixed_length(_agent(alpha, gamma, default_epsilon_schedule(n), None), n))
      return _agent(alpha, gamma, None, None)._replace(bind_run=bind_run)
    return _fixed_length(_agent(alpha, gamma, default_epsilon_schedule(num_episodes), None),
                         num_episodes)
  if num_episodes is not None:
    raise ValueError("num_episodes only sets the horizon of the default epsilon decay; with "
                     f"epsilon={epsilon!r} given, leave num_episodes=None")
  if callable(epsilon):
    return _agent(alpha, gamma, epsilon, None)
  _checks.check_real("epsilon", epsilon, 0, 1)
  return _agent(alpha, gamma, None, epsilon)


def _fixed_length(agent: base.Agent, num_episodes: int) -> base.Agent:
  """`agent`, refusing runs of other than `num_episodes` episodes."""
  def bind_run(run_episodes: int) -> base.Agent:
    if run_episodes != num_episodes:
      raise ValueError(
          f"q_learning's default epsilon decay is laid over num_episodes={num_episodes}, but the "
          f"run has {run_episodes} episodes: build the agent with num_episodes={run_episodes}, or "
          "with num_episodes=None to follow the run")
    return bound
  bound = agent._replace(bind_run=bind_run)
  return bound


def _agent(alpha, gamma, schedule, constant_epsilon) -> base.Agent:
  """The agent. Exactly one of `schedule` and `constant_epsilon` is set, except for the unbound
  default (both None), whose `update` refuses to be traced."""

  def init(key: jax.Array, env: env_lib.FrozenLake) -> QLearningState:
    _, env_state = env_lib.reset(key, env)
    epsilon = None if constant_epsilon is None else jnp.asarray(constant_epsilon, jnp.float32)
    return QLearningState(
        q=jnp.zeros((env.num_states, env.num_actions), jnp.float32),
        env_state=env_state,
        stats=base.init_stats(),
        params=QLearningParams(alpha=jnp.asarray(alpha, jnp.float32),
                               gamma=jnp.asarray(gamma, jnp.float32), epsilon=epsilon),
        env=env,
    )

  def update(state: QLearningState, key: jax.Array) -> QLearningState:
    if schedule is None and constant_epsilon is None:
      raise ValueError(
          "q_learning() with the default epsilon decay and num_episodes=None follows the run it "
          "is trained in: train it with lakejax.train / run_experiment, or build it with "
          "num_episodes=N (or agents.for_run(agent, N)) to step it by hand")
    bits = env_lib.random_words(key, 4)
    s = state.env_state.pos
    eps = state.params.epsilon if schedule is None else schedule(state.stats.episodes)
    explore = env_lib.uniform_from_bits(bits[0]) < eps
    random_action = (bits[1] >> jnp.uint32(30)).astype(jnp.int32)  # top 2 bits: uniform 0..3
    greedy_action = base.argmax_random_tie(bits[1], state.q[s])
    action = jnp.where(explore, random_action, greedy_action)

    step = base.real_step(state.env, state.env_state, state.stats, action, bits[2:])
    bootstrap = jnp.where(step.terminated, 0.0, state.q[step.obs].max())
    target = step.reward + state.params.gamma * bootstrap
    q_sa = state.q[s, action]
    q = state.q.at[s, action].set(q_sa + state.params.alpha * (target - q_sa))
    return state.replace(q=q, env_state=step.next_env_state, stats=step.stats)

  def greedy_policy(state: QLearningState) -> jax.Array:
    return jnp.argmax(state.q, axis=-1).astype(jnp.int32)

  def episode_policy(state: QLearningState) -> jax.Array:
    if schedule is None and constant_epsilon is None:
      raise ValueError("q_learning() with the default epsilon decay follows the run it is "
                       "trained in: lay it over a run first (agents.for_run(agent, N))")
    eps = state.params.epsilon if schedule is None else schedule(state.stats.episodes)
    greedy = base.tie_probabilities(state.q)
    return eps / state.q.shape[-1] + (1.0 - eps) * greedy

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy, name="q_learning",
                    episode_policy=episode_policy)
