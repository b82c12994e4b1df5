"""Scores over many tasks (e.g. random maps), rliable-style: normalisation, profiles, aggregates.

Scores are `[maps, seeds]`: one row per task (map), every map with the same number of seeds
(runs). rliable (Agarwal et al., 2021, google-research/rliable) writes the transpose,
`[runs, tasks]`; its estimators, which these reproduce exactly on the point estimate:

* score distribution (performance profile) at tau: the fraction of runs scoring strictly above
  tau, `mean(scores > tau)`;
* IQM: `scipy.stats.trim_mean(scores, 0.25, axis=None)`, over all runs of all tasks;
* mean: the mean over tasks of each task's mean (with equal seeds per map, the mean of all runs);
* median: the median over tasks of each task's mean;
* optimality gap: `gamma - mean(min(scores, gamma))` over all runs, i.e. the mean shortfall
  `max(gamma - score, 0)`;
* probability of improvement of X over Y: the mean over tasks of each task's
  `P(X > Y) + 0.5 P(X = Y)` (the Mann-Whitney U / (n m)).

The intervals are percentile bootstraps (as in `lakejax.stats.mean_ci`); each function says
what it resamples. rliable's default is the stratified bootstrap (seeds within each task, the
tasks fixed), `resample="seeds"` here where offered.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from lakejax.stats import _bootstrap
from lakejax.stats import _checks
from lakejax.stats._bootstrap import DEFAULT_NUM_RESAMPLES
from lakejax.stats.intervals import Interval
from lakejax.stats.intervals import iqm_ci
from lakejax.stats.intervals import mean_ci
from lakejax.stats.intervals import median_ci

__all__ = (
    "RESAMPLE",
    "ScoreAggregates",
    "aggregate_probability_of_improvement",
    "aggregate_scores",
    "normalized_scores",
    "optimality_gap",
    "performance_profile",
)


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
  s = _checks.check_numpy("scores", scores, min_ndim=1)
  opt = _checks.check_numpy("optimum", optimum, min_ndim=1)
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
  batch = max(1, min(num_maps, _bootstrap.MAX_BATCH_ELEMENTS // (num_resamples * n)))
  num_batches = -(-num_maps // batch)
  pad = num_batches * batch - num_maps
  hit = jnp.concatenate([hit, jnp.zeros((pad, n, num_taus), hit.dtype)]).reshape(
      num_batches, batch, n, num_taus)
  map_ids = jnp.arange(num_batches * batch).reshape(num_batches, batch)
  counts_of = jax.vmap(lambda m: _bootstrap.resample_counts(jax.random.fold_in(key, m),
                                                             num_resamples, n, hit.dtype))

  def add_batch(boot, args):
    ids, hit_b = args  # [B], [B, N, T]
    return boot + jnp.einsum("brn,bnt->rt", counts_of(ids), hit_b,
                             precision=jax.lax.Precision.HIGHEST), None

  boot, _ = jax.lax.scan(add_batch, jnp.zeros((num_resamples, num_taus), hit.dtype),
                         (map_ids, hit))
  return _bootstrap.quantiles(boot / (num_maps * n), level)


def performance_profile(scores, taus, resample: str = "maps", level: float = 0.95,
                        num_resamples: int = DEFAULT_NUM_RESAMPLES,
                        key: jax.Array | None = None) -> Interval:
  """Fraction of runs whose score is above `tau` (`> tau`), for each tau, with a bootstrap band.

  rliable's score distribution (performance profile), `mean(scores > tau)`: strictly above, so on
  scores of exact 0s and 1s the profile at tau = 0 is the fraction of runs that score at all
  and at tau = 1 it is 0 (no run beats the optimum). Every map has the same number of seeds, so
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
    taus: `[T]` thresholds; any finite values (a tau at or above every score gives 0, one below
      every score gives 1).
    resample: `"maps"` or `"seeds"`, as above.
    level, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` of shape `[T]`.
  """
  s = _checks.check_numpy("scores", scores, min_ndim=1)
  if s.ndim > 2:
    raise ValueError(f"scores must be [maps, seeds] or [runs], got shape {s.shape}")
  t = _checks.check_numpy("taus", taus, min_ndim=1)
  if t.ndim != 1:
    raise ValueError(f"taus must be [T], got shape {t.shape}")
  if resample not in RESAMPLE:
    raise ValueError(f"resample must be one of {RESAMPLE}, got {resample!r}")
  level = _checks.check_level(level)
  num_resamples = _checks.check_num_resamples(num_resamples)
  if s.ndim == 1:
    s, resample = s[:, None], "maps"  # each run its own map: runs resampled
  hit = s[:, :, None] > t[None, None, :]  # [M, N, T]
  if resample == "maps":
    return mean_ci(hit.mean(axis=1), level=level, num_resamples=num_resamples, key=key)
  hit = jnp.asarray(hit, jnp.result_type(float))
  low, high = _stratified_fraction_bootstrap(_bootstrap.key_or_default(key), hit, level,
                                             num_resamples)
  return Interval(hit.mean(axis=(0, 1)), low, high, level, "bootstrap")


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
  a = _checks.check_numpy("x", x, min_ndim=1)
  optimum = _checks.check_number("optimum", optimum)
  return mean_ci(np.maximum(optimum - a, 0.0), axis=axis, level=level, method=method,
                 num_resamples=num_resamples, key=key)


class ScoreAggregates(NamedTuple):
  """Aggregates of `[maps, seeds]` scores (rliable's set), each an `Interval` of shape `[]`.

  The point estimates are rliable's (see the module docstring). "Runs resampled": all
  maps x seeds runs with replacement as one sample; "maps resampled": the per-map means.

  Attributes:
    iqm: interquartile mean over all runs (maps x seeds), rliable's `aggregate_iqm`; runs
      resampled.
    mean: mean over all runs, which with equal seeds per map is rliable's `aggregate_mean` (the
      mean over maps of the per-map means); runs resampled.
    mean_over_maps: the same mean with maps resampled (the uncertainty of the mean score on a
      new map from the same distribution).
    median: median over maps of each map's mean over seeds, rliable's `aggregate_median`; maps
      resampled.
    median_of_runs: median over all runs (not rliable's: on scores of 0s and 1s it is 0 or 1);
      runs resampled.
    optimality_gap: mean over runs of `max(optimum - score, 0)`, rliable's
      `aggregate_optimality_gap`; runs resampled.
  """

  iqm: Interval
  mean: Interval
  mean_over_maps: Interval
  median: Interval
  median_of_runs: Interval
  optimality_gap: Interval

  def to_dict(self) -> dict:
    return {k: _checks.json_value(v) for k, v in self._asdict().items()}


def aggregate_scores(scores, optimum: float = 1.0, level: float = 0.95,
                     num_resamples: int = DEFAULT_NUM_RESAMPLES,
                     key: jax.Array | None = None) -> ScoreAggregates:
  """rliable's IQM, mean, median and optimality gap of `[maps, seeds]` scores, with CIs.

  Each is a public function of `lakejax.stats` on the flattened runs (`iqm_ci`, `mean_ci`,
  `median_ci`, `optimality_gap`) or on the per-map means (`mean_ci`, `median_ci`), all
  percentile bootstraps with the same `key` (so with `key=None` each equals that function's own
  default call).

  Args:
    scores: `[maps, seeds]`, e.g. `normalized_scores(...)`; a `[runs]` array is one map per run.
    optimum: the optimality gap's reference (1.0 for normalised scores).
    level, num_resamples, key: as in `mean_ci`.

  Returns:
    A `ScoreAggregates`.
  """
  s = _checks.check_numpy("scores", scores, min_ndim=1)
  if s.ndim > 2:
    raise ValueError(f"scores must be [maps, seeds] or [runs], got shape {s.shape}")
  optimum = _checks.check_number("optimum", optimum)
  runs = s.reshape(-1)
  per_map = s.mean(axis=1) if s.ndim == 2 else s
  kw = dict(level=level, num_resamples=num_resamples, key=key)
  return ScoreAggregates(iqm=iqm_ci(runs, **kw), mean=mean_ci(runs, **kw),
                         mean_over_maps=mean_ci(per_map, **kw), median=median_ci(per_map, **kw),
                         median_of_runs=median_ci(runs, **kw),
                         optimality_gap=optimality_gap(runs, optimum, **kw))


@functools.partial(jax.jit, static_argnames=("num_resamples",))
def _poi_over_maps_bootstrap(key, x, y, level, num_resamples):
  """`x: [M, n]`, `y: [M, m]` -> mean over maps of each map's P(X > Y) + 0.5 P(X = Y), with
  the seeds of x and of y resampled within each map (map m with `fold_in(key, m)`)."""
  num_maps, n = x.shape
  m = y.shape[1]

  def one_map(args):
    index, xm, ym = args
    key_x, key_y = jax.random.split(jax.random.fold_in(key, index))
    cx = _bootstrap.resample_counts(key_x, num_resamples, n, x.dtype)
    cy = _bootstrap.resample_counts(key_y, num_resamples, m, x.dtype)
    return _bootstrap.poi_column(xm, ym, cx, cy)

  batch_size = max(1, min(num_maps, _bootstrap.MAX_BATCH_ELEMENTS // (num_resamples * (n + m))))
  est, boot = jax.lax.map(one_map, (jnp.arange(num_maps), x, y), batch_size=batch_size)
  low, high = _bootstrap.quantiles(boot.mean(axis=0), level)
  return est.mean(), low, high


def aggregate_probability_of_improvement(x, y, level: float = 0.95,
                                         num_resamples: int = DEFAULT_NUM_RESAMPLES,
                                         key: jax.Array | None = None) -> Interval:
  """rliable's probability of improvement of X over Y over many maps, with an interval.

  The mean over maps of each map's `P(X > Y) + 0.5 P(X = Y)` (its Mann-Whitney U / (n m),
  `lakejax.stats.probability_of_improvement` of that map), for a random seed of X against a
  random seed of Y on the same map. Not the probability over the pooled runs: a map where both
  always fail counts 0.5, as does every other map. The interval is rliable's stratified
  bootstrap: within each map the seeds of X and of Y with replacement, independently, the maps
  fixed.

  Args:
    x: `[maps, n]` scores of X (e.g. `normalized_scores(...)`); a `[n]` array is one map.
    y: `[maps, m]` scores of Y on the same maps.
    level, num_resamples, key: as in `mean_ci`.

  Returns:
    `Interval` of shape `[]`.
  """
  x = _checks.check_numpy("x", x, min_ndim=1)
  y = _checks.check_numpy("y", y, min_ndim=1)
  x, y = (a[None] if a.ndim == 1 else a for a in (x, y))
  if x.ndim != 2 or y.ndim != 2 or x.shape[0] != y.shape[0]:
    raise ValueError(f"x and y must be [maps, seeds] with the same maps, got shapes {x.shape} "
                     f"and {y.shape}")
  level = _checks.check_level(level)
  num_resamples = _checks.check_num_resamples(num_resamples)
  dtype = jnp.result_type(float)
  est, low, high = _poi_over_maps_bootstrap(_bootstrap.key_or_default(key), jnp.asarray(x, dtype),
                                            jnp.asarray(y, dtype), level, num_resamples)
  return Interval(est, low, high, level, "bootstrap")
