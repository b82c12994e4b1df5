"""What the model-based agents (PSRL, UCBVI) share: the known structure of the map, transition
counts over the reachable next tiles, and the finite-horizon DP they solve at each episode start.

Known to these agents (as in Osband et al. 2013 and Azar et al. 2017, where rewards are known or
estimated separately): the map, hence each tile's landing reward under `env.reward_schedule`,
which tiles are terminal (holes, goals), and the time limit `T = env.max_episode_steps`. Unknown:
the slip probabilities. From `(s, a)` the env can only land on the tiles of the three moves
`a - 1, a, a + 1` (mod 4; "never the opposite"), with wall bumps keeping the position, so the
next-state distribution of `(s, a)` lives on at most 3 distinct tiles, its *support*. Counts and
models are stored per support slot `k` of `neighbours(env).next [S, A, 3]`; a slot that repeats an
earlier slot's tile (two moves bumping into the same wall) is not distinct and always holds 0.

Everything here is unbatched; the agents `vmap` it.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax import rng
from lakejax.agents import base

# Slip outcomes per (s, a): the intended move and the two perpendicular ones.
NUM_OUTCOMES = 3


@chex.dataclass(frozen=True)
class Neighbours:
  """The known structure of a map.

  Attributes:
    next: `[S, A, 3] int32`, the tile each of the moves `a - 1, a, a + 1` (mod 4) lands on.
    distinct: `[S, A, 3] bool`, slot `k` is the first slot with its tile (the support).
    landing_reward: `[S] float32`, reward for landing on each tile (`env.reward_schedule`).
    live: `[S] bool`, not terminal (the episode goes on after landing there).
    max_reward: `[]`, the largest landing reward.
  """

  next: jax.Array
  distinct: jax.Array
  landing_reward: jax.Array
  live: jax.Array
  max_reward: jax.Array


def neighbours(env: env_lib.FrozenLake) -> Neighbours:
  states = jnp.arange(env.num_states)
  actions = jnp.arange(env.num_actions)
  directions = (actions[:, None] + jnp.arange(-1, 2)[None, :]) % env.num_actions  # [A, 3]
  nxt = env_lib.move(env, states[:, None, None], directions[None])
  nxt = nxt.astype(jnp.int32)
  earlier = jnp.tril(jnp.ones((NUM_OUTCOMES, NUM_OUTCOMES), bool), k=-1)  # [k, k'] k' < k
  repeats = ((nxt[..., :, None] == nxt[..., None, :]) & earlier).any(axis=-1)
  tiles = env.tiles.reshape(-1)
  reward = env_lib.tile_reward(env, tiles).astype(jnp.float32)
  return Neighbours(next=nxt, distinct=~repeats, landing_reward=reward,
                    live=~env_lib.terminal_mask(env), max_reward=reward.max())


def slot_of(nb: Neighbours, s: jax.Array, a: jax.Array, landing: jax.Array) -> jax.Array:
  """`[] int32`: the support slot of `(s, a)` whose tile is `landing` (its first slot)."""
  return jnp.argmax(nb.next[s, a] == landing).astype(jnp.int32)


def max_value(nb: Neighbours, steps_left: jax.Array) -> jax.Array:
  """The largest possible return with `steps_left` steps to go (`[...]`, same shape).

  At most one landing can be on a terminal tile, and every other landing is on a frozen (or
  start) tile: `(k - 1) max(frozen, 0) + max(goal, hole, frozen)` bounds it (1 under the default
  schedule `(1, 0, 0)`: the value is a success probability). Zero for `k = 0`.
  """
  frozen = nb.landing_reward.max(where=nb.live, initial=-jnp.inf)
  frozen = jnp.where(jnp.isfinite(frozen), frozen, 0.0)
  k = steps_left.astype(jnp.float32)
  return jnp.where(k > 0, (k - 1.0) * jnp.maximum(frozen, 0.0) + nb.max_reward, 0.0)


def dense(nb: Neighbours, p: jax.Array, num_states: int) -> jax.Array:
  """`[S, A, S']` transition probabilities from support probabilities `p: [S, A, 3]`."""
  return jnp.einsum("sak,sakt->sat", p, jax.nn.one_hot(nb.next, num_states, dtype=p.dtype))


def plan(nb: Neighbours, probs: jax.Array, bonus: jax.Array, num_steps: int):
  """Finite-horizon DP of a model, optimistic by `bonus`, values clipped at `max_value`.

  `Q_t(s, a) = sum_s' P(s' | s, a) (r(s') + live(s') V_{t+1}(s')) + bonus(s, a)`,
  `V_t(s) = max_a min(Q_t(s, a), max_value(T - t))` on live `s` (0 on terminal `s`), `V_T = 0`;
  the policy is the argmax of the clipped `Q_t`, ties to the lowest action index. One `lax.scan`
  over the `T` steps; each step is one `[S, A, S'] x [S']` contraction: `T S^2 A` multiply-adds.

  Args:
    nb: the map's structure.
    probs: `[S, A, S']` model.
    bonus: `[S, A]` optimism bonus (zeros for a plain solve).
    num_steps: `T` (static).

  Returns:
    `(policy [T, S] int32, values [S])`: row `t` for elapsed time `t`; values at `t = 0`.
  """
  steps_left = jnp.arange(1, num_steps + 1)  # the scan runs t = T - 1 .. 0

  def backup(v_next, k):
    w = nb.landing_reward + jnp.where(nb.live, v_next, 0.0)
    q = jnp.minimum(jnp.einsum("sat,t->sa", probs, w) + bonus, max_value(nb, k))
    v = jnp.where(nb.live, q.max(axis=-1), 0.0)
    return v, jnp.argmax(q, axis=-1).astype(jnp.int32)

  v, policy = jax.lax.scan(backup, jnp.zeros(nb.live.shape, jnp.float32), steps_left)
  return policy[::-1], v


def one_hot_policy(policy: jax.Array, num_actions: int) -> jax.Array:
  """`[T, S, A] float32` probabilities of a deterministic `[T, S]` policy."""
  return jax.nn.one_hot(policy, num_actions, dtype=jnp.float32)



# ------------------------------------------------------------------------------------------------
# The episode loop both planners share: states with `counts`, `policy [T, S]`, `plan_for`.


def follow_plan(state, key: jax.Array):
  """One real step under the episode's plan `state.policy[t, s]`, its transition counted.

  `key`'s words: slip, then the next episode's start (a plan's sample uses `fold_in(key, 1)`).
  """
  bits = rng.random_words(key, 2)
  s, t = state.env_state.pos, state.env_state.time
  action = state.policy[t, s]
  step = base.real_step(state.env, state.env_state, state.stats, action, bits)
  k = slot_of(neighbours(state.env), s, action, step.obs)
  counts = state.counts.at[s, action, k].add(1)
  return state.replace(counts=counts, env_state=step.next_env_state, stats=step.stats)


def plan_then_step(begin_episode):
  """`update(state, key)`: `begin_episode` when the episode has no plan yet, then `follow_plan`
  (bit for bit `follow_plan(begin_episode(state, key), key)` at an episode start)."""
  def update(state, key: jax.Array):
    begun = state.plan_for == state.stats.episodes
    state = jax.lax.cond(begun, lambda x: x, lambda x: begin_episode(x, key), state)
    return follow_plan(state, key)
  return update
