"""Tests of lakejax.stats.curves: thresholds, smoothing, tails and modal policies on hand-made
curves."""

import json

import numpy as np
from absl.testing import absltest

from lakejax import stats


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
    curves = np.zeros((4, 5))  # 4 seeds, 5 windows: test_hand_made's shape, its compiled bootstrap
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


if __name__ == "__main__":
  absltest.main()
