"""Jitted percentile-bootstrap cores of `lakejax.stats` (private to the package).

Shapes and resample counts are static. The public functions validate their inputs, move the
seeds axis to the front and flatten the rest into columns (`[n, m]`) before calling these.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

DEFAULT_NUM_RESAMPLES = 2000
DEFAULT_SEED = 0  # The bootstrap key is `jax.random.PRNGKey(DEFAULT_SEED)` unless one is given.
# Elements held at once by one batch of the per-column bootstrap (`bootstrap_ci`, `iqm_ci`).
MAX_BATCH_ELEMENTS = 1 << 22


def key_or_default(key):
  return jax.random.PRNGKey(DEFAULT_SEED) if key is None else key


def resample_counts(key: jax.Array, num_resamples: int, n: int, dtype) -> jax.Array:
  """`[R, n]`: how many times each of `n` items is drawn in each of `R` resamples of size n."""
  idx = jax.random.randint(key, (num_resamples, n), 0, n)
  rows = jnp.arange(num_resamples)[:, None]
  return jnp.zeros((num_resamples, n), dtype).at[rows, idx].add(1.0)


def boot_means(key: jax.Array, x: jax.Array, num_resamples: int) -> jax.Array:
  """`x: [n, m]` -> `[R, m]` bootstrap means (whole rows resampled together)."""
  n = x.shape[0]
  counts = resample_counts(key, num_resamples, n, x.dtype)
  return jnp.matmul(counts, x, precision=jax.lax.Precision.HIGHEST) / n


def quantiles(boot: jax.Array, level) -> tuple[jax.Array, jax.Array]:
  q = jnp.stack([(1.0 - level) / 2.0, (1.0 + level) / 2.0]).astype(boot.dtype)
  lo_hi = jnp.quantile(boot, q, axis=0)
  return lo_hi[0], lo_hi[1]


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def mean_bootstrap(key, x, level, num_resamples):
  boot = boot_means(key, x, num_resamples)
  low, high = quantiles(boot, level)
  return x.mean(axis=0), low, high


@jax.jit
def mean_normal(x, level):
  n = x.shape[0]
  mean = x.mean(axis=0)
  z = jax.scipy.stats.norm.ppf((1.0 + level) / 2.0).astype(x.dtype)
  sd = jnp.std(x, axis=0, ddof=1) if n > 1 else jnp.zeros_like(mean)
  half = z * sd / jnp.sqrt(n)
  return mean, mean - half, mean + half


@functools.partial(jax.jit, static_argnames=("statistic", "num_resamples"))
def columns_bootstrap(key, x, level, statistic, num_resamples):
  """Per column of `x: [n, m]`: `statistic([n]) -> []` and its percentile interval."""
  n, m = x.shape
  idx = jax.random.randint(key, (num_resamples, n), 0, n)  # Shared by all columns.

  def one_column(col):
    boot = jax.vmap(statistic)(col[idx])  # [R]
    low, high = quantiles(boot, level)
    return statistic(col), low, high

  batch_size = max(1, min(m, MAX_BATCH_ELEMENTS // (num_resamples * n)))
  return jax.lax.map(one_column, x.T, batch_size=batch_size)


def trimmed_mean_1d(v: jax.Array, proportion: float = 0.25) -> jax.Array:
  """scipy.stats.trim_mean(v, proportion) for `v: [n]` (n static)."""
  n = v.shape[0]
  cut = int(proportion * n)
  return jnp.sort(v)[cut:n - cut].mean()


def iqm_1d(v: jax.Array) -> jax.Array:
  return trimmed_mean_1d(v, 0.25)


@functools.partial(jax.jit, static_argnames=("proportion", "num_resamples"))
def trimmed_mean_bootstrap(key, x, level, proportion, num_resamples):
  """Per column of `x: [n, m]`: trimmed mean and percentile interval, without sorting resamples.

  A resample is the sorted column with item j repeated `c_j` times; its trimmed mean weights
  item j by the overlap of its run `[cum_{j-1}, cum_j)` with the kept positions `[cut, n - cut)`.
  """
  n, m = x.shape
  cut = int(proportion * n)
  lo, hi = cut, n - cut
  counts = resample_counts(key, num_resamples, n, x.dtype)  # [R, n], shared by all columns.
  order = jnp.argsort(x, axis=0)
  x_sorted = jnp.take_along_axis(x, order, axis=0)

  def one_column(args):
    col_order, col_sorted = args  # [n], [n]
    c = counts[:, col_order]
    cum = jnp.cumsum(c, axis=1)
    weight = jnp.clip(jnp.minimum(cum, hi) - jnp.maximum(cum - c, lo), 0.0)
    boot = jnp.matmul(weight, col_sorted, precision=jax.lax.Precision.HIGHEST) / (hi - lo)
    return quantiles(boot, level)

  batch_size = max(1, min(m, MAX_BATCH_ELEMENTS // (num_resamples * n)))
  low, high = jax.lax.map(one_column, (order.T, x_sorted.T), batch_size=batch_size)
  return x_sorted[lo:hi].mean(axis=0), low, high


def poi_column(xc, yc, cx, cy):
  """P(X > Y) + 0.5 P(X = Y) of `xc: [n]` over `yc: [m]`, and its value on each resample.

  For a resample with counts `cx: [R, n]`, `cy: [R, m]`, the statistic is
  `sum_i cx_i (#{resampled y < x_i} + 0.5 #{resampled y = x_i}) / (n m)`, where the counts of
  resampled y below x_i are prefix sums of `cy` in sorted-y order: O(R (n + m)).

  Returns:
    `(estimate [], boot [R])`.
  """
  n, m = xc.shape[0], yc.shape[0]
  order = jnp.argsort(yc)
  y_sorted = yc[order]
  below = jnp.searchsorted(y_sorted, xc, side="left")  # [n]: #y < x_i
  upto = jnp.searchsorted(y_sorted, xc, side="right")  # [n]: #y <= x_i
  est = (below.sum() + 0.5 * (upto - below).sum()) / (n * m)
  zero = jnp.zeros((cy.shape[0], 1), cy.dtype)
  cum = jnp.concatenate([zero, jnp.cumsum(cy[:, order], axis=1)], axis=1)  # [R, m + 1]
  less = cum[:, below]  # [R, n]
  equal = cum[:, upto] - less
  boot = jnp.sum(cx * (less + 0.5 * equal), axis=1) / (n * m)
  return est.astype(xc.dtype), boot


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def poi_bootstrap(key, x, y, level, num_resamples):
  """Per column of `x: [n, k]`, `y: [m, k]`: `poi_column`'s estimate and percentile interval,
  all columns sharing the resamples."""
  n, m, k = x.shape[0], y.shape[0], x.shape[1]
  key_x, key_y = jax.random.split(key)
  cx = resample_counts(key_x, num_resamples, n, x.dtype)  # [R, n]
  cy = resample_counts(key_y, num_resamples, m, x.dtype)  # [R, m]

  def one_column(args):
    est, boot = poi_column(*args, cx, cy)
    return (est,) + quantiles(boot, level)

  batch_size = max(1, min(k, MAX_BATCH_ELEMENTS // (num_resamples * (n + m))))
  return jax.lax.map(one_column, (x.T, y.T), batch_size=batch_size)


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def difference_bootstrap(key, x, y, level, num_resamples):
  key_x, key_y = jax.random.split(key)
  boot = boot_means(key_x, x, num_resamples) - boot_means(key_y, y, num_resamples)
  low, high = quantiles(boot, level)
  return x.mean(axis=0) - y.mean(axis=0), low, high


@jax.jit
def difference_normal(x, y, level):
  n, m = x.shape[0], y.shape[0]
  diff = x.mean(axis=0) - y.mean(axis=0)
  var_x = jnp.var(x, axis=0, ddof=1) if n > 1 else jnp.zeros_like(diff)
  var_y = jnp.var(y, axis=0, ddof=1) if m > 1 else jnp.zeros_like(diff)
  z = jax.scipy.stats.norm.ppf((1.0 + level) / 2.0).astype(x.dtype)
  half = z * jnp.sqrt(var_x / n + var_y / m)
  return diff, diff - half, diff + half
