"""Seeds sized by the question: confidence sequences, stopping rules and sample-size planning.

A fixed-n confidence interval (`lakejax.stats.mean_ci`) is valid only at a number of seeds chosen
before looking at the data. A study that adds seeds in batches and stops "when the interval is
narrow enough" or "when it excludes 0" looks many times; a fixed-n interval checked at every look
covers the mean less often than its level says (each look is one more chance to stop on a lucky
draw). A *confidence sequence* (CS) `(C_t)` is a sequence of intervals with

    P(mu in C_t for every t >= 1) >= level,

so the interval at a data-dependent stopping time `tau` covers the mean with probability at
least `level`, whatever rule chose `tau` ("valid at the stopping time").

Scores must lie in [0, 1] (per-seed final success rates, per-episode Bernoulli successes) and be
independent with a common mean `mu` (i.i.d. seeds suffice). Two CSs are implemented, both from
Waudby-Smith & Ramdas (2023), "Estimating means of bounded random variables by betting", JRSS-B:

* `method="betting"` (default, narrower): the hedged capital process
  `K_t(m) = max(K_t^+(m), K_t^-(m)) / 2` with `K_t^+-(m) = prod_{i<=t} (1 +- lambda_i^+-(m)
  (x_i - m))`, and `mu_hat_t = (1/2 + sum x) / (t + 1)`, `sigma2_t = (1/4 + sum (x_i -
  mu_hat_i)^2) / (t + 1)`. The bets are the paper's predictable plug-in `lambda_i =
  sqrt(2 log(2 / alpha) / (sigma2_{i-1} i log(1 + i)))`, truncated per side at a fraction `c`
  of the bound that keeps that side's capital nonnegative at m (as in the paper: `1 + lambda (x
  - m) >= 0` for every x in [0, 1] iff `-1 / (1 - m) <= lambda <= 1 / m`) and at a cap `B_i`:

      lambda_i^+(m) = min(lambda_i, B_i, c / m),  lambda_i^-(m) = min(lambda_i, B_i, c / (1 - m)),
      B_i = max(1/2, 1 / (32 v_{i-1})),  c = 0.9 (`BET_BOUND_FRACTION`),

  where `v_t = (1 + sum_{i<=t} (x_i - mu_hat_i)^2) / (t + 4)` is `sigma2_t` with its prior 1/4
  worth 4 seeds instead of 1, so that a short early run of equal scores does not raise the cap.

  At m = mu every factor is >= 1 - c > 0 with conditional mean 1, so `(K_t^+(mu) + K_t^-(mu)) / 2
  >= K_t(mu)` is a nonnegative martingale starting at 1, and by Ville's inequality `C_t = {m :
  K_t(m) < 1 / alpha}` is a CS. Each cap `b(m)` above has `m b(m)` nondecreasing and `(1 - m)
  b(m)` nonincreasing, which makes every factor nonincreasing in m for `K^+` and nondecreasing
  for `K^-`, so `C_t` is an interval; its ends are found on a grid of `grid_size + 1` values of
  m in [0, 1] and rounded outward to the grid (conservative by at most `1 / grid_size` at each
  end). Why two caps: near 0 (or 1) the upper (lower) end moves in only as fast as the bets
  near the bound allow: after n scores of 0, `K_n^-(m) <= (1 + lambda m)^n`, so the upper end
  is about `log(2 / alpha) / (lambda n)`: 0.0785 at n = 96 with bets capped at 1/2, 0.047 with
  the bets above (the exact Clopper-Pearson bound is 0.0377). With scores of high variance,
  though, the plug-in bets of the first few dozen seeds are far larger than the growth-optimal
  bet at the ends, and their losses stay in the capital: capping them at `c / m` and `c / (1 -
  m)` alone made the CS 22% wider at 1600 Bernoulli(0.744) seeds. `B_i` keeps the flat cap 1/2
  while the predictable variance estimate `v` is >= 1/16 (Bernoulli means in [0.07, 0.93]) and
  lets the bets rise to the bound as the scores concentrate (success rates near 0 or 1, paired
  differences that mostly cancel). The price: at Bernoulli means near 0.02 or 0.98 with a few
  hundred seeds the large early bets lose on the rare successes (1.03x the flat-cap width at
  400 seeds; docs/studies_precision.md has the widths across means). `bets="flat"` gives the flat
  cap `min(lambda_i, 1/2)` on both sides, for comparison.
* `method="eb"`: the predictable-plug-in empirical-Bernstein CS (their Theorem 2), in closed form:
  `sum(lambda_i x_i) / sum(lambda_i) +- (log(2 / alpha) + sum v_i psi(lambda_i)) / sum(lambda_i)`
  with `v_i = (x_i - mu_hat_{i-1})^2`, `psi(l) = -log(1 - l) - l` and the bets above truncated at
  `BET_TRUNCATION` = 1/2 (psi needs bets below 1). Cheaper (no grid), and wider than betting
  (17% at 1600 Bernoulli(0.744) seeds).

* `method="clt"`: the asymptotic confidence sequence of Waudby-Smith, Arbour, Sinha, Kennedy &
  Ramdas (2024), "Time-uniform central limit theory and asymptotic confidence sequences", Ann.
  Statist. (their Theorem 2.2, and Proposition 2.5 for martingale dependence): `mean_t +- s_t
  sqrt(2 (t rho^2 + 1) / (t^2 rho^2) log(sqrt(t rho^2 + 1) / alpha))`, with `s_t` the sample
  standard deviation of the first t scores and `rho^2 = (-2 log alpha + log(1 - 2 log alpha)) /
  n*` tuned for `n* = optimize_at` seeds (default `CLT_OPTIMIZE_AT`). For unbounded scores
  (the control-variate twins of `lakejax.stats.twins`, whose batches may carry a
  predictable `beta` each). Its coverage is asymptotic (exact as t grows, uniformly over time
  from then on), not guaranteed at every t like the two above; `benchmarks.sequential_precision`
  measures its miscoverage on twins of real runs. No running intersection (an early interval
  rests on a poor variance estimate); with one score the interval is the whole line.

The bets above spread the width over all t; `optimize_at=n*` sizes them for n* seeds instead,
which on Bernoulli(0.744) seeds brought the betting CS from 1.71x to 1.22x the fixed-n normal
width at 1600 seeds (docs/studies_precision.md has the measured costs and a recipe).

Both take the running intersection by default (`C_t` intersected with every earlier interval),
which keeps the guarantee and makes the ends monotone. If the running intersection is ever empty
(only possible on the miscoverage event) the returned `low` exceeds `high`.

Outputs are `Interval`s; `level` is the time-uniform coverage and `method` records the CS.
Validation raises `ValueError` naming the argument and its allowed range.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from lakejax.stats._checks import check_int
from lakejax.stats._checks import check_level
from lakejax.stats._checks import check_positive
from lakejax.stats._checks import check_scores
from lakejax.stats.intervals import Interval

__all__ = (
    "BETS",
    "BET_BOUND_FRACTION",
    "BET_TRUNCATION",
    "BOUNDED_METHODS",
    "CLT_OPTIMIZE_AT",
    "DEFAULT_GRID_SIZE",
    "Decision",
    "SEQUENCE_METHODS",
    "STOP_REASONS",
    "StopResult",
    "clt_margin",
    "confidence_sequence",
    "difference_sequence",
    "first_stop",
    "fixed_n_sequence",
    "stop_when",
    "stop_when_difference",
)

SEQUENCE_METHODS = ("betting", "eb", "clt")
# Methods whose scores must lie in [0, 1]; "clt" takes any finite scores.
BOUNDED_METHODS = ("betting", "eb")
# Seeds the "clt" sequence is tuned for when no `optimize_at` is given.
CLT_OPTIMIZE_AT = 256
# Flat cap of the bets while the scores look spread out (and of every EB bet).
BET_TRUNCATION = 0.5
# Fraction c of the bound 1/m (1/(1 - m)) that a betting CS's + (-) bets may reach at m: every
# capital factor stays >= 1 - c > 0.
BET_BOUND_FRACTION = 0.9
# Below this predictable variance estimate the betting cap rises above BET_TRUNCATION.
_SPREAD_VARIANCE = 1.0 / 16.0
# Seeds' worth of the prior variance 1/4 in that estimate.
_PRIOR_SEEDS = 4
# How a betting CS truncates its bets: "bounded" (up to c times the bound at m, the default) or
# "flat" (at BET_TRUNCATION on both sides).
BETS = ("bounded", "flat")
DEFAULT_GRID_SIZE = 2000
# The reasons a stopping rule gives, in the order of the integer codes of `first_stop`.
STOP_REASONS = ("continue", "target_met", "decided", "max_seeds")
# Elements of the [columns, grid] log capitals carried by one betting scan.
_MAX_BLOCK = 1 << 22


# ------------------------------------------------------------------------------------------------
# Validation (concrete inputs only; these functions are not meant to be traced)


def _method(method) -> str:
  if method not in SEQUENCE_METHODS:
    raise ValueError(f"method must be one of {SEQUENCE_METHODS}, got {method!r}")
  return method


def _bets_rule(bets) -> str:
  if bets not in BETS:
    raise ValueError(f"bets must be one of {BETS}, got {bets!r}")
  return bets


# ------------------------------------------------------------------------------------------------
# Confidence sequences


def _plugin_bets(x: np.ndarray, alpha: float, optimize_at: int | None = None):
  """Predictable plug-in bets for `x: [n, k]`: `(lambda, mu_hat_{t-1}, sigma2_{t-1})`, each
  `[n, k]`, lambda untruncated.

  `lambda_t` and `mu_hat_{t-1}` use only `x_1 .. x_{t-1}` (predictable), with the prior
  observation 1/2 (mean) and 1/4 (variance) so that the first bet is defined. `t log(1 + t)`
  spreads the width evenly over all t; `optimize_at` replaces it by a constant n*, which makes
  the CS tightest near n* seeds (still valid at every t: any predictable bets are). NumPy
  float64: running sums are cheap here and XLA's CPU cumsum over a long axis is not.
  """
  n = x.shape[0]
  t = np.arange(1, n + 1, dtype=np.float64)[:, None]
  mu = (0.5 + np.cumsum(x, axis=0)) / (t + 1.0)
  var = (0.25 + np.cumsum((x - mu) ** 2, axis=0)) / (t + 1.0)
  mu_prev = np.concatenate([np.full_like(x[:1], 0.5), mu[:-1]], axis=0)
  var_prev = np.concatenate([np.full_like(x[:1], 0.25), var[:-1]], axis=0)
  spread = t * np.log1p(t) if optimize_at is None else float(optimize_at)
  lam = np.sqrt(2.0 * math.log(2.0 / alpha) / (var_prev * spread))
  return lam, mu_prev, var_prev


def clt_margin(t, alpha: float, optimize_at: int | None = None) -> np.ndarray:
  """The `"clt"` sequence's half-width per unit standard deviation after `t` scores (`[...]`)."""
  n_star = CLT_OPTIMIZE_AT if optimize_at is None else optimize_at
  log_a = math.log(alpha)
  rho2 = (-2.0 * log_a + math.log(1.0 - 2.0 * log_a)) / float(n_star)
  t = np.asarray(t, np.float64)
  return np.sqrt(2.0 * (t * rho2 + 1.0) / (t * t * rho2) * np.log(np.sqrt(t * rho2 + 1.0) / alpha))


def _clt_ends(x: np.ndarray, alpha: float, optimize_at: int | None):
  """Asymptotic CS ends for `x: [n, k]` (any finite scores); infinite after one score."""
  n = x.shape[0]
  t = np.arange(1, n + 1, dtype=np.float64)[:, None]
  c = x - x[:1]  # shifted sums: no cancellation of large means
  s1, s2 = np.cumsum(c, axis=0), np.cumsum(c * c, axis=0)
  mean = s1 / t + x[:1]
  var = np.maximum(s2 - s1 * s1 / t, 0.0) / np.maximum(t - 1.0, 1.0)
  half = np.sqrt(var) * clt_margin(t, alpha, optimize_at)
  half = np.where(t > 1, half, np.inf)
  return mean - half, mean + half


def _eb_ends(x: np.ndarray, alpha: float, optimize_at: int | None):
  """PrPl-EB CS ends (no running intersection) for `x: [n, k]`."""
  lam, mu_prev, _ = _plugin_bets(x, alpha, optimize_at)
  lam = np.minimum(lam, BET_TRUNCATION)
  psi = -np.log1p(-lam) - lam
  sum_lam = np.cumsum(lam, axis=0)
  center = np.cumsum(lam * x, axis=0) / sum_lam
  margin = (math.log(2.0 / alpha) + np.cumsum((x - mu_prev) ** 2 * psi, axis=0)) / sum_lam
  return np.maximum(center - margin, 0.0), np.minimum(center + margin, 1.0)


def _side_caps(m, bounded: bool):
  """Caps `(b^+(m), b^-(m))` of the two sides' bets at the grid values `m: [G + 1]` (NumPy).

  `bounded`: `BET_BOUND_FRACTION` times the bound that keeps each side's capital nonnegative at
  m (`1 / m` for `K^+`, `1 / (1 - m)` for `K^-`; infinite at the end where the side cannot
  lose); otherwise no cap beyond the per-seed one. Both keep `m b(m)` nondecreasing and
  `(1 - m) b(m)` nonincreasing, so the capitals stay monotone in m.
  """
  m = np.asarray(m, np.float64)
  if not bounded:
    return np.full_like(m, np.inf), np.full_like(m, np.inf)
  with np.errstate(divide="ignore"):
    return BET_BOUND_FRACTION / m, BET_BOUND_FRACTION / (1.0 - m)


def _seed_caps(lam: np.ndarray, var_prev: np.ndarray, bounded: bool) -> np.ndarray:
  """The plug-in bets `[n, k]` truncated at the per-seed cap `B_t` (flat 1/2 if not bounded).

  `var_prev` is `sigma2_{t-1} = (1/4 + S_{t-1}) / t` (row t - 1); `B_t` uses `v_{t-1} = (1 +
  S_{t-1}) / (t + 3)`, the same sum with a prior of 1/4 worth 4 seeds.
  """
  if not bounded:
    return np.minimum(lam, BET_TRUNCATION)
  t = np.arange(1, lam.shape[0] + 1, dtype=np.float64)[:, None]
  v = (var_prev * t + 0.25 * (_PRIOR_SEEDS - 1)) / (t - 1 + _PRIOR_SEEDS)
  cap = np.maximum(BET_TRUNCATION, BET_TRUNCATION * _SPREAD_VARIANCE / v)
  return np.minimum(lam, cap)


@functools.partial(jax.jit, static_argnames=("alpha", "grid_size", "bounded"))
def _betting_counts(x, lam, alpha, grid_size, bounded):
  """Grid points rejected from below and above after each prefix, for `x, lam: [n, k]`.

  With `theta = 1/2`, m is rejected at t when `log K_t^+(m) >= log(2 / alpha)` or the same for
  `K^-`. `K^+` rejects an initial run of grid points (it decreases in m) and `K^-` a final run, so
  counting the rejected points gives the ends. One scan over seeds carries the `[k, grid]` log
  capitals, so memory does not grow with n. `lam` is already truncated per seed; the bets at m
  are `min(lam, b^+-(m))` (`_side_caps`).
  """
  threshold = math.log(2.0 / alpha)
  m_np = np.arange(grid_size + 1, dtype=np.float64) / grid_size
  cap_plus, cap_minus = (jnp.asarray(c, x.dtype) for c in _side_caps(m_np, bounded))
  m = jnp.asarray(m_np, x.dtype)

  def step(carry, xl):
    log_plus, log_minus = carry  # [k, G + 1]
    xt, lt = xl  # [k]
    d = xt[:, None] - m[None, :]
    log_plus = log_plus + jnp.log1p(jnp.minimum(lt[:, None], cap_plus[None, :]) * d)
    log_minus = log_minus + jnp.log1p(-jnp.minimum(lt[:, None], cap_minus[None, :]) * d)
    counts = ((log_plus >= threshold).sum(axis=1, dtype=jnp.int32),
              (log_minus >= threshold).sum(axis=1, dtype=jnp.int32))
    return (log_plus, log_minus), counts

  zeros = jnp.zeros((x.shape[1], grid_size + 1), x.dtype)
  _, (lo_count, hi_count) = jax.lax.scan(step, (zeros, zeros), (x, lam))
  return lo_count, hi_count


def _betting_ends(x: np.ndarray, alpha: float, grid_size: int, optimize_at: int | None,
                  bets: str = "bounded"):
  lam, _, var_prev = _plugin_bets(x, alpha, optimize_at)
  bounded = bets == "bounded"
  lam = _seed_caps(lam, var_prev, bounded)
  n, k = x.shape
  # Pad seeds to a power of two with zero bets (factors of exactly 1), so that a harness
  # calling after every batch compiles the scan about log2(n) times rather than once per look;
  # a last partial block of columns is padded to the block size for the same reason.
  rows = max(64, 1 << (n - 1).bit_length())
  block = max(1, _MAX_BLOCK // (grid_size + 1))  # Columns per scan, bounding the carried state.
  cols = k if k <= block else -(-k // block) * block
  xp = np.zeros((rows, cols))
  lp = np.zeros((rows, cols))
  xp[:n, :k], lp[:n, :k] = x, lam
  f = jnp.result_type(float)
  lows, highs = [], []
  for j in range(0, cols, block):
    lo_count, hi_count = _betting_counts(jnp.asarray(xp[:, j:j + block], f),
                                         jnp.asarray(lp[:, j:j + block], f), alpha, grid_size,
                                         bounded)
    lo_count, hi_count = np.asarray(lo_count)[:n], np.asarray(hi_count)[:n]
    # The end lies between the last rejected and the first accepted grid point: report the
    # rejected one (outward rounding keeps the guarantee).
    lows.append(np.maximum(lo_count - 1, 0) / grid_size)
    highs.append(np.minimum(grid_size - hi_count + 1, grid_size) / grid_size)
  return np.concatenate(lows, axis=1)[:, :k], np.concatenate(highs, axis=1)[:, :k]


def confidence_sequence(x, level: float = 0.95, method: str = "betting",
                        running_intersection: bool = True, grid_size: int = DEFAULT_GRID_SIZE,
                        optimize_at: int | None = None, bets: str = "bounded") -> Interval:
  """Time-uniform confidence sequence for the mean of scores in [0, 1] (any finite scores with
  `method="clt"`), after every prefix.

  Args:
    x: `[n, ...]` scores in [0, 1] in the order they arrived (seeds first); extra axes are
      independent streams (e.g. `[n, repetitions]` in a simulation).
    level: time-uniform coverage in (0, 1): with probability >= level every interval of the
      sequence covers the mean, so the one at any stopping time does.
    method: `"betting"` (hedged capital, narrower), `"eb"` (empirical Bernstein, closed form)
      or `"clt"` (asymptotic, for unbounded scores; see the module docstring).
    running_intersection: intersect each interval with all earlier ones (valid, monotone ends);
      ignored by `"clt"`.
    grid_size: grid intervals of m in [0, 1] for `"betting"` (ends rounded outward to it);
      ignored by `"eb"`.
    optimize_at: None (bets `~ 1 / sqrt(t log t)`, width spread over all t) or a number of
      seeds n* where the study expects to stop (e.g. from `seeds_for_halfwidth`): the bets are
      tuned for n*, so the CS is narrowest near n* and wider far from it. Valid at every t
      either way; choose it before seeing the data.
    bets: truncation of the `"betting"` bets, one of `BETS`: `"bounded"` (up to
      `BET_BOUND_FRACTION` of the bound at m once the scores concentrate: narrower near 0 and 1)
      or `"flat"` (at `BET_TRUNCATION`); ignored by `"eb"`.

  Returns:
    `Interval` with fields `[n, ...]`: row `t - 1` is the interval after the first `t`
    scores; `estimate` is the running sample mean.
  """
  method = _method(method)
  a = check_scores("x", x) if method in BOUNDED_METHODS else _check_finite("x", x)
  level = check_level(level)
  bets = _bets_rule(bets)
  grid_size = check_int("grid_size", grid_size, minimum=2)
  if optimize_at is not None:
    optimize_at = check_int("optimize_at", optimize_at, 1)
  alpha = 1.0 - level
  n, rest = a.shape[0], a.shape[1:]
  cols = a.reshape(n, -1)
  if method == "clt":
    low, high = _clt_ends(cols, alpha, optimize_at)
    running_intersection = False
  elif method == "eb":
    low, high = _eb_ends(cols, alpha, optimize_at)
  else:
    low, high = _betting_ends(cols, alpha, grid_size, optimize_at, bets)
  if running_intersection:
    low = np.maximum.accumulate(low, axis=0)
    high = np.minimum.accumulate(high, axis=0)
  est = np.cumsum(cols, axis=0) / np.arange(1, n + 1)[:, None]
  shape = (n,) + rest
  f = jnp.result_type(float)
  return Interval(jnp.asarray(est.reshape(shape), f), jnp.asarray(low.reshape(shape), f),
                        jnp.asarray(high.reshape(shape), f), level, method)


def _check_finite(name: str, x) -> np.ndarray:
  a = np.asarray(x, dtype=np.float64)
  if a.ndim < 1 or a.shape[0] == 0:
    raise ValueError(f"{name} must be non-empty with seeds first, got shape {a.shape}")
  if not np.isfinite(a).all():
    raise ValueError(f"{name} must be finite numbers")
  return a


def fixed_n_sequence(x, level: float = 0.95) -> Interval:
  """The fixed-n normal interval `mean +- z s / sqrt(t)` after every prefix, for comparison.

  Each row is `lakejax.stats.mean_ci(x[:t], method="normal")`. It is NOT valid at a data-dependent
  stopping time: checking it after every batch and stopping when it looks good is the "peeking"
  that the confidence sequences above fix. One score gives a zero-width interval.

  Args:
    x: `[n, ...]` numbers (seeds first); not restricted to [0, 1].
    level: nominal fixed-n coverage in (0, 1).

  Returns:
    `Interval` with fields `[n, ...]`, method `"normal"`.
  """
  a = _check_finite("x", x)
  level = check_level(level)
  n = a.shape[0]
  t = np.arange(1, n + 1, dtype=np.float64).reshape((n,) + (1,) * (a.ndim - 1))
  # Shifted sums keep the running variance accurate (no cancellation of large means).
  c = a - a[:1]
  s1, s2 = np.cumsum(c, axis=0), np.cumsum(c * c, axis=0)
  mean = s1 / t + a[:1]
  var = np.maximum(s2 - s1 * s1 / t, 0.0) / np.maximum(t - 1.0, 1.0)
  import scipy.stats  # lazy: about 1 s to import
  half = scipy.stats.norm.ppf((1.0 + level) / 2.0) * np.sqrt(var / t)
  f = jnp.result_type(float)
  return Interval(jnp.asarray(mean, f), jnp.asarray(mean - half, f),
                        jnp.asarray(mean + half, f), level, "normal")


def difference_sequence(x, y, level: float = 0.95, method: str = "betting",
                        paired: bool = False, running_intersection: bool = True,
                        grid_size: int = DEFAULT_GRID_SIZE,
                        optimize_at: int | None = None, bets: str = "bounded") -> Interval:
  """Confidence sequence for `mean(x) - mean(y)`, two arms observed in step (prefix t of each).

  Independent arms (`paired=False`): a CS for each arm at level `1 - (1 - level) / 2` and the
  difference interval `[low_x - high_y, high_x - low_y]` (a union bound: both arm CSs hold at all
  times with probability >= level). Conservative: it ignores that both arms rarely err at once,
  so it is wider than needed, never narrower.

  Paired arms (`paired=True`, seed i of x and of y share randomness, e.g. the same map or env
  keys): a CS at `level` for the mean of `(x_i - y_i + 1) / 2` in [0, 1], mapped back to the
  difference. Narrower when the pairing removes shared noise; also valid for independent pairs.
  A bet `lambda` on `(x - y + 1) / 2 - m` is a bet `lambda / 2` on `d - (2 m - 1)` for `d = x -
  y` in [-1, 1], so the betting bound `c / m`, `c / (1 - m)` is the difference's own: `1 + l (d
  - m_d) >= 0` for every d in [-1, 1] iff `-1 / (1 - m_d) <= l <= 1 / (1 + m_d)`. Arms that
  rarely differ (both near 0 or both near 1) concentrate `d` at 0, and their bets rise to it.

  With `method="clt"` (any finite scores), paired arms get the asymptotic sequence of the
  per-seed differences themselves.

  Args:
    x: `[n, ...]` scores in [0, 1] of arm X; y: `[n, ...]` of arm Y, same shape.
    level, method, running_intersection, grid_size, optimize_at, bets: as in
      `confidence_sequence`.

  Returns:
    `Interval` with fields `[n, ...]`, estimate the running difference of means.
  """
  method = _method(method)
  check = check_scores if method in BOUNDED_METHODS else _check_finite
  a = check("x", x)
  b = check("y", y)
  if a.shape != b.shape:
    raise ValueError(f"x and y must have the same shape (arms observed in step), got {a.shape} "
                     f"and {b.shape}")
  level = check_level(level)
  kw = dict(method=method, running_intersection=running_intersection, grid_size=grid_size,
            optimize_at=optimize_at, bets=bets)
  if paired and method == "clt":
    return confidence_sequence(a - b, level=level, **kw)
  if paired:
    cs = confidence_sequence((a - b + 1.0) / 2.0, level=level, **kw)
    return Interval(2.0 * cs.estimate - 1.0, 2.0 * cs.low - 1.0, 2.0 * cs.high - 1.0,
                          level, cs.method)
  arm_level = 1.0 - (1.0 - level) / 2.0
  cx = confidence_sequence(a, level=arm_level, **kw)
  cy = confidence_sequence(b, level=arm_level, **kw)
  return Interval(cx.estimate - cy.estimate, cx.low - cy.high, cx.high - cy.low, level,
                        cx.method)


# ------------------------------------------------------------------------------------------------
# Stopping rules


class Decision(NamedTuple):
  """What a stopping rule says about the data so far.

  Attributes:
    reason: one of `STOP_REASONS`: `"decided"` (the interval excludes `null`), `"target_met"` (its
      half-width is <= the target), `"max_seeds"` (the budget is spent), or `"continue"`.
    stop: `reason != "continue"`.
    n: seeds seen.
    next_n: seeds to have at the next look (`min(n + batch, max_seeds)`; `n` when stopping).
    interval: the CS after the `n` seeds (scalar fields), the one to report when stopping.
  """

  reason: str
  stop: bool
  n: int
  next_n: int
  interval: Interval


def _rule_code(low, high, n, halfwidth, null, max_seeds):
  """Integer reason (index into STOP_REASONS): decided > target_met > max_seeds > continue."""
  code = np.zeros(np.shape(low), np.int32)
  if max_seeds is not None:
    code = np.where(n >= max_seeds, 3, code)
  if halfwidth is not None:
    code = np.where((high - low) / 2.0 <= halfwidth, 1, code)
  if null is not None:
    code = np.where((low > null) | (high < null), 2, code)
  return code


def _check_rule(halfwidth, null, batch, max_seeds):
  halfwidth = check_positive("halfwidth", halfwidth, allow_none=True)
  if null is not None:
    try:
      null = float(null)
    except (TypeError, ValueError):
      raise ValueError(f"null must be a number or None, got {null!r}") from None
  batch = check_int("batch", batch, 1)
  if max_seeds is not None:
    max_seeds = check_int("max_seeds", max_seeds, 1)
  if halfwidth is None and null is None and max_seeds is None:
    raise ValueError("give at least one of halfwidth, null or max_seeds, or the rule never stops")
  return halfwidth, null, batch, max_seeds


def _decide(cs: Interval, n, halfwidth, null, batch, max_seeds) -> Decision:
  if max_seeds is not None and n > max_seeds:
    raise ValueError(f"got {n} seeds, more than max_seeds={max_seeds}")
  last = Interval(cs.estimate[-1], cs.low[-1], cs.high[-1], cs.level, cs.method)
  code = int(_rule_code(float(last.low), float(last.high), n, halfwidth, null, max_seeds))
  reason = STOP_REASONS[code]
  stop = code != 0
  next_n = n if stop else (n + batch if max_seeds is None else min(n + batch, max_seeds))
  return Decision(reason, stop, n, next_n, last)


def stop_when(x, halfwidth: float | None = None, null: float | None = None, batch: int = 16,
              max_seeds: int | None = None, level: float = 0.95, method: str = "betting",
              grid_size: int = DEFAULT_GRID_SIZE, optimize_at: int | None = None) -> Decision:
  """Stopping rule for one arm, for a harness that adds seeds in batches and asks after each.

  Stops with `"decided"` when the CS excludes `null` (e.g. the DP optimum, to ask "is this agent
  below the optimum?"), `"target_met"` when the CS half-width `(high - low) / 2 <= halfwidth`,
  `"max_seeds"` at the budget. The CS is valid at whatever time this rule stops, and `batch` only
  sets how often it looks (checking more often costs nothing in validity, only compute).

  Args:
    x: `[n]` scores in [0, 1] seen so far, in arrival order (the same order every call).
    halfwidth: precision target (same units as x), or None.
    null: a value whose exclusion answers the question, or None.
    batch: seeds added per look (sets `next_n`).
    max_seeds: budget, or None for no budget.
    level, method, grid_size, optimize_at: as in `confidence_sequence` (fix them before the
      study starts: the rule must see the same CS at every look).

  Returns:
    `Decision`.
  """
  halfwidth, null, batch, max_seeds = _check_rule(halfwidth, null, batch, max_seeds)
  a = check_scores("x", x) if _method(method) in BOUNDED_METHODS else _check_finite("x", x)
  if a.ndim != 1:
    raise ValueError(f"x must be 1-D [n] (one arm), got shape {a.shape}")
  cs = confidence_sequence(a, level=level, method=method, grid_size=grid_size,
                           optimize_at=optimize_at)
  return _decide(cs, a.shape[0], halfwidth, null, batch, max_seeds)


def stop_when_difference(x, y, halfwidth: float | None = None, null: float | None = 0.0,
                         batch: int = 16, max_seeds: int | None = None, level: float = 0.95,
                         method: str = "betting", paired: bool = False,
                         grid_size: int = DEFAULT_GRID_SIZE,
                         optimize_at: int | None = None) -> Decision:
  """Stopping rule for comparing two arms seeded in step: stop when the CS of `mean(x) -
  mean(y)` excludes `null` (0: one arm is better, `"decided"`) or its half-width is <=
  `halfwidth` (the difference is pinned down, e.g. to within +-delta: `"target_met"`).

  Args:
    x, y: `[n]` scores in [0, 1] of the two arms (seed i of each added at the same look).
    halfwidth, null, batch, max_seeds, level, method, grid_size, optimize_at: as in
      `stop_when`.
    paired: as in `difference_sequence`.

  Returns:
    `Decision` whose interval is the difference CS.
  """
  halfwidth, null, batch, max_seeds = _check_rule(halfwidth, null, batch, max_seeds)
  check = check_scores if _method(method) in BOUNDED_METHODS else _check_finite
  a, b = check("x", x), check("y", y)
  if a.ndim != 1 or a.shape != b.shape:
    raise ValueError(f"x and y must be 1-D [n] of one length, got {a.shape} and {b.shape}")
  cs = difference_sequence(a, b, level=level, method=method, paired=paired, grid_size=grid_size,
                           optimize_at=optimize_at)
  return _decide(cs, a.shape[0], halfwidth, null, batch, max_seeds)


class StopResult(NamedTuple):
  """Where a stopping rule stops on whole sequences of intervals (e.g. simulated studies).

  Attributes:
    n: `[...]` int, seeds at the stop.
    reason: `[...]` int, index into `STOP_REASONS` (never 0: a sequence that never fires stops at
      its last row with `"max_seeds"`).
    interval: `Interval` with fields `[...]`: the sequence's row at the stop.
  """

  n: np.ndarray
  reason: np.ndarray
  interval: Interval


def first_stop(seq: Interval, halfwidth: float | None = None, null: float | None = None,
               batch: int = 16) -> StopResult:
  """Applies the batched rule of `stop_when` to sequences of intervals, all looks at once.

  The rule looks after `batch, 2 batch, ...` seeds and after the last row (the budget), and stops
  at the first look where it fires. Used to simulate many studies in one call; pass any interval
  sequence (a `confidence_sequence`, or a `fixed_n_sequence` to see what peeking does).

  Args:
    seq: `Interval` with fields `[n, ...]` (row t - 1 after t seeds); n is the budget.
    halfwidth, null, batch: as in `stop_when`.

  Returns:
    `StopResult` with the shape of `seq` without its first axis.
  """
  low, high, est = (np.asarray(v, np.float64) for v in (seq.low, seq.high, seq.estimate))
  if low.ndim < 1:
    raise ValueError(f"seq must have a seeds axis first, got shape {low.shape}")
  n = low.shape[0]
  halfwidth, null, batch, _ = _check_rule(halfwidth, null, batch, n)
  t = np.arange(1, n + 1).reshape((n,) + (1,) * (low.ndim - 1))
  looks = (t % batch == 0) | (t == n)
  fire = (_rule_code(low, high, t, halfwidth, null, n) > 0) & looks
  idx = np.argmax(fire, axis=0)  # The last row always fires (max_seeds), so argmax finds one.
  take = lambda v: np.take_along_axis(v, idx[None], axis=0)[0]
  code = take(_rule_code(low, high, t, halfwidth, null, n))
  f = jnp.result_type(float)
  interval = Interval(jnp.asarray(take(est), f), jnp.asarray(take(low), f),
                            jnp.asarray(take(high), f), seq.level, seq.method)
  return StopResult(idx + 1, code, interval)


# ------------------------------------------------------------------------------------------------
# Planning
