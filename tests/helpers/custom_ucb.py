"""Action selections written outside lakejax, as a user would: records of the public type.

`my_ucb1(c)` is UCB1 from its formula (not from `lakejax.agents.uct`), and `ucb_sqrt(c)` a
different bonus, `Q + c / sqrt(N_a)` (no log term). Both read the `THTSParams` leaf `c`.
"""

from __future__ import annotations

import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax.agents import thts


def _select(bonus_fn):
  def select_fn(params, row, word):
    n = row.n_sa.astype(row.q.dtype)
    bonus = bonus_fn(params.c.astype(row.q.dtype), n)
    scores = jnp.where(row.n_sa > 0, row.q + bonus, jnp.inf)  # untried actions first
    scores = jnp.where(row.avail, scores, -jnp.inf)
    return env_lib.choose_index(word, scores == scores.max())
  return select_fn


def my_ucb1(c=1.4) -> thts.ActionSelection:
  log_bonus = lambda c, n: c * jnp.sqrt(jnp.log(jnp.maximum(n.sum(), 1.0)) / jnp.maximum(n, 1.0))
  return thts.ActionSelection("my_ucb1", _select(log_bonus), leaves={"c": c})


def ucb_sqrt(c=1.4) -> thts.ActionSelection:
  return thts.ActionSelection("ucb_sqrt", _select(lambda c, n: c / jnp.sqrt(jnp.maximum(n, 1.0))),
                              leaves={"c": c})
