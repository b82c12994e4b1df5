"""Statistics over seeds: confidence intervals, IQM, probability of improvement, thresholds.

Inputs are plain arrays (NumPy or JAX) with seeds on `axis` (0 by default), such as the runner's
`[seeds, windows]` window means or `[seeds]` final scores. Outputs are small NamedTuples of JAX
arrays with a `to_dict()` that returns JSON-ready Python floats and lists (non-finite -> `None`).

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

Validation runs in Python on concrete inputs and raises `ValueError` naming the argument (empty,
NaN or infinite values, bad `level`, `axis`, `method`, `num_resamples`). Under a JAX trace the
checks are skipped.
"""

from __future__ import annotations

import functools
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

METHODS = ("bootstrap", "normal")
DEFAULT_NUM_RESAMPLES = 2000
DEFAULT_SEED = 0  # The bootstrap key is `jax.random.PRNGKey(DEFAULT_SEED)` unless one is given.
# Elements held at once by one batch of the per-column bootstrap (`bootstrap_ci`, `iqm_ci`).
_MAX_BATCH_ELEMENTS = 1 << 22


def _json_value(x):
  """Array / scalar -> Python float, int, bool or nested lists; non-finite floats -> None."""
  if isinstance(x, (str, type(None))):
    return x
  if isinstance(x, tuple) and hasattr(x, "_asdict"):
    return {k: _json_value(v) for k, v in x._asdict().items()}
  a = np.asarray(x)
  if a.dtype.kind == "f":
    obj = a.astype(np.float64).tolist()

    def clean(v):
      if isinstance(v, list):
        return [clean(u) for u in v]
      return v if math.isfinite(v) else None

    return clean(obj)
  return a.tolist()


class Interval(NamedTuple):
  """A point estimate with a confidence interval (each field broadcast to one shape).

  Attributes:
    estimate: `[...]`, the statistic on the data.
    low: `[...]`, lower end of the interval.
    high: `[...]`, upper end of the interval.
    level: nominal coverage, e.g. 0.95.
    method: `"bootstrap"` (percentile) or `"normal"` (normal approximation).
  """

  estimate: jax.Array
  low: jax.Array
  high: jax.Array
  level: float
  method: str

  def to_dict(self) -> dict:
    """JSON-ready: floats or (nested) lists of floats; NaN and infinities become `None`."""
    return {k: _json_value(v) for k, v in self._asdict().items()}


class ThresholdResult(NamedTuple):
  """When each seed's curve first reaches a threshold.

  Attributes:
    episodes: `[seeds] float`, episodes completed at the end of the first window whose value is
      `>= threshold`; NaN when the curve never reaches it.
    window: `[seeds] int32`, index of that window; -1 when never reached.
    reached: `[seeds] bool`.
    fraction_reached: `[]`, the fraction of seeds that reach the threshold.
    median: `Interval` of the median of `episodes` over seeds, with never-reached seeds ranked
      after every finite value (right-censored at +inf). A bound or the median itself is +inf
      (`None` in `to_dict`) when it falls on never-reached seeds, e.g. the median when half or
      more never reach.
  """

  episodes: jax.Array
  window: jax.Array
  reached: jax.Array
  fraction_reached: jax.Array
  median: Interval

  def to_dict(self) -> dict:
    return {k: _json_value(v) for k, v in self._asdict().items()}


# ------------------------------------------------------------------------------------------------
# Validation


def _is_traced(x) -> bool:
  return isinstance(x, jax.core.Tracer)


def _check_numpy(name: str, x, min_ndim: int = 0) -> np.ndarray:
  """Concrete inputs: numeric, non-empty, finite. Returns a NumPy array (floats as float64)."""
  try:
    a = np.asarray(x)
  except Exception as e:  # pragma: no cover - exotic inputs
    raise ValueError(f"{name} must be an array of numbers, got {type(x).__name__}") from e
  if a.dtype.kind not in "biuf":
    raise ValueError(f"{name} must be an array of numbers, got dtype {a.dtype}")
  if a.ndim < min_ndim:
    raise ValueError(f"{name} must have at least {min_ndim} dimension(s), got shape {a.shape}")
  if a.size == 0:
    raise ValueError(f"{name} must be non-empty, got shape {a.shape}")
  if a.dtype.kind == "f":
    num_nan = int(np.isnan(a).sum())
    if num_nan:
      raise ValueError(f"{name} contains {num_nan} NaN value(s); drop or impute them first")
    if not np.isfinite(a).all():
      raise ValueError(f"{name} contains infinite values")
  return a.astype(np.float64)


def _check_array(name: str, x, min_ndim: int = 0) -> jax.Array:
  """As `_check_numpy`, returned as a JAX array of the default float dtype (checks skipped
  under a trace)."""
  if _is_traced(x):
    if x.ndim < min_ndim:
      raise ValueError(f"{name} must have at least {min_ndim} dimension(s), got shape {x.shape}")
    return x.astype(jnp.result_type(float))
  return jnp.asarray(_check_numpy(name, x, min_ndim), dtype=jnp.result_type(float))


def _check_level(level) -> float:
  try:
    lv = float(level)
  except (TypeError, ValueError):
    raise ValueError(f"level must be a number in (0, 1), got {level!r}") from None
  if not 0.0 < lv < 1.0:
    raise ValueError(f"level must be a number in (0, 1), got {level!r}")
  return lv


def _check_method(method) -> str:
  if method not in METHODS:
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")
  return method


def _check_num_resamples(num_resamples) -> int:
  if (not isinstance(num_resamples, (int, np.integer)) or isinstance(num_resamples, bool)
      or num_resamples < 1):
    raise ValueError(f"num_resamples must be an int >= 1, got {num_resamples!r}")
  return int(num_resamples)


def _check_axis(axis, ndim: int) -> int:
  if not isinstance(axis, (int, np.integer)) or isinstance(axis, bool) or not -ndim <= axis < ndim:
    raise ValueError(f"axis must be an int in [{-ndim}, {ndim}), got {axis!r}")
  return int(axis) % ndim


def _key_or_default(key):
  return jax.random.PRNGKey(DEFAULT_SEED) if key is None else key


def _to_columns(x: jax.Array, axis: int):
  """`x` with `axis` moved to the front and the rest flattened: `([n, m], rest_shape)`."""
  x = jnp.moveaxis(x, axis, 0)
  return x.reshape(x.shape[0], -1), x.shape[1:]


# ------------------------------------------------------------------------------------------------
# Bootstrap cores (jitted; shapes and counts static)


def _resample_counts(key: jax.Array, num_resamples: int, n: int, dtype) -> jax.Array:
  """`[R, n]`: how many times each of `n` items is drawn in each of `R` resamples of size n."""
  idx = jax.random.randint(key, (num_resamples, n), 0, n)
  rows = jnp.arange(num_resamples)[:, None]
  return jnp.zeros((num_resamples, n), dtype).at[rows, idx].add(1.0)


def _boot_means(key: jax.Array, x: jax.Array, num_resamples: int) -> jax.Array:
  """`x: [n, m]` -> `[R, m]` bootstrap means (whole rows resampled together)."""
  n = x.shape[0]
  counts = _resample_counts(key, num_resamples, n, x.dtype)
  return jnp.matmul(counts, x, precision=jax.lax.Precision.HIGHEST) / n


def _quantiles(boot: jax.Array, level) -> tuple[jax.Array, jax.Array]:
  q = jnp.stack([(1.0 - level) / 2.0, (1.0 + level) / 2.0]).astype(boot.dtype)
  lo_hi = jnp.quantile(boot, q, axis=0)
  return lo_hi[0], lo_hi[1]


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def _mean_bootstrap(key, x, level, num_resamples):
  boot = _boot_means(key, x, num_resamples)
  low, high = _quantiles(boot, level)
  return x.mean(axis=0), low, high


@jax.jit
def _mean_normal(x, level):
  n = x.shape[0]
  mean = x.mean(axis=0)
  z = jax.scipy.stats.norm.ppf((1.0 + level) / 2.0).astype(x.dtype)
  sd = jnp.std(x, axis=0, ddof=1) if n > 1 else jnp.zeros_like(mean)
  half = z * sd / jnp.sqrt(n)
  return mean, mean - half, mean + half


@functools.partial(jax.jit, static_argnames=("statistic", "num_resamples"))
def _columns_bootstrap(key, x, level, statistic, num_resamples):
  """Per column of `x: [n, m]`: `statistic([n]) -> []` and its percentile interval."""
  n, m = x.shape
  idx = jax.random.randint(key, (num_resamples, n), 0, n)  # Shared by all columns.

  def one_column(col):
    boot = jax.vmap(statistic)(col[idx])  # [R]
    low, high = _quantiles(boot, level)
    return statistic(col), low, high

  batch_size = max(1, min(m, _MAX_BATCH_ELEMENTS // (num_resamples * n)))
  return jax.lax.map(one_column, x.T, batch_size=batch_size)


def _trimmed_mean_1d(v: jax.Array, proportion: float = 0.25) -> jax.Array:
  """scipy.stats.trim_mean(v, proportion) for `v: [n]` (n static)."""
  n = v.shape[0]
  cut = int(proportion * n)
  return jnp.sort(v)[cut:n - cut].mean()


def _iqm_1d(v: jax.Array) -> jax.Array:
  return _trimmed_mean_1d(v, 0.25)


# ------------------------------------------------------------------------------------------------
# Public API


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
  x = _check_array("x", x, min_ndim=1)
  axis = _check_axis(axis, x.ndim)
  level = _check_level(level)
  method = _check_method(method)
  num_resamples = _check_num_resamples(num_resamples)
  cols, rest = _to_columns(x, axis)
  if method == "normal":
    est, low, high = _mean_normal(cols, level)
  else:
    est, low, high = _mean_bootstrap(_key_or_default(key), cols, level, num_resamples)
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
  x = _check_array("x", x, min_ndim=1)
  axis = _check_axis(axis, x.ndim)
  level = _check_level(level)
  num_resamples = _check_num_resamples(num_resamples)
  if not callable(statistic):
    raise ValueError(f"statistic must be a callable [n] -> [], got {statistic!r}")
  cols, rest = _to_columns(x, axis)
  est, low, high = _columns_bootstrap(_key_or_default(key), cols, level, statistic, num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, "bootstrap")


def iqm(x, axis: int | None = 0) -> jax.Array:
  """Interquartile mean over `axis` (None: over all elements): `scipy.stats.trim_mean(x, 0.25)`."""
  x = _check_array("x", x)
  if axis is None:
    x, axis = x.reshape(-1), 0
  else:
    if x.ndim == 0:
      raise ValueError("x must have at least 1 dimension when axis is given, got a scalar")
    axis = _check_axis(axis, x.ndim)
  cols, rest = _to_columns(x, axis)
  return jax.vmap(_iqm_1d, in_axes=1)(cols).reshape(rest)


@functools.partial(jax.jit, static_argnames=("proportion", "num_resamples"))
def _trimmed_mean_bootstrap(key, x, level, proportion, num_resamples):
  """Per column of `x: [n, m]`: trimmed mean and percentile interval, without sorting resamples.

  A resample is the sorted column with item j repeated `c_j` times; its trimmed mean weights
  item j by the overlap of its run `[cum_{j-1}, cum_j)` with the kept positions `[cut, n - cut)`.
  """
  n, m = x.shape
  cut = int(proportion * n)
  lo, hi = cut, n - cut
  counts = _resample_counts(key, num_resamples, n, x.dtype)  # [R, n], shared by all columns.
  order = jnp.argsort(x, axis=0)
  x_sorted = jnp.take_along_axis(x, order, axis=0)

  def one_column(args):
    col_order, col_sorted = args  # [n], [n]
    c = counts[:, col_order]
    cum = jnp.cumsum(c, axis=1)
    weight = jnp.clip(jnp.minimum(cum, hi) - jnp.maximum(cum - c, lo), 0.0)
    boot = jnp.matmul(weight, col_sorted, precision=jax.lax.Precision.HIGHEST) / (hi - lo)
    return _quantiles(boot, level)

  batch_size = max(1, min(m, _MAX_BATCH_ELEMENTS // (num_resamples * n)))
  low, high = jax.lax.map(one_column, (order.T, x_sorted.T), batch_size=batch_size)
  return x_sorted[lo:hi].mean(axis=0), low, high


def iqm_ci(x, axis: int = 0, level: float = 0.95, num_resamples: int = DEFAULT_NUM_RESAMPLES,
           key: jax.Array | None = None) -> Interval:
  """Interquartile mean over seeds with a percentile-bootstrap interval (rliable's estimator).

  Args:
    x: `[seeds, ...]` with seeds on `axis` (all columns share the resampled seeds).
    axis, level, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` with the shape of `x` without `axis`.
  """
  x = _check_array("x", x, min_ndim=1)
  axis = _check_axis(axis, x.ndim)
  level = _check_level(level)
  num_resamples = _check_num_resamples(num_resamples)
  cols, rest = _to_columns(x, axis)
  est, low, high = _trimmed_mean_bootstrap(_key_or_default(key), cols, level, 0.25, num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, "bootstrap")


def median_ci(x, axis: int = 0, level: float = 0.95, num_resamples: int = DEFAULT_NUM_RESAMPLES,
              key: jax.Array | None = None) -> Interval:
  """Median over seeds with a percentile-bootstrap interval."""
  return bootstrap_ci(x, jnp.median, axis=axis, level=level, num_resamples=num_resamples, key=key)


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def _poi_bootstrap(key, x, y, level, num_resamples):
  """Per column of `x: [n, k]`, `y: [m, k]`: P(X > Y) + 0.5 P(X = Y) and its interval.

  For a resample with counts `cx`, `cy`, the statistic is
  `sum_i cx_i (#{resampled y < x_i} + 0.5 #{resampled y = x_i}) / (n m)`, where the counts of
  resampled y below x_i are prefix sums of `cy` in sorted-y order: O(R (n + m)) per column.
  """
  n, m, k = x.shape[0], y.shape[0], x.shape[1]
  key_x, key_y = jax.random.split(key)
  cx = _resample_counts(key_x, num_resamples, n, x.dtype)  # [R, n]
  cy = _resample_counts(key_y, num_resamples, m, x.dtype)  # [R, m]
  zero = jnp.zeros((num_resamples, 1), x.dtype)

  def one_column(args):
    xc, yc = args  # [n], [m]
    order = jnp.argsort(yc)
    y_sorted = yc[order]
    below = jnp.searchsorted(y_sorted, xc, side="left")  # [n]: #y < x_i
    upto = jnp.searchsorted(y_sorted, xc, side="right")  # [n]: #y <= x_i
    est = (below.sum() + 0.5 * (upto - below).sum()) / (n * m)
    cum = jnp.concatenate([zero, jnp.cumsum(cy[:, order], axis=1)], axis=1)  # [R, m + 1]
    less = cum[:, below]  # [R, n]
    equal = cum[:, upto] - less
    boot = jnp.sum(cx * (less + 0.5 * equal), axis=1) / (n * m)
    low, high = _quantiles(boot, level)
    return est.astype(x.dtype), low, high

  batch_size = max(1, min(k, _MAX_BATCH_ELEMENTS // (num_resamples * (n + m))))
  return jax.lax.map(one_column, (x.T, y.T), batch_size=batch_size)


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
  x = _check_array("x", x, min_ndim=1)
  y = _check_array("y", y, min_ndim=1)
  cx, rest = _to_columns(x, _check_axis(axis, x.ndim))
  cy, rest_y = _to_columns(y, _check_axis(axis, y.ndim))
  if rest != rest_y:
    raise ValueError(f"x and y must have the same shape apart from the seeds axis, got {x.shape} "
                     f"and {y.shape}")
  level = _check_level(level)
  num_resamples = _check_num_resamples(num_resamples)
  dtype = jnp.result_type(cx.dtype, cy.dtype)
  est, low, high = _poi_bootstrap(_key_or_default(key), cx.astype(dtype), cy.astype(dtype), level,
                                  num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, "bootstrap")


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def _difference_bootstrap(key, x, y, level, num_resamples):
  key_x, key_y = jax.random.split(key)
  boot = _boot_means(key_x, x, num_resamples) - _boot_means(key_y, y, num_resamples)
  low, high = _quantiles(boot, level)
  return x.mean(axis=0) - y.mean(axis=0), low, high


@jax.jit
def _difference_normal(x, y, level):
  n, m = x.shape[0], y.shape[0]
  diff = x.mean(axis=0) - y.mean(axis=0)
  var_x = jnp.var(x, axis=0, ddof=1) if n > 1 else jnp.zeros_like(diff)
  var_y = jnp.var(y, axis=0, ddof=1) if m > 1 else jnp.zeros_like(diff)
  z = jax.scipy.stats.norm.ppf((1.0 + level) / 2.0).astype(x.dtype)
  half = z * jnp.sqrt(var_x / n + var_y / m)
  return diff, diff - half, diff + half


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
  x = _check_array("x", x, min_ndim=1)
  y = _check_array("y", y, min_ndim=1)
  axis_x = _check_axis(axis, x.ndim)
  axis_y = _check_axis(axis, y.ndim)
  level = _check_level(level)
  method = _check_method(method)
  num_resamples = _check_num_resamples(num_resamples)
  cx, rest = _to_columns(x, axis_x)
  cy, rest_y = _to_columns(y, axis_y)
  if rest != rest_y:
    raise ValueError(f"x and y must have the same shape apart from the seeds axis, got {x.shape} "
                     f"and {y.shape}")
  dtype = jnp.result_type(cx.dtype, cy.dtype)
  cx, cy = cx.astype(dtype), cy.astype(dtype)
  if method == "normal":
    est, low, high = _difference_normal(cx, cy, level)
  else:
    est, low, high = _difference_bootstrap(_key_or_default(key), cx, cy, level, num_resamples)
  return Interval(est.reshape(rest), low.reshape(rest), high.reshape(rest), level, method)


def cohens_d(x, y, axis: int = 0) -> jax.Array:
  """Standardised mean difference `(mean(x) - mean(y)) / s_pooled` (Cohen's d).

  `s_pooled = sqrt(((n - 1) s_x^2 + (m - 1) s_y^2) / (n + m - 2))` with ddof=1 variances; needs
  `n + m > 2`. When both groups have zero spread the result is +-inf (or NaN for equal means).
  """
  x = _check_array("x", x, min_ndim=1)
  y = _check_array("y", y, min_ndim=1)
  cx, rest = _to_columns(x, _check_axis(axis, x.ndim))
  cy, rest_y = _to_columns(y, _check_axis(axis, y.ndim))
  if rest != rest_y:
    raise ValueError(f"x and y must have the same shape apart from the seeds axis, got {x.shape} "
                     f"and {y.shape}")
  n, m = cx.shape[0], cy.shape[0]
  if n + m <= 2:
    raise ValueError(f"cohens_d needs more than 2 seeds in all, got n={n} and m={m}")
  ss = ((cx - cx.mean(0)) ** 2).sum(0) + ((cy - cy.mean(0)) ** 2).sum(0)
  pooled = jnp.sqrt(ss / (n + m - 2))
  return ((cx.mean(0) - cy.mean(0)) / pooled).reshape(rest)


def episodes_to_threshold(curves, threshold, episodes_per_window: int | None = None,
                          episodes=None, level: float = 0.95,
                          num_resamples: int = DEFAULT_NUM_RESAMPLES,
                          key: jax.Array | None = None) -> ThresholdResult:
  """First window of each seed's curve whose value reaches `threshold`, in episodes.

  Smooth the curves first (`smooth`) if single windows are noisy: one lucky window counts.

  Args:
    curves: `[seeds, windows]`, e.g. success window means.
    threshold: a number, or `[seeds]` (e.g. 95% of each seed's own plateau). A window qualifies
      when its value is `>= threshold`.
    episodes_per_window: episodes per window; window `w` ends after `(w + 1) * episodes_per_window`
      episodes.
    episodes: alternatively `[windows]`, the episode count at each column (e.g. evaluation
      episodes of the greedy success); exactly one of the two must be given.
    level, num_resamples, key: the median's bootstrap interval, as in `mean_ci`.

  Returns:
    A `ThresholdResult`: per seed the episodes (NaN when never reached) and window (-1 when
    never), the fraction of seeds that reach it, and the median over seeds with its interval
    (never-reached seeds count as +inf).
  """
  curves = _check_array("curves", curves, min_ndim=2)
  if curves.ndim != 2:
    raise ValueError(f"curves must be [seeds, windows], got shape {curves.shape}")
  num_seeds, num_windows = curves.shape
  threshold = _check_array("threshold", threshold)
  if threshold.ndim > 1 or (threshold.ndim == 1 and threshold.shape[0] != num_seeds):
    raise ValueError(f"threshold must be a number or [seeds] = [{num_seeds}], got shape "
                     f"{threshold.shape}")
  if (episodes_per_window is None) == (episodes is None):
    raise ValueError("give exactly one of episodes_per_window and episodes")
  if episodes is None:
    if (not isinstance(episodes_per_window, (int, np.integer))
        or isinstance(episodes_per_window, bool) or episodes_per_window < 1):
      raise ValueError(f"episodes_per_window must be an int >= 1, got {episodes_per_window!r}")
    episodes = (np.arange(num_windows) + 1) * int(episodes_per_window)
  else:
    episodes = np.asarray(_check_array("episodes", episodes, min_ndim=1))
    if episodes.shape != (num_windows,):
      raise ValueError(f"episodes must be [windows] = [{num_windows}], got shape {episodes.shape}")
  episodes = jnp.asarray(episodes, curves.dtype)
  level = _check_level(level)
  num_resamples = _check_num_resamples(num_resamples)

  hit = curves >= jnp.reshape(threshold, (-1, 1))
  reached = hit.any(axis=1)
  window = jnp.where(reached, jnp.argmax(hit, axis=1), -1).astype(jnp.int32)
  first = episodes[jnp.maximum(window, 0)]
  per_seed = jnp.where(reached, first, jnp.nan)
  # Never-reached seeds rank after every finite value: a huge sentinel, mapped back to +inf.
  # Any median or quantile that interpolates with the sentinel exceeds the last episode count.
  sentinel = jnp.asarray(1e30, curves.dtype)
  censored = jnp.where(reached, first, sentinel)
  est, low, high = _columns_bootstrap(_key_or_default(key), censored[:, None], level, jnp.median,
                                      num_resamples)
  last = episodes.max()
  to_inf = lambda v: jnp.where(v > last, jnp.inf, v)[0]
  median = Interval(to_inf(est), to_inf(low), to_inf(high), level, "bootstrap")
  return ThresholdResult(episodes=per_seed, window=window, reached=reached,
                         fraction_reached=reached.mean(), median=median)


def smooth(curves, window: int) -> np.ndarray:
  """Trailing moving average along the last axis (windows), applied to each seed separately.

  `out[..., t] = mean(curves[..., max(0, t - window + 1) : t + 1])`: same length as the input;
  the first `window - 1` points average only the windows seen so far (no look-ahead, no padding).
  `window=1` returns the curves unchanged. Smooth per seed first, then take bands across seeds.

  Args:
    curves: `[..., windows]`, e.g. `[seeds, windows]`.
    window: number of windows averaged, an int >= 1.

  Returns:
    NumPy float64 array of the same shape.
  """
  if not isinstance(window, (int, np.integer)) or isinstance(window, bool) or window < 1:
    raise ValueError(f"window must be an int >= 1, got {window!r}")
  a = _check_numpy("curves", curves, min_ndim=1)
  c = np.cumsum(a, axis=-1)
  out = np.empty_like(a)
  w = int(window)
  head = min(w, a.shape[-1])
  out[..., :head] = c[..., :head] / np.arange(1, head + 1)
  if a.shape[-1] > w:
    out[..., w:] = (c[..., w:] - c[..., :-w]) / w
  return out


def tail_mean(curves, fraction: float = 0.1) -> np.ndarray:
  """Per-seed mean of the last `ceil(fraction * windows)` windows (at least one).

  Args:
    curves: `[seeds, windows]`.
    fraction: in (0, 1], e.g. 0.1 for "the last 10% of episodes" when windows are equal.

  Returns:
    NumPy float64 `[seeds]`.
  """
  a = _check_numpy("curves", curves, min_ndim=1)
  f = float(fraction) if isinstance(fraction, (int, float, np.number)) else float("nan")
  if not 0.0 < f <= 1.0:
    raise ValueError(f"fraction must be a number in (0, 1], got {fraction!r}")
  k = max(1, math.ceil(f * a.shape[-1] - 1e-9))
  return a[..., -k:].mean(axis=-1)


def modal_policy(policies, num_actions: int = 4) -> tuple[np.ndarray, np.ndarray]:
  """The most common action per state across seeds, and how many seeds agree with it.

  Args:
    policies: `[seeds, S] int` greedy policies.
    num_actions: number of actions.

  Returns:
    `(policy, agreement)`: `[S] int32` modal actions (ties to the lowest action) and `[S] float`
    the fraction of seeds choosing it.
  """
  p = np.asarray(policies)
  if p.ndim != 2 or p.size == 0:
    raise ValueError(f"policies must be a non-empty [seeds, S] array, got shape {p.shape}")
  if p.dtype.kind not in "iu" or p.min() < 0 or p.max() >= num_actions:
    raise ValueError(f"policies must be ints in [0, {num_actions}), got dtype {p.dtype}")
  counts = np.stack([(p == a).sum(axis=0) for a in range(num_actions)])  # [A, S]
  policy = counts.argmax(axis=0).astype(np.int32)
  return policy, counts.max(axis=0) / p.shape[0]


# ------------------------------------------------------------------------------------------------
# Scores over many tasks (e.g. random maps): normalisation, performance profiles, aggregates.

RESAMPLE = ("maps", "seeds")


def normalized_scores(scores, optimum) -> np.ndarray:
  """Each map's scores divided by that map's optimum (e.g. its exact optimal success).

  Args:
    scores: `[maps, seeds]` (or `[maps, ...]`), per-run scores such as final greedy success.
    optimum: `[maps]`, each map's optimum; every entry finite and > 0.

  Returns:
    NumPy float64 `scores / optimum` broadcast over the seeds, the shape of `scores`; 1.0 is the
    map's optimum.
  """
  s = _check_numpy("scores", scores, min_ndim=1)
  opt = _check_numpy("optimum", optimum, min_ndim=1)
  if opt.shape != s.shape[:1]:
    raise ValueError(f"optimum must be [maps] = [{s.shape[0]}] for scores of shape {s.shape}, got "
                     f"shape {opt.shape}")
  if np.any(opt <= 0):
    raise ValueError(f"optimum must be > 0 for every map to normalise by, got "
                     f"{int((opt <= 0).sum())} map(s) with optimum <= 0")
  return s / opt.reshape((-1,) + (1,) * (s.ndim - 1))


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def _stratified_fraction_bootstrap(key, hit, level, num_resamples):
  """`hit: [M, N, T]` indicators -> mean over maps of each map's fraction, seeds resampled within
  each map (map m's counts drawn with `fold_in(key, m)`), maps kept. Returns `(low, high)`.

  Maps go in batches of B (counts `[B, R, N]` at once); padding maps have no hits, adding 0.
  """
  num_maps, n, num_taus = hit.shape
  batch = max(1, min(num_maps, _MAX_BATCH_ELEMENTS // (num_resamples * n)))
  num_batches = -(-num_maps // batch)
  pad = num_batches * batch - num_maps
  hit = jnp.concatenate([hit, jnp.zeros((pad, n, num_taus), hit.dtype)]).reshape(
      num_batches, batch, n, num_taus)
  map_ids = jnp.arange(num_batches * batch).reshape(num_batches, batch)
  counts_of = jax.vmap(lambda m: _resample_counts(jax.random.fold_in(key, m), num_resamples, n,
                                                  hit.dtype))

  def add_batch(boot, args):
    ids, hit_b = args  # [B], [B, N, T]
    return boot + jnp.einsum("brn,bnt->rt", counts_of(ids), hit_b,
                             precision=jax.lax.Precision.HIGHEST), None

  boot, _ = jax.lax.scan(add_batch, jnp.zeros((num_resamples, num_taus), hit.dtype),
                         (map_ids, hit))
  return _quantiles(boot / (num_maps * n), level)


def performance_profile(scores, taus, resample: str = "maps", level: float = 0.95,
                        num_resamples: int = DEFAULT_NUM_RESAMPLES,
                        key: jax.Array | None = None) -> Interval:
  """Fraction of runs whose score is `>= tau`, for each tau, with a percentile-bootstrap band.

  rliable's score distribution (performance profile). Every map has the same number of seeds, so
  the mean over maps of each map's fraction is the fraction over all runs. The band is pointwise
  (each tau's interval has coverage `level`) and all taus share the resamples. What is resampled:

  * `resample="maps"` (default): maps with replacement, each drawn map keeping all its seeds
    (the mean over maps of the per-map fractions, `mean_ci` of `[maps, T]`). The band is the
    uncertainty of the profile over the population of maps the maps were drawn from.
  * `resample="seeds"`: rliable's stratified bootstrap: within each map its seeds with
    replacement (map m with `fold_in(key, m)`), the maps themselves fixed. The band is the
    uncertainty for these very maps; a map whose seeds all score alike adds no width.
  * scores `[runs]` (1-D): the runs with replacement, whatever `resample` says.

  Args:
    scores: `[maps, seeds]` (e.g. from `normalized_scores`) or `[runs]`.
    taus: `[T]` thresholds; any finite values (a tau above every score gives 0, one at or below
      every score gives 1).
    resample: `"maps"` or `"seeds"`, as above.
    level, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` of shape `[T]`.
  """
  s = _check_numpy("scores", scores, min_ndim=1)
  if s.ndim > 2:
    raise ValueError(f"scores must be [maps, seeds] or [runs], got shape {s.shape}")
  t = _check_numpy("taus", taus, min_ndim=1)
  if t.ndim != 1:
    raise ValueError(f"taus must be [T], got shape {t.shape}")
  if resample not in RESAMPLE:
    raise ValueError(f"resample must be one of {RESAMPLE}, got {resample!r}")
  level = _check_level(level)
  num_resamples = _check_num_resamples(num_resamples)
  if s.ndim == 1:
    s, resample = s[:, None], "maps"  # each run its own map: runs resampled
  hit = s[:, :, None] >= t[None, None, :]  # [M, N, T]
  if resample == "maps":
    return mean_ci(hit.mean(axis=1), level=level, num_resamples=num_resamples, key=key)
  hit = jnp.asarray(hit, jnp.result_type(float))
  low, high = _stratified_fraction_bootstrap(_key_or_default(key), hit, level, num_resamples)
  return Interval(hit.mean(axis=(0, 1)), low, high, level, "bootstrap")


def _check_number(name: str, value) -> float:
  if (not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool)
      or not math.isfinite(value)):
    raise ValueError(f"{name} must be a finite number, got {value!r}")
  return float(value)


def optimality_gap(x, optimum: float = 1.0, axis: int = 0, level: float = 0.95,
                   method: str = "bootstrap", num_resamples: int = DEFAULT_NUM_RESAMPLES,
                   key: jax.Array | None = None) -> Interval:
  """rliable's optimality gap: the mean over seeds of `max(optimum - x, 0)`, with an interval.

  How far runs fall short of `optimum`, scores above it counting as exactly at it (so, unlike
  `optimum - mean`, a run above the optimum does not make up for another below it). Lower is
  better; 0 means every run reached the optimum. The interval is `mean_ci`'s of the shortfalls.

  Args:
    x: `[seeds, ...]` scores with seeds on `axis` (e.g. `[runs]` normalised scores).
    optimum: a finite number, e.g. 1.0 for scores normalised by the optimum.
    axis, level, method, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` with the shape of `x` without `axis`.
  """
  a = _check_numpy("x", x, min_ndim=1)
  optimum = _check_number("optimum", optimum)
  return mean_ci(np.maximum(optimum - a, 0.0), axis=axis, level=level, method=method,
                 num_resamples=num_resamples, key=key)


class ScoreAggregates(NamedTuple):
  """Aggregates of `[maps, seeds]` scores (rliable's set), each an `Interval` of shape `[]`.

  Attributes:
    iqm: interquartile mean over all runs (maps x seeds); runs resampled.
    mean: mean over all runs; runs resampled.
    mean_over_maps: mean over maps of each map's mean over seeds; maps resampled (the
      uncertainty of the mean score on a new map from the same distribution).
    median: median over all runs; runs resampled.
    optimality_gap: mean over runs of `max(optimum - score, 0)`; runs resampled.
  """

  iqm: Interval
  mean: Interval
  mean_over_maps: Interval
  median: Interval
  optimality_gap: Interval

  def to_dict(self) -> dict:
    return {k: _json_value(v) for k, v in self._asdict().items()}


def aggregate_scores(scores, optimum: float = 1.0, level: float = 0.95,
                     num_resamples: int = DEFAULT_NUM_RESAMPLES,
                     key: jax.Array | None = None) -> ScoreAggregates:
  """IQM, mean, mean over maps, median and optimality gap of `[maps, seeds]` scores, with CIs.

  Each is the public function of this module on the flattened runs (`iqm_ci`, `mean_ci`,
  `median_ci`, `optimality_gap`) or on the per-map means (`mean_ci`), all percentile bootstraps
  with the same `key` (so with `key=None` each equals that function's own default call).

  Args:
    scores: `[maps, seeds]`, e.g. `normalized_scores(...)`; a `[runs]` array is one map per run.
    optimum: the optimality gap's reference (1.0 for normalised scores).
    level, num_resamples, key: as in `mean_ci`.

  Returns:
    A `ScoreAggregates`.
  """
  s = _check_numpy("scores", scores, min_ndim=1)
  if s.ndim > 2:
    raise ValueError(f"scores must be [maps, seeds] or [runs], got shape {s.shape}")
  optimum = _check_number("optimum", optimum)
  runs = s.reshape(-1)
  per_map = s.mean(axis=1) if s.ndim == 2 else s
  kw = dict(level=level, num_resamples=num_resamples, key=key)
  return ScoreAggregates(iqm=iqm_ci(runs, **kw), mean=mean_ci(runs, **kw),
                         mean_over_maps=mean_ci(per_map, **kw), median=median_ci(runs, **kw),
                         optimality_gap=optimality_gap(runs, optimum, **kw))


# Cumulative regret (issue 13).


def cumulative_regret(regret, episodes_per_window: int, level: float = 0.95,
                      method: str = "bootstrap", num_resamples: int = DEFAULT_NUM_RESAMPLES,
                      key: jax.Array | None = None) -> Interval:
  """Mean cumulative regret over seeds after each window, with a pointwise confidence band.

  Args:
    regret: `[seeds, windows]` per-window mean regret per episode (the runner's `regret` or
      `realized_regret`).
    episodes_per_window: episodes per window (the run's `log_every`), an int >= 1.
    level, method, num_resamples, key: as in `mean_ci`. A bootstrap resample draws whole
      seeds, so every window's band comes from the same resampled curves.

  Returns:
    `Interval` of `[windows]`: the mean over seeds of `episodes_per_window * cumsum(regret)`,
    the regret summed over all episodes up to the end of each window.
  """
  x = _check_numpy("regret", regret, min_ndim=2)
  if x.ndim != 2:
    raise ValueError(f"regret must be [seeds, windows], got shape {x.shape}")
  if (not isinstance(episodes_per_window, (int, np.integer)) or isinstance(episodes_per_window, bool)
      or episodes_per_window < 1):
    raise ValueError(f"episodes_per_window must be an int >= 1, got {episodes_per_window!r}")
  total = np.cumsum(x.astype(np.float64), axis=1) * int(episodes_per_window)
  return mean_ci(total.astype(np.float32), axis=0, level=level, method=method,
                 num_resamples=num_resamples, key=key)


def binomial_ci(successes: int, trials: int, level: float = 0.95) -> Interval:
  """Exact (Clopper-Pearson) interval of a binomial rate; closed form at 0 and `trials`."""
  alpha = 1.0 - _check_level(level)
  if successes == 0:
    low, high = 0.0, 1.0 - (alpha / 2) ** (1.0 / trials)
  elif successes == trials:
    low, high = (alpha / 2) ** (1.0 / trials), 1.0
  else:
    raise NotImplementedError("temporary: only 0 or all successes")
  return Interval(jnp.asarray(successes / trials), jnp.asarray(low), jnp.asarray(high), level,
                  "clopper-pearson")
