"""UCBVI with a Chernoff-Hoeffding bonus (Azar, Osband and Munos 2017, "Minimax regret bounds for
reinforcement learning", UCBVI-CH), on FrozenLake's finite horizon.

What lakejax implements:

* Known: the map (landing rewards, terminal tiles) and the time limit `T` (see
  `lakejax.agents.model_based`). Estimated: the next-tile distribution of each `(s, a)`, as the
  empirical `P_hat = counts / N(s, a)` over its support (the up to 3 tiles its moves can land on;
  an empirical distribution never puts mass elsewhere, so this is the paper's estimate, stored
  sparsely).
* At the start of every episode (`begin_episode`, in the `update` that takes the episode's first
  step) the optimistic DP over the whole time limit (`model_based.plan`: `T` backups of `S^2 A`
  multiply-adds each):
  `Q_t(s, a) = r_hat(s, a) + P_hat V_{t+1}(s, a) + b(s, a)` for `N(s, a) > 0`, and the maximal
  value for unvisited pairs; `V_t(s) = min(max_a Q_t(s, a), V_max(T - t))` with `V_max(k)` the
  largest return possible with `k` steps left (`model_based.max_value`: 1 under the default
  reward schedule, where values are success probabilities). The action is the argmax of `Q_t`
  clipped at `V_max(T - t)` (the paper clips `Q` at `H`), ties to the lowest action index.
* Bonus, UCBVI-CH's `7 H L sqrt(1 / N)` with the constant 7 made the sweepable `c` and the value
  range `H` (rewards in [0, 1] per step) replaced by the value range here, `V_max(T)`:
  `b(s, a) = c * V_max(T) * L / sqrt(N(s, a))`, `L = ln(5 S A T_total / delta)`, with
  `T_total = T * 100,000` (the paper's `T` is the total number of steps; lakejax fixes it at
  the paper's run length of 100,000 episodes of the full time limit) and `delta = 0.05`. With
  `c = 7` the bonus is the paper's; on a 4x4 map `L` is about 22, so such a bonus stays above
  the value range for ~10^4 visits of a pair: useful values of `c` are far smaller (sweep it).
* Left out: the paper's `min` with the previous episode's `Q` (a monotonicity device of the
  analysis); every episode solves from scratch.
* `episode_policy`: the plan, one-hot `[T, S, A]`: exactly the policy followed in the episode.
* Greedy policy (scored by the runner): the `t = 0` row of the plan of the episode last begun
  (the optimistic policy with the whole time limit left), stationary `[S]`.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax.agents import base
from lakejax.agents import model_based

DELTA = 0.05
EPISODES_FOR_LOG = 100_000  # T_total = T * EPISODES_FOR_LOG in L = ln(5 S A T_total / delta)


@chex.dataclass(frozen=True)
class UCBVIParams:
  """Sweepable hyperparameters (pytree leaves).

  Attributes:
    c: `[] float32`, the bonus constant (the paper's 7), >= 0.
  """

  c: jax.Array


@chex.dataclass(frozen=True)
class UCBVIState:
  """Attributes:
    counts: `[S, A, 3] int32`, observed transitions per support slot (`model_based`).
    policy: `[T, S] int32`, the optimistic plan of the episode last begun.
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
  params: UCBVIParams
  env: env_lib.FrozenLake


def log_term(env: env_lib.FrozenLake) -> float:
  """`L = ln(5 S A T_total / delta)` (a Python float: the map's size and time limit are static)."""
  total = env.max_episode_steps * EPISODES_FOR_LOG
  return math.log(5 * env.num_states * env.num_actions * total / DELTA)


def optimistic_model(counts: jax.Array, c: jax.Array, nb: model_based.Neighbours,
                     env: env_lib.FrozenLake):
  """`(probs [S, A, S'], bonus [S, A])` of the optimistic DP (unvisited pairs: `P = 0` and the
  bonus `V_max(T)`, so that their `Q` is the maximal value)."""
  n = counts.sum(axis=-1)
  visited = n > 0
  nf = jnp.maximum(n, 1).astype(jnp.float32)
  p_hat = counts.astype(jnp.float32) / nf[..., None]
  v_max = model_based.max_value(nb, jnp.asarray(env.max_episode_steps))
  bonus = jnp.where(visited, c * v_max * log_term(env) / jnp.sqrt(nf), v_max)
  return model_based.dense(nb, p_hat, env.num_states), bonus


def ucbvi(c=0.003) -> base.Agent:
  """UCBVI-CH (see the module docstring for the constants).

  Args:
    c: bonus constant, finite and >= 0 (0: no optimism beyond unvisited pairs; the paper's
      value is 7); may be traced (a sweep over it is one compile).

  Returns:
    An `Agent` with `begin_episode`, `step_in_episode` and `episode_policy`; its state is a
    `UCBVIState`.
  """
  _checks.check_real("c", c, 0)

  def init(key: jax.Array, env: env_lib.FrozenLake) -> UCBVIState:
    _, env_state = env_lib.reset(key, env)
    return UCBVIState(
        counts=jnp.zeros((env.num_states, env.num_actions, model_based.NUM_OUTCOMES), jnp.int32),
        policy=jnp.zeros((env.max_episode_steps, env.num_states), jnp.int32),
        plan_for=jnp.full((), -1, jnp.int32),
        env_state=env_state, stats=base.init_stats(),
        params=UCBVIParams(c=jnp.asarray(c, jnp.float32)), env=env)

  def begin_episode(state: UCBVIState, key: jax.Array) -> UCBVIState:
    del key  # deterministic
    nb = model_based.neighbours(state.env)
    probs, bonus = optimistic_model(state.counts, state.params.c, nb, state.env)
    policy, _ = model_based.plan(nb, probs, bonus, state.env.max_episode_steps)
    return state.replace(policy=policy, plan_for=state.stats.episodes)

  step_in_episode = model_based.follow_plan
  update = model_based.plan_then_step(begin_episode)

  def greedy_policy(state: UCBVIState) -> jax.Array:
    return state.policy[0]

  def episode_policy(state: UCBVIState) -> jax.Array:
    return model_based.one_hot_policy(state.policy, state.env.num_actions)

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy, name="ucbvi",
                    episode_policy=episode_policy, begin_episode=begin_episode,
                    step_in_episode=step_in_episode)
