"""Learning curves over seeds: smoothing, tails, when a threshold is reached, regret, policies.

Curves are `[seeds, windows]` arrays (the runner's window means); every function works per seed
first and aggregates over seeds last, so bands are taken across seeds of smoothed curves.
Intervals are `lakejax.stats.Interval`s (percentile bootstrap over seeds by default, as in
`mean_ci`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from lakejax.stats import _bootstrap
from lakejax.stats import _checks
from lakejax.stats._bootstrap import DEFAULT_NUM_RESAMPLES
from lakejax.stats.intervals import Interval
from lakejax.stats.intervals import mean_ci

__all__ = (
    "ThresholdResult",
    "cumulative_regret",
    "episodes_to_threshold",
    "modal_policy",
    "smooth",
    "tail_mean",
)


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
    return {k: _checks.json_value(v) for k, v in self._asdict().items()}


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
  curves = _checks.check_array("curves", curves, min_ndim=2)
  if curves.ndim != 2:
    raise ValueError(f"curves must be [seeds, windows], got shape {curves.shape}")
  num_seeds, num_windows = curves.shape
  threshold = _checks.check_array("threshold", threshold)
  if threshold.ndim > 1 or (threshold.ndim == 1 and threshold.shape[0] != num_seeds):
    raise ValueError(f"threshold must be a number or [seeds] = [{num_seeds}], got shape "
                     f"{threshold.shape}")
  if (episodes_per_window is None) == (episodes is None):
    raise ValueError("give exactly one of episodes_per_window and episodes")
  if episodes is None:
    episodes_per_window = _checks.check_int("episodes_per_window", episodes_per_window, 1)
    episodes = (np.arange(num_windows) + 1) * episodes_per_window
  else:
    episodes = np.asarray(_checks.check_array("episodes", episodes, min_ndim=1))
    if episodes.shape != (num_windows,):
      raise ValueError(f"episodes must be [windows] = [{num_windows}], got shape {episodes.shape}")
  episodes = jnp.asarray(episodes, curves.dtype)
  level = _checks.check_level(level)
  num_resamples = _checks.check_num_resamples(num_resamples)

  hit = curves >= jnp.reshape(threshold, (-1, 1))
  reached = hit.any(axis=1)
  window = jnp.where(reached, jnp.argmax(hit, axis=1), -1).astype(jnp.int32)
  first = episodes[jnp.maximum(window, 0)]
  per_seed = jnp.where(reached, first, jnp.nan)
  # Never-reached seeds rank after every finite value: a huge sentinel, mapped back to +inf.
  # Any median or quantile that interpolates with the sentinel exceeds the last episode count.
  sentinel = jnp.asarray(1e30, curves.dtype)
  censored = jnp.where(reached, first, sentinel)
  est, low, high = _bootstrap.columns_bootstrap(_bootstrap.key_or_default(key), censored[:, None],
                                                level, jnp.median, num_resamples)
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
  _checks.check_int("window", window, 1)
  a = _checks.check_numpy("curves", curves, min_ndim=1)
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
  a = _checks.check_numpy("curves", curves, min_ndim=1)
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
  x = _checks.check_numpy("regret", regret, min_ndim=2)
  if x.ndim != 2:
    raise ValueError(f"regret must be [seeds, windows], got shape {x.shape}")
  episodes_per_window = _checks.check_int("episodes_per_window", episodes_per_window, 1)
  total = np.cumsum(x.astype(np.float64), axis=1) * episodes_per_window
  return mean_ci(total.astype(np.float32), axis=0, level=level, method=method,
                 num_resamples=num_resamples, key=key)
