"""Action selection: which action a trial takes at a decision node.

Each ingredient is an `ActionSelection`, a record of pure functions of one node (unbatched):

* `select_fn(params, row, word) -> [] int32`: the action, among `row.avail`, from one uint32 word;
* `backup_fn(params, update, q, avail) -> (h_q [A], h_v [])` or None: the statistics the
  selection itself keeps in the tables named in `tables`, after the node's backup (DENTS's
  entropies).

`leaves` are the `THTSParams` fields it reads, with their values; `params` passed to the functions
is the planner's `THTSParams`, whose leaves may be traced (a sweep).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax.agents import base
from lakejax.agents import uct


class ActionSelection(NamedTuple):
  """An action-selection ingredient (see the module docstring)."""

  name: str
  select_fn: Callable
  leaves: dict = {}
  tables: tuple = ()
  backup_fn: Callable | None = None


def uniform(word: jax.Array, dtype) -> jax.Array:
  """`[0, 1)` from one uint32 word (24 bits)."""
  return (word >> jnp.uint32(8)).astype(dtype) * (1.0 / (1 << 24))


def sample(word: jax.Array, weights: jax.Array) -> jax.Array:
  """Index drawn with probability `weights / sum(weights)` (`[K] >= 0`, positive sum); an entry
  of weight 0 is never drawn."""
  cum = jnp.cumsum(weights)
  x = uniform(word, weights.dtype) * cum[-1]
  return jnp.minimum(jnp.sum(cum <= x), weights.shape[0] - 1).astype(jnp.int32)


def ucb1(c=1.4) -> ActionSelection:
  """UCB1 (`lakejax.agents.uct`): untried actions first, uniformly among them; then
  `Q + c sqrt(ln N / N_a)`, ties uniform. Reads the leaf `c` (>= 0)."""
  base.check_exploration_constant(c)

  def select_fn(params, row, word):
    return uct.select_action(word, row.q, row.n_sa, params.c.astype(row.q.dtype), row.avail)

  return ActionSelection(f"ucb1(c={c!r})", select_fn, leaves={"c": c})


def greedy() -> ActionSelection:
  """Argmax `Q` over the available actions, ties uniform (RTDP's)."""

  def select_fn(params, row, word):
    del params
    scores = jnp.where(row.avail, row.q, -jnp.inf)
    return env_lib.choose_index(word, scores == scores.max())

  return ActionSelection("greedy()", select_fn)


def boltzmann_policy(q, h_q, n_node, avail, temperature, epsilon, entropy_bonus: bool):
  """`[A]` search policy of BTS/DENTS over `avail` actions: `(1 - lam) softmax((Q + beta H_Q) /
  temperature) + lam / |avail|`, `lam = min(1, epsilon / log(e + N))`, `beta = temperature /
  log(e + N)` with the entropy bonus, else 0."""
  dtype = q.dtype
  log_n = jnp.log(math.e + n_node.astype(dtype))
  beta = jnp.where(entropy_bonus, temperature / log_n, 0.0)
  bonus = 0.0 if h_q is None else beta * h_q
  logits = jnp.where(avail, (q + bonus) / temperature, -jnp.inf)
  soft = jax.nn.softmax(logits)
  lam = jnp.minimum(1.0, epsilon / log_n)
  flat = avail.astype(dtype) / jnp.maximum(avail.sum(), 1)
  return (1.0 - lam) * soft + lam * flat


def entropy(pi: jax.Array) -> jax.Array:
  return -jnp.sum(jnp.where(pi > 0, pi * jnp.log(jnp.where(pi > 0, pi, 1.0)), 0.0))


def boltzmann(temperature=0.1, epsilon=1.0, entropy_bonus: bool = False) -> ActionSelection:
  """Boltzmann search policy (BTS; DENTS with `entropy_bonus`, Painter et al. 2023).

  An action is drawn from `boltzmann_policy` at the node's visits `N`. With the entropy bonus,
  `H_Q(t, s, a)` is the visit-weighted entropy of the search policy below the chance node
  (tables `h_q`, `h_v`, kept by `backup_fn`). Reads the leaves `temperature` (> 0) and `epsilon`
  (>= 0).
  """
  _checks.check_real("temperature", temperature, 0.0, low_open=True)
  _checks.check_real("epsilon", epsilon, 0.0)
  _checks.check_bool("entropy_bonus", entropy_bonus, static=True)

  def policy(params, q, h_q, n_node, avail):
    dtype = q.dtype
    return boltzmann_policy(q, h_q, n_node, avail, params.temperature.astype(dtype),
                            params.epsilon.astype(dtype), entropy_bonus)

  def select_fn(params, row, word):
    return sample(word, policy(params, row.q, row.h_q, row.n_node, row.avail))

  def backup_fn(params, update, q, avail):
    row = update.row
    n_sa = jnp.maximum(update.n_sa, 1).astype(q.dtype)
    h_q = jnp.where(update.onehot, jnp.sum(update.n_out.astype(q.dtype) * row.h_v_next, -1) / n_sa,
                    row.h_q)
    pi = policy(params, q, h_q, update.n_node, avail)
    return h_q, entropy(pi) + jnp.sum(pi * h_q)

  leaves = {"temperature": temperature, "epsilon": epsilon}
  if not entropy_bonus:
    return ActionSelection(f"boltzmann(temperature={temperature!r}, epsilon={epsilon!r})",
                           select_fn, leaves=leaves)
  return ActionSelection(
      f"boltzmann(temperature={temperature!r}, epsilon={epsilon!r}, entropy_bonus=True)",
      select_fn, leaves=leaves, tables=("h_v", "h_q", "n_out"), backup_fn=backup_fn)
