"""lakejax.agents.ucb_q_learning: one update by hand, the episode policy, learning, arguments,
seed invariance (the one-compile sweep: tests/test_agents_shared.py)."""

from __future__ import annotations

import functools
import importlib
import math

import jax
import numpy as np
import pytest

import lakejax
from helpers import agent_checks
from helpers import stats
from lakejax import agents

ucbq_lib = importlib.import_module("lakejax.agents.ucb_q_learning")

# One xdist worker for the file: the exact-regret run below is shared by two tests.
pytestmark = pytest.mark.xdist_group("test_ucb_q_learning")

ENV = lakejax.make()
# The default agent, built once: its closures are the static part of its training programs, so
# tests that train it with the same arguments share one compiled program.
AGENT = agents.ucb_q_learning()


@functools.cache
def exact_regret_run():
  """32 seeds x 100 episodes with exact regret: the regret test's run, and the batch half of the
  seed-invariance check (the same program, run once)."""
  keys = jax.random.split(jax.random.PRNGKey(5), 32)
  return keys, lakejax.train(AGENT, ENV, keys, 100, log_every=50, regret=True)


def test_first_update_by_hand():
  c = 1e-3
  agent = agents.ucb_q_learning(c=c)
  state = agent.init(jax.random.PRNGKey(0), ENV)
  np.testing.assert_array_equal(np.asarray(state.q), 1.0)  # V_max = 1 under (1, 0, 0)
  new = jax.tree.map(np.asarray, jax.jit(agent.update)(state, jax.random.PRNGKey(1)))
  changed = np.argwhere(new.n != 0)
  assert changed.shape == (1, 3) and tuple(changed[0][:2]) == (0, 0)
  h, s, a = changed[0]
  horizon = ENV.max_episode_steps
  iota = math.log(16 * 4 * horizon * 100_000 / 0.05)
  assert ucbq_lib.iota(ENV) == pytest.approx(iota)
  bonus = c * math.sqrt(horizon**3 * iota)
  # alpha_1 = 1: Q = r + V_1(s') + b, with V_1(s') = min(1, max_a Q_1(s', a)) = 1 (no terminal
  # tile is reachable in one step from the 4x4 start).
  np.testing.assert_allclose(float(new.q[h, s, a]), 0.0 + 1.0 + bonus, rtol=1e-6)


def test_episode_policy_is_uniform_over_ties():
  state = AGENT.init(jax.random.PRNGKey(0), ENV)
  q = np.array(state.q)
  q[3, 5, 2] = 2.0
  pi = np.asarray(jax.jit(AGENT.episode_policy)(state.replace(q=q)))
  assert pi.shape == (100, 16, 4)
  np.testing.assert_allclose(pi[3, 5], [0, 0, 1, 0])
  np.testing.assert_allclose(pi[0, 0], 0.25)


@pytest.mark.slow  # 64 seeds x 2000 episodes
def test_regret_falls():
  keys = jax.random.split(jax.random.PRNGKey(4), 64)
  r = lakejax.train(agents.ucb_q_learning(c=1e-4), ENV, keys, 2000, log_every=500)
  regret = float(lakejax.optimal_success(ENV).success) - np.asarray(r.success, np.float64)
  drop, se = agent_checks.paired_drop(regret)
  # Without the bonus the tables stay at their optimistic start until visited and the agent
  # falls in holes for good (a drop of a few hundredths); with it the regret falls markedly.
  stats.assert_above_in_se(drop, 0.0, se, f"regret drop {regret.mean(0)}")
  assert drop > 0.1, regret.mean(0)


@pytest.mark.slow  # a program with exact regret per episode
def test_exact_regret_matches_realised():
  _, r = exact_regret_run()
  diff = np.asarray(r.regret, np.float64) - np.asarray(r.realized_regret, np.float64)
  assert abs(diff.mean()) <= 4 * diff.std(ddof=1) / math.sqrt(diff.size)


@pytest.mark.parametrize("c", [-1.0, float("nan"), float("inf"), "1", True])
def test_bad_c_raises(c):
  with pytest.raises(ValueError, match="c must be a finite real number >= 0"):
    agents.ucb_q_learning(c=c)


# Two programs: 32 seeds (shared with the exact-regret test), 1 seed. (The one-compile sweep:
# tests/test_agents_shared.py.)
@pytest.mark.slow
def test_seed_invariant():
  keys, together = exact_regret_run()
  agent_checks.assert_seed_invariant(AGENT, 100, regret=True, keys=keys, log_every=50,
                                     together=together)
