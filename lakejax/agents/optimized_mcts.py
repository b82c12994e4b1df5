"""The paper's "Optimized MCTS": UCT over persistent `Q`/`N` tables, one backup per episode.

What lakejax implements (the paper's pseudocode, "for each episode: select actions by UCT along
the real trajectory, then backpropagate the reward along the path"):

* Tables `Q(s, a)` (cumulative return) and `N(s, a)` (visit count) start at zero and persist
  across episodes. There is no search tree and no model: every step is a real env step.
* Selection, in the current state `s`: if some action has `N(s, a) = 0`, a uniformly random one
  of those untried actions; otherwise
  `argmax_a Q(s, a) / N(s, a) + c * sqrt(ln N(s) / N(s, a))` with `N(s) = sum_a N(s, a)` (the
  paper says only "the total visit count for state s"; lakejax defines it as this sum), ties
  broken uniformly at random. `c = 0` is pure greedy in `Q / N`.
* Backup: the tables change only when an episode ends (terminated *or* truncated by the time
  limit). Then every `(s, a)` on the episode's path gets `N += 1` and `Q += G`, where `G` is the
  episode's undiscounted return. Within an episode selection therefore reads the tables as they
  were when it started (a state revisited before any of its actions was ever tried is still
  "untried" on the second visit).
* Repeats: a pair visited `k` times in one episode gets `N += k`, `Q += k * G` (every-visit, the
  paper's loop `for (s, a) in path: N += 1; Q += G` taken literally). `first_visit=True` counts
  each pair at most once per episode instead; this is an interpretation, as the paper does not
  say whether its path can repeat.
* Implementation: instead of a path list (O(T) work per step under `vmap`), an episode count
  table `C[s, a]` gets `+1` per step; at the episode end `N += C`, `Q += G * C`, `C = 0`, which is
  exactly the loop over the path, repeats included. Per step that is elementwise work over the
  `[S, A]` tables (a one-hot add and the episode-end select), which XLA fuses. `N` and `C` are
  int32; `Q` is float32, exact for integer returns up to 2**24 per pair (100,000 episodes of at
  most 100 steps give at most 1e7).
* Greedy policy: `argmax_a Q(s, a) / N(s, a)` over tried actions (untried ones count as -inf),
  ties to the lowest index, action 0 where no action was tried (e.g. holes and the goal).

Episode policy (for exact regret): the tables change only when an episode ends, so within an
episode Optimized MCTS follows one fixed stationary stochastic policy, exactly: in state `s`,
uniform over the untried actions if any, else uniform over the maximal UCT scores (read from the
tables as they are when the episode starts). `episode_policy` gives it as `[S, A]` probabilities.

No NaN or inf is produced: `N = 0` is masked before any division, and `ln N(s) >= ln 4 > 0`
whenever the formula is used (every action tried at least once).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax.agents import base
from lakejax.agents import uct


@chex.dataclass(frozen=True)
class OptimizedMCTSParams:
  """Sweepable hyperparameters (pytree leaves).

  Attributes:
    c: `[] float32`, the UCT exploration constant, >= 0.
  """

  c: jax.Array


@chex.dataclass(frozen=True)
class OptimizedMCTSState:
  """Attributes:
    q: `[S, A] float32`, cumulative episode return of each pair over completed episodes.
    n: `[S, A] int32`, visit count of each pair over completed episodes.
    episode_counts: `[S, A] int32`, visits of each pair in the episode in progress (the path).
    env_state: the real environment's state.
    stats: episode bookkeeping.
    params: hyperparameters.
    env: the environment (carried so that vmap over maps is a vmap over states).
  """

  q: jax.Array
  n: jax.Array
  episode_counts: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: OptimizedMCTSParams
  env: env_lib.FrozenLake


def optimized_mcts(c=1.4, first_visit: bool = False) -> base.Agent:
  """The paper's Optimized MCTS (see the module docstring for exactly what runs).

  Args:
    c: UCT exploration constant, finite and >= 0 (0 is pure greedy); may be traced (vmap over
      it is one compile).
    first_visit: static; False (default) backs up a pair once per visit (`N += k` for `k`
      visits in the episode), True once per episode.

  Returns:
    An `Agent`; its state is an `OptimizedMCTSState`.
  """
  _checks.check_real("c", c, 0)
  _checks.check_bool("first_visit", first_visit, static=True)

  def init(key: jax.Array, env: env_lib.FrozenLake) -> OptimizedMCTSState:
    _, env_state = env_lib.reset(key, env)
    shape = (env.num_states, env.num_actions)
    return OptimizedMCTSState(
        q=jnp.zeros(shape, jnp.float32),
        n=jnp.zeros(shape, jnp.int32),
        episode_counts=jnp.zeros(shape, jnp.int32),
        env_state=env_state,
        stats=base.init_stats(),
        params=OptimizedMCTSParams(c=jnp.asarray(c, jnp.float32)),
        env=env,
    )

  def update(state: OptimizedMCTSState, key: jax.Array) -> OptimizedMCTSState:
    bits = env_lib.random_words(key, 3)  # tie-break, slip, reset
    s = state.env_state.pos
    n_s = state.n[s]
    q_mean_s = state.q[s] / jnp.maximum(n_s, 1).astype(jnp.float32)
    action = uct.select_action(bits[0], q_mean_s, n_s, state.params.c)
    step = base.real_step(state.env, state.env_state, state.stats, action, bits[1:])

    # The path count as a one-hot add, not a scatter: it fuses with the episode-end pass below.
    num_states, num_actions = state.q.shape
    visit = ((jnp.arange(num_states)[:, None] == s)
             & (jnp.arange(num_actions)[None, :] == action)).astype(jnp.int32)
    if first_visit:
      counts = jnp.maximum(state.episode_counts, visit)
    else:
      counts = state.episode_counts + visit
    done = step.stats.done
    episode_return = state.stats.episode_return + step.reward
    # Episode end: N += C, Q += G * C, C = 0 (elementwise; the tables are unchanged otherwise).
    n = jnp.where(done, state.n + counts, state.n)
    q = jnp.where(done, state.q + episode_return * counts.astype(jnp.float32), state.q)
    counts = jnp.where(done, 0, counts)
    return state.replace(q=q, n=n, episode_counts=counts, env_state=step.next_env_state,
                         stats=step.stats)

  def greedy_policy(state: OptimizedMCTSState) -> jax.Array:
    mean = state.q / jnp.maximum(state.n, 1).astype(jnp.float32)
    return jnp.argmax(jnp.where(state.n > 0, mean, -jnp.inf), axis=-1).astype(jnp.int32)

  def episode_policy(state: OptimizedMCTSState) -> jax.Array:
    q_mean = state.q / jnp.maximum(state.n, 1).astype(jnp.float32)
    scores = jax.vmap(uct.uct_scores, in_axes=(0, 0, None))(q_mean, state.n, state.params.c)
    scores = jnp.where(state.n > 0, scores, jnp.inf)
    return base.tie_probabilities(scores)

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy, name="optimized_mcts",
                    episode_policy=episode_policy)
