"""The slot pool: one evaluation period of every seed, a fixed number of seeds stepped at once.

Seeds differ a lot in how many steps their episodes take (a seed whose policy survives runs
episodes several times longer than one that falls into a hole early), so stepping all seeds in
lockstep until the slowest is done wastes most of the batch. Instead a fixed pool of slots is
stepped together (a `vmap` of `agent.update`) until some slot's seed has its episodes; that
seed's state is handed back and its slot takes the next waiting seed. Only the last seeds of the
pass leave slots idle.

Two loops, each with a named carry:

  swaps   (lax.while_loop over `SlotPool`)  -> hands finished seeds back, gives their slots the
                                               next waiting seeds
    steps (lax.while_loop over `SlotCarry`) -> only the slots, unmasked: a finished slot leaves
                                               the loop before its next step, and idle slots
                                               are never written back

(A `cond` for the swap inside the step loop would make XLA copy every seed's state on every
step.) A seed's `t`-th step always uses `fold_in(step_key, t)`, so its results do not depend on
which slot runs it, or when.

Decision gaps (`q_table` given): every real step from `(t, s)` with action `a` adds its exact
loss `V*_t(s) - Q*_t(s, a)` to the slot's running sum for the episode, read from the `(t, s)` of
the state before the step and the action the step records (`EpisodeStats.last_action`); an
episode's sum goes to its window when it ends. A seed is handed back only at an episode end, so
the running sum of a slot that takes a new seed is 0.

Episode-start work (an agent's `begin_episode`, the exact evaluation for `regret`) is done
before a slot's first step of each episode, for the pending slots only, `NUM_BEGIN_SLOTS` at a
time, with that first step's key. A seed handed to a slot is always at an episode start (its
last period ended with an episode), so handing out marks it pending.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax import rng
from lakejax import solve
from lakejax.agents.base import Agent
from lakejax.layout import RunLayout

# Slots handled together at episode starts (an agent's `begin_episode`, the exact evaluation of
# the episode's policy for `regret=True`). With 128 slots and episodes of tens of steps a few
# episodes start per step; the work is a `T`-step scan whose cost hardly depends on the batch.
NUM_BEGIN_SLOTS = 8


class SlotInfo(NamedTuple):
  """What a slot needs from its seed, gathered once per swap, not on every step."""

  valid: jax.Array  # [slots] bool, holds a seed
  key: jax.Array  # [slots, 2] the seed's step key
  first: jax.Array  # [slots] the seed's episodes at the start of the period
  q_row: jax.Array  # [slots] int32, the seed's row of a per-seed `q_table` (else unused)


class SlotCarry(NamedTuple):
  """The carry of the step loop: the slots alone."""

  info: SlotInfo
  states: chex.ArrayTree  # [slots, ...] the slots' agent states
  sums: jax.Array  # [slots, windows_per_eval, M] the slots' window sums
  # Only with episode-start work (`begin_episode` or `regret=True`), else None:
  pending: jax.Array | None = None  # [slots] bool, the slot's episode starts, not yet begun
  start_value: jax.Array | None = None  # [slots], V^pi of the slot's episode (regret=True)
  episode_gap: jax.Array | None = None  # [slots] float32, decision gaps so far this episode


class PendingStarts(NamedTuple):
  """The carry of the episode-start loop: the slots' states and their pending starts."""

  states: chex.ArrayTree  # [slots, ...]
  pending: jax.Array  # [slots] bool
  start_value: jax.Array  # [slots] float32


class SlotPool(NamedTuple):
  """The carry of the swap loop. `seed[j] == num_seeds` marks slot `j` idle."""

  all_states: chex.ArrayTree  # [seeds, ...] every seed's agent state
  all_sums: jax.Array  # [seeds, windows_per_eval, M] every seed's window sums
  seed: jax.Array  # [slots] int32, the seed each slot runs
  states: chex.ArrayTree  # [slots, ...] the slots' agent states
  sums: jax.Array  # [slots, windows_per_eval, M] the slots' window sums
  next_seed: jax.Array  # [] int32, the first seed not yet handed to a slot
  # Only with episode-start work (`begin_episode` or `regret=True`), else None:
  pending: jax.Array | None = None  # [slots] bool, the slot's episode starts, not yet begun
  start_value: jax.Array | None = None  # [slots], V^pi of the slot's episode (regret=True)
  episode_gap: jax.Array | None = None  # [slots] float32, decision gaps so far this episode


def select(mask: jax.Array, new, old):
  """Leaf-wise `where(mask, new, old)` with `mask: [B]` over the leading batch axis."""
  def pick(n, o):
    return jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - 1)), n, o)
  return jax.tree.map(pick, new, old)


def episode_start_fn(agent: Agent, env: env_lib.FrozenLake | None, regret: bool):
  """`(state, key) -> (state, value)` of one slot at an episode start: the agent's
  `begin_episode` (if any), then the exact success of its `episode_policy` (if `regret`)."""
  def start(state, key):
    if agent.begin_episode is not None:
      state = agent.begin_episode(state, key)
    value = jnp.zeros((), jnp.float32)
    if regret:
      own = state.env if env is None else env
      value = solve.evaluate_policy(own, agent.episode_policy(state)).success.astype(jnp.float32)
    return state, value
  return start


@dataclasses.dataclass(frozen=True)
class Period:
  """One evaluation period of a batch of seeds: what every loop body reads (traced arrays and
  static counts), and the bodies themselves."""

  agent: Agent
  layout: RunLayout
  num_slots: int
  step_keys: jax.Array  # [seeds, 2] each seed's step key
  first_episode: jax.Array  # [seeds] each seed's episodes at the start of the period
  update: Callable  # vmapped over slots: (states, keys) -> states
  start: Callable  # vmapped over slots: (states, keys) -> (states, values)
  starts: bool  # whether episodes have start work (`begin_episode` or regret)
  regret: bool
  # Q*_t(s, a) that decision gaps are read from: `[T, S, A]` shared by every seed, or `[R, T, S,
  # A]` with seed i on row `q_rows[i]`; None: no decision gaps.
  q_table: jax.Array | None = None
  q_rows: jax.Array | None = None  # [seeds] int32 with a per-seed `q_table`

  @property
  def gaps(self) -> bool:
    return self.q_table is not None

  @property
  def num_seeds(self) -> int:
    return self.step_keys.shape[0]

  @property
  def num_metrics(self) -> int:
    return 3 + int(self.regret) + int(self.gaps)

  def gather(self, tree, index):
    """Rows `index` of a `[seeds, ...]` tree (an idle slot's out-of-range index reads the last)."""
    return jax.tree.map(lambda x: x[jnp.minimum(index, self.num_seeds - 1)], tree)

  def info_for(self, seed) -> SlotInfo:
    rows = seed if self.q_rows is None else self.gather(self.q_rows, seed)
    return SlotInfo(valid=seed < self.num_seeds, key=self.gather(self.step_keys, seed),
                    first=self.gather(self.first_episode, seed), q_row=rows.astype(jnp.int32))

  def finished(self, info: SlotInfo, slot_states) -> jax.Array:
    """`[slots]` bool: the slot's seed has its `eval_every` episodes of the period."""
    return info.valid & (slot_states.stats.episodes >= info.first + self.layout.eval_every)

  def begin_pending(self, c: SlotCarry) -> SlotCarry:
    """Episode-start work for the pending slots, `NUM_BEGIN_SLOTS` at a time."""
    num_slots = self.num_slots
    num_begin = min(NUM_BEGIN_SLOTS, num_slots)

    def body(p: PendingStarts) -> PendingStarts:
      index = jnp.nonzero(p.pending, size=num_begin, fill_value=num_slots)[0]
      safe = jnp.minimum(index, num_slots - 1)
      sub = jax.tree.map(lambda x: x[safe], p.states)
      keys = jax.vmap(rng.fold_in)(c.info.key[safe], sub.stats.steps)
      sub, value = self.start(sub, keys)
      states = p.states
      if self.agent.begin_episode is not None:
        states = jax.tree.map(lambda a, x: a.at[index].set(x, mode="drop"), states, sub)
      return PendingStarts(states=states, pending=p.pending.at[index].set(False, mode="drop"),
                           start_value=p.start_value.at[index].set(value, mode="drop"))

    p = jax.lax.while_loop(lambda p: p.pending.any(), body,
                           PendingStarts(c.states, c.pending, c.start_value))
    return c._replace(states=p.states, pending=p.pending, start_value=p.start_value)

  def decision_gap(self, info: SlotInfo, before, action: jax.Array) -> jax.Array:
    """`[slots]` exact loss `V*_t(s) - Q*_t(s, a)` of each slot's action `a` taken from the
    env state `before` (`(t, s)`): one row of `q_table` per slot."""
    q = self.q_table
    if q.ndim == 3:
      rows = q[before.time, before.pos]  # [slots, A]
    else:
      rows = q[info.q_row, before.time, before.pos]
    taken = jnp.take_along_axis(rows, action[:, None], axis=-1)[:, 0]
    return rows.max(axis=-1) - taken

  def add_to_windows(self, c: SlotCarry, steps_before: jax.Array,
                     episode_gap: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """`(sums, ended)`: each episode that ended on this step added to its window's sums (with
    gaps, `episode_gap` is the episode's sum of decision gaps, this step's included). With one
    window per evaluation a plain add that fuses with the step; otherwise a scatter (measured: a
    one-hot add over 10 windows costs more than the scatter)."""
    stats = c.states.stats
    columns = [stats.last_success.astype(jnp.float32), stats.last_return,
               stats.last_length.astype(jnp.float32)]
    if self.regret:
      columns.append(c.start_value)
    if self.gaps:
      columns.append(episode_gap)
    values = jnp.stack(columns, axis=-1)
    ended = stats.done & (stats.steps != steps_before) & c.info.valid
    values = jnp.where(ended[:, None], values, 0.0)
    num_windows = self.layout.windows_per_eval
    if num_windows == 1:
      return c.sums + values[:, None, :], ended
    window = jnp.clip((stats.episodes - 1 - c.info.first) // self.layout.log_every, 0,
                      num_windows - 1)
    return c.sums.at[jnp.arange(self.num_slots), window].add(values), ended

  def step(self, c: SlotCarry) -> SlotCarry:
    """One step of every slot (after the episode-start work of the pending ones)."""
    if self.starts:
      c = self.begin_pending(c)
    steps_before = c.states.stats.steps
    before = c.states.env_state  # (t, s) of each slot's next real step
    keys = jax.vmap(rng.fold_in)(c.info.key, steps_before)
    c = c._replace(states=self.update(c.states, keys))
    episode_gap = None
    if self.gaps:
      # A planning piece that did not reach its real step adds nothing.
      stepped = c.states.stats.steps != steps_before
      gap = self.decision_gap(c.info, before, c.states.stats.last_action)
      episode_gap = c.episode_gap + jnp.where(stepped, gap, 0.0)
    sums, ended = self.add_to_windows(c, steps_before, episode_gap)
    if self.gaps:
      c = c._replace(episode_gap=jnp.where(ended, 0.0, episode_gap))
    if self.starts:
      return c._replace(sums=sums, pending=c.pending | ended)
    return c._replace(sums=sums)

  def stepping(self, c: SlotCarry) -> jax.Array:
    # "Some slot busy" matters under an outer vmap (e.g. over hyperparameters), where this loop
    # also runs for batch members whose slots are all idle already.
    return ~self.finished(c.info, c.states).any() & c.info.valid.any()

  def swap(self, pool: SlotPool) -> SlotPool:
    """Steps the slots until some seed is done, hands the finished seeds back and gives their
    slots the next waiting seeds."""
    c = jax.lax.while_loop(self.stepping, self.step, SlotCarry(
        info=self.info_for(pool.seed), states=pool.states, sums=pool.sums,
        pending=pool.pending, start_value=pool.start_value, episode_gap=pool.episode_gap))
    num_seeds = self.num_seeds
    finished = self.finished(c.info, c.states)
    back = jnp.where(finished, pool.seed, num_seeds)  # out of range: dropped
    all_states = jax.tree.map(lambda a, x: a.at[back].set(x, mode="drop"), pool.all_states,
                              c.states)
    all_sums = pool.all_sums.at[back].set(c.sums, mode="drop")
    seed = jnp.where(finished, pool.next_seed + jnp.cumsum(finished) - 1, pool.seed)
    seed = jnp.where(finished & (seed >= num_seeds), num_seeds, seed)
    extra = {}
    if self.starts:
      # A seed handed to a slot is at an episode start; an idle slot has nothing pending.
      extra = dict(pending=(c.pending | finished) & (seed < num_seeds), start_value=c.start_value)
    if self.gaps:  # a finished seed's episode just ended: its sum is 0 already
      extra["episode_gap"] = jnp.where(finished, 0.0, c.episode_gap)
    return SlotPool(all_states=all_states, all_sums=all_sums, seed=seed,
                    states=select(finished, self.gather(all_states, seed), c.states),
                    sums=jnp.where(finished[:, None, None], 0.0, c.sums),
                    next_seed=pool.next_seed + finished.sum(), **extra)

  def initial_pool(self, states) -> SlotPool:
    """Every slot holding one of the first seeds (`num_slots <= num_seeds`), nothing summed."""
    seed = jnp.arange(self.num_slots)
    shape = (self.layout.windows_per_eval, self.num_metrics)
    extra = {}
    if self.starts:
      extra = dict(pending=jnp.ones((self.num_slots,), bool),
                   start_value=jnp.zeros((self.num_slots,), jnp.float32))
    if self.gaps:
      extra["episode_gap"] = jnp.zeros((self.num_slots,), jnp.float32)
    return SlotPool(all_states=states, all_sums=jnp.zeros((self.num_seeds,) + shape, jnp.float32),
                    seed=seed, states=self.gather(states, seed),
                    sums=jnp.zeros((self.num_slots,) + shape, jnp.float32),
                    next_seed=jnp.int32(self.num_slots), **extra)


def run_eval_period(agent: Agent, step_keys: jax.Array, states, layout: RunLayout,
                    num_slots: int, env: env_lib.FrozenLake | None = None,
                    regret: bool = False, q_table: jax.Array | None = None,
                    q_rows: jax.Array | None = None):
  """Steps every seed until it has `layout.eval_every` more episodes, `num_slots` at a time.

  Args:
    agent: the agent (laid over the run; with a shared env, acting on env-less states).
    step_keys: `[seeds, 2]` each seed's step key.
    states: `[seeds, ...]` batched agent states, each at an episode start.
    layout: the run layout.
    num_slots: seeds stepped at once (static, at most the number of seeds).
    env: the env shared by every seed, None: each state's own.
    regret: static; also sum each episode's exact `V^{pi_k}`.
    q_table: `[T, S, A]` Q* of the shared env, or `[R, T, S, A]` with seed i's on row
      `q_rows[i]`: also sum each episode's decision gaps. None: no gaps.
    q_rows: `[seeds] int32` with a per-seed `q_table`; None: row i for seed i.

  Returns:
    `(states, sums [seeds, windows_per_eval, M])`: per window the sums of success, return and
    length over its `log_every` episodes, then with `regret` of `V^{pi_k}` and with
    `q_table` of the episodes' decision gaps (M = 3 to 5).
  """
  # A planner steps in bounded pieces, so that no slot waits for another's planning; a piece
  # that did not reach its real step leaves `stats.steps` (and so the step's key) unchanged.
  if agent.step_in_episode is not None:
    update = jax.vmap(agent.step_in_episode)
  else:
    update = jax.vmap(agent.update if agent.partial_update is None else agent.partial_update)
  period = Period(agent=agent, layout=layout, num_slots=num_slots, step_keys=step_keys,
                  first_episode=states.stats.episodes, update=update,
                  start=jax.vmap(episode_start_fn(agent, env, regret)),
                  starts=regret or agent.begin_episode is not None, regret=regret,
                  q_table=q_table, q_rows=q_rows)
  pool = jax.lax.while_loop(lambda pool: jnp.any(pool.seed < period.num_seeds), period.swap,
                            period.initial_pool(states))
  return pool.all_states, pool.all_sums
