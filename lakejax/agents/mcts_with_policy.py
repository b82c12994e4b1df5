"""The paper's "MCTS with Policy": UCT planning with the env's own model before every real move.

What lakejax implements (the paper gives no pseudocode for this agent; every choice below is
lakejax's interpretation, and `persistent` selects the main alternative):

* Before each real move, `num_simulations` simulations start from the current real state *and
  its elapsed time* (`env_state.time`), and use `env.step_from_bits`, the same pure step function
  as the real environment, as the model. A simulation therefore truncates at
  `max_episode_steps` exactly where the real episode would.
* One simulation: while the current state has every action tried (`N(s, a) > 0` for all `a`),
  descend with UCT over the tried actions,
  `Q(s, a) / N(s, a) + c * sqrt(ln N(s) / N(s, a))` with `N(s) = sum_a N(s, a)`, ties broken
  uniformly at random; at the first state with an untried action, expand one untried action
  (uniformly among the untried ones); then roll out with uniformly random actions until the
  episode terminates (hole or goal) or reaches the time limit. A simulation that terminates or
  truncates during the descent has no expansion and no rollout.
* Backup: every tree edge `(s_d, a_d)` of the path (the descent edges and the expanded edge, not
  the rollout) gets `N += 1` and `Q += G_d`, where `G_d` is the undiscounted return-to-go from
  that edge, `sum_{j >= d} r_j` (the rollout's rewards included). With the default reward schedule
  (1 at the goal, 0 elsewhere) all reward comes at the end, so `G_d` is the simulation's total
  return for every edge. A state visited twice on one path is backed up twice.
* The statistics live in tables `[S, A]` indexed by the state alone (a transposition table: one
  entry per state whatever the path or time that reached it). With `persistent=True` (default)
  they persist across real moves and episodes and act as the policy; with `persistent=False` (the
  classic per-move UCT) they are reset to zero before every real move.
* Real move: the most visited root action, `argmax_a N(s, a)` after the simulations, ties broken
  uniformly at random.
* Greedy policy `[S]` (what `greedy_success` scores): the most visited action per state,
  `argmax_a N(s, a)`, ties to the lowest action index (so a never visited state says 0 = left).
  With `persistent=False` the tables are those of the last move's search only.
* Storage: `n` counts visits exactly as int32; `q_mean` stores `Q(s, a) / N(s, a)`, the mean
  return, updated incrementally. The paper's cumulative `Q` is `q_mean * n` (the `q` property).
  A running mean keeps float32 meaningful past 2^24 backups of one entry, where a float32 sum of
  returns would stop growing while `N` kept counting. `n` is exact up to 2^31 - 1 visits per entry.

Randomness, and why it matters: the simulations must never see the random numbers the real
environment will use. Each `update` splits its key in two: the real step (slip, next start, root
tie-break) draws from the first half, the planning from the second, where model step `g` of the
move's simulations (counted over all of them) uses the two words of `fold_in(plan_key, g)`: one
Threefry block per step (`lakejax.rng`, unrolled), the slip and the action choice. A
deepcopy-style planner (gymnasium: `copy.deepcopy(env)` per simulation, which copies the env's
`np_random` state) instead replays the real env's future random draws in every simulation: it
sees the slips before they happen, plans in an effectively deterministic lake and "succeeds"
about 97-98% of the time on 4x4 (measured with 200 simulations), far above the 0.744 optimum
that no honest agent can beat. `tests/test_mcts_with_policy.py` builds such a cheating planner
from this module's pure functions and checks that it beats the optimum while this agent does not.

Cost: a real step costs up to `num_simulations * (max_episode_steps - time)` model steps;
`MCTSWithPolicyState.model_steps` counts them. A model step costs O(A): backups are applied
lazily (see `PlanState`), the whole move's simulations are one loop over model steps run in
chunks of `STEPS_PER_CHUNK`, and the code is written for one seed (the runner's `vmap` batches
it). `update` plans to the end in one `while_loop`; under `vmap` that loop runs until the
slowest seed's planning is done. The runner therefore calls `partial_update`, one chunk per call
and the real move when the planning is done, so that seeds stepped together never wait for each
other (same results bit for bit; 1.6x the simulated steps per second at 1000 seeds).
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import rng
from lakejax.agents import base
from lakejax.agents import uct

# Model steps per iteration of the planning loop and per `partial_update`. Under `vmap` each
# iteration selects (copies) the whole carry, tables included; fixed-length chunks (a finished
# phase makes its remaining steps no-ops) pay that once per chunk instead of once per step.
# Results do not depend on it. Measured with the runner at 256 seeds: 32, 128 and 512 within 5%.
STEPS_PER_CHUNK = 64


@chex.dataclass(frozen=True)
class MCTSWithPolicyParams:
  """Sweepable hyperparameters (pytree leaves).

  Attributes:
    c: `[] float32`, UCT exploration weight, >= 0 (0 is pure greedy over tried actions).
    persistent: `[] bool`, keep the tables across moves (True) or reset them before every move.
  """

  c: jax.Array
  persistent: jax.Array


# ----------------------------------------------------------------------------------------------
# Pure pieces, unbatched (one state, one search): `plan` composes them, the agent runs them in
# chunks.


class PlanState(NamedTuple):
  """The carry of one planning phase (one real move's simulations), unbatched.

  Backups are applied lazily so that a model step costs O(A), not O(S A) or O(T): each entry
  `(s, a)` keeps, beside its settled statistics, the contribution still pending from the last
  simulation that used it as a tree edge (`stamp`, `count`, `prefix_sum`). Once that simulation has
  ended its return is in `totals`, and the entry's value after it is
  `N = n_base + count`, `Q = Q_base + totals[stamp] * count - prefix_sum` (sums, in mean form
  below). Rows are resolved when read, entries when rewritten, and the whole table once at the
  end of the phase; the result is exactly a backup at the end of every simulation.

  The five per-entry fields share one int32 array (floats bit-cast), so that a step reads one row
  and writes one entry with a single gather and a single scatter.

  Attributes:
    table: `[S, A, 5] int32`, per entry: `n_base` (settled visit count), `q_base` (settled mean
      return, float32 bits), `stamp` (the simulation that last used the entry as a tree edge, -1
      if none in this phase), `count` (how many times that simulation used it), `prefix_sum`
      (float32 bits: the sum of the rewards collected before each of those uses).
    totals: `[num_simulations] float32`, each ended simulation's return.
    sim: `[] int32`, the simulation in progress (`num_simulations` when all have ended).
    state: the current simulated `EnvState`.
    in_tree: `[] bool`, still in the tree part (descent, or the expansion step to come).
    ret: `[] float32`, reward collected so far in the current simulation.
    depth: `[] int32`, steps taken in the current simulation.
    steps: `[] int32`, model steps taken in this phase (the index into the bit stream).
  """

  table: jax.Array
  totals: jax.Array
  sim: jax.Array
  state: env_lib.EnvState
  in_tree: jax.Array
  ret: jax.Array
  depth: jax.Array
  steps: jax.Array

  UNUSED = -1


@chex.dataclass(frozen=True)
class MCTSWithPolicyState:
  """Attributes:
    q_mean: `[S, A] float32`, mean return `Q(s, a) / N(s, a)` of the backups (0 where `N = 0`).
    n: `[S, A] int32`, visit counts `N(s, a)`.
    model_steps: `[] int32`, model (simulated) steps taken so far, for throughput figures; it
      wraps past 2^31 - 1.
    plan: the `PlanState` of the planning for the next real move while `planning`, else that
      of the last move (read by nothing). Only `partial_update` carries planning across calls.
    planning: `[] bool`, a `partial_update` has started planning the next move.
    env_state: the real environment's state.
    stats: episode bookkeeping.
    params: hyperparameters.
    env: the environment.
  """

  q_mean: jax.Array
  n: jax.Array
  model_steps: jax.Array
  plan: PlanState
  planning: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: MCTSWithPolicyParams
  env: env_lib.FrozenLake

  @property
  def q(self) -> jax.Array:
    """`[S, A]`, the paper's cumulative return `Q(s, a)`."""
    return self.q_mean * self.n.astype(self.q_mean.dtype)


def _pack(n_base, q_base, stamp, count, prefix_sum) -> jax.Array:
  as_int = lambda x: jax.lax.bitcast_convert_type(x.astype(jnp.float32), jnp.int32)
  return jnp.stack([n_base, as_int(q_base), stamp, count, as_int(prefix_sum)], axis=-1)


def _unpack(table: jax.Array):
  """`(n_base, q_base, stamp, count, prefix_sum)` from a packed `[..., 5]` table."""
  as_float = lambda x: jax.lax.bitcast_convert_type(x, jnp.float32)
  return (table[..., 0], as_float(table[..., 1]), table[..., 2], table[..., 3],
          as_float(table[..., 4]))


def _settle(n_base, q_base, count, prefix_sum, total, finished):
  """Merges pending contributions of ended simulations (any matching shapes)."""
  n = n_base + jnp.where(finished, count, 0)
  count_f = count.astype(q_base.dtype)
  d_sum = total * count_f - prefix_sum
  q = q_base + (d_sum - count_f * q_base) / jnp.maximum(n, 1).astype(q_base.dtype)
  return n, jnp.where(finished & (count > 0), q, q_base)


def _row(p: PlanState, s: jax.Array):
  """Row `s`, read once: `(n [A], q_mean [A], stamp [A], count [A], prefix_sum [A])`.

  `n` and `q_mean` are the values after every ended simulation (the tree policy's view).
  """
  n_base, q_base, stamp, count, prefix_sum = _unpack(p.table[s])
  finished = (stamp != PlanState.UNUSED) & (stamp < p.sim)
  total = p.totals[jnp.maximum(stamp, 0)]
  n, q_mean = _settle(n_base, q_base, count, prefix_sum, total, finished)
  return n, q_mean, stamp, count, prefix_sum


def init_plan(q_mean: jax.Array, n: jax.Array, env: env_lib.FrozenLake, root: env_lib.EnvState,
              num_simulations: int) -> PlanState:
  """A planning phase from tables `q_mean, n: [S, A]` and the real state `root`."""
  root_done = env_lib.terminal_mask(env)[root.pos] | (root.time >= env.max_episode_steps)
  return PlanState(
      table=_pack(n.astype(jnp.int32), q_mean, jnp.full(n.shape, PlanState.UNUSED, jnp.int32),
                  jnp.zeros(n.shape, jnp.int32), jnp.zeros(n.shape, jnp.float32)),
      totals=jnp.zeros((num_simulations,), jnp.float32),
      # A root that is already over (never the case for a real state) gets no simulation.
      sim=jnp.where(root_done, num_simulations, 0).astype(jnp.int32),
      state=root, in_tree=jnp.asarray(True), ret=jnp.zeros((), jnp.float32),
      depth=jnp.zeros((), jnp.int32), steps=jnp.zeros((), jnp.int32))


def model_step(p: PlanState, bits: jax.Array, c: jax.Array, env: env_lib.FrozenLake,
               root: env_lib.EnvState, num_simulations: int) -> PlanState:
  """One model step of the simulation in progress; a no-op once all simulations have ended.

  Args:
    p: the phase so far.
    bits: `[2] uint32`: word 0 the slip, word 1 the action choice (UCT tie, untried action, or
      rollout action from its top two bits).
    c: `[]` exploration weight.
    env, root: the model and the real state every simulation starts from.
    num_simulations: static.
  """
  active = p.sim < num_simulations
  s = p.state.pos
  # The one read of the table, before its one write (keeps the update in place).
  n_row, q_row, stamp_row, count_row, prefix_row = _row(p, s)
  tree_action = uct.select_action(bits[1], q_row, n_row, c)
  rollout_action = (bits[1] >> jnp.uint32(30)).astype(jnp.int32)  # top 2 bits: uniform 0..3
  action = jnp.where(p.in_tree, tree_action, rollout_action)
  _, next_state, reward, terminated, truncated = env_lib.step_from_bits(bits[0], p.state, action,
                                                                        env)

  # A tree edge: settle what an ended simulation left on (s, a), then add this use as pending.
  record = active & p.in_tree
  same = stamp_row[action] == p.sim
  entry = _pack(n_row[action], q_row[action], p.sim,
                jnp.where(same, count_row[action] + 1, 1),
                jnp.where(same, prefix_row[action] + p.ret, p.ret))
  row = jnp.where(record, s, p.table.shape[0])  # out of bounds: the write is dropped

  ret = p.ret + reward
  end = active & (terminated | truncated)
  slot = jnp.where(end, p.sim, num_simulations)  # out of bounds unless a simulation ended
  return PlanState(
      table=p.table.at[row, action].set(entry, mode="drop"),
      totals=p.totals.at[slot].set(ret, mode="drop"),
      sim=p.sim + end.astype(jnp.int32),
      state=jax.tree.map(lambda r, x, y: jnp.where(active, jnp.where(end, r, x), y),
                         root, next_state, p.state),
      in_tree=jnp.where(end, True, jnp.where(active, p.in_tree & (n_row > 0).all(), p.in_tree)),
      ret=jnp.where(end, 0.0, jnp.where(active, ret, p.ret)),
      depth=jnp.where(end, 0, p.depth + active.astype(jnp.int32)),
      steps=p.steps + active.astype(jnp.int32),
  )


def finish_plan(p: PlanState):
  """`(q_mean, n)` with every simulation of the phase backed up."""
  n_base, q_base, stamp, count, prefix_sum = _unpack(p.table)
  finished = stamp != PlanState.UNUSED
  total = p.totals[jnp.maximum(stamp, 0)]
  n, q_mean = _settle(n_base, q_base, count, prefix_sum, total, finished)
  return q_mean, n


def step_bits(key: jax.Array, step: jax.Array) -> jax.Array:
  """`[2] uint32`, the bits of model step `step` of a phase: the data of
  `jax.random.fold_in(key, step)`, one Threefry block (computed unrolled by `lakejax.rng`)."""
  return rng.fold_in(key, step)


def plan(q_mean: jax.Array, n: jax.Array, c: jax.Array, env: env_lib.FrozenLake,
         root: env_lib.EnvState, key: jax.Array, num_simulations: int):
  """`num_simulations` simulations from `root`, each backed up before the next starts.

  Model step `g` of the phase (counting over all its simulations) uses `step_bits(key, g)`:
  one counter-mode Threefry block per step, so the bits drawn are exactly those used. The phase
  is one `while_loop` over chunks of `STEPS_PER_CHUNK` model steps (steps after the last
  simulation ended are no-ops). Unbatched.

  Args:
    q_mean, n: `[S, A]` tables to start from.
    c: `[]`.
    env, root: the model and the real state (with its elapsed time).
    key: the phase's key; it must be independent of the real env's bits.
    num_simulations: static int.

  Returns:
    `(q_mean, n, model_steps)`, `model_steps: [] int32` the model steps taken.
  """
  p = jax.lax.while_loop(
      lambda p: p.sim < num_simulations,
      lambda p: plan_chunk(p, key, c, env, root, num_simulations),
      init_plan(q_mean, n, env, root, num_simulations))
  q_mean, n = finish_plan(p)
  return q_mean, n, p.steps


def plan_chunk(p: PlanState, key: jax.Array, c: jax.Array, env: env_lib.FrozenLake,
               root: env_lib.EnvState, num_simulations: int) -> PlanState:
  """`STEPS_PER_CHUNK` model steps of a phase (those after its last simulation are no-ops)."""
  key = rng.raw_key(key)
  return jax.lax.fori_loop(
      0, STEPS_PER_CHUNK,
      lambda _, p: model_step(p, step_bits(key, p.steps), c, env, root, num_simulations), p)


# ----------------------------------------------------------------------------------------------
# The agent.


def mcts_with_policy(c=1.4, num_simulations: int = 100, persistent=True) -> base.Agent:
  """The paper's "MCTS with Policy" (see the module docstring for exactly what it does).

  Args:
    c: UCT exploration weight, >= 0; may be traced (vmap over it).
    num_simulations: simulations per real move, a static int >= 1.
    persistent: keep the Q/N tables across moves and episodes (True, they act as the policy) or
      reset them before every move (False, classic UCT); a bool, may be traced.

  Returns:
    An `Agent`; its state is a `MCTSWithPolicyState`. Its greedy policy is the most visited
    action per state, ties to the lowest index.
  """
  _checks.check_real("c", c, 0)
  num_simulations = _checks.check_int("num_simulations", num_simulations, 1)
  _checks.check_bool("persistent", persistent)

  def start_plan(state: MCTSWithPolicyState) -> PlanState:
    keep = state.params.persistent
    q_mean = jnp.where(keep, state.q_mean, 0.0)
    n = jnp.where(keep, state.n, 0)
    return init_plan(q_mean, n, state.env, state.env_state, num_simulations)

  def init(key: jax.Array, env: env_lib.FrozenLake) -> MCTSWithPolicyState:
    _, env_state = env_lib.reset(key, env)
    shape = (env.num_states, env.num_actions)
    q_mean, n = jnp.zeros(shape, jnp.float32), jnp.zeros(shape, jnp.int32)
    return MCTSWithPolicyState(
        q_mean=q_mean,
        n=n,
        model_steps=jnp.zeros((), jnp.int32),
        plan=init_plan(q_mean, n, env, env_state, num_simulations),
        planning=jnp.zeros((), bool),
        env_state=env_state,
        stats=base.init_stats(),
        params=MCTSWithPolicyParams(c=jnp.asarray(c, jnp.float32),
                                    persistent=jnp.asarray(persistent, bool)),
        env=env,
    )

  def split(key: jax.Array):
    # Two independent halves: the real env never shares a bit with the simulations.
    real_key, plan_key = jax.random.split(key)
    real_bits = jax.random.bits(real_key, (3,), jnp.uint32)  # slip, next start, root tie
    return real_bits, plan_key

  def real_move(state: MCTSWithPolicyState, p: PlanState, real_bits) -> MCTSWithPolicyState:
    """The real move after the phase `p`: its tables, the most visited root action."""
    q_mean, n = finish_plan(p)
    root = state.env_state
    action = base.argmax_random_tie(real_bits[2], n[root.pos])
    step = base.real_step(state.env, root, state.stats, action, real_bits[:2])
    return state.replace(q_mean=q_mean, n=n, model_steps=state.model_steps + p.steps, plan=p,
                         planning=jnp.zeros((), bool), env_state=step.next_env_state,
                         stats=step.stats)

  def update(state: MCTSWithPolicyState, key: jax.Array) -> MCTSWithPolicyState:
    real_bits, plan_key = split(key)
    p = jax.lax.while_loop(
        lambda p: p.sim < num_simulations,
        lambda p: plan_chunk(p, plan_key, state.params.c, state.env, state.env_state,
                             num_simulations),
        start_plan(state))
    return real_move(state, p, real_bits)

  def partial_update(state: MCTSWithPolicyState, key: jax.Array) -> MCTSWithPolicyState:
    """One chunk of the planning (started from the tables if not yet started), and the real
    move once the planning is done. Called with the same key until the real move, it is
    exactly `update`: the same chunks on the same bits."""
    real_bits, plan_key = split(key)
    p = jax.tree.map(lambda carried, fresh: jnp.where(state.planning, carried, fresh),
                     state.plan, start_plan(state))
    p = plan_chunk(p, plan_key, state.params.c, state.env, state.env_state, num_simulations)
    moved = real_move(state, p, real_bits)
    waiting = state.replace(plan=p, planning=jnp.ones((), bool))
    return jax.tree.map(lambda m, w: jnp.where(p.sim >= num_simulations, m, w), moved, waiting)

  def greedy_policy(state: MCTSWithPolicyState) -> jax.Array:
    return jnp.argmax(state.n, axis=-1).astype(jnp.int32)

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy,
                    name="mcts_with_policy", partial_update=partial_update,
                    model_steps=lambda state: state.model_steps)
