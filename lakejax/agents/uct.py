"""UCT, shared by the MCTS agents and THTS's `ucb1`: one state's scores and tree policy (unbatched).

`Q/N + c sqrt(ln N(s) / N(s, a))` with `N(s) = sum_a N(s, a)` (Kocsis and Szepesvari 2006), and
the rule both agents use to act: an untried action first (uniformly among them), else the UCT
maximum with ties broken uniformly at random. Randomness comes first, as everywhere in lakejax.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from lakejax import env as env_lib


def uct_scores(q_mean_s: jax.Array, n_s: jax.Array, c: jax.Array) -> jax.Array:
  """`[A]` UCT scores of one state, finite everywhere.

  Args:
    q_mean_s: `[A] float32`, mean returns `Q(s, .) / N(s, .)` (any value where `N = 0`).
    n_s: `[A] int`, visit counts `N(s, .)`.
    c: `[]`, exploration constant (0 is pure greedy).

  Returns:
    `[A]`: `q_mean + c * sqrt(ln N(s) / N(s, a))`; an untried action scores as if
    `N(s, a) = 1`, which never matters because `select_action` tries it first.
  """
  n = n_s.astype(q_mean_s.dtype)
  log_total = jnp.log(jnp.maximum(n.sum(), 1.0))
  return q_mean_s + c * jnp.sqrt(log_total / jnp.maximum(n, 1.0))


def select_action(bits: jax.Array, q_mean_s: jax.Array, n_s: jax.Array, c: jax.Array,
                  mask: jax.Array | None = None) -> jax.Array:
  """The tree policy at one state: uniform among untried actions if any, else UCT argmax.

  Args:
    bits: `[] uint32`, one random word (picks among untried actions or among tied maxima).
    q_mean_s: `[A]`, mean returns; n_s: `[A] int`, visit counts; c: `[]`.
    mask: `[A] bool` or None, the actions allowed (at least one; THTS's unsolved actions); None
      allows all.

  Returns:
    `[] int32` action.
  """
  # Untried actions score +inf: the maximal scores are the untried actions if there are any,
  # else the UCT maxima, and one uniform draw among them covers both cases.
  scores = jnp.where(n_s > 0, uct_scores(q_mean_s, n_s, c), jnp.inf)
  if mask is not None:
    scores = jnp.where(mask, scores, -jnp.inf)
  return env_lib.choose_index(bits, scores == scores.max())
