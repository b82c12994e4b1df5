"""lakejax.agents.ucbvi: the bonus and DP against a NumPy reference on a tiny lake, learning,
arguments, seed invariance (the one-compile sweep: tests/test_agents_shared.py)."""

from __future__ import annotations

import importlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers import agent_checks
from helpers import stats
from lakejax import agents
from lakejax.agents import model_based

ucbvi_lib = importlib.import_module("lakejax.agents.ucbvi")
ENV = lakejax.make()


def numpy_ucbvi_plan(env, counts, c):
  """Hand-written UCBVI-CH plan in float64 over the dense next-tile counts `[S, A, S']`."""
  desc = lakejax.to_desc(env)
  tiles = "".join(desc)
  num_states, num_steps = len(tiles), env.max_episode_steps
  reward = np.array([1.0 if t == "G" else 0.0 for t in tiles])
  live = np.array([t not in "HG" for t in tiles])
  n = counts.sum(-1)
  p_hat = counts / np.maximum(n, 1)[..., None]
  big_l = math.log(5 * num_states * 4 * num_steps * 100_000 / 0.05)
  bonus = np.where(n > 0, c * big_l / np.sqrt(np.maximum(n, 1)), 1.0)  # V_max = 1
  v = np.zeros(num_states)
  policy = np.zeros((num_steps, num_states), int)
  for t in reversed(range(num_steps)):
    q = np.minimum(p_hat @ (reward + live * v) + bonus, 1.0)
    policy[t] = q.argmax(-1)
    v = np.where(live, q.max(-1), 0.0)
  return policy, v


def test_plan_against_numpy_on_a_tiny_lake():
  env = lakejax.make(desc=["SF", "HG"], max_episode_steps=4)
  nb = jax.tree.map(np.asarray, model_based.neighbours(env))
  rng = np.random.default_rng(0)
  counts3 = rng.integers(0, 6, (4, 4, 3)) * nb.distinct
  counts3[1, 2] = 0  # an unvisited pair
  dense = np.zeros((4, 4, 4))
  for s in range(4):
    for a in range(4):
      for k in range(3):
        dense[s, a, nb.next[s, a, k]] += counts3[s, a, k]

  @jax.jit  # one program for the three values of c (traced), not eager ops per value
  def plan(counts, c):
    probs, bonus = ucbvi_lib.optimistic_model(counts, c, model_based.neighbours(env), env)
    return model_based.plan(model_based.neighbours(env), probs, bonus, 4)

  for c in [0.0, 0.003, 0.05]:
    policy, v = plan(jnp.asarray(counts3, jnp.int32), jnp.float32(c))
    want_policy, want_v = numpy_ucbvi_plan(env, dense, c)
    np.testing.assert_allclose(np.asarray(v), want_v, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(policy), want_policy)
  assert ucbvi_lib.log_term(env) == pytest.approx(math.log(5 * 4 * 4 * 4 * 100_000 / 0.05))


@pytest.mark.slow  # 32 seeds x 600 episodes, a 100-step plan per episode
def test_regret_falls_to_near_zero():
  keys = jax.random.split(jax.random.PRNGKey(4), 32)
  r = lakejax.train(agents.ucbvi(c=0.003), ENV, keys, 600, log_every=100)
  regret = np.asarray(r.realized_regret if r.realized_regret is not None else
                      lakejax.optimal_success(ENV).success - r.success)
  drop, se = agent_checks.paired_drop(regret)
  stats.assert_above_in_se(drop, 0.0, se, f"regret drop {regret.mean(0)}")
  # Realised regret over the last 300 episodes (exact regret's unbiased estimate) is near 0;
  # without the bonus UCBVI settles on suboptimal plans in some seeds (about 0.04 here).
  last = regret[:, -3:].mean(axis=1)
  assert last.mean() + 2 * last.std(ddof=1) / np.sqrt(last.size) < 0.025, regret.mean(0)


@pytest.mark.parametrize("c", [-1.0, float("nan"), float("inf"), "1", True])
def test_bad_c_raises(c):
  with pytest.raises(ValueError, match="c must be a finite real number >= 0"):
    agents.ucbvi(c=c)


@pytest.mark.slow  # two UCBVI programs (4 seeds, 1 seed)
def test_seed_invariant():
  agent_checks.assert_seed_invariant(agents.ucbvi(), 10, regret=True)
