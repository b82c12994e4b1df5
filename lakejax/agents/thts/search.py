"""The THTS search loop: a move's trials as one loop over steps, each step one node of a trial.

A trial runs in three phases, one node per step: the descent (an action by the action selection,
an outcome by the outcome selection, one model call, the edge recorded on the path), the rollout
(with a rollout leaf: one uniformly random step and one model call), and the backup (one path
node, deepest first, its new values written into the tables at once). Nodes of one trial are
distinct (time increases along it), so a backup written in place is exactly a backup of the
whole path at its end. Every step reads one node's row of the tables and the model (`Row`) and
writes at most one node's, and a step after the move's last trial is a no-op; so the loop runs in
fixed chunks of `STEPS_PER_CHUNK` steps (`plan_chunk`), written for one search and batched by the
caller's `vmap`, as MCTS with Policy's. Results do not depend on the chunk length.

Randomness: descent and rollout step `g` of a move (counted over its trials) uses the two words of
`fold_in(plan_key, g)`: word 0 the outcome, word 1 the action. Backup steps draw nothing.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax import rng
from lakejax import solve
from lakejax.agents.thts import tables as tables_lib
from lakejax.agents.thts.backups import Update
from lakejax.agents.thts.selection import sample

# Steps per `partial_update` (a no-op once the move's trials are done), and per iteration of
# `update`'s loop over chunks: under `vmap` each iteration selects the whole carry, tables
# included, so `update` takes longer chunks and pays that less often. Results do not depend on
# either length.
STEPS_PER_CHUNK = 64
STEPS_PER_UPDATE_CHUNK = 1024

DESCEND, ROLLOUT, BACKUP = 0, 1, 2


class Planner(NamedTuple):
  """A planner's ingredients (static), as `thts` validated them."""

  backup: object
  select: object
  outcome: object
  trial: object
  leaf: object
  recommend: object
  labels: bool
  num_simulations: int
  table_names: tuple


class Child(NamedTuple):
  """The node below the path node being backed up: its state and new values, and `g`, the
  trial's return-to-go from it. All `[]`."""

  s: jax.Array
  v: jax.Array
  v_lo: jax.Array
  solved: jax.Array
  h_v: jax.Array
  g: jax.Array


class PlanState(NamedTuple):
  """The carry of one move's trials, unbatched (the tables travel beside it).

  Attributes:
    sim: `[] int32`, the trial in progress (`num_simulations` once all have ended; at once when
      the root is solved, terminal or at the time limit, whose trials would be skipped).
    phase: `[] int32`, `DESCEND`, `ROLLOUT` or `BACKUP`.
    t, s: `[] int32`, the trial's current node (descent and rollout).
    depth: `[] int32`, the edges on the path (the backup's next node is `depth - 1`).
    path: `[T] int32`, edge `d` at time `root.time + d`, packed `(s * A + a) * C + c`.
    steps: `[] int32`, descent and rollout steps so far (the index into the bit stream).
    calls: `[] int32`, model calls so far.
    trials: `[] int32`, trials ended so far.
    ret: `[]`, the rollout's return so far.
    root_gap: `[]`, BRTDP's `U - L` at the root when the trial started (0 otherwise).
    leaf_new: `[] bool`, the trial's leaf is new: its value and visit are written with the
      backup's first node.
    child: the `Child` of the next backup node.
  """

  sim: jax.Array
  phase: jax.Array
  t: jax.Array
  s: jax.Array
  depth: jax.Array
  path: jax.Array
  steps: jax.Array
  calls: jax.Array
  trials: jax.Array
  ret: jax.Array
  root_gap: jax.Array
  leaf_new: jax.Array
  child: Child


class Context(NamedTuple):
  """What every step reads and no step writes."""

  model: solve.ChanceModel
  over: jax.Array  # [T + 1, S] bool, from tables.over_mask
  terminal: jax.Array  # [S] bool
  root: env_lib.EnvState
  key: jax.Array  # [2] uint32, the move's planning key
  horizon: int


def context(env: env_lib.FrozenLake, root: env_lib.EnvState, key: jax.Array) -> Context:
  return Context(model=solve.chance_model(env), over=tables_lib.over_mask(env),
                 terminal=env_lib.terminal_mask(env), root=root, key=rng.raw_key(key),
                 horizon=env.max_episode_steps)


def init_plan(tables: tables_lib.Tables, ctx: Context, planner: Planner) -> PlanState:
  """The move's trials before the first step, from `tables` and the real state `ctx.root`."""
  root, horizon = ctx.root, ctx.horizon
  skip = ctx.terminal[root.pos] | (root.time >= horizon)
  if planner.labels:
    skip = skip | tables.solved[jnp.minimum(root.time, horizon), root.pos]
  zero_i = jnp.zeros((), jnp.int32)
  zero_f = jnp.zeros((), tables.v.dtype)
  return PlanState(
      sim=jnp.where(skip, planner.num_simulations, 0).astype(jnp.int32),
      phase=jnp.int32(DESCEND), t=root.time.astype(jnp.int32), s=root.pos.astype(jnp.int32),
      depth=zero_i, path=jnp.zeros((horizon,), jnp.int32), steps=zero_i, calls=zero_i,
      trials=zero_i, ret=zero_f, root_gap=zero_f, leaf_new=jnp.zeros((), bool),
      child=Child(s=zero_i, v=zero_f, v_lo=zero_f, solved=jnp.zeros((), bool), h_v=zero_f,
                  g=zero_f))


def _or_zero(x, like):
  return jnp.zeros_like(like) if x is None else x


class Move(NamedTuple):
  """A descent or rollout step's outcome (unbatched; what it does is gated by the phase).

  Attributes:
    a, c: `[] int32`, the action and outcome taken; t_next, s_next: `[] int32`, the landing.
    moves: `[] bool`, the trial stepped (one model call, one draw of bits).
    stop_here: `[] bool`, BRTDP's stop at the current node (a model call, no step).
    to_rollout, to_backup: `[] bool`, the phase changes.
    child: the `Child` the backup starts from, where the phase changes to it.
    leaf_new: `[] bool`, the trial's leaf is new (its value and visit to write).
    ret: `[]`, the rollout's return after the step; root_gap: `[]`.
    dep: `[] bool`, a function of every table value read and not written back (see `plan_step`).
  """

  a: jax.Array
  c: jax.Array
  t_next: jax.Array
  s_next: jax.Array
  moves: jax.Array
  stop_here: jax.Array
  to_rollout: jax.Array
  to_backup: jax.Array
  child: Child
  leaf_new: jax.Array
  ret: jax.Array
  root_gap: jax.Array
  dep: jax.Array


def _select(p: PlanState, row, bits, params, planner, rolling):
  """`(action, outcome, stop here, root gap)` of a descent step at `(p.t, p.s)`, or of a rollout
  step (uniform action: the top 2 bits of word 1; outcome by `P`)."""
  a = planner.select.select_fn(params, row, bits[1])
  w = planner.outcome.weights_fn(params, row, a)
  w = jnp.where(w.sum() > 0, w, row.prob[a])
  root_gap, stop = p.root_gap, jnp.zeros((), bool)
  if planner.outcome.stop_fn is not None:
    root_gap = jnp.where(p.depth == 0, row.v - row.v_lo, p.root_gap)
    stop = (p.depth > 0) & planner.outcome.stop_fn(params, row, a, root_gap)
  a = jnp.where(rolling, (bits[1] >> jnp.uint32(30)).astype(jnp.int32), a)
  c = sample(bits[0], jnp.where(rolling, row.prob[a], w))
  return a, c, stop & ~rolling, root_gap


def _move(tb, p: PlanState, row, t_n, s_n, bits, params, ctx: Context, planner) -> Move:
  """The descent or rollout step at the current node `(t_n, s_n)`."""
  horizon = ctx.horizon
  active = p.sim < planner.num_simulations
  rolling = active & (p.phase == ROLLOUT)
  descending = active & (p.phase == DESCEND)
  a, c, stop_here, root_gap = _select(p, row, bits, params, planner, p.phase == ROLLOUT)
  stop_here = descending & stop_here
  t_next, s_next = t_n + 1, row.landing[a, c]
  over = ctx.terminal[s_next] | (t_next >= horizon)
  solved = tables_lib.pick(row.solved_next, a, c)
  stops = solved if planner.labels else jnp.zeros((), bool)  # a solved landing ends the trial
  is_new = tables_lib.pick(row.n_node_next, a, c) == 0
  new = planner.trial.stop_fn(is_new) & ~over & ~stops
  ends = over | stops | new
  at = lambda x: tables_lib.pick(_or_zero(x, row.v_next), a, c)
  leaf_v = jnp.where(new, jnp.asarray(planner.leaf.constant, row.v.dtype), at(row.v_next))
  landed = Child(s=s_next, v=leaf_v, v_lo=at(row.v_lo_next), solved=solved, h_v=at(row.h_v_next),
                 g=leaf_v)
  # BRTDP's stop: the trial's leaf is the current node (visited before).
  node = jnp.minimum(t_n, horizon), s_n
  here = Child(s=s_n, v=row.v, v_lo=_or_zero(row.v_lo, row.v), solved=ctx.over[node],
               h_v=jnp.zeros_like(row.v) if tb.h_v is None else tb.h_v[node], g=row.v)
  ret = p.ret + row.reward[a, c]
  from_rollout = p.child._replace(v=ret, g=ret)
  steps = descending & ~stop_here
  to_rollout = steps & ends & new & planner.leaf.rollout
  to_backup = stop_here | (steps & ends & ~to_rollout) | (rolling & over)
  child = jax.tree.map(lambda r, h, la, old: jnp.where(rolling, r, jnp.where(
      stop_here, h, jnp.where(steps & ends, la, old))), from_rollout, here, landed, p.child)
  dep = ((landed.v > 2) | (landed.v_lo > 2) | landed.solved | (landed.h_v > 2) | (here.h_v > 2)
         | (row.n_node < 0) | is_new | stop_here | (root_gap > 2))
  return Move(a=a, c=c, t_next=t_next, s_next=s_next, moves=steps | rolling, stop_here=stop_here,
              to_rollout=to_rollout, to_backup=to_backup, child=child,
              leaf_new=(steps & new) | rolling, ret=jnp.where(rolling, ret, p.ret),
              root_gap=jnp.where(descending, root_gap, p.root_gap), dep=dep)


def _backed_up(row, s, a, c, child: Child, params, planner):
  """One path node's new values: `(fields to write, new child)`."""
  num_actions, num_outcomes = row.q.shape[0], row.prob.shape[-1]
  on_child = row.landing == child.s
  pick = lambda new, old: None if old is None else jnp.where(on_child, new, old)
  row = row._replace(v_next=pick(child.v, row.v_next), v_lo_next=pick(child.v_lo, row.v_lo_next),
                     solved_next=pick(child.solved, row.solved_next),
                     h_v_next=pick(child.h_v, row.h_v_next))
  onehot = jnp.arange(num_actions) == a
  n_out = None
  if row.n_out is not None:
    n_out = row.n_out + (onehot[:, None] & (jnp.arange(num_outcomes) == c)).astype(jnp.int32)
  g = row.reward[a, c] + child.g
  target = row.reward + row.v_next
  u = Update(row=row, onehot=onehot, n_sa=row.n_sa + onehot.astype(jnp.int32),
             n_node=row.n_node + 1, n_out=n_out, g=g, target=target)
  backup = planner.backup
  q, q_lo = backup.q_fn(params, u)
  tried = u.n_sa > 0
  out = dict(v=None, n_node=u.n_node, q=None, n_sa=u.n_sa, n_out=n_out, q_lo=q_lo)
  solved = jnp.zeros((), bool)
  avail = jnp.ones((num_actions,), bool)
  if planner.labels:
    solved_sa = jnp.all((row.prob <= 0) | row.solved_next, axis=-1)
    if backup.exact_when_solved:
      q = jnp.where(solved_sa, jnp.sum(row.prob * target, axis=-1), q)
      tried = tried | solved_sa
    avail = jnp.where((~solved_sa).any(), ~solved_sa, True)
    out["solved_sa"] = solved_sa
  v, v_lo = backup.v_fn(params, u, q, q_lo, tried)
  if planner.labels:
    solved = out["solved_sa"][jnp.argmax(q)] if backup.label == "greedy" else out["solved_sa"].all()
    out["solved"] = solved
  h_v = jnp.zeros_like(v)
  if planner.select.backup_fn is not None:
    out["h_q"], h_v = planner.select.backup_fn(params, u, q, avail)
    out["h_v"] = h_v
  out.update(v=v, q=q, v_lo=v_lo)
  child = Child(s=s, v=v, v_lo=_or_zero(v_lo, v), solved=solved,
                h_v=h_v, g=g)
  return out, child


def _write(tb: tables_lib.Tables, out: dict, t, s) -> tables_lib.Tables:
  """Writes one node's `out` fields at `(t, s)` (dropped where `t` is out of bounds)."""
  new = {}
  for name, value in out.items():
    table = getattr(tb, name)
    if table is None or value is None:
      continue
    new[name] = table.at[t, s].set(value, mode="drop")
  return tb.replace(**new)


def _backup_node(tb, p: PlanState, row, t_n, s_n, a, c, write, off, params, planner):
  """The backup step at path node `(t_n, s_n)` (edge `(a, c)`), written in place unless `write`
  is False; a new leaf's value and visit with the path's deepest node: `(tables, out, child)`."""
  out, child = _backed_up(row, s_n, a, c, p.child, params, planner)
  v, _ = out.pop("v"), out.pop("n_node")
  tb = _write(tb, out, jnp.where(write, t_n, off), s_n)
  # The node and the trial's new leaf (below it) in one scatter per table.
  ts = jnp.stack([jnp.where(write, t_n, off), jnp.where(write & p.leaf_new, t_n + 1, off)])
  ss = jnp.stack([s_n, p.child.s])
  tb = tb.replace(v=tb.v.at[ts, ss].set(jnp.stack([v, p.child.v]), mode="drop"),
                  n_node=tb.n_node.at[ts, ss].add(1, mode="drop"))
  return tb, out, child


def plan_step(tb: tables_lib.Tables, p: PlanState, params, ctx: Context, planner: Planner):
  """One step of the move's trials (a no-op once they are done): `(tables, plan)`.

  The step reads one node's row: the path's next node in the backup, else the current one. A
  descent or rollout step and a backup step are both computed from it (a batch of searches is
  in different phases) and the phase selects which takes effect.
  """
  num_actions, num_outcomes = ctx.model.prob.shape[1], ctx.model.prob.shape[2]
  active = p.sim < planner.num_simulations
  write = active & (p.phase == BACKUP)
  d_b = jnp.maximum(p.depth - 1, 0)
  code = p.path[d_b]
  s_b, a_b, c_b = (code // (num_actions * num_outcomes), (code // num_outcomes) % num_actions,
                   code % num_outcomes)
  t_n = jnp.where(p.phase == BACKUP, ctx.root.time + d_b, p.t)
  s_n = jnp.where(p.phase == BACKUP, s_b, p.s)
  row = tables_lib.read_row(tb, ctx.model, ctx.over, jnp.minimum(t_n, ctx.horizon - 1), s_n)
  # The step's bits once, materialised: XLA would otherwise recompute the hash inside each of
  # the fusions that read them (10 of them a step).
  bits = jax.lax.optimization_barrier(rng.fold_in(ctx.key, p.steps))
  m = _move(tb, p, row, t_n, s_n, bits, params, ctx, planner)
  # The table values the step reads and writes nowhere enter the writes' out-of-bounds index
  # (`off` or `off + 1`, both dropped): every read is then an ancestor of every write, which
  # keeps the writes in place (XLA copies a table whose read is not, twice per step).
  off = tb.v.shape[0] + m.dep.astype(jnp.int32)
  tb, out, up = _backup_node(tb, p, row, t_n, s_n, a_b, c_b, write, off, params, planner)
  root_done = write & (p.depth == 1)
  skip_next = root_done & out["solved"] if planner.labels else jnp.zeros((), bool)
  calls = p.calls + (m.moves | m.stop_here).astype(jnp.int32)
  if planner.backup.reads_all_rows:
    calls = calls + write.astype(jnp.int32) * (num_actions - 1)
  steps = m.moves & (p.phase == DESCEND)
  sim = p.sim + root_done.astype(jnp.int32)
  return tb, PlanState(
      sim=jnp.where(skip_next, planner.num_simulations, sim).astype(jnp.int32),
      phase=jnp.where(m.to_backup, BACKUP, jnp.where(m.to_rollout, ROLLOUT, jnp.where(
          root_done, DESCEND, p.phase))).astype(jnp.int32),
      t=jnp.where(root_done, ctx.root.time, jnp.where(m.moves, m.t_next, p.t)).astype(jnp.int32),
      s=jnp.where(root_done, ctx.root.pos, jnp.where(m.moves, m.s_next, p.s)).astype(jnp.int32),
      depth=p.depth + steps.astype(jnp.int32) - write.astype(jnp.int32),
      path=p.path.at[jnp.where(steps, p.depth, ctx.horizon)].set(
          (s_n * num_actions + m.a) * num_outcomes + m.c, mode="drop"),
      steps=p.steps + m.moves.astype(jnp.int32), calls=calls,
      trials=p.trials + root_done.astype(jnp.int32),
      ret=jnp.where(m.to_rollout | root_done, 0.0, m.ret), root_gap=m.root_gap,
      leaf_new=jnp.where(m.to_backup, m.leaf_new, p.leaf_new & ~write),
      child=jax.tree.map(lambda bk, mv: jnp.where(write, bk, mv), up, m.child))


def plan_chunk(tb, p: PlanState, params, ctx: Context, planner: Planner,
               num_steps: int = STEPS_PER_CHUNK):
  """`num_steps` steps of the move's trials: `(tables, plan)`."""
  return jax.lax.fori_loop(
      0, num_steps, lambda _, carry: plan_step(*carry, params, ctx, planner), (tb, p))
