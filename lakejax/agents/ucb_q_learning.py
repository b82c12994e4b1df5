"""Q-learning with a Hoeffding exploration bonus over the finite horizon (Jin, Allen-Zhu, Bubeck
and Jordan 2018, "Is Q-learning provably efficient?", Algorithm 1: UCB-Hoeffding).

What lakejax implements, with `H = T = env.max_episode_steps` (the time limit) and `h` the
elapsed time of the episode (0-based, `H - h` steps left):

* Time-indexed tables `Q_h(s, a)` and counts `N_h(s, a)`, `[H, S, A]`. The paper initialises
  `Q_h = H` (rewards in [0, 1] per step); lakejax initialises `Q_h = V_max(H - h)`, the largest
  return possible with `H - h` steps left (`model_based.max_value`: 1 under the default reward
  schedule, where the return is a success indicator), the same optimism on this value scale.
* Step at `(h, s)`: `a = argmax_a Q_h(s, a)`, ties broken uniformly at random. After the real
  step to `s'` with reward `r`: `n = N_h(s, a) += 1`, `alpha_n = (H + 1) / (H + n)`,
  `b_n = c * sqrt(H^3 * iota / n)`, `Q_h(s, a) = (1 - alpha_n) Q_h(s, a) + alpha_n (r +
  V_{h+1}(s') + b_n)` with `V_{h+1}(s') = min(V_max(H - h - 1), max_a Q_{h+1}(s', a))`, and 0
  when `s'` is terminal (hole or goal) or `h + 1 = H` (the time limit).
* `iota = log(S A T_total / p)` with `p = 0.05` and `T_total = H * 100,000` steps (the paper's `T`
  is the total number of steps; lakejax fixes it at the paper's run length); it is a constant,
  so `c` and `iota` only enter as their product. The paper's `c` is an unspecified absolute
  constant; on 4x4 `sqrt(H^3 iota)` is about 4,800, so a bonus on the value scale [0, 1] needs
  a small `c` (sweep it: `params.c` is a leaf).
* `Q_h` is changed only at step `h`, so an episode's later steps read tables the episode has not
  touched: the episode follows exactly the policy its tables give at its start.
  `episode_policy` is that `[T, S, A]`: uniform over the maximal actions of `Q_h(s, .)`.
* Greedy policy (scored by the runner): per state `s`, the argmax of `Q_h(s, .)` at the `h` where
  `s` was visited most (`sum_a N_h(s, a)`; ties to the earliest `h`, so `h = 0` for unvisited
  states), action ties to the lowest index. Q at `h = 0` alone would be learned only at the
  start tile.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import rng
from lakejax.agents import base
from lakejax.agents import model_based

P_FAIL = 0.05
EPISODES_FOR_LOG = 100_000  # T_total = H * EPISODES_FOR_LOG in iota = log(S A T_total / p)


@chex.dataclass(frozen=True)
class UCBQLearningParams:
  """Sweepable hyperparameters (pytree leaves).

  Attributes:
    c: `[] float32`, the bonus constant, >= 0.
  """

  c: jax.Array


@chex.dataclass(frozen=True)
class UCBQLearningState:
  """Attributes:
    q: `[T, S, A] float32`, `Q_h(s, a)`.
    n: `[T, S, A] int32`, `N_h(s, a)`.
    env_state: the real environment's state.
    stats: episode bookkeeping.
    params: hyperparameters.
    env: the environment.
  """

  q: jax.Array
  n: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: UCBQLearningParams
  env: env_lib.FrozenLake


def iota(env: env_lib.FrozenLake) -> float:
  """`log(S A T_total / p)`, a Python float."""
  total = env.max_episode_steps * EPISODES_FOR_LOG
  return math.log(env.num_states * env.num_actions * total / P_FAIL)


def ucb_q_learning(c=1e-4) -> base.Agent:
  """UCB-Hoeffding Q-learning (see the module docstring for the constants).

  Args:
    c: bonus constant, finite and >= 0; may be traced (a sweep over it is one compile).

  Returns:
    An `Agent` with `episode_policy`; its state is a `UCBQLearningState`.
  """
  _checks.check_real("c", c, 0)

  def init(key: jax.Array, env: env_lib.FrozenLake) -> UCBQLearningState:
    _, env_state = env_lib.reset(key, env)
    horizon = env.max_episode_steps
    nb = model_based.neighbours(env)
    v0 = model_based.max_value(nb, horizon - jnp.arange(horizon))  # [H]
    shape = (horizon, env.num_states, env.num_actions)
    return UCBQLearningState(
        q=jnp.broadcast_to(v0[:, None, None], shape).astype(jnp.float32),
        n=jnp.zeros(shape, jnp.int32), env_state=env_state, stats=base.init_stats(),
        params=UCBQLearningParams(c=jnp.asarray(c, jnp.float32)), env=env)

  def update(state: UCBQLearningState, key: jax.Array) -> UCBQLearningState:
    bits = rng.random_words(key, 3)  # tie-break, slip, reset
    horizon = state.env.max_episode_steps
    s, h = state.env_state.pos, state.env_state.time
    action = base.argmax_random_tie(bits[0], state.q[h, s])
    step = base.real_step(state.env, state.env_state, state.stats, action, bits[1:])
    nb = model_based.neighbours(state.env)
    n = state.n[h, s, action] + 1
    nf = n.astype(jnp.float32)
    alpha = (horizon + 1.0) / (horizon + nf)
    bonus = state.params.c * jnp.sqrt(horizon**3 * iota(state.env) / nf)
    h_next = jnp.minimum(h + 1, horizon - 1)
    v_next = jnp.minimum(model_based.max_value(nb, horizon - h - 1),
                         state.q[h_next, step.obs].max())
    v_next = jnp.where(step.terminated | (h + 1 >= horizon), 0.0, v_next)
    q_sa = state.q[h, s, action]
    q = state.q.at[h, s, action].set((1.0 - alpha) * q_sa + alpha * (step.reward + v_next + bonus))
    return state.replace(q=q, n=state.n.at[h, s, action].set(n), env_state=step.next_env_state,
                         stats=step.stats)

  def greedy_policy(state: UCBQLearningState) -> jax.Array:
    visits = state.n.sum(axis=-1)  # [H, S]
    h_star = jnp.argmax(visits, axis=0)  # [S]
    q = jnp.take_along_axis(state.q, h_star[None, :, None], axis=0)[0]  # [S, A]
    return jnp.argmax(q, axis=-1).astype(jnp.int32)

  def episode_policy(state: UCBQLearningState) -> jax.Array:
    return base.tie_probabilities(state.q)

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy,
                    name="ucb_q_learning", episode_policy=episode_policy)
