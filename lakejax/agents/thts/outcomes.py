"""Outcome selection: which slip outcome a trial follows after its action.

Each ingredient is an `OutcomeSelection`, a record of pure functions of one node (unbatched):

* `weights_fn(params, row, a) -> [C]`: unnormalised weights of the outcomes of action `a` (an
  outcome of weight 0 is never drawn; all-zero weights fall back to the probabilities);
* `stop_fn(params, row, a, root_gap) -> [] bool` or None: whether the trial ends at this node
  instead of taking `a` (BRTDP's; it costs the model call that read the row).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from lakejax import _checks
from lakejax.agents.thts.tables import pick


class OutcomeSelection(NamedTuple):
  """An outcome-selection ingredient (see the module docstring). `needs` names what it needs of
  the planner: "labels" (solved labels) or "bounds" (upper and lower bounds)."""

  name: str
  weights_fn: Callable
  stop_fn: Callable | None = None
  leaves: dict = {}
  tables: tuple = ()
  needs: tuple = ()


def sample() -> OutcomeSelection:
  """Outcomes drawn by their probabilities `P`."""
  return OutcomeSelection("sample()", lambda params, row, a: row.prob[a])


def unsolved() -> OutcomeSelection:
  """Outcomes drawn by `P` renormalised over those whose landing is not solved (DP-UCT's)."""

  def weights_fn(params, row, a):
    del params
    return row.prob[a] * (~pick(row.solved_next, a)).astype(row.prob.dtype)

  return OutcomeSelection("unsolved()", weights_fn, needs=("labels",))


def gap(tau: float = 10.0) -> OutcomeSelection:
  """BRTDP's (McMahan et al. 2005): outcomes drawn by `P (U - L)` of their landing, and the trial
  ends below the root when the chosen action's expected gap `sum_c P_c (U - L)` is under the
  root's gap over `tau` (a static float > 1)."""
  _checks.check_real("tau", tau, 1.0, low_open=True)
  tau = float(tau)

  def weights_fn(params, row, a):
    del params
    return row.prob[a] * pick(row.v_next - row.v_lo_next, a)

  def stop_fn(params, row, a, root_gap):
    del params
    return jnp.sum(row.prob[a] * pick(row.v_next - row.v_lo_next, a)) < root_gap / tau

  return OutcomeSelection(f"gap(tau={tau!r})", weights_fn, stop_fn, needs=("bounds",))
