"""Backups: the values a trial writes at each node of its path, from the deepest edge up.

Each ingredient is a `Backup`, a record of pure functions of one path node (unbatched), given an
`Update` (the node's row after this trial's visit, with its child's new values):

* `q_fn(params, update) -> (q [A], q_lo [A] or None)`: the chance nodes' values;
* `v_fn(params, update, q, q_lo, tried) -> (v [], v_lo [] or None)`: the decision node's value
  (`tried`: `[A] bool`, visited actions and, with labels, solved ones).

With solved labels (`labels=True`) a chance node is solved when each outcome of positive
probability lands on a solved decision node; `exact_when_solved` replaces a solved action's `Q` by
its exact value `sum_c P_c (r_c + V(t + 1, s'_c))`. A decision node is solved when all its
actions are (`label="all"`) or its greedy action is (`label="greedy"`: Bonet and Geffner's label
on an acyclic graph, exact when every other action's `Q` is an upper bound).

`reads_all_rows`: the backup reads every action's row of the model (`A - 1` model calls more per
node than the one the descent read). `recommend` is the real move the backup's values support.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax.agents.thts import recommend as recommend_lib
from lakejax.agents.thts import tables as tables_lib


class Update(NamedTuple):
  """One path node's backup input (unbatched).

  Attributes:
    row: the node's `Row`, its landings' values with the child's new values.
    onehot: `[A] bool`, the action the trial took.
    n_sa: `[A] int32`, n_node: `[] int32`, n_out: `[A, C] int32` or None: the visit counts with
      this trial's.
    g: `[]`, the trial's sampled return-to-go from the node (rewards and the leaf's value).
    target: `[A, C]`, `r_c + V(t + 1, s'_c)`.
  """

  row: tables_lib.Row
  onehot: jax.Array
  n_sa: jax.Array
  n_node: jax.Array
  n_out: jax.Array | None
  g: jax.Array
  target: jax.Array


class Backup(NamedTuple):
  """A backup ingredient (see the module docstring)."""

  name: str
  q_fn: Callable
  v_fn: Callable
  recommend: recommend_lib.Recommend
  label: str = "all"
  exact_when_solved: bool = True
  reads_all_rows: bool = False
  bounds: bool = False
  leaves: dict = {}
  tables: tuple = ()


def _visits(update):
  return jnp.maximum(update.n_sa, 1).astype(update.target.dtype)


def _empirical(update):
  """`[A]`, the visit-weighted mean of each action's targets."""
  return jnp.sum(update.n_out.astype(update.target.dtype) * update.target, axis=-1) / _visits(
      update)


def _max_tried(params, update, q, q_lo, tried):
  del params, update, q_lo
  return jnp.max(jnp.where(tried, q, -jnp.inf)), None


def mc() -> Backup:
  """Monte Carlo (UCT): `Q(t, s, a)` and `V(t, s)` are running means of the sampled return."""

  def q_fn(params, u):
    del params
    q = u.row.q
    return jnp.where(u.onehot, q + (u.g - q) / _visits(u), q), None

  def v_fn(params, u, q, q_lo, tried):
    del params, q, q_lo, tried
    v = u.row.v
    return v + (u.g - v) / u.n_node.astype(v.dtype), None

  return Backup("mc()", q_fn, v_fn, recommend_lib.most_visited(), exact_when_solved=False)


def max_mc() -> Backup:
  """Max-Monte-Carlo (MaxUCT): `Q = sum_c N_c (r_c + V(t + 1, s'_c)) / N(t, s, a)`, `V` the max
  over tried actions."""

  def q_fn(params, u):
    del params
    return jnp.where(u.onehot, _empirical(u), u.row.q), None

  return Backup("max_mc()", q_fn, _max_tried, recommend_lib.greedy_tried(), tables=("n_out",))


def partial_bellman() -> Backup:
  """Partial Bellman (DP-UCT, UCT*): `Q` the probability-weighted mean over explicated outcomes
  (visited, terminal or solved landings), renormalised; `V` the max over tried actions."""

  def q_fn(params, u):
    del params
    row = u.row
    w = row.prob * ((u.n_out > 0) | row.solved_next).astype(row.prob.dtype)
    partial = jnp.sum(w * u.target, axis=-1) / jnp.where(w.sum(-1) > 0, w.sum(-1), 1.0)
    return jnp.where(u.onehot, partial, row.q), None

  return Backup("partial_bellman()", q_fn, _max_tried, recommend_lib.greedy_tried(),
                tables=("n_out",))


def full_bellman(bounds: bool = False) -> Backup:
  """Full Bellman (RTDP): every action's `Q` from all outcomes, `V = max_a Q`. With `bounds`, a
  lower bound `L` from 0 alongside (BRTDP): tables `v_lo`, `q_lo`. Needs a constant leaf."""
  _checks.check_bool("bounds", bounds, static=True)

  def q_fn(params, u):
    del params
    row = u.row
    q = jnp.sum(row.prob * u.target, axis=-1)
    if not bounds:
      return q, None
    return q, jnp.sum(row.prob * (row.reward + row.v_lo_next), axis=-1)

  def v_fn(params, u, q, q_lo, tried):
    del params, u, tried
    return q.max(), (q_lo.max() if bounds else None)

  return Backup(f"full_bellman(bounds={bounds})", q_fn, v_fn, recommend_lib.upper_bound(),
                label="greedy", exact_when_solved=False, reads_all_rows=True, bounds=bounds,
                tables=("v_lo", "q_lo") if bounds else ())


def power_mean(p=2.0) -> Backup:
  """Power mean (Power-UCT, Dam et al. 2019): `Q` as `max_mc`, `V = (sum_a N_a / N Q_a^p)^(1/p)`.
  Reads the leaf `p` (>= 1)."""
  _checks.check_real("p", p, 1.0)

  def q_fn(params, u):
    del params
    return jnp.where(u.onehot, _empirical(u), u.row.q), None

  def v_fn(params, u, q, q_lo, tried):
    del q_lo, tried
    dtype = q.dtype
    p_exp = params.p.astype(dtype)
    weights = u.n_sa.astype(dtype) / jnp.maximum(u.n_sa.sum(), 1).astype(dtype)
    return jnp.sum(weights * jnp.maximum(q, 0.0) ** p_exp) ** (1.0 / p_exp), None

  return Backup(f"power_mean(p={p!r})", q_fn, v_fn, recommend_lib.greedy_tried(), leaves={"p": p},
                tables=("n_out",))
