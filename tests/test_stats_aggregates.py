"""Tests of lakejax.stats.aggregates: rliable's estimators over maps, profile-band coverage by
simulation."""

import json

import chex
import jax
import numpy as np
import scipy.stats
from absl.testing import absltest
from absl.testing import parameterized

from helpers.coverage import LEVEL
from helpers.coverage import NUM_REPS
from helpers.coverage import NUM_SEEDS
from helpers.coverage import check_coverage
from helpers.stats import Z
from helpers.stats import binomial_se
from lakejax import stats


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
PROFILE_TOL = Z * float(binomial_se(LEVEL, NUM_PROFILE_REPS))
PROFILE_TAUS = np.array([0.3, 0.5, 0.8])
NOISE = 0.2  # score = map mean + N(0, NOISE^2)


class PerformanceProfileTest(parameterized.TestCase):

  def test_hand_made_resampling_maps(self):
    # Map 0 scores {0, 0.5, 1}, map 1 {0.2, 0.6, 0.6}: per-map fractions > tau, then their mean.
    scores = np.array([[0.0, 0.5, 1.0], [0.2, 0.6, 0.6]])
    taus = np.array([-1.0, 0.0, 0.5, 0.6, 1.0, 1.5])
    ci = stats.performance_profile(scores, taus)
    chex.assert_shape((ci.estimate, ci.low, ci.high), (6,))
    np.testing.assert_allclose(ci.estimate, [1, 5 / 6, 1 / 2, 1 / 6, 0, 0], atol=1e-6)
    # At tau = 0.5 the maps' fractions are 1/3 and 2/3; a resample of two maps is both map 0
    # (probability 1/4, mean 1/3), both map 1 (1/4, 2/3) or one of each (1/2, 1/2), so the 2.5%
    # and 97.5% quantiles of 2000 resamples are 1/3 and 2/3. Likewise 2/3 and 1 at tau = 0 and
    # 1/3 and 0 at tau = 0.6; at tau = 1 no run is above and both maps have 0.
    np.testing.assert_allclose(ci.low, [1, 2 / 3, 1 / 3, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(ci.high, [1, 1, 2 / 3, 1 / 3, 0, 0], atol=1e-6)
    # The same as the mean over maps of the per-map fractions, resampled by `mean_ci`.
    per_map = (scores[:, :, None] > taus).mean(axis=1)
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
      ref = stats.mean_ci((runs > 0.5).astype(float))
      self.assertAlmostEqual(float(ci.estimate[0]), 0.5, places=6)
      self.assertEqual((float(ci.low[0]), float(ci.high[0])), (float(ref.low), float(ref.high)))

  @parameterized.named_parameters(("maps", "maps"), ("seeds", "seeds"))
  def test_all_equal_and_taus_beyond_the_range(self, resample):
    # A tau at the common score counts no run: rliable's profile is strictly above tau.
    # [11 maps, 8 seeds] like `_tied_scores`: the bootstraps compiled for
    # RliableDefinitionsTest serve this test too (one program per sample shape).
    ci = stats.performance_profile(np.full((11, 8), 0.7), [-5.0, 0.69999, 0.7, 0.70001, 9.0],
                                   resample=resample)
    for field in (ci.estimate, ci.low, ci.high):
      np.testing.assert_array_equal(field, [1.0, 1.0, 0.0, 0.0, 0.0])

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
    # P(mu + e > tau) = E_mu[Phi((mu - tau) / NOISE)], by a fine midpoint rule over mu.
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
    check_coverage(self, ci.low, ci.high, 1.0 / 3.0)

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
    # The median over maps of the two per-map means (0.6, 0.625), and the median of the runs.
    self.assertAlmostEqual(float(agg.median.estimate), (0.6 + 0.625) / 2, places=6)
    self.assertAlmostEqual(float(agg.median_of_runs.estimate), 0.6, places=6)
    self.assertAlmostEqual(float(agg.optimality_gap.estimate), (1 + 0.5 + 0.1 + 0.8 + 0.4 + 0.4)
                           / 8, places=6)
    for got, want in [(agg.iqm, stats.iqm_ci(runs)), (agg.mean, stats.mean_ci(runs)),
                      (agg.mean_over_maps, stats.mean_ci(scores.mean(axis=1))),
                      (agg.median, stats.median_ci(scores.mean(axis=1))),
                      (agg.median_of_runs, stats.median_ci(runs)),
                      (agg.optimality_gap, stats.optimality_gap(runs))]:
      chex.assert_trees_all_equal(tuple(got), tuple(want))
    d = agg.to_dict()
    json.dumps(d, allow_nan=False)
    self.assertEqual(set(d), {"iqm", "mean", "mean_over_maps", "median", "median_of_runs",
                              "optimality_gap"})
    self.assertIsInstance(d["iqm"]["low"], float)

  def test_key_and_validation(self):
    # [11 maps, 8 seeds] like `_tied_scores`: the same compiled bootstraps as
    # RliableDefinitionsTest.test_aggregates (one program per sample shape).
    scores = np.random.default_rng(0).random((11, 8))
    a = stats.aggregate_scores(scores, key=jax.random.PRNGKey(1))
    chex.assert_trees_all_equal(tuple(a.mean), tuple(stats.mean_ci(scores.reshape(-1),
                                                                   key=jax.random.PRNGKey(1))))
    with self.assertRaisesRegex(ValueError, "scores"):
      stats.aggregate_scores(np.ones((2, 2, 2)))
    with self.assertRaisesRegex(ValueError, "optimum"):
      stats.aggregate_scores(scores, optimum=np.nan)
    with self.assertRaisesRegex(ValueError, "level"):
      stats.aggregate_scores(scores, level=2.0)


# rliable's estimators (google-research/rliable, rliable/metrics.py and rliable/library.py),
# written out independently on its `[runs, tasks]` layout: the transpose of `[maps, seeds]`.


def rliable_score_distribution(scores, taus):
  return np.array([np.mean(scores > tau) for tau in taus])  # strictly above tau


def rliable_iqm(scores):
  return scipy.stats.trim_mean(scores, 0.25, axis=None)


def rliable_mean(scores):
  return np.mean(np.mean(scores, axis=0))  # mean over tasks of the per-task means


def rliable_median(scores):
  return np.median(np.mean(scores, axis=0))  # median over tasks of the per-task means


def rliable_optimality_gap(scores, gamma=1.0):
  return gamma - np.mean(np.minimum(scores, gamma))


def rliable_probability_of_improvement(scores_x, scores_y):
  per_task = []
  for task in range(scores_x.shape[1]):
    x, y = scores_x[:, task], scores_y[:, task]
    if np.array_equal(x, y):
      per_task.append(0.5)
    else:
      u = scipy.stats.mannwhitneyu(x, y, alternative="greater").statistic
      per_task.append(u / (x.size * y.size))
  return np.mean(per_task)


def _tied_scores(seed, num_maps=11, num_seeds=8, p=0.6):
  """`[maps, seeds]` of exact 0s and 1s (the common case: success of a greedy policy that
  reaches the goal or not), a map of all 0s, one of all 1s and a few exact halves."""
  rng = np.random.default_rng(seed)
  s = (rng.random((num_maps, num_seeds)) < p).astype(np.float64)
  s[0], s[1] = 0.0, 1.0
  s[2, :3] = 0.5
  return s


class RliableDefinitionsTest(parameterized.TestCase):
  """Every rliable-style estimator equals rliable's definition on tied scores."""

  @parameterized.named_parameters(("maps", "maps"), ("seeds", "seeds"))
  def test_performance_profile_is_the_fraction_strictly_above(self, resample):
    scores = _tied_scores(0)
    taus = np.array([0.0, 0.25, 0.5, 0.75, 1.0])  # ties at 0, 0.5 and 1
    ci = stats.performance_profile(scores, taus, resample=resample)
    np.testing.assert_allclose(ci.estimate, rliable_score_distribution(scores.T, taus),
                               rtol=0, atol=1e-6)
    # No run is above 1, and a run at 0 is not above 0.
    self.assertEqual(float(ci.estimate[-1]), 0.0)
    self.assertLess(float(ci.estimate[0]), 1.0)

  def test_aggregates(self):
    differs = []
    for seed in range(3):
      scores = _tied_scores(seed)
      agg = stats.aggregate_scores(scores)
      for got, want in [(agg.iqm, rliable_iqm(scores.T)), (agg.mean, rliable_mean(scores.T)),
                        (agg.median, rliable_median(scores.T)),
                        (agg.optimality_gap, rliable_optimality_gap(scores.T))]:
        self.assertAlmostEqual(float(got.estimate), want, places=6)
        self.assertTrue(float(got.low) <= float(got.estimate) <= float(got.high))
      differs.append(abs(float(agg.median.estimate) - float(np.median(scores))) > 1e-3)
      self.assertAlmostEqual(float(agg.median_of_runs.estimate), float(np.median(scores)),
                             places=6)
      gap = stats.aggregate_scores(scores, optimum=0.75).optimality_gap
      self.assertAlmostEqual(float(gap.estimate), rliable_optimality_gap(scores.T, 0.75), places=6)
    # The data tell the two medians apart (seed 0: 0.5625 over maps, 1.0 over runs).
    self.assertTrue(any(differs), differs)

  def test_probability_of_improvement(self):
    x, y = _tied_scores(1, p=0.7), _tied_scores(2, num_seeds=5, p=0.5)
    x[3] = y[3, 0]  # a map where both always score alike
    y[4] = x[4, :5]
    for xs, ys in [(x, y), (y, x), (x, x)]:
      ci = stats.aggregate_probability_of_improvement(xs, ys)
      self.assertAlmostEqual(float(ci.estimate), rliable_probability_of_improvement(xs.T, ys.T),
                             places=6)
      self.assertTrue(float(ci.low) <= float(ci.estimate) <= float(ci.high))
      # Per map, rliable's per-task probability is `probability_of_improvement` of that map.
      per_map = stats.probability_of_improvement(xs.T, ys.T)
      self.assertAlmostEqual(float(np.mean(per_map.estimate)), float(ci.estimate), places=6)
    with self.assertRaisesRegex(ValueError, "same maps"):
      stats.aggregate_probability_of_improvement(np.ones((3, 2)), np.ones((2, 2)))
    with self.assertRaisesRegex(ValueError, "y"):
      stats.aggregate_probability_of_improvement(np.ones((3, 2)), np.full((3, 2), np.nan))


if __name__ == "__main__":
  absltest.main()
