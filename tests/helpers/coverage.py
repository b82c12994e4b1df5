"""Shared pieces of the lakejax.stats tests: the coverage tolerance of simulated intervals."""

import numpy as np

from helpers import stats

LEVEL = 0.95
NUM_REPS = 1000  # Simulated experiments per coverage test.
NUM_SEEDS = 200  # Seeds per simulated experiment.
# Coverage must lie within `stats.Z` binomial standard errors of the nominal level.
COVERAGE_TOL = stats.Z * float(stats.binomial_se(LEVEL, NUM_REPS))


def check_coverage(test, low, high, truth):
  """Asserts that the fraction of intervals `[low, high]` covering `truth` is `LEVEL` within
  `COVERAGE_TOL`; returns it."""
  low, high = np.asarray(low), np.asarray(high)
  covered = (low <= truth) & (truth <= high)
  coverage = covered.mean()
  test.assertLessEqual(abs(coverage - LEVEL), COVERAGE_TOL,
                       msg=f"coverage {coverage:.4f}, nominal {LEVEL} +- {COVERAGE_TOL:.4f}")
  return coverage
