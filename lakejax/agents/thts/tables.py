"""The search statistics of THTS, indexed by elapsed time and state, and the reads of one node.

`[T + 1, S]` tables for decision nodes `(t, s)`, `[T, S, A]` for chance nodes `(t, s, a)` and
`[T, S, A, C]` for outcome counts (`T` the time limit, `C = solve.NUM_OUTCOMES`). `v`, `n_node`,
`q` and `n_sa` exist for every planner; the others only where an ingredient reads them (None
otherwise), as each ingredient's `tables` names them.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax import solve

# The tables an ingredient may ask for, beside the four every planner has.
OPTIONAL = ("v_lo", "q_lo", "solved", "solved_sa", "h_v", "h_q", "n_out")


@chex.dataclass(frozen=True)
class Tables:
  """The search statistics (None where no ingredient of the planner reads the table).

  Attributes:
    v: `[T + 1, S]`, decision-node value (BRTDP: the upper bound); unvisited nodes hold the leaf
      constant, terminal and time-limit nodes 0.
    n_node: `[T + 1, S] int32`, decision-node visits.
    q: `[T, S, A]`, chance-node value (BRTDP: the upper bound).
    n_sa: `[T, S, A] int32`, chance-node visits.
    v_lo: `[T + 1, S]` or None, the lower bound (`full_bellman(bounds=True)`).
    q_lo: `[T, S, A]` or None, the lower bound of chance nodes.
    solved: `[T + 1, S] bool` or None, solved labels (terminal and time-limit nodes from the
      start; `labels=True`).
    solved_sa: `[T, S, A] bool` or None, chance-node labels.
    h_v: `[T + 1, S]` or None, DENTS's subtree entropy of the search policy.
    h_q: `[T, S, A]` or None, DENTS's entropy below a chance node.
    n_out: `[T, S, A, C] int32` or None, outcome visits (an outcome is explicated once visited).
  """

  v: jax.Array
  n_node: jax.Array
  q: jax.Array
  n_sa: jax.Array
  v_lo: jax.Array | None = None
  q_lo: jax.Array | None = None
  solved: jax.Array | None = None
  solved_sa: jax.Array | None = None
  h_v: jax.Array | None = None
  h_q: jax.Array | None = None
  n_out: jax.Array | None = None


def over_mask(env: env_lib.FrozenLake) -> jax.Array:
  """`[T + 1, S] bool`: the decision nodes whose value is 0 and known (terminal or at `T`)."""
  horizon = env.max_episode_steps
  over = jnp.zeros((horizon + 1, env.num_states), bool).at[horizon].set(True)
  return over | env_lib.terminal_mask(env)[None, :]


def fresh(env: env_lib.FrozenLake, names, leaf_constant: float, dtype) -> Tables:
  """Tables before any trial: the four every planner has and the optional `names`."""
  horizon, num_states, num_actions = env.max_episode_steps, env.num_states, env.num_actions
  over = over_mask(env)
  node = (horizon + 1, num_states)
  edge = (horizon, num_states, num_actions)
  make = {"v_lo": lambda: jnp.zeros(node, dtype), "q_lo": lambda: jnp.zeros(edge, dtype),
          "solved": lambda: over, "solved_sa": lambda: jnp.zeros(edge, bool),
          "h_v": lambda: jnp.zeros(node, dtype), "h_q": lambda: jnp.zeros(edge, dtype),
          "n_out": lambda: jnp.zeros(edge + (solve.NUM_OUTCOMES,), jnp.int32)}
  return Tables(v=jnp.where(over, 0.0, leaf_constant).astype(dtype),
                n_node=jnp.zeros(node, jnp.int32), q=jnp.zeros(edge, dtype),
                n_sa=jnp.zeros(edge, jnp.int32), **{name: make[name]() for name in names})


class Row(NamedTuple):
  """What the ingredients read at one decision node `(t, s)` (unbatched), None where the table
  does not exist. The landings' values are those at `t + 1` of the model's `[A, C]` landings.

  Attributes:
    n_node: `[] int32`; v, v_lo: `[]`.
    q, q_lo, h_q: `[A]`; n_sa: `[A] int32`; solved_sa: `[A] bool`; n_out: `[A, C] int32`.
    prob, reward: `[A, C]`; landing: `[A, C] int32`, the model's row at `s`.
    v_next, v_lo_next, h_v_next: `[A, C]`; solved_next: `[A, C] bool` (without labels: the
      landings that are terminal or at the time limit); n_node_next: `[A, C] int32`.
    avail: `[A] bool`, the actions a trial may take (unsolved ones with labels, else all).
  """

  n_node: jax.Array
  v: jax.Array
  v_lo: jax.Array | None
  q: jax.Array
  q_lo: jax.Array | None
  h_q: jax.Array | None
  n_sa: jax.Array
  solved_sa: jax.Array | None
  n_out: jax.Array | None
  prob: jax.Array
  reward: jax.Array
  landing: jax.Array
  v_next: jax.Array
  v_lo_next: jax.Array | None
  h_v_next: jax.Array | None
  solved_next: jax.Array
  n_node_next: jax.Array
  avail: jax.Array


def pick(x: jax.Array, a: jax.Array, c: jax.Array | None = None) -> jax.Array:
  """`x[a]` (`[C]`) or `x[a, c]` (`[]`) of an `[A, C]` row read from the tables, as a masked
  reduction: an index into a row read before a write must not become a late read of the table
  (XLA would then copy the table to keep the write in place). Exact: one term is not 0."""
  mask = jnp.arange(x.shape[0])[:, None] == a
  if c is not None:
    mask = mask & (jnp.arange(x.shape[1]) == c)
  if x.dtype == bool:
    return jnp.any(mask & x, axis=0 if c is None else None)
  return jnp.sum(jnp.where(mask, x, jnp.zeros((), x.dtype)), axis=0 if c is None else None)


def _get(table, *idx):
  return None if table is None else table[idx]


def read_row(tb: Tables, model: solve.ChanceModel, over: jax.Array, t, s) -> Row:
  """The row of node `(t, s)`, `0 <= t < T` (unbatched); `over`: `[T + 1, S]` from `over_mask`."""
  landing = model.next_state[s]
  solved_sa = _get(tb.solved_sa, t, s)
  avail = jnp.ones(tb.q.shape[-1:], bool) if solved_sa is None else ~solved_sa

  def next_row(table):
    # Time t + 1's row `[S]`, then the landings in it: a gather of the table itself at the
    # landings could be fused into a late reader, and XLA would copy the table to keep the
    # step's write in place.
    return None if table is None else jax.lax.dynamic_index_in_dim(table, t + 1, 0, False)[landing]

  return Row(n_node=tb.n_node[t, s], v=tb.v[t, s], v_lo=_get(tb.v_lo, t, s), q=tb.q[t, s],
             q_lo=_get(tb.q_lo, t, s), h_q=_get(tb.h_q, t, s), n_sa=tb.n_sa[t, s],
             solved_sa=solved_sa, n_out=_get(tb.n_out, t, s), prob=model.prob[s],
             reward=model.reward[s], landing=landing, v_next=next_row(tb.v),
             v_lo_next=next_row(tb.v_lo), h_v_next=next_row(tb.h_v),
             solved_next=next_row(over if tb.solved is None else tb.solved),
             n_node_next=next_row(tb.n_node), avail=jnp.where(avail.any(), avail, True))
