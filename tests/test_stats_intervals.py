"""Tests of lakejax.stats.intervals: interval coverage by simulation, exact values on hand-made
arrays."""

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
from helpers.coverage import LEVEL
from helpers.coverage import NUM_REPS
from helpers.coverage import NUM_SEEDS
from helpers.coverage import check_coverage
from helpers.stats import assert_close_in_se
from helpers.stats import mean_se
from lakejax import stats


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
    check_coverage(self, ci.low, ci.high, P1)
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
    check_coverage(self, ci.low, ci.high, P1 - P2)

  def test_iqm_ci_covers_population_iqm(self):
    # The IQM of a symmetric distribution is its centre: 0.3 for N(0.3, 1).
    x = np.random.default_rng(3).normal(0.3, 1.0, (NUM_SEEDS, NUM_REPS)).astype(np.float32)
    ci = stats.iqm_ci(x, level=LEVEL, num_resamples=1000)
    check_coverage(self, ci.low, ci.high, 0.3)

  def test_probability_of_improvement_covers_exact_value(self):
    # Bernoulli X ~ p1, Y ~ p2: P(X > Y) + 0.5 P(X = Y) = p1 (1 - p2) + 0.5 (p1 p2 + q1 q2).
    truth = P1 * (1 - P2) + 0.5 * (P1 * P2 + (1 - P1) * (1 - P2))
    x = _bernoulli(4, P1, (NUM_SEEDS, NUM_REPS))
    y = _bernoulli(5, P2, (NUM_SEEDS, NUM_REPS))
    ci = stats.probability_of_improvement(x, y, level=LEVEL, num_resamples=1000)
    chex.assert_shape(ci.low, (NUM_REPS,))
    check_coverage(self, ci.low, ci.high, truth)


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
      low, est, high = map(np.asarray, (ci.low, ci.estimate, ci.high))  # no eager op per shape
      self.assertTrue(np.all(low <= est) and np.all(est <= high))

  def test_normal_formula(self):
    x = self.x[:, 0, 0]
    ci = stats.mean_ci(x, method="normal", level=0.9)
    half = scipy.stats.norm.ppf(0.95) * x.std(ddof=1) / math.sqrt(x.size)
    self.assertAlmostEqual(float(ci.low), x.mean() - half, places=5)
    self.assertAlmostEqual(float(ci.high), x.mean() + half, places=5)

  def test_bootstrap_agrees_with_normal_for_large_n(self):
    # Normal data, n = 4000: both intervals estimate mean +- 1.96 se; the bootstrap ends carry
    # Monte Carlo error of about 0.06 se with 2000 resamples.
    x = np.random.default_rng(1).normal(size=4000)
    _, se = mean_se(x)
    boot = stats.mean_ci(x)
    norm = stats.mean_ci(x, method="normal")
    assert_close_in_se(float(boot.low), float(norm.low), 0.06 * se, "bootstrap low end")
    assert_close_in_se(float(boot.high), float(norm.high), 0.06 * se, "bootstrap high end")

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
    # [30, 5] as in test_columns_are_independent_of_each_other: the same compiled bootstrap.
    const = stats.mean_ci(np.full((30, 5), 0.25), method=method)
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
    # Sample shapes compiled by other tests ([30, 5] above, [4] in test_accepts_jax_ints_and_bools).
    d = stats.mean_ci(self.x[:, 0, :]).to_dict()
    self.assertEqual(set(d), {"estimate", "low", "high", "level", "method"})
    self.assertLen(d["low"], 5)
    json.dumps(d, allow_nan=False)
    self.assertIsInstance(stats.mean_ci(self.x[:4, 0, 0]).to_dict()["estimate"], float)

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


class BinomialCiTest(parameterized.TestCase):

  def test_matches_scipy_clopper_pearson(self):
    # Every k of small n (k = 0 and k = n included), and the ends and middle of larger n.
    grid = [(k, n) for n in (1, 2, 3, 5, 10, 17) for k in range(n + 1)]
    grid += [(k, n) for n in (100, 1000, 64_000) for k in (0, 1, 2, n // 3, n // 2, n - 1, n)]
    for level in (0.95, 0.5):
      k, n = np.array(grid).T
      ci = stats.binomial_ci(k, n, level=level)
      self.assertEqual((ci.level, ci.method), (level, "clopper_pearson"))
      want = np.array([tuple(scipy.stats.binomtest(int(a), int(b)).proportion_ci(
          confidence_level=level, method="exact")) for a, b in grid])
      np.testing.assert_allclose(ci.low, want[:, 0], rtol=0, atol=1e-6)
      np.testing.assert_allclose(ci.high, want[:, 1], rtol=0, atol=1e-6)
      np.testing.assert_allclose(ci.estimate, k / n, rtol=1e-6)

  def test_the_ends_in_closed_form(self):
    # k = 0: [0, 1 - (alpha / 2)^(1 / n)]; k = n: [(alpha / 2)^(1 / n), 1].
    for n in (1, 7, 40, 5000):
      ci = stats.binomial_ci(np.array([0, n]), n)
      np.testing.assert_array_equal([ci.low[0], ci.high[1]], [0.0, 1.0])
      np.testing.assert_allclose([ci.high[0], ci.low[1]],
                                 [1.0 - 0.025 ** (1.0 / n), 0.025 ** (1.0 / n)], rtol=1e-6)

  def test_all_seeds_zero_gives_an_informative_interval(self):
    # Where every seed's success rate is 0 the bootstrap over seeds is [0, 0]; pooled episodes
    # give the exact one-sided-looking [0, 1 - 0.025^(1/n)].
    boot = stats.mean_ci(np.zeros(64))
    self.assertEqual((float(boot.low), float(boot.high)), (0.0, 0.0))
    ci = stats.binomial_ci(0, 64 * 100)
    self.assertEqual(float(ci.low), 0.0)
    self.assertAlmostEqual(float(ci.high), 1.0 - 0.025 ** (1 / 6400), delta=1e-7)

  def test_shapes_broadcast_and_json(self):
    ci = stats.binomial_ci(np.array([[0, 5], [10, 3]]), 10)
    chex.assert_shape((ci.estimate, ci.low, ci.high), (2, 2))
    d = ci.to_dict()
    self.assertEqual(set(d), {"estimate", "low", "high", "level", "method"})
    json.dumps(d, allow_nan=False)
    self.assertIsInstance(stats.binomial_ci(3, 10).to_dict()["low"], float)
    # Whole-valued floats (e.g. summed success indicators) are counts.
    np.testing.assert_array_equal(stats.binomial_ci(np.float32(3.0), 10.0).low,
                                  stats.binomial_ci(3, 10).low)

  def test_coverage_is_at_least_the_level(self):
    # Exact: P(low <= p <= high) summed over the binomial pmf, for p on a grid.
    n = 30
    ci = stats.binomial_ci(np.arange(n + 1), n)
    low, high = np.asarray(ci.low, np.float64), np.asarray(ci.high, np.float64)
    for p in np.linspace(0.01, 0.99, 25):
      pmf = scipy.stats.binom.pmf(np.arange(n + 1), n, p)
      self.assertGreaterEqual(pmf[(low <= p) & (p <= high)].sum(), 0.95 - 1e-9, p)

  @parameterized.named_parameters(
      ("negative", dict(successes=-1, trials=3), "successes"),
      ("above_trials", dict(successes=4, trials=3), "successes"),
      ("fraction", dict(successes=1.5, trials=3), "successes"),
      ("nan", dict(successes=np.nan, trials=3), "successes"),
      ("empty", dict(successes=[], trials=3), "successes"),
      ("zero_trials", dict(successes=0, trials=0), "trials"),
      ("strings", dict(successes=1, trials="3"), "trials"),
      ("shapes", dict(successes=[1, 2], trials=[3, 4, 5]), "broadcast"),
      ("level", dict(successes=1, trials=3, level=1.0), "level"),
  )
  def test_validation(self, kwargs, word):
    with self.assertRaisesRegex(ValueError, word):
      stats.binomial_ci(**kwargs)


class FormatTest(absltest.TestCase):

  def test_intervals_and_dicts(self):
    ci = stats.Interval(jnp.float32(0.615), jnp.float32(0.6), jnp.float32(0.63), 0.95,
                        "bootstrap")
    self.assertEqual(stats.format_interval(ci), "0.615 [0.600, 0.630]")
    self.assertEqual(stats.format_interval(ci.to_dict()), "0.615 [0.600, 0.630]")
    self.assertEqual(stats.format_interval(ci, digits=1), "0.6 [0.6, 0.6]")
    d = {"estimate": 0.5734, "low": 0.5512, "high": 0.594}
    self.assertEqual(stats.format_difference(d), "+0.573 [+0.551, +0.594]")
    d = {"estimate": -0.02, "low": -0.05, "high": 0.01, "n": 64}  # extra keys are ignored
    self.assertEqual(stats.format_difference(d, 2), "-0.02 [-0.05, +0.01]")
    self.assertEqual(stats.format_interval(stats.mean_ci(np.array([1.0, 1.0]))),
                     "1.000 [1.000, 1.000]")

  def test_non_finite(self):
    # An episodes-to-threshold median whose upper end falls on never-reached seeds.
    # Seeds reaching at 20, 10, never and 20 episodes: median 20, low end 10 (resamples with
    # three or four 10s), high end inf (two or more "never"). [4 seeds, 5 windows], the shape of
    # test_stats_curves.py's hand-made curves (their compiled programs).
    curves = np.array([[0.0, 1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0, 1.0],
                       [0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 1.0, 1.0, 1.0]])
    r = stats.episodes_to_threshold(curves, 0.5, episodes_per_window=10)
    self.assertEqual(stats.format_interval(r.median, 0), "20 [10, inf]")
    self.assertEqual(stats.format_interval(r.median.to_dict(), 0), "20 [10, inf]")
    self.assertEqual(stats.format_interval({"estimate": None, "low": None, "high": None}),
                     "- [-, inf]")
    self.assertEqual(stats.format_difference({"estimate": None, "low": 0.1, "high": None}),
                     "- [+0.100, +inf]")
    self.assertEqual(stats.format_interval({"estimate": float("nan"), "low": -math.inf,
                                            "high": math.inf}), "- [-inf, inf]")

  def test_validation(self):
    with self.assertRaisesRegex(ValueError, "scalar"):
      stats.format_interval(stats.mean_ci(np.ones((30, 5))))  # a shape MeanCiTest compiles
    with self.assertRaisesRegex(ValueError, "missing"):
      stats.format_interval({"estimate": 1.0, "low": 0.0})
    with self.assertRaisesRegex(ValueError, "Interval or a dict"):
      stats.format_interval((1.0, 0.0, 2.0))
    with self.assertRaisesRegex(ValueError, "digits"):
      stats.format_interval({"estimate": 1.0, "low": 0.0, "high": 2.0}, digits=-1)


if __name__ == "__main__":
  absltest.main()
