"""Tests of lakejax.stats: interval coverage by simulation, exact values on hand-made arrays."""

import json
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats
from absl.testing import absltest
from absl.testing import parameterized

import lakejax
from lakejax import stats

LEVEL = 0.95
NUM_REPS = 1000  # Simulated experiments per coverage test.
NUM_SEEDS = 200  # Seeds per simulated experiment.
# Coverage must lie within 3 standard errors of a binomial proportion around the nominal level.
COVERAGE_TOL = 3.0 * math.sqrt(LEVEL * (1.0 - LEVEL) / NUM_REPS)


def _exact_success_probabilities():
  """Exact success of two fixed stationary policies on slippery 4x4 (100 steps).

  The value-iteration policy (0.740164) and the same policy with `down` at the start (0.545885).
  """
  env = lakejax.make()
  policy = lakejax.value_iteration(env).policy
  p1 = float(lakejax.evaluate_policy(env, policy).success)
  p2 = float(lakejax.evaluate_policy(env, policy.at[0].set(1)).success)
  return p1, p2


P1, P2 = _exact_success_probabilities()


def _bernoulli(seed, p, shape):
  return (np.random.default_rng(seed).random(shape) < p).astype(np.float32)


def _check_coverage(test, low, high, truth):
  low, high = np.asarray(low), np.asarray(high)
  covered = (low <= truth) & (truth <= high)
  coverage = covered.mean()
  test.assertLessEqual(abs(coverage - LEVEL), COVERAGE_TOL,
                       msg=f"coverage {coverage:.4f}, nominal {LEVEL} +- {COVERAGE_TOL:.4f}")
  return coverage


class CoverageTest(parameterized.TestCase):
  """About 95% of the 95% intervals must cover a quantity known exactly.

  Each column of `x: [NUM_SEEDS, NUM_REPS]` is one simulated experiment: per-seed success
  indicators of a policy whose success probability `evaluate_policy` gives exactly. One call
  computes all intervals, as for curves `[seeds, windows]`. The bootstrap resamples are shared by
  columns; the columns' data are independent, and with 2000 resamples the shared Monte Carlo
  error of the interval ends is small next to the sampling error, so the coverage indicators are
  nearly independent and the binomial tolerance applies.
  """

  def test_probabilities_are_the_known_ones(self):
    self.assertAlmostEqual(P1, 0.740165, delta=2e-5)
    self.assertTrue(0.5 < P2 < P1 - 0.1)

  @parameterized.named_parameters(("bootstrap", "bootstrap"), ("normal", "normal"))
  def test_mean_ci_covers_exact_success(self, method):
    x = _bernoulli(0, P1, (NUM_SEEDS, NUM_REPS))
    ci = stats.mean_ci(x, level=LEVEL, method=method)
    chex.assert_shape((ci.estimate, ci.low, ci.high), (NUM_REPS,))
    self.assertEqual(ci.method, method)
    _check_coverage(self, ci.low, ci.high, P1)
    # The interval is informative: its width is about 2 * 1.96 * sqrt(p (1 - p) / n).
    expected_width = 2 * 1.959964 * math.sqrt(P1 * (1 - P1) / NUM_SEEDS)
    self.assertAlmostEqual(float(np.mean(ci.high - ci.low)), expected_width,
                           delta=0.05 * expected_width)

  @parameterized.named_parameters(("bootstrap", "bootstrap"), ("normal", "normal"))
  def test_difference_ci_covers_exact_difference(self, method):
    x = _bernoulli(1, P1, (NUM_SEEDS, NUM_REPS))
    y = _bernoulli(2, P2, (NUM_SEEDS // 2, NUM_REPS))  # Unequal group sizes.
    ci = stats.difference_ci(x, y, level=LEVEL, method=method)
    chex.assert_shape(ci.low, (NUM_REPS,))
    _check_coverage(self, ci.low, ci.high, P1 - P2)

  def test_iqm_ci_covers_population_iqm(self):
    # The IQM of a symmetric distribution is its centre: 0.3 for N(0.3, 1).
    x = np.random.default_rng(3).normal(0.3, 1.0, (NUM_SEEDS, NUM_REPS)).astype(np.float32)
    ci = stats.iqm_ci(x, level=LEVEL, num_resamples=1000)
    _check_coverage(self, ci.low, ci.high, 0.3)

  def test_probability_of_improvement_covers_exact_value(self):
    # Bernoulli X ~ p1, Y ~ p2: P(X > Y) + 0.5 P(X = Y) = p1 (1 - p2) + 0.5 (p1 p2 + q1 q2).
    truth = P1 * (1 - P2) + 0.5 * (P1 * P2 + (1 - P1) * (1 - P2))
    x = _bernoulli(4, P1, (NUM_SEEDS, NUM_REPS))
    y = _bernoulli(5, P2, (NUM_SEEDS, NUM_REPS))
    ci = stats.probability_of_improvement(x, y, level=LEVEL, num_resamples=1000)
    chex.assert_shape(ci.low, (NUM_REPS,))
    _check_coverage(self, ci.low, ci.high, truth)


class MeanCiTest(parameterized.TestCase):

  def setUp(self):
    super().setUp()
    self.x = np.random.default_rng(0).normal(size=(30, 4, 5))

  def test_estimate_is_the_mean(self):
    for axis in (0, 1, -1):
      ci = stats.mean_ci(self.x, axis=axis)
      np.testing.assert_allclose(ci.estimate, self.x.mean(axis=axis), rtol=1e-5, atol=1e-6)
      expected_shape = tuple(np.delete(np.array(self.x.shape), axis % 3).tolist())
      chex.assert_shape((ci.estimate, ci.low, ci.high), expected_shape)
      self.assertTrue(np.all(ci.low <= ci.estimate) and np.all(ci.estimate <= ci.high))

  def test_normal_formula(self):
    x = self.x[:, 0, 0]
    ci = stats.mean_ci(x, method="normal", level=0.9)
    half = scipy.stats.norm.ppf(0.95) * x.std(ddof=1) / math.sqrt(x.size)
    self.assertAlmostEqual(float(ci.low), x.mean() - half, places=5)
    self.assertAlmostEqual(float(ci.high), x.mean() + half, places=5)

  def test_bootstrap_agrees_with_normal_for_large_n(self):
    # Normal data, n = 4000: both intervals estimate mean +- 1.96 se; the bootstrap ends carry
    # Monte Carlo error of about 0.06 se with 2000 resamples, so 0.3 se is a 5-sigma bound.
    x = np.random.default_rng(1).normal(size=4000)
    se = x.std(ddof=1) / math.sqrt(x.size)
    boot = stats.mean_ci(x)
    norm = stats.mean_ci(x, method="normal")
    self.assertLess(abs(float(boot.low - norm.low)), 0.3 * se)
    self.assertLess(abs(float(boot.high - norm.high)), 0.3 * se)

  def test_fixed_default_key_and_explicit_key(self):
    a = stats.mean_ci(self.x)
    b = stats.mean_ci(self.x)
    np.testing.assert_array_equal(a.low, b.low)
    c = stats.mean_ci(self.x, key=jax.random.PRNGKey(7))
    self.assertFalse(np.array_equal(np.asarray(a.low), np.asarray(c.low)))

  def test_columns_are_independent_of_each_other(self):
    # One column's interval depends only on that column's data (for a fixed key).
    x = self.x[:, 0, :]
    full = stats.mean_ci(x)
    changed = x.copy()
    changed[:, 1:] = 5.0
    part = stats.mean_ci(changed)
    self.assertAlmostEqual(float(full.low[0]), float(part.low[0]), places=6)
    self.assertAlmostEqual(float(part.low[2]), 5.0, places=5)

  @parameterized.named_parameters(("bootstrap", "bootstrap"), ("normal", "normal"))
  def test_degenerate_inputs(self, method):
    const = stats.mean_ci(np.full((10, 3), 0.25), method=method)
    np.testing.assert_allclose(const.low, 0.25, atol=1e-6)
    np.testing.assert_allclose(const.high, 0.25, atol=1e-6)
    one_seed = stats.mean_ci(np.array([[0.5, 0.7]]), method=method)
    np.testing.assert_allclose(one_seed.low, [0.5, 0.7], atol=1e-6)
    np.testing.assert_allclose(one_seed.high, [0.5, 0.7], atol=1e-6)

  def test_accepts_jax_ints_and_bools(self):
    ci = stats.mean_ci(jnp.array([True, False, True, True]))
    self.assertAlmostEqual(float(ci.estimate), 0.75)
    ci = stats.mean_ci(jnp.arange(5), method="normal")
    self.assertAlmostEqual(float(ci.estimate), 2.0)

  def test_jittable(self):
    f = jax.jit(lambda x: stats.mean_ci(x).estimate)
    np.testing.assert_allclose(f(self.x), self.x.mean(0), rtol=1e-5, atol=1e-6)

  def test_to_dict_is_json(self):
    d = stats.mean_ci(self.x[:, 0, :2]).to_dict()
    self.assertEqual(set(d), {"estimate", "low", "high", "level", "method"})
    self.assertLen(d["low"], 2)
    json.dumps(d, allow_nan=False)
    self.assertIsInstance(stats.mean_ci(self.x[:, 0, 0]).to_dict()["estimate"], float)

  @parameterized.named_parameters(
      ("empty", dict(x=np.zeros((0, 3))), "x"),
      ("scalar", dict(x=np.float32(1.0)), "x"),
      ("nan", dict(x=np.array([1.0, np.nan])), "NaN"),
      ("inf", dict(x=np.array([1.0, np.inf])), "infinite"),
      ("strings", dict(x=np.array(["a", "b"])), "x"),
      ("level_high", dict(x=np.ones(3), level=1.0), "level"),
      ("level_zero", dict(x=np.ones(3), level=0.0), "level"),
      ("level_str", dict(x=np.ones(3), level="a"), "level"),
      ("method", dict(x=np.ones(3), method="bca"), "method"),
      ("num_resamples", dict(x=np.ones(3), num_resamples=0), "num_resamples"),
      ("axis", dict(x=np.ones((3, 2)), axis=2), "axis"),
  )
  def test_validation(self, kwargs, word):
    with self.assertRaisesRegex(ValueError, word):
      stats.mean_ci(**kwargs)


class IqmTest(parameterized.TestCase):

  @parameterized.parameters(1, 2, 3, 4, 5, 7, 8, 10, 13, 200)
  def test_matches_scipy_trim_mean(self, n):
    x = np.random.default_rng(n).normal(size=(n, 3))
    np.testing.assert_allclose(stats.iqm(x), scipy.stats.trim_mean(x, 0.25, axis=0), rtol=1e-5,
                               atol=1e-6)

  def test_axes(self):
    x = np.random.default_rng(0).exponential(size=(6, 9))
    np.testing.assert_allclose(stats.iqm(x, axis=1), scipy.stats.trim_mean(x, 0.25, axis=1),
                               rtol=1e-5)
    self.assertAlmostEqual(float(stats.iqm(x, axis=None)),
                           scipy.stats.trim_mean(x, 0.25, axis=None), places=5)

  def test_hand_made(self):
    # n = 8: drop two at each end, mean of the middle four.
    self.assertAlmostEqual(float(stats.iqm(np.array([100., 0., 1., 2., 3., 4., 5., -50.]))), 2.5)

  def test_iqm_ci(self):
    x = np.random.default_rng(1).normal(size=(40, 2))
    ci = stats.iqm_ci(x)
    np.testing.assert_allclose(ci.estimate, scipy.stats.trim_mean(x, 0.25, axis=0), rtol=1e-5)
    self.assertTrue(np.all(ci.low < ci.estimate) and np.all(ci.estimate < ci.high))

  def test_median_ci_and_generic_bootstrap(self):
    x = np.random.default_rng(2).normal(size=(41, 3))
    ci = stats.median_ci(x)
    np.testing.assert_allclose(ci.estimate, np.median(x, axis=0), rtol=1e-6)
    ci2 = stats.bootstrap_ci(x, jnp.median)
    np.testing.assert_array_equal(ci.low, ci2.low)
    with self.assertRaisesRegex(ValueError, "statistic"):
      stats.bootstrap_ci(x, "median")


class ProbabilityOfImprovementTest(parameterized.TestCase):

  def test_hand_made(self):
    # x=1 beats only 0 (1); x=2 ties two 2s and beats 0 (0.5 + 0.5 + 1); x=3 beats all (3).
    ci = stats.probability_of_improvement(np.array([1., 2., 3.]), np.array([2., 2., 0.]))
    self.assertAlmostEqual(float(ci.estimate), 6.0 / 9.0, places=6)
    self.assertLessEqual(float(ci.low), float(ci.estimate))
    self.assertGreaterEqual(float(ci.high), float(ci.estimate))

  def test_identical_and_dominated(self):
    x = np.array([0.1, 0.5, 0.9])
    self.assertAlmostEqual(float(stats.probability_of_improvement(x, x).estimate), 0.5)
    ci = stats.probability_of_improvement(x + 1.0, x)
    self.assertEqual((float(ci.estimate), float(ci.low), float(ci.high)), (1.0, 1.0, 1.0))
    ci = stats.probability_of_improvement(x, x + 1.0)
    self.assertEqual((float(ci.estimate), float(ci.low), float(ci.high)), (0.0, 0.0, 0.0))

  def test_matches_mann_whitney_with_ties(self):
    rng = np.random.default_rng(0)
    x = rng.integers(0, 5, size=37).astype(float)
    y = rng.integers(0, 5, size=23).astype(float)
    u = scipy.stats.mannwhitneyu(x, y).statistic
    p_xy = float(stats.probability_of_improvement(x, y).estimate)
    self.assertAlmostEqual(p_xy, u / (37 * 23), places=6)
    p_yx = float(stats.probability_of_improvement(y, x).estimate)
    self.assertAlmostEqual(p_xy + p_yx, 1.0, places=6)

  def test_validation(self):
    with self.assertRaisesRegex(ValueError, "same shape"):
      stats.probability_of_improvement(np.ones((3, 2)), np.ones(3))
    with self.assertRaisesRegex(ValueError, "y"):
      stats.probability_of_improvement(np.ones(3), np.array([]))


class DifferenceAndEffectSizeTest(absltest.TestCase):

  def test_difference_estimate_and_normal(self):
    rng = np.random.default_rng(0)
    x, y = rng.normal(1.0, 1.0, 50), rng.normal(0.0, 2.0, 30)
    ci = stats.difference_ci(x, y, method="normal")
    half = 1.959964 * math.sqrt(x.var(ddof=1) / 50 + y.var(ddof=1) / 30)
    self.assertAlmostEqual(float(ci.estimate), x.mean() - y.mean(), places=5)
    self.assertAlmostEqual(float(ci.high - ci.low), 2 * half, places=4)
    boot = stats.difference_ci(x, y)
    self.assertAlmostEqual(float(boot.estimate), x.mean() - y.mean(), places=5)
    with self.assertRaisesRegex(ValueError, "same shape"):
      stats.difference_ci(np.ones((3, 2)), np.ones((3, 3)))

  def test_cohens_d(self):
    x, y = np.array([1., 2., 3., 4.]), np.array([0., 1., 2.])
    pooled = math.sqrt((x.var(ddof=1) * 3 + y.var(ddof=1) * 2) / 5)
    self.assertAlmostEqual(float(stats.cohens_d(x, y)), (2.5 - 1.0) / pooled, places=5)
    with self.assertRaisesRegex(ValueError, "more than 2"):
      stats.cohens_d(np.ones(1), np.ones(1))


class EpisodesToThresholdTest(absltest.TestCase):

  def test_hand_made(self):
    curves = np.array([
        [0.0, 0.2, 0.5, 0.9, 0.95],  # first >= 0.9 at window 3 -> 40 episodes
        [0.0, 0.0, 0.0, 0.0, 0.0],  # never
        [1.0, 1.0, 1.0, 1.0, 1.0],  # window 0 -> 10
        [0.0, 0.95, 0.1, 0.1, 0.1],  # one window reaching counts: window 1 -> 20
    ])
    r = stats.episodes_to_threshold(curves, 0.9, episodes_per_window=10)
    np.testing.assert_array_equal(r.window, [3, -1, 0, 1])
    np.testing.assert_array_equal(r.reached, [True, False, True, True])
    np.testing.assert_array_equal(np.isnan(r.episodes), [False, True, False, False])
    np.testing.assert_array_equal(np.asarray(r.episodes)[[0, 2, 3]], [40, 10, 20])
    self.assertAlmostEqual(float(r.fraction_reached), 0.75)
    # Median of {10, 20, 40, never=inf} = (20 + 40) / 2.
    self.assertAlmostEqual(float(r.median.estimate), 30.0)
    self.assertTrue(np.isinf(r.median.high))  # Resamples with two or more "never" seeds.
    self.assertEqual(float(r.median.low), 10.0)
    d = r.to_dict()
    json.dumps(d, allow_nan=False)
    self.assertIsNone(d["episodes"][1])
    self.assertIsNone(d["median"]["high"])

  def test_per_seed_threshold_and_checkpoints(self):
    curves = np.array([[0.1, 0.5, 0.6], [0.1, 0.5, 0.6]])
    r = stats.episodes_to_threshold(curves, np.array([0.5, 0.6]), episodes=[0, 500, 2000])
    np.testing.assert_array_equal(r.episodes, [500, 2000])
    self.assertAlmostEqual(float(r.median.estimate), 1250.0)

  def test_most_never_reach(self):
    curves = np.zeros((5, 4))
    curves[0, 2] = 1.0
    r = stats.episodes_to_threshold(curves, 0.5, episodes_per_window=100)
    self.assertTrue(np.isinf(r.median.estimate))
    self.assertEqual(float(r.median.low), 300.0)  # Resamples with >= 3 copies of seed 0.

  def test_validation(self):
    with self.assertRaisesRegex(ValueError, "curves"):
      stats.episodes_to_threshold(np.ones(3), 0.5, episodes_per_window=1)
    with self.assertRaisesRegex(ValueError, "threshold"):
      stats.episodes_to_threshold(np.ones((3, 2)), np.ones(2), episodes_per_window=1)
    with self.assertRaisesRegex(ValueError, "episodes_per_window"):
      stats.episodes_to_threshold(np.ones((3, 2)), 0.5, episodes_per_window=0)
    with self.assertRaisesRegex(ValueError, "exactly one"):
      stats.episodes_to_threshold(np.ones((3, 2)), 0.5, episodes_per_window=1, episodes=[1, 2])
    with self.assertRaisesRegex(ValueError, "episodes"):
      stats.episodes_to_threshold(np.ones((3, 2)), 0.5, episodes=[1, 2, 3])
    with self.assertRaisesRegex(ValueError, "NaN"):
      stats.episodes_to_threshold(np.full((3, 2), np.nan), 0.5, episodes_per_window=1)


class SmoothTest(absltest.TestCase):

  def test_hand_made(self):
    np.testing.assert_allclose(stats.smooth(np.arange(6.0), 3), [0.0, 0.5, 1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(stats.smooth(np.array([1.0, 3.0]), 1), [1.0, 3.0])
    # A window longer than the curve is the running mean.
    np.testing.assert_allclose(stats.smooth(np.array([1.0, 3.0, 2.0]), 10), [1.0, 2.0, 2.0])

  def test_per_seed_matches_loop(self):
    x = np.random.default_rng(0).random((3, 50))
    x[1] += 10.0  # Seeds do not leak into each other.
    out = stats.smooth(x, 7)
    expected = np.array([[row[max(0, t - 6):t + 1].mean() for t in range(50)] for row in x])
    np.testing.assert_allclose(out, expected, rtol=1e-12)
    self.assertEqual(out.shape, x.shape)

  def test_validation(self):
    for bad in (0, 2.5, True):
      with self.assertRaisesRegex(ValueError, "window"):
        stats.smooth(np.ones(4), bad)
    with self.assertRaisesRegex(ValueError, "curves"):
      stats.smooth(np.ones((2, 0)), 2)


class HelpersTest(absltest.TestCase):

  def test_tail_mean(self):
    x = np.arange(20.0).reshape(2, 10)
    np.testing.assert_allclose(stats.tail_mean(x, 0.1), [9.0, 19.0])
    np.testing.assert_allclose(stats.tail_mean(x, 0.25), [8.0, 18.0])  # ceil(2.5) = 3 windows
    np.testing.assert_allclose(stats.tail_mean(x, 1.0), x.mean(axis=1))
    with self.assertRaisesRegex(ValueError, "fraction"):
      stats.tail_mean(x, 0.0)

  def test_modal_policy(self):
    policies = np.array([[0, 1, 2], [0, 3, 2], [1, 3, 0], [1, 1, 2]])
    policy, agreement = stats.modal_policy(policies)
    np.testing.assert_array_equal(policy, [0, 1, 2])  # Ties go to the lowest action.
    np.testing.assert_allclose(agreement, [0.5, 0.5, 0.75])
    with self.assertRaisesRegex(ValueError, "policies"):
      stats.modal_policy(np.array([[4]]))


class NormalizedScoresTest(absltest.TestCase):

  def test_hand_made(self):
    out = stats.normalized_scores(np.array([[0.5, 0.25], [0.2, 0.4]]), np.array([0.5, 0.8]))
    np.testing.assert_array_equal(out, [[1.0, 0.5], [0.25, 0.5]])
    self.assertEqual(out.dtype, np.float64)
    # Extra trailing axes broadcast like the seeds axis.
    out = stats.normalized_scores(np.ones((2, 3, 4)), np.array([0.5, 2.0]))
    np.testing.assert_array_equal(out[:, 0, 0], [2.0, 0.5])

  def test_validation(self):
    scores = np.ones((2, 3))
    for optimum, word in [([0.5, 0.0], "> 0"), ([0.5, -0.1], "> 0"), ([0.5, np.nan], "NaN"),
                          ([0.5, np.inf], "infinite"), ([0.5, 0.5, 0.5], r"\[maps\] = \[2\]"),
                          ([[0.5, 0.5]], r"\[maps\]"), (0.5, "optimum")]:
      with self.assertRaisesRegex(ValueError, "optimum.*" + word if word != "optimum" else word):
        stats.normalized_scores(scores, np.asarray(optimum))
    with self.assertRaisesRegex(ValueError, "scores"):
      stats.normalized_scores(np.array([[1.0, np.nan]]), np.ones(1))


# Monte Carlo coverage of the profile bands: each rep is one simulated study, one call.
NUM_PROFILE_REPS = 400
PROFILE_TOL = 3.0 * math.sqrt(LEVEL * (1.0 - LEVEL) / NUM_PROFILE_REPS)
PROFILE_TAUS = np.array([0.3, 0.5, 0.8])
NOISE = 0.2  # score = map mean + N(0, NOISE^2)


class PerformanceProfileTest(parameterized.TestCase):

  def test_hand_made_resampling_maps(self):
    # Map 0 scores {0, 0.5, 1}, map 1 {0.2, 0.6, 0.6}: per-map fractions >= tau, then their mean.
    scores = np.array([[0.0, 0.5, 1.0], [0.2, 0.6, 0.6]])
    taus = np.array([-1.0, 0.0, 0.5, 0.6, 1.0, 1.5])
    ci = stats.performance_profile(scores, taus)
    chex.assert_shape((ci.estimate, ci.low, ci.high), (6,))
    np.testing.assert_allclose(ci.estimate, [1, 1, 2 / 3, 1 / 2, 1 / 6, 0], atol=1e-6)
    # At tau = 0.6 the maps' fractions are 1/3 and 2/3; a resample of two maps is both map 0
    # (probability 1/4, mean 1/3), both map 1 (1/4, 2/3) or one of each (1/2, 1/2), so the 2.5%
    # and 97.5% quantiles of 2000 resamples are 1/3 and 2/3. At tau = 0.5 both maps have 2/3.
    np.testing.assert_allclose(ci.low, [1, 1, 2 / 3, 1 / 3, 0, 0], atol=1e-6)
    np.testing.assert_allclose(ci.high, [1, 1, 2 / 3, 2 / 3, 1 / 3, 0], atol=1e-6)
    # The same as the mean over maps of the per-map fractions, resampled by `mean_ci`.
    per_map = (scores[:, :, None] >= taus).mean(axis=1)
    same = stats.mean_ci(per_map)
    np.testing.assert_array_equal(ci.low, same.low)
    np.testing.assert_array_equal(ci.high, same.high)

  def test_what_is_resampled(self):
    # Map 0 always scores 1, map 1 always 0. Resampling maps: a resample may hold only map 0 or
    # only map 1 (1/4 each), so the band is [0, 1]. Resampling seeds within maps: nothing varies.
    scores = np.array([[1.0, 1.0], [0.0, 0.0]])
    maps = stats.performance_profile(scores, [0.5])
    self.assertEqual((float(maps.estimate[0]), float(maps.low[0]), float(maps.high[0])),
                     (0.5, 0.0, 1.0))
    seeds = stats.performance_profile(scores, [0.5], resample="seeds")
    self.assertEqual((float(seeds.estimate[0]), float(seeds.low[0]), float(seeds.high[0])),
                     (0.5, 0.5, 0.5))
    # One map with seeds {0, 1}: resampling maps cannot vary it, resampling seeds does.
    one_map = np.array([[0.0, 1.0]])
    self.assertEqual(float(stats.performance_profile(one_map, [0.5]).high[0]), 0.5)
    seeds = stats.performance_profile(one_map, [0.5], resample="seeds")
    self.assertEqual((float(seeds.low[0]), float(seeds.high[0])), (0.0, 1.0))

  def test_runs_resample_runs(self):
    runs = np.array([0.0, 1.0, 0.3, 0.9])
    for resample in ("maps", "seeds"):
      ci = stats.performance_profile(runs, [0.5], resample=resample)
      ref = stats.mean_ci((runs >= 0.5).astype(float))
      self.assertAlmostEqual(float(ci.estimate[0]), 0.5, places=6)
      self.assertEqual((float(ci.low[0]), float(ci.high[0])), (float(ref.low), float(ref.high)))

  @parameterized.named_parameters(("maps", "maps"), ("seeds", "seeds"))
  def test_all_equal_and_taus_beyond_the_range(self, resample):
    ci = stats.performance_profile(np.full((4, 3), 0.7), [-5.0, 0.7, 0.70001, 9.0],
                                   resample=resample)
    for field in (ci.estimate, ci.low, ci.high):
      np.testing.assert_array_equal(field, [1.0, 1.0, 0.0, 0.0])

  def test_fixed_default_key_and_explicit_key(self):
    x = np.random.default_rng(0).random((30, 20))
    taus = np.linspace(0.1, 0.9, 5)
    for resample in ("maps", "seeds"):
      a = stats.performance_profile(x, taus, resample=resample)
      b = stats.performance_profile(x, taus, resample=resample)
      c = stats.performance_profile(x, taus, resample=resample, key=jax.random.PRNGKey(3))
      np.testing.assert_array_equal(a.low, b.low)
      self.assertFalse(np.array_equal(np.concatenate([a.low, a.high]),
                                      np.concatenate([c.low, c.high])), resample)

  def _coverage(self, draw, truth, resample, num_reps=NUM_PROFILE_REPS, num_resamples=1000):
    """Fraction of `num_reps` simulated studies whose band covers `truth`, per tau."""
    covered = np.zeros(len(PROFILE_TAUS))
    for rep in range(num_reps):
      ci = stats.performance_profile(draw(np.random.default_rng(rep)), PROFILE_TAUS,
                                     resample=resample, num_resamples=num_resamples)
      covered += (np.asarray(ci.low) <= truth) & (truth <= np.asarray(ci.high))
    return covered / num_reps

  def test_maps_band_covers_the_population_profile(self):
    # Each study draws 100 maps (as many as `experiments/random_maps.py`) with mean mu ~ U(0, 1),
    # 5 seeds each. The population profile is
    # P(mu + e >= tau) = E_mu[Phi((mu - tau) / NOISE)], by a fine midpoint rule over mu.
    mu = (np.arange(100_000) + 0.5) / 100_000
    truth = scipy.stats.norm.cdf((mu[:, None] - PROFILE_TAUS) / NOISE).mean(axis=0)
    draw = lambda rng: rng.random((100, 1)) + NOISE * rng.normal(size=(100, 5))
    coverage = self._coverage(draw, truth, "maps")
    print(f"maps band coverage of the population profile: {coverage}")
    self.assertTrue((np.abs(coverage - LEVEL) <= PROFILE_TOL).all(),
                    f"coverage {coverage}, nominal {LEVEL} +- {PROFILE_TOL:.3f}")
    # The stratified band is for the study's own maps: for the population it is too narrow
    # (0.4 to 0.6 here, some 7 binomial s.e. of 100 studies below the tolerance's edge).
    narrow = self._coverage(draw, truth, "seeds", num_reps=100, num_resamples=500)
    print(f"seeds band coverage of the population profile: {narrow}")
    self.assertTrue((narrow < LEVEL - PROFILE_TOL).all(), narrow)

  def test_seeds_band_covers_the_profile_of_fixed_maps(self):
    # 20 fixed maps (means 0.1 ... 0.9), 20 fresh seeds each per study: the profile of these maps
    # is the mean over maps of Phi((mu_m - tau) / NOISE).
    mu = np.linspace(0.1, 0.9, 20)[:, None]
    truth = scipy.stats.norm.cdf((mu - PROFILE_TAUS) / NOISE).mean(axis=0)
    draw = lambda rng: mu + NOISE * rng.normal(size=(20, 20))
    coverage = self._coverage(draw, truth, "seeds", num_resamples=500)
    print(f"seeds band coverage of the fixed maps' profile: {coverage}")
    self.assertTrue((np.abs(coverage - LEVEL) <= PROFILE_TOL).all(),
                    f"coverage {coverage}, nominal {LEVEL} +- {PROFILE_TOL:.3f}")

  @parameterized.named_parameters(
      ("scores_3d", dict(scores=np.ones((2, 2, 2)), taus=[0.5]), "scores"),
      ("scores_nan", dict(scores=np.array([[np.nan, 1.0]]), taus=[0.5]), "scores"),
      ("scores_empty", dict(scores=np.ones((0, 3)), taus=[0.5]), "scores"),
      ("taus_2d", dict(scores=np.ones((2, 2)), taus=np.ones((2, 2))), "taus"),
      ("taus_scalar", dict(scores=np.ones((2, 2)), taus=0.5), "taus"),
      ("taus_inf", dict(scores=np.ones((2, 2)), taus=[np.inf]), "taus"),
      ("resample", dict(scores=np.ones((2, 2)), taus=[0.5], resample="runs"), "resample"),
      ("level", dict(scores=np.ones((2, 2)), taus=[0.5], level=95), "level"),
      ("num_resamples", dict(scores=np.ones((2, 2)), taus=[0.5], num_resamples=0),
       "num_resamples"),
  )
  def test_validation(self, kwargs, word):
    with self.assertRaisesRegex(ValueError, word):
      stats.performance_profile(**kwargs)


class OptimalityGapTest(parameterized.TestCase):

  def test_hand_made(self):
    x = np.array([0.5, 1.2, 0.8, 1.0])
    # Shortfalls 0.5, 0 (above the optimum counts as at it), 0.2, 0: mean 0.175.
    self.assertAlmostEqual(float(stats.optimality_gap(x).estimate), 0.175, places=6)
    # optimum 2: 1.5, 0.8, 1.2, 1.0.
    self.assertAlmostEqual(float(stats.optimality_gap(x, optimum=2.0).estimate), 1.125, places=6)
    # Columns with seeds on axis 1.
    ci = stats.optimality_gap(np.stack([x, x - 1.0]), axis=1)
    np.testing.assert_allclose(ci.estimate, [0.175, 1.125], rtol=1e-6)  # x - 1 below 1 by 1 more
    # Every run at or above the optimum: zero gap, zero-width interval.
    ci = stats.optimality_gap(np.array([1.0, 1.3, 2.0]))
    self.assertEqual((float(ci.estimate), float(ci.low), float(ci.high)), (0.0, 0.0, 0.0))

  @parameterized.named_parameters(("bootstrap", "bootstrap"), ("normal", "normal"))
  def test_covers_exact_gap(self, method):
    # X ~ U(0, 1.5): E[max(1 - X, 0)] = (1 / 1.5) * integral_0^1 (1 - x) dx = 1/3.
    x = np.random.default_rng(6).uniform(0.0, 1.5, (NUM_SEEDS, NUM_REPS))
    ci = stats.optimality_gap(x, level=LEVEL, method=method)
    chex.assert_shape(ci.low, (NUM_REPS,))
    self.assertEqual(ci.method, method)
    _check_coverage(self, ci.low, ci.high, 1.0 / 3.0)

  def test_validation(self):
    for bad in (np.nan, np.inf, "1", None, True, [1.0]):
      with self.assertRaisesRegex(ValueError, "optimum"):
        stats.optimality_gap(np.ones(3), optimum=bad)
    with self.assertRaisesRegex(ValueError, "x"):
      stats.optimality_gap(np.array([1.0, np.nan]))
    with self.assertRaisesRegex(ValueError, "method"):
      stats.optimality_gap(np.ones(3), method="bca")


class AggregateScoresTest(absltest.TestCase):

  def test_hand_made_and_equal_to_the_single_functions(self):
    scores = np.array([[0.0, 0.5, 1.0, 0.9], [0.2, 0.6, 0.6, 1.1]])
    agg = stats.aggregate_scores(scores)
    runs = scores.reshape(-1)  # sorted: 0, 0.2, 0.5, 0.6, 0.6, 0.9, 1.0, 1.1
    self.assertAlmostEqual(float(agg.iqm.estimate), (0.5 + 0.6 + 0.6 + 0.9) / 4, places=6)
    self.assertAlmostEqual(float(agg.mean.estimate), 4.9 / 8, places=6)
    self.assertAlmostEqual(float(agg.mean_over_maps.estimate), (0.6 + 0.625) / 2, places=6)
    self.assertAlmostEqual(float(agg.median.estimate), 0.6, places=6)
    self.assertAlmostEqual(float(agg.optimality_gap.estimate), (1 + 0.5 + 0.1 + 0.8 + 0.4 + 0.4)
                           / 8, places=6)
    for got, want in [(agg.iqm, stats.iqm_ci(runs)), (agg.mean, stats.mean_ci(runs)),
                      (agg.mean_over_maps, stats.mean_ci(scores.mean(axis=1))),
                      (agg.median, stats.median_ci(runs)),
                      (agg.optimality_gap, stats.optimality_gap(runs))]:
      chex.assert_trees_all_equal(tuple(got), tuple(want))
    d = agg.to_dict()
    json.dumps(d, allow_nan=False)
    self.assertEqual(set(d), {"iqm", "mean", "mean_over_maps", "median", "optimality_gap"})
    self.assertIsInstance(d["iqm"]["low"], float)

  def test_key_and_validation(self):
    scores = np.random.default_rng(0).random((6, 5))
    a = stats.aggregate_scores(scores, key=jax.random.PRNGKey(1))
    chex.assert_trees_all_equal(tuple(a.mean), tuple(stats.mean_ci(scores.reshape(-1),
                                                                   key=jax.random.PRNGKey(1))))
    with self.assertRaisesRegex(ValueError, "scores"):
      stats.aggregate_scores(np.ones((2, 2, 2)))
    with self.assertRaisesRegex(ValueError, "optimum"):
      stats.aggregate_scores(scores, optimum=np.nan)
    with self.assertRaisesRegex(ValueError, "level"):
      stats.aggregate_scores(scores, level=2.0)


if __name__ == "__main__":
  absltest.main()
