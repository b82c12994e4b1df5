"""The frozen test agent: a fixed, possibly time-dependent policy whose values DP knows exactly
(`lakejax.agents.fixed_policy`, under the name the tests use)."""

from __future__ import annotations

import jax

from lakejax import agents


def fixed_policy_agent(pi: jax.Array, name: str) -> agents.Agent:
  """An agent that never learns: action probabilities `pi [T, S, A]` (or `[S, A]`)."""
  return agents.fixed_policy(pi, name)
