"""Shared pieces of the lakejax.stats tests: the coverage tolerance of simulated intervals."""

import math

import numpy as np

LEVEL = 0.95
NUM_REPS = 1000  # Simulated experiments per coverage test.
NUM_SEEDS = 200  # Seeds per simulated experiment.
# Coverage must lie within 3 standard errors of a binomial proportion around the nominal level.
COVERAGE_TOL = 3.0 * math.sqrt(LEVEL * (1.0 - LEVEL) / NUM_REPS)


def check_coverage(test, low, high, truth):
  """Asserts that the fraction of intervals `[low, high]` covering `truth` is `LEVEL` within
  `COVERAGE_TOL`; returns it."""
  low, high = np.asarray(low), np.asarray(high)
  covered = (low <= truth) & (truth <= high)
  coverage = covered.mean()
  test.assertLessEqual(abs(coverage - LEVEL), COVERAGE_TOL,
                       msg=f"coverage {coverage:.4f}, nominal {LEVEL} +- {COVERAGE_TOL:.4f}")
  return coverage
