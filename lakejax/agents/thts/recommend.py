"""Recommendation: the real move after a move's trials.

A `Recommend` is `act_fn(tables, t, s, word) -> [] int32`, the action at the root `(t, s)`
(`0 <= t < T`, unbatched) from one uint32 word for its ties; `tables` names the optional tables
it reads.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

from lakejax.agents import base


class Recommend(NamedTuple):
  """A recommendation ingredient (see the module docstring); `needs`: "bounds" if it reads the
  lower bound."""

  name: str
  act_fn: Callable
  tables: tuple = ()
  needs: tuple = ()


def most_visited() -> Recommend:
  """The most visited root action, ties uniform (MCTS with Policy's)."""
  return Recommend("most_visited()",
                   lambda tb, t, s, word: base.argmax_random_tie(word, tb.n_sa[t, s]))


def greedy_tried() -> Recommend:
  """Argmax `Q` over the tried root actions, ties uniform."""
  return Recommend("greedy_tried()", lambda tb, t, s, word: base.argmax_random_tie(
      word, tb.q[t, s], tb.n_sa[t, s] > 0))


def upper_bound() -> Recommend:
  """Argmax `Q` over all root actions, ties uniform: with `full_bellman` from the leaf value 1,
  greedy in the upper bound (RTDP's)."""
  return Recommend("upper_bound()", lambda tb, t, s, word: base.argmax_random_tie(word,
                                                                                   tb.q[t, s]))


def lower_bound() -> Recommend:
  """Argmax of the lower bound `Q_lo` over all root actions, ties uniform: BRTDP's anytime
  policy (McMahan et al. 2005 act greedily in the pessimistic bound, their cost's upper bound)."""
  return Recommend("lower_bound()", lambda tb, t, s, word: base.argmax_random_tie(
      word, tb.q_lo[t, s]), tables=("q_lo",), needs=("bounds",))
