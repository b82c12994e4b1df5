"""Decision gaps: the runner's exact loss of every decision, and the control-variate twins built
from them (`lakejax.stats.twins`), against exact DP."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers.fixed_policy import fixed_policy_agent
from helpers.stats import Z
from helpers.stats import assert_agree
from helpers.stats import assert_close_in_se
from helpers.stats import mean_se
from lakejax import agents
from lakejax import stats
from lakejax._src import slots

# A short time limit makes Q*_t depend strongly on t, so a gap read at the wrong t is biased.
ENV = lakejax.make("FrozenLake-v1", max_episode_steps=10)
OPT = lakejax.optimal_success(ENV)
V_STAR = float(OPT.success)
EPSILON = 0.3
EPS_PI = (1 - EPSILON) * jax.nn.one_hot(OPT.policy[0], 4) + EPSILON / 4  # [S, A] stationary
EPS_AGENT = fixed_policy_agent(jnp.broadcast_to(EPS_PI, (10,) + EPS_PI.shape), "eps_greedy")
OPT_AGENT = fixed_policy_agent(jax.nn.one_hot(OPT.policy, 4, dtype=jnp.float32), "optimal")
NUM_SEEDS, NUM_EPISODES = 1024, 20  # 20480 episodes: the off-by-one gap moves z by ~20 s.e.


def _twin_parts(result):
  y = np.asarray(result.success, np.float64).mean(1)
  return y, stats.control_variate(y, np.asarray(result.decision_gap).mean(1), V_STAR)


def _train(agent, num_seeds=NUM_SEEDS, **kw):
  keys = jax.random.split(jax.random.PRNGKey(0), num_seeds)
  return lakejax.train(agent, ENV, keys, NUM_EPISODES, log_every=NUM_EPISODES, **kw)


def assert_gap_score_is_exact(result, exact):
  """The gap score `V* - mean gap` of a fixed policy has the policy's exact success as its
  mean, and so has the raw success (within the suite's Z rule)."""
  y, c = _twin_parts(result)
  z = y - c
  mean, se = mean_se(z)
  assert_close_in_se(mean, exact, se, "gap score")
  assert_close_in_se(*mean_se(y)[:1], exact, mean_se(y)[1], "raw success")


@pytest.fixture(scope="module")
def eps_result():
  return _train(EPS_AGENT)


def test_fixed_policy_twin_mean_is_the_exact_success(eps_result):
  exact = float(lakejax.evaluate_policy(ENV, EPS_PI).success)
  assert_gap_score_is_exact(eps_result, exact)
  y, c = _twin_parts(eps_result)
  twin = stats.twin(y, c)
  assert_close_in_se(mean_se(twin)[0], exact, mean_se(twin)[1], "fitted twin")


def test_gap_read_one_step_late_is_caught(monkeypatch):
  """The check above fails for gaps read at `t + 1` (a plausible off-by-one)."""
  right = slots.Period.decision_gap

  def late(self, info, before, action):
    later = before.replace(time=jnp.minimum(before.time + 1, ENV.max_episode_steps - 1))
    return right(self, info, later, action)

  monkeypatch.setattr(slots.Period, "decision_gap", late)
  result = _train(EPS_AGENT, num_seeds=NUM_SEEDS + 1)  # a new shape: traced with the patch
  with pytest.raises(AssertionError, match="gap score"):
    assert_gap_score_is_exact(result, float(lakejax.evaluate_policy(ENV, EPS_PI).success))


def test_optimal_policy_twin_has_zero_variance():
  result = _train(OPT_AGENT)
  gaps = np.asarray(result.decision_gap)
  np.testing.assert_array_equal(gaps, 0.0)  # every decision is optimal: no loss, exactly
  y, c = _twin_parts(result)
  np.testing.assert_allclose(y - c, V_STAR, rtol=0, atol=1e-7)
  assert np.var(y, ddof=1) > 0  # the raw score is noisy
  assert stats.variance_ratio(y, stats.twin(y, c, beta=1.0)) is None


def test_gaps_change_nothing_else(eps_result):
  """Raw metrics are bitwise those of a run without decision gaps; without them there is no
  `decision_gap`."""
  off = _train(EPS_AGENT, decision_gaps=False)
  assert off.decision_gap is None
  for field in ("success", "episode_return", "episode_length", "greedy_success", "env_steps"):
    np.testing.assert_array_equal(np.asarray(getattr(off, field)),
                                  np.asarray(getattr(eps_result, field)), err_msg=field)


def test_out_of_sample_beta_reduces_variance(eps_result):
  """`variance_ratio >= 1` in expectation for a fitted beta: fitted on one half of the seeds and
  applied to the other, the twin's variance is below the raw score's by more than Z standard
  errors of the variance difference (epsilon-greedy: about 3x lower)."""
  y, c = _twin_parts(eps_result)
  half = NUM_SEEDS // 2
  beta = stats.fitted_beta(y[:half], c[:half])
  twin = y[half:] - beta * c[half:]
  diff = (y[half:] - y[half:].mean()) ** 2 - (twin - twin.mean()) ** 2
  mean, se = mean_se(diff)
  assert mean > Z * se, (mean, se)
  assert stats.variance_ratio(y, stats.twin(y, c)) >= 1.0  # in sample


def test_decision_gaps_do_not_depend_on_the_slots():
  keys = jax.random.split(jax.random.PRNGKey(3), 6)
  layout = lakejax.make_layout(8, 4)
  states = lakejax.runner.init_states(EPS_AGENT, ENV, keys)
  gaps = [np.asarray(lakejax.runner.advance(EPS_AGENT, keys, states, layout, layout.num_evals,
                                            ENV, num_slots=n)[1].decision_gap) for n in (2, 6)]
  np.testing.assert_array_equal(gaps[0], gaps[1])
  assert (gaps[0] > 0).any()


def test_planner_twin_agrees_with_its_raw_success():
  """An adaptive planner stepped in pieces (`partial_update`): the identity holds for any policy,
  so the gap score and the raw success estimate one mean."""
  agent = agents.mcts_with_policy(num_simulations=8)
  keys = jax.random.split(jax.random.PRNGKey(5), 256)
  r = lakejax.train(agent, ENV, keys, 8, log_every=8)
  y, c = _twin_parts(r)
  assert_agree(y - c, y, "gap score vs raw success")


def test_maps_read_their_own_q_table():
  """`train_on_maps` reads each map's Q* table: its gaps equal those of `train` on each map."""
  tiles = [lakejax.generate_random_map(jax.random.PRNGKey(s), 4) for s in (1, 2)]
  envs = [lakejax.make(desc=t, max_episode_steps=10) for t in tiles]
  batched = jax.tree.map(lambda *x: jnp.stack(x), *envs)
  keys = jax.random.split(jax.random.PRNGKey(7), 8).reshape(2, 4, 2)
  both = lakejax.train_on_maps(EPS_AGENT, batched, keys, 4, log_every=4)
  for m, env in enumerate(envs):
    one = lakejax.train(EPS_AGENT, env, keys[m], 4, log_every=4)
    np.testing.assert_array_equal(np.asarray(both.decision_gap[m]), np.asarray(one.decision_gap))


def test_predictable_twin_uses_only_earlier_batches():
  rng = np.random.default_rng(0)
  y, c = rng.normal(size=40), rng.normal(size=40)
  twins, betas = stats.predictable_twin(y, c, [8, 16, 16])
  np.testing.assert_array_equal(betas[:8], 1.0)
  np.testing.assert_allclose(betas[8:24], stats.fitted_beta(y[:8], c[:8]))
  np.testing.assert_allclose(betas[24:], stats.fitted_beta(y[:24], c[:24]))
  np.testing.assert_allclose(twins, y - betas * c)
  # A later batch's seeds never move an earlier batch's twins.
  y2 = y.copy()
  y2[30:] += 5.0
  np.testing.assert_array_equal(stats.predictable_twin(y2, c, [8, 16, 16])[0][:24],
                                twins[:24])
  with pytest.raises(ValueError, match="cover fewer"):
    stats.predictable_twin(y, c, [8, 8])


def test_train_refuses_a_non_bool_decision_gaps():
  with pytest.raises(ValueError, match="decision_gaps must be a bool"):
    lakejax.train(EPS_AGENT, ENV, jax.random.split(jax.random.PRNGKey(0), 2), 4, log_every=4,
                  decision_gaps="yes")
