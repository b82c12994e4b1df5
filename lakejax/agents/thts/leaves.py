"""Leaf values: what a new decision node is worth.

A `Leaf` gives a new decision node its value: `constant`, the value every unvisited node holds
in `V` (which Bellman reads of not-yet-visited landings use), and with `rollout` a uniformly random
rollout to the end of the episode instead (one model call per step, as MCTS with Policy).
"""

from __future__ import annotations

from typing import NamedTuple


class Leaf(NamedTuple):
  """A leaf-value ingredient (see the module docstring)."""

  name: str
  constant: float
  rollout: bool = False


def rollout() -> Leaf:
  """A uniformly random rollout to the end of the episode (its return; 0 in `V` until visited)."""
  return Leaf("rollout()", 0.0, rollout=True)


def zero() -> Leaf:
  """0 (a pessimistic value for a success probability)."""
  return Leaf("zero()", 0.0)


def one() -> Leaf:
  """1 (the upper bound of a success probability: admissible for RTDP)."""
  return Leaf("one()", 1.0)
