"""Confidence intervals over seeds: means, IQM, medians, differences, P(X > Y), binomial.

Inputs are plain arrays (NumPy or JAX) with seeds on `axis` (0 by default), such as the runner's
`[seeds, windows]` window means or `[seeds]` final scores. Outputs are `Interval`s of JAX arrays
whose `to_dict()` is the one interval schema of the project's JSON.

Conventions:

* Percentile bootstrap (`method="bootstrap"`, the default): `num_resamples` resamples of the
  seeds with replacement; the interval is the `(1 - level) / 2` and `(1 + level) / 2` quantiles
  (linear interpolation) of the resampled statistic. The key defaults to `PRNGKey(0)`, so every
  call is reproducible. For curves `[seeds, windows]` a resample draws whole curves: all windows
  share the same resampled seeds, which makes `mean_ci` of many curves one matrix product. The
  band is pointwise (each window's interval covers that window's mean at `level`).
* Normal approximation (`method="normal"`): `mean +- z * s / sqrt(n)` with `s` the sample
  standard deviation (ddof=1) and `z` the standard normal quantile. It assumes n large enough for
  the central limit theorem (hundreds of seeds); the result's `method` field records which was
  used.
* A single seed (n = 1) gives a zero-width interval at the point estimate: there is no spread to
  estimate.
* rliable's definitions: the interquartile mean (IQM) is `scipy.stats.trim_mean(x, 0.25)`, the
  mean of the middle 50% after dropping `int(0.25 n)` values at each end; the probability of
  improvement is `P(X > Y) + 0.5 P(X = Y)` over all pairs of seeds (the Mann-Whitney U / (n m)).
* `binomial_ci` is exact (Clopper-Pearson) rather than resampled: for pooled Bernoulli trials
  such as episodes, where every seed scoring 0 (or 1) makes the bootstrap degenerate.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from lakejax.stats import _bootstrap
from lakejax.stats import _checks
from lakejax.stats._bootstrap import DEFAULT_NUM_RESAMPLES
from lakejax.stats._bootstrap import DEFAULT_SEED
from lakejax.stats._checks import METHODS

__all__ = (
    "DEFAULT_NUM_RESAMPLES",
    "DEFAULT_SEED",
    "METHODS",
    "Interval",
    "binomial_ci",
    "bootstrap_ci",
    "cohens_d",
    "difference_ci",
    "format_difference",
    "format_interval",
    "iqm",
    "iqm_ci",
    "mean_ci",
    "median_ci",
    "probability_of_improvement",
)


class Interval(NamedTuple):
  """A point estimate with a confidence interval (each field broadcast to one shape).

  `to_dict()` is THE interval schema: exactly the keys `estimate, low, high, level, method`.
  summary.json's intervals use these keys, plus `n` where over seeds.

  Attributes:
    estimate: `[...]`, the statistic on the data.
    low: `[...]`, lower end of the interval.
    high: `[...]`, upper end of the interval.
    level: nominal coverage, e.g. 0.95.
    method: `"bootstrap"` (percentile), `"normal"` (normal approximation) or
      `"clopper_pearson"` (exact binomial, `binomial_ci`).
  """

  estimate: jax.Array
  low: jax.Array
  high: jax.Array
  level: float
  method: str

  def to_dict(self) -> dict:
    """JSON-ready: floats or (nested) lists of floats; NaN and infinities become `None`."""
    return {k: _checks.json_value(v) for k, v in self._asdict().items()}




def mean_ci(x, axis: int = 0, level: float = 0.95, method: str = "bootstrap",
            num_resamples: int = DEFAULT_NUM_RESAMPLES, key: jax.Array | None = None) -> Interval:
  """Mean over seeds with a confidence interval, for one or many curves at once.

  Args:
    x: `[seeds, ...]` (seeds on `axis`), e.g. `[seeds, windows]` window means.
    axis: the seeds axis.
    level: nominal coverage in (0, 1).
    method: `"bootstrap"` (percentile bootstrap over seeds) or `"normal"` (mean +- z s / sqrt(n)).
    num_resamples: bootstrap resamples (ignored by `"normal"`).
    key: bootstrap key; `PRNGKey(0)` when None.

  Returns:
    `Interval` whose fields have the shape of `x` without `axis` (e.g. `[windows]`).
  """
  x = _checks.check_array("x", x, min_ndim=1)
  axis = _checks.check_axis(axis, x.ndim)
  level = _checks.check_level(level)
  method = _checks.check_method(method)
  num_resamples = _checks.check_num_resamples(num_resamples)
  cols, rest = _checks.to_columns(x, axis)
  if method == "normal":
    est, low, high = _bootstrap.mean_normal(cols, level)
  else:
    key = _bootstrap.key_or_default(key)
    est, low, high = _bootstrap.mean_bootstrap(key, cols, level, num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, method)


def bootstrap_ci(x, statistic: Callable[[jax.Array], jax.Array], axis: int = 0,
                 level: float = 0.95, num_resamples: int = DEFAULT_NUM_RESAMPLES,
                 key: jax.Array | None = None) -> Interval:
  """Percentile-bootstrap interval of any statistic over seeds, per column.

  Args:
    x: `[seeds, ...]` with seeds on `axis`.
    statistic: jittable `[seeds] -> []` (e.g. `jnp.median`); pass a module-level function, not
      a fresh lambda, so that the compiled code is reused between calls.
    axis, level, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` with the shape of `x` without `axis`.
  """
  x = _checks.check_array("x", x, min_ndim=1)
  axis = _checks.check_axis(axis, x.ndim)
  level = _checks.check_level(level)
  num_resamples = _checks.check_num_resamples(num_resamples)
  if not callable(statistic):
    raise ValueError(f"statistic must be a callable [n] -> [], got {statistic!r}")
  cols, rest = _checks.to_columns(x, axis)
  key = _bootstrap.key_or_default(key)
  est, low, high = _bootstrap.columns_bootstrap(key, cols, level, statistic, num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, "bootstrap")


def iqm(x, axis: int | None = 0) -> jax.Array:
  """Interquartile mean over `axis` (None: over all elements): `scipy.stats.trim_mean(x, 0.25)`."""
  x = _checks.check_array("x", x)
  if axis is None:
    x, axis = x.reshape(-1), 0
  else:
    if x.ndim == 0:
      raise ValueError("x must have at least 1 dimension when axis is given, got a scalar")
    axis = _checks.check_axis(axis, x.ndim)
  cols, rest = _checks.to_columns(x, axis)
  return jax.vmap(_bootstrap.iqm_1d, in_axes=1)(cols).reshape(rest)



def iqm_ci(x, axis: int = 0, level: float = 0.95, num_resamples: int = DEFAULT_NUM_RESAMPLES,
           key: jax.Array | None = None) -> Interval:
  """Interquartile mean over seeds with a percentile-bootstrap interval (rliable's estimator).

  Args:
    x: `[seeds, ...]` with seeds on `axis` (all columns share the resampled seeds).
    axis, level, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` with the shape of `x` without `axis`.
  """
  x = _checks.check_array("x", x, min_ndim=1)
  axis = _checks.check_axis(axis, x.ndim)
  level = _checks.check_level(level)
  num_resamples = _checks.check_num_resamples(num_resamples)
  cols, rest = _checks.to_columns(x, axis)
  key = _bootstrap.key_or_default(key)
  est, low, high = _bootstrap.trimmed_mean_bootstrap(key, cols, level, 0.25, num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, "bootstrap")


def median_ci(x, axis: int = 0, level: float = 0.95, num_resamples: int = DEFAULT_NUM_RESAMPLES,
              key: jax.Array | None = None) -> Interval:
  """Median over seeds with a percentile-bootstrap interval."""
  return bootstrap_ci(x, jnp.median, axis=axis, level=level, num_resamples=num_resamples, key=key)



def probability_of_improvement(x, y, axis: int = 0, level: float = 0.95,
                               num_resamples: int = DEFAULT_NUM_RESAMPLES,
                               key: jax.Array | None = None) -> Interval:
  """`P(X > Y) + 0.5 P(X = Y)` for a random seed of X against a random seed of Y.

  rliable's probability of improvement on one task: the Mann-Whitney U statistic of `x` over
  `(n m)`. 0.5 means neither tends to score higher. The interval resamples the seeds of `x` and
  of `y` independently (percentile bootstrap); extra columns (e.g. windows) share the resamples.

  Args:
    x: `[n, ...]` per-seed scores of algorithm X (e.g. `[n]` final success), seeds on `axis`.
    y: `[m, ...]` per-seed scores of algorithm Y, same shape as `x` apart from the seeds axis.
    axis, level, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` with the shape of `x` without `axis` (scalars for 1-D inputs).
  """
  x = _checks.check_array("x", x, min_ndim=1)
  y = _checks.check_array("y", y, min_ndim=1)
  cx, rest = _checks.to_columns(x, _checks.check_axis(axis, x.ndim))
  cy, rest_y = _checks.to_columns(y, _checks.check_axis(axis, y.ndim))
  if rest != rest_y:
    raise ValueError(f"x and y must have the same shape apart from the seeds axis, got {x.shape} "
                     f"and {y.shape}")
  level = _checks.check_level(level)
  num_resamples = _checks.check_num_resamples(num_resamples)
  dtype = jnp.result_type(cx.dtype, cy.dtype)
  key = _bootstrap.key_or_default(key)
  est, low, high = _bootstrap.poi_bootstrap(key, cx.astype(dtype), cy.astype(dtype), level,
                                  num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, "bootstrap")



def difference_ci(x, y, axis: int = 0, level: float = 0.95, method: str = "bootstrap",
                  num_resamples: int = DEFAULT_NUM_RESAMPLES,
                  key: jax.Array | None = None) -> Interval:
  """Difference of means `mean(x) - mean(y)` between two independent groups of seeds.

  The bootstrap resamples the seeds of each group independently; `"normal"` uses the unpooled
  (Welch) standard error `sqrt(s_x^2 / n + s_y^2 / m)`.

  Args:
    x: `[n, ...]` and `y: [m, ...]` with seeds on `axis` and equal shapes otherwise.
    axis, level, method, num_resamples, key: as in `mean_ci`.
  """
  x = _checks.check_array("x", x, min_ndim=1)
  y = _checks.check_array("y", y, min_ndim=1)
  axis_x = _checks.check_axis(axis, x.ndim)
  axis_y = _checks.check_axis(axis, y.ndim)
  level = _checks.check_level(level)
  method = _checks.check_method(method)
  num_resamples = _checks.check_num_resamples(num_resamples)
  cx, rest = _checks.to_columns(x, axis_x)
  cy, rest_y = _checks.to_columns(y, axis_y)
  if rest != rest_y:
    raise ValueError(f"x and y must have the same shape apart from the seeds axis, got {x.shape} "
                     f"and {y.shape}")
  dtype = jnp.result_type(cx.dtype, cy.dtype)
  cx, cy = cx.astype(dtype), cy.astype(dtype)
  if method == "normal":
    est, low, high = _bootstrap.difference_normal(cx, cy, level)
  else:
    key = _bootstrap.key_or_default(key)
    est, low, high = _bootstrap.difference_bootstrap(key, cx, cy, level, num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, method)


def cohens_d(x, y, axis: int = 0) -> jax.Array:
  """Standardised mean difference `(mean(x) - mean(y)) / s_pooled` (Cohen's d).

  `s_pooled = sqrt(((n - 1) s_x^2 + (m - 1) s_y^2) / (n + m - 2))` with ddof=1 variances; needs
  `n + m > 2`. When both groups have zero spread the result is +-inf (or NaN for equal means).
  """
  x = _checks.check_array("x", x, min_ndim=1)
  y = _checks.check_array("y", y, min_ndim=1)
  cx, rest = _checks.to_columns(x, _checks.check_axis(axis, x.ndim))
  cy, rest_y = _checks.to_columns(y, _checks.check_axis(axis, y.ndim))
  if rest != rest_y:
    raise ValueError(f"x and y must have the same shape apart from the seeds axis, got {x.shape} "
                     f"and {y.shape}")
  n, m = cx.shape[0], cy.shape[0]
  if n + m <= 2:
    raise ValueError(f"cohens_d needs more than 2 seeds in all, got n={n} and m={m}")
  ss = ((cx - cx.mean(0)) ** 2).sum(0) + ((cy - cy.mean(0)) ** 2).sum(0)
  pooled = jnp.sqrt(ss / (n + m - 2))
  return ((cx.mean(0) - cy.mean(0)) / pooled).reshape(rest)


# ------------------------------------------------------------------------------------------------
# Exact binomial interval (Clopper-Pearson), in float64 Python, so that this module does not
# import scipy (scipy.stats takes about a second to import; lakejax.stats imports it lazily).


def _betainc(a: float, b: float, x: float) -> float:
  """The regularized incomplete beta function `I_x(a, b)`, `a, b > 0`, to float64 precision.

  Its continued fraction (evaluated by the modified Lentz method) converges fast for
  `x < (a + 1) / (a + b + 2)`; above, `I_x(a, b) = 1 - I_{1 - x}(b, a)`.
  """
  if x <= 0.0:
    return 0.0
  if x >= 1.0:
    return 1.0
  if x > (a + 1.0) / (a + b + 2.0):
    return 1.0 - _betainc(b, a, 1.0 - x)
  log_front = (a * math.log(x) + b * math.log1p(-x) + math.lgamma(a + b) - math.lgamma(a)
               - math.lgamma(b) - math.log(a))
  tiny = 1e-300
  f, c, d = 1.0, 1.0, 0.0  # The fraction 1 + d_1 / (1 + d_2 / (1 + ...)), by modified Lentz.
  for j in range(1, 100_000 + int(100 * math.sqrt(a + b))):
    m = j // 2
    if j % 2:
      coef = -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))
    else:
      coef = m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m))
    d = 1.0 + coef * d
    d = 1.0 / (d if abs(d) > tiny else tiny)
    c = 1.0 + coef / c
    c = c if abs(c) > tiny else tiny
    f *= c * d
    if abs(c * d - 1.0) < 1e-16:
      break
  return math.exp(log_front) / f


def _beta_ppf(q: float, a: float, b: float) -> float:
  """The `q`-quantile of Beta(a, b), by bisection on the increasing `_betainc(a, b, .)`."""
  lo, hi = 0.0, 1.0
  for _ in range(2000):  # Ends when the bracket is two adjacent floats.
    mid = 0.5 * (lo + hi)
    if mid in (lo, hi):
      break
    if _betainc(a, b, mid) < q:
      lo = mid
    else:
      hi = mid
  return 0.5 * (lo + hi)


def _clopper_pearson(k: int, n: int, level: float) -> tuple[float, float]:
  alpha = 1.0 - level
  low = 0.0 if k == 0 else _beta_ppf(alpha / 2.0, k, n - k + 1)
  high = 1.0 if k == n else _beta_ppf(1.0 - alpha / 2.0, k + 1, n - k)
  return low, high


def _check_counts(name: str, x) -> np.ndarray:
  a = np.asarray(x)
  if a.dtype.kind not in "iuf" or a.size == 0:
    raise ValueError(f"{name} must be a non-empty array of whole numbers, got {a.dtype} of shape "
                     f"{a.shape}")
  if a.dtype.kind == "f" and not (np.isfinite(a).all() and (a == np.round(a)).all()):
    raise ValueError(f"{name} must hold whole numbers, got {a.ravel()[:5]}")
  return a.astype(np.int64)


def binomial_ci(successes, trials, level: float = 0.95) -> Interval:
  """`successes / trials` with the exact (Clopper-Pearson) binomial interval.

  The interval's ends are the `(1 - level) / 2` quantile of Beta(k, n - k + 1) and the
  `(1 + level) / 2` quantile of Beta(k + 1, n - k) (0 when k = 0, 1 when k = n). Its coverage is
  at least `level` for every success probability. For successes pooled over independent trials
  (e.g. all episodes of all seeds), where a percentile bootstrap over seeds that all score 0 (or
  1) collapses to [0, 0]; the pooled count treats episodes as independent, so it suits
  success probabilities shared by the seeds (as with a fixed policy on a fixed map).

  Args:
    successes: `[...]` whole numbers `k` in `[0, trials]`.
    trials: `[...]` whole numbers `n >= 1`, broadcast with `successes`.
    level: nominal coverage in (0, 1).

  Returns:
    `Interval` of the broadcast shape, `method="clopper_pearson"`.
  """
  k = _check_counts("successes", successes)
  n = _check_counts("trials", trials)
  level = _checks.check_level(level)
  try:
    k, n = np.broadcast_arrays(k, n)
  except ValueError:
    raise ValueError(f"successes and trials must broadcast, got shapes {k.shape} and "
                     f"{n.shape}") from None
  if (n < 1).any():
    raise ValueError(f"trials must be >= 1, got {int(n.min())}")
  if (k < 0).any() or (k > n).any():
    raise ValueError("successes must be in [0, trials], got successes "
                     f"{k.ravel()[:5]} for trials {n.ravel()[:5]}")
  ends = np.array([_clopper_pearson(int(a), int(b), level) for a, b in zip(k.ravel(), n.ravel())],
                  np.float64).reshape(k.shape + (2,))
  dtype = jnp.result_type(float)
  return Interval(jnp.asarray(k / n, dtype), jnp.asarray(ends[..., 0], dtype),
                  jnp.asarray(ends[..., 1], dtype), level, "clopper_pearson")


# ------------------------------------------------------------------------------------------------
# Text


def _scalar_fields(x) -> tuple:
  """`(estimate, low, high)` of a scalar `Interval` or of a dict with those keys."""
  if isinstance(x, Interval):
    values = (x.estimate, x.low, x.high)
    if any(np.size(v) != 1 for v in values):
      raise ValueError(f"x must be a scalar Interval, got shape {np.shape(x.estimate)}")
    return tuple(float(np.asarray(v).reshape(())) for v in values)
  if isinstance(x, dict):
    missing = {"estimate", "low", "high"} - set(x)
    if missing:
      raise ValueError(f"x must have keys estimate, low and high; missing {sorted(missing)}")
    return tuple(None if x[k] is None else float(x[k]) for k in ("estimate", "low", "high"))
  raise ValueError(f"x must be an Interval or a dict with keys estimate, low, high, got "
                   f"{type(x).__name__}")


def _format(x, digits, sign: bool, thousands: bool = False) -> str:
  if not isinstance(digits, (int, np.integer)) or isinstance(digits, bool) or digits < 0:
    raise ValueError(f"digits must be an int >= 0, got {digits!r}")
  plus = "+" if sign else ""

  def one(v, end):
    # `to_dict` writes non-finite values as None, losing the sign: in these intervals a missing
    # upper end is +inf (e.g. a median of episodes past never-reached seeds); elsewhere "-".
    if v is None:
      return plus + "inf" if end == "high" else "-"
    if math.isnan(v):
      return "-"
    if math.isinf(v):
      return (plus if v > 0 else "-") + "inf"
    return f"{v:{plus}{',' if thousands else ''}.{int(digits)}f}"

  estimate, low, high = _scalar_fields(x)
  return f"{one(estimate, 'estimate')} [{one(low, 'low')}, {one(high, 'high')}]"


def format_interval(x, digits: int = 3, thousands: bool = False) -> str:
  """`"0.615 [0.600, 0.630]"`: estimate and interval with `digits` decimals.

  Args:
    x: a scalar `Interval`, or a dict with keys `estimate, low, high` (e.g. its `to_dict()`).
      Infinities render as `inf` / `-inf` and NaN as `-`; a `None` (a non-finite value in
      `to_dict`) as `inf` for the upper end and `-` for the others.
    digits: decimals, an int >= 0.
    thousands: group the integer part by thousands (`"9,000 [8,000, inf]"`, for episodes).
  """
  return _format(x, digits, sign=False, thousands=thousands)


def format_difference(x, digits: int = 3) -> str:
  """`"+0.573 [+0.551, +0.594]"`: as `format_interval`, every number signed (for differences)."""
  return _format(x, digits, sign=True)
