"""Standard errors and the one tolerance rule of the statistical tests.

The rule: a statistical check compares an estimate with what it should be and fails when they
differ by more than `Z = 4` standard errors of that difference, `|estimate - expected| > Z * se`
(one-sided checks: `estimate > bound + Z * se`, or below). The standard error is that of the
estimate, from the test's own draws (`mean_se`, or `binomial_se` for a frequency), combined in
quadrature for the difference of two independent estimates (`assert_agree`).

Why 4: the suite makes some hundreds of such comparisons, each with its seeds fixed. For a normal
estimate a correct implementation fails one check with probability 6.3e-5, so the chance that a
new seed or a new JAX version turns any check red for correct code stays under a few percent.
Power comes from the number of draws, not from a smaller Z: a test whose bug moves the estimate
by less than about 5 standard errors needs more draws, and says so beside its draw count.
"""

from __future__ import annotations

import math

import numpy as np

Z = 4.0


def mean_se(x) -> tuple[float, float]:
  """`(mean, standard error of the mean)` of a 1-D sample (ddof = 1) of at least two values."""
  x = np.asarray(x, np.float64).ravel()
  return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size))


def binomial_se(p, n):
  """Standard error of a frequency estimated from `n` draws of probability `p` (array-wise)."""
  p = np.asarray(p, np.float64)
  return np.sqrt(p * (1.0 - p) / n)


def assert_close_in_se(estimate, expected, se, what="estimate", z=Z):
  """`|estimate - expected| <= z * se`, element-wise over broadcast arrays."""
  estimate, expected, se = (np.asarray(v, np.float64) for v in (estimate, expected, se))
  ok = np.abs(estimate - expected) <= z * se
  assert ok.all(), f"{what}: {estimate} vs {expected}, |diff| > {z} s.e. ({z * se})"


def assert_above_in_se(estimate, bound, se, what="estimate", z=Z):
  """`estimate > bound + z * se`, element-wise: the estimate is significantly above `bound`."""
  estimate, bound, se = (np.asarray(v, np.float64) for v in (estimate, bound, se))
  ok = estimate > bound + z * se
  assert ok.all(), f"{what}: {estimate} not above {bound} by {z} s.e. ({z * se})"


def assert_below_in_se(estimate, bound, se, what="estimate", z=Z):
  """`estimate <= bound + z * se`, element-wise: the estimate is not significantly above `bound`."""
  estimate, bound, se = (np.asarray(v, np.float64) for v in (estimate, bound, se))
  ok = estimate <= bound + z * se
  assert ok.all(), f"{what}: {estimate} above {bound} by more than {z} s.e. ({z * se})"


def agree(x, y, z=Z) -> bool:
  """Whether the means of two independent samples agree within `z` standard errors of their
  difference (`hypot` of the two standard errors)."""
  (mx, sx), (my, sy) = mean_se(x), mean_se(y)
  return abs(mx - my) <= z * math.hypot(sx, sy)


def assert_agree(x, y, what="means", z=Z):
  """The means of two independent samples agree within `z` standard errors of their difference."""
  (mx, sx), (my, sy) = mean_se(x), mean_se(y)
  bound = z * math.hypot(sx, sy)
  print(f"{what}: {mx:.4f} +- {sx:.4f} vs {my:.4f} +- {sy:.4f}")
  assert abs(mx - my) <= bound, (f"{what}: {mx:.4f} vs {my:.4f}, |diff| {abs(mx - my):.4f} > "
                                 f"{z} s.e. {bound:.4f}")
