"""Posterior sampling for reinforcement learning (Osband, Russo and Van Roy 2013, "(More) efficient
reinforcement learning via posterior sampling"), on FrozenLake's finite horizon.

What lakejax implements:

* Known: the map (landing rewards under `env.reward_schedule`, terminal tiles) and the time
  limit `T` (see `lakejax.agents.model_based`). Unknown: the next-tile distribution of each
  `(s, a)`. Its prior is a Dirichlet with concentration `prior` on each of the up to 3 distinct
  tiles the moves `a - 1, a, a + 1` can land on (the support; the paper's prior is over all `S`
  tiles, lakejax restricts it to the tiles the map's geometry allows, which the slip rule makes
  known: a choice). The posterior is Dirichlet(`prior + counts`), `counts [S, A, 3]` the
  observed transitions.
* At the start of every episode (`begin_episode`, in the `update` that takes the episode's first
  step): one MDP is sampled from the posterior, independently per `(s, a)`, as normalised gamma
  draws (`jax.random.loggamma`, in log space so that small concentrations cannot underflow to
  0/0) from `fold_in(key, 1)` of that step's key, and solved by finite-horizon DP over the whole
  time limit (`model_based.plan`: `T` backups of `S^2 A` multiply-adds each, ties to the lowest
  action index). Every episode starts at elapsed time 0, so "the remaining time limit" at the
  episode start is all `T` steps. The episode follows that plan's time-dependent policy
  `[T, S]`: action `policy[t, s]` at elapsed time `t`.
* The posterior changes on every step (a count), but the plan only at episode starts, as in the
  paper's episodic PSRL.
* `episode_policy`: the plan, one-hot `[T, S, A]`: exactly the policy followed in the episode.
* Greedy policy (scored by the runner): the `t = 0` row of the DP solution of the posterior
  *mean* model (`(prior + counts) / sum`), i.e. its best first action with the whole time limit
  left, as a stationary `[S]` policy. It does not sample, so it is the posterior's best guess.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import rng
from lakejax.agents import base
from lakejax.agents import model_based


@chex.dataclass(frozen=True)
class PSRLParams:
  """Sweepable hyperparameters (pytree leaves).

  Attributes:
    prior: `[] float32`, Dirichlet concentration per support tile, > 0.
  """

  prior: jax.Array


@chex.dataclass(frozen=True)
class PSRLState:
  """Attributes:
    counts: `[S, A, 3] int32`, observed transitions per support slot (`model_based`).
    policy: `[T, S] int32`, the plan of the episode last begun.
    plan_for: `[] int32`, the episode index that plan was made for (-1 before the first).
    env_state: the real environment's state.
    stats: episode bookkeeping.
    params: hyperparameters.
    env: the environment.
  """

  counts: jax.Array
  policy: jax.Array
  plan_for: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: PSRLParams
  env: env_lib.FrozenLake


def sample_model(key: jax.Array, counts: jax.Array, prior: jax.Array,
                 nb: model_based.Neighbours) -> jax.Array:
  """`[S, A, 3]` support probabilities drawn from Dirichlet(`prior + counts`) per `(s, a)`."""
  alpha = prior + counts.astype(jnp.float32)
  log_g = jax.random.loggamma(key, alpha)
  log_g = jnp.where(nb.distinct, log_g, -jnp.inf)
  return jax.nn.softmax(log_g, axis=-1)


def posterior_mean(counts: jax.Array, prior: jax.Array, nb: model_based.Neighbours) -> jax.Array:
  alpha = jnp.where(nb.distinct, prior + counts.astype(jnp.float32), 0.0)
  return alpha / alpha.sum(axis=-1, keepdims=True)


def psrl(prior=1.0) -> base.Agent:
  """PSRL with a Dirichlet posterior per `(s, a)` (see the module docstring).

  Args:
    prior: Dirichlet concentration per support tile, finite and > 0; may be traced.

  Returns:
    An `Agent` with `begin_episode`, `step_in_episode` and `episode_policy`; its state is a
    `PSRLState`.
  """
  _checks.check_real("prior", prior, 0, low_open=True)

  def init(key: jax.Array, env: env_lib.FrozenLake) -> PSRLState:
    _, env_state = env_lib.reset(key, env)
    return PSRLState(
        counts=jnp.zeros((env.num_states, env.num_actions, model_based.NUM_OUTCOMES), jnp.int32),
        policy=jnp.zeros((env.max_episode_steps, env.num_states), jnp.int32),
        plan_for=jnp.full((), -1, jnp.int32),
        env_state=env_state, stats=base.init_stats(),
        params=PSRLParams(prior=jnp.asarray(prior, jnp.float32)), env=env)

  def begin_episode(state: PSRLState, key: jax.Array) -> PSRLState:
    nb = model_based.neighbours(state.env)
    p = sample_model(rng.fold_in(key, 1), state.counts, state.params.prior, nb)
    probs = model_based.dense(nb, p, state.env.num_states)
    policy, _ = model_based.plan(nb, probs, jnp.zeros(p.shape[:2], jnp.float32),
                                 state.env.max_episode_steps)
    return state.replace(policy=policy, plan_for=state.stats.episodes)

  step_in_episode = model_based.follow_plan
  update = model_based.plan_then_step(begin_episode)

  def greedy_policy(state: PSRLState) -> jax.Array:
    nb = model_based.neighbours(state.env)
    probs = model_based.dense(nb, posterior_mean(state.counts, state.params.prior, nb),
                              state.env.num_states)
    policy, _ = model_based.plan(nb, probs, jnp.zeros(probs.shape[:2], jnp.float32),
                                 state.env.max_episode_steps)
    return policy[0]

  def episode_policy(state: PSRLState) -> jax.Array:
    return model_based.one_hot_policy(state.policy, state.env.num_actions)

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy, name="psrl",
                    episode_policy=episode_policy, begin_episode=begin_episode,
                    step_in_episode=step_in_episode)
