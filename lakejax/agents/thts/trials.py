"""Trial length: where a trial ends.

A `TrialLength` is `stop_fn(is_new) -> [] bool`: whether a trial ends on landing at a decision
node it has never visited. Time-limit and terminal nodes end every trial, and with labels so do
solved ones.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp


class TrialLength(NamedTuple):
  """A trial-length ingredient (see the module docstring)."""

  name: str
  stop_fn: Callable


def to_horizon() -> TrialLength:
  """Trials run to the end of the episode (or a solved node)."""
  return TrialLength("to_horizon()", lambda is_new: jnp.zeros_like(is_new))


def first_new() -> TrialLength:
  """A trial ends at the first never-visited decision node below its root (one new node per
  trial, as UCT grows its tree)."""
  return TrialLength("first_new()", lambda is_new: is_new)
