"""Planning a study's seeds from a pilot: the seeds a half-width needs, and the seeds a
difference needs for a given power (Colas, Sigaud & Oudeyer 2018, "How many random seeds?").

Both plan a study of fixed n. A confidence sequence (`lakejax.stats.sequential`) is wider at the
same n, so a study that stops on it at the same half-width runs longer (measured in the docs'
"seeds by precision" page).
"""

from __future__ import annotations

import math

import jax
import numpy as np

from lakejax.stats._checks import check_fraction
from lakejax.stats._checks import check_int
from lakejax.stats._checks import check_level
from lakejax.stats._checks import check_positive
from lakejax.stats._checks import check_scores

__all__ = ("seeds_for_difference", "seeds_for_halfwidth")


def seeds_for_halfwidth(pilot, halfwidth: float, level: float = 0.95,
                        bound: str = "normal") -> int:
  """Seeds for a fixed-n normal interval of half-width `halfwidth`: `ceil((z sd / h)^2)`.

  `bound="normal"` takes `sd` from the pilot (ddof=1) and assumes the normal approximation of
  the mean holds at the returned n and that the pilot's spread is the real one (a small pilot
  underestimates it about half the time: the half-width misses the target by the ratio of the
  two sds). `bound="bounded"` uses the largest standard deviation of scores in [0, 1], 1/2 (a
  Bernoulli(1/2)), so the half-width is at most the target whatever the distribution (up to the
  normal approximation); the pilot is then only checked to lie in [0, 1].

  This plans a fixed-n study. A confidence sequence is wider at the same n (see
  docs/studies_precision.md), so a sequential study stopping at this half-width runs longer.

  Args:
    pilot: `[m]` pilot scores (m >= 2 for "normal").
    halfwidth: target half-width > 0, in the units of the scores.
    level: coverage in (0, 1).
    bound: `"normal"` or `"bounded"`.

  Returns:
    Seeds n >= 2.
  """
  halfwidth = check_positive("halfwidth", halfwidth)
  level = check_level(level)
  import scipy.stats  # lazy: about 1 s to import
  z = scipy.stats.norm.ppf((1.0 + level) / 2.0)
  if bound == "normal":
    p = np.asarray(pilot, np.float64).reshape(-1)
    if p.size < 2 or not np.isfinite(p).all():
      raise ValueError(f"pilot must hold >= 2 finite scores, got {p.size}")
    sd = float(np.std(p, ddof=1))
    if sd == 0.0:
      raise ValueError("pilot has no spread (all scores equal), so it says nothing about the "
                       "seeds needed; use a larger pilot or bound='bounded'")
  elif bound == "bounded":
    check_scores("pilot", pilot)
    sd = 0.5
  else:
    raise ValueError(f"bound must be one of ('normal', 'bounded'), got {bound!r}")
  return max(2, math.ceil((z * sd / halfwidth) ** 2 - 1e-9))


def _pilot(name: str, v) -> np.ndarray:
  p = np.asarray(v, np.float64).reshape(-1)
  if p.size < 2 or not np.isfinite(p).all():
    raise ValueError(f"{name} must hold >= 2 finite scores, got {p.size}")
  return p


def _welch_reject(mx, vx, my, vy, n, alpha):
  """Two-sided Welch t-test at `alpha` with n seeds per arm (arrays of sample moments).

  Resamples without spread (e.g. all successes at small n) reject iff their means differ.
  """
  se2 = (vx + vy) / n
  spread = se2 > 0
  safe = np.where(spread, se2, 1.0)
  df = safe ** 2 / np.maximum(((vx / n) ** 2 + (vy / n) ** 2) / (n - 1), 1e-300)
  t = np.abs(mx - my) / np.sqrt(safe)
  import scipy.stats  # lazy: about 1 s to import
  crit = scipy.stats.t.ppf(1.0 - alpha / 2.0, np.maximum(df, 1.0))
  return np.where(spread, t > crit, mx != my)


def seeds_for_difference(pilot_x, pilot_y, delta: float, power: float = 0.8,
                         alpha: float = 0.05, test: str = "welch",
                         num_simulations: int = 2000, max_seeds: int = 100_000,
                         key: jax.Array | None = None) -> int:
  """Seeds per arm for a two-sided test at `alpha` to detect a difference of means `delta`.

  Colas, Sigaud & Oudeyer (2018), "How many random seeds?": with pilot variances `s_x^2`,
  `s_y^2`, `n = (s_x^2 + s_y^2) (t_{1 - alpha/2, nu} + t_{power, nu})^2 / delta^2`, iterated on
  the degrees of freedom nu (starting from the normal quantiles) until n is stable:

  * `test="welch"`: Welch's nu for equal n, `(n - 1) (s_x^2 + s_y^2)^2 / (s_x^4 + s_y^4)`;
  * `test="t"`: Student's pooled t-test, `nu = 2 n - 2`;
  * `test="bootstrap"`: no formula: the pilots, shifted so their means differ by `delta`, are
    resampled (`num_simulations` experiments of n seeds per arm) and the Welch test's rejection
    rate is the power; the smallest n with simulated power >= `power` is found by doubling then
    bisection. Keeps the pilots' shape (skew, mass at 0 and 1) instead of assuming normality;
    reproducible with `key` (default `PRNGKey(0)`).

  The formulas ignore the far tail and assume normal means (CLT) and pilot variances equal to
  the real ones; a small pilot's variance is itself noisy.

  Args:
    pilot_x, pilot_y: `[m]` pilot scores of each arm (m >= 2).
    delta: difference of means to detect, > 0 (units of the scores).
    power: target power in (0, 1).
    alpha: two-sided test level in (0, 1).
    test: `"welch"`, `"t"` or `"bootstrap"`.
    num_simulations: simulated experiments per candidate n (`"bootstrap"`).
    max_seeds: the search's upper end (`"bootstrap"`); ValueError if not enough.
    key: JAX PRNG key for `"bootstrap"`.

  Returns:
    Seeds per arm n >= 2.
  """
  px, py = _pilot("pilot_x", pilot_x), _pilot("pilot_y", pilot_y)
  delta = check_positive("delta", delta)
  power = check_fraction("power", power)
  alpha = check_fraction("alpha", alpha)
  vx, vy = float(np.var(px, ddof=1)), float(np.var(py, ddof=1))
  if vx + vy == 0.0:
    raise ValueError("pilot_x and pilot_y have no spread (all scores equal); use larger pilots")
  if test in ("welch", "t"):
    n = None
    import scipy.stats  # lazy: about 1 s to import
    seen = set()
    for _ in range(100):
      if n is None:
        q = scipy.stats.norm.ppf(1.0 - alpha / 2.0) + scipy.stats.norm.ppf(power)
      else:
        if test == "welch":
          nu = (n - 1) * (vx + vy) ** 2 / (vx ** 2 + vy ** 2)
        else:
          nu = 2 * n - 2
        q = scipy.stats.t.ppf(1.0 - alpha / 2.0, nu) + scipy.stats.t.ppf(power, nu)
      new = max(2, math.ceil((vx + vy) * q ** 2 / delta ** 2 - 1e-9))
      if new == n or new in seen:  # Converged, or cycling between neighbours: take the larger.
        return max(new, n)
      seen.add(new)
      n = new
    return n
  if test != "bootstrap":
    raise ValueError(f"test must be one of ('welch', 't', 'bootstrap'), got {test!r}")
  num_simulations = check_int("num_simulations", num_simulations, 1)
  max_seeds = check_int("max_seeds", max_seeds, minimum=2)
  key = jax.random.PRNGKey(0) if key is None else key
  py = py - py.mean() + px.mean() - delta  # Means differ by exactly delta; shapes kept.

  # One NumPy generator per candidate n, seeded from the key: reproducible, and NumPy draws
  # arrays of a new shape without a compile per n.
  seed = int(jax.random.randint(key, (), 0, np.iinfo(np.int32).max))

  def simulated_power(n):
    rng = np.random.default_rng([seed, n])
    sx = px[rng.integers(0, px.size, (num_simulations, n))]
    sy = py[rng.integers(0, py.size, (num_simulations, n))]
    reject = _welch_reject(sx.mean(1), sx.var(1, ddof=1), sy.mean(1), sy.var(1, ddof=1), n,
                           alpha)
    return float(reject.mean())

  lo, hi = 1, 2  # Invariant: power(lo) < target (n = 1 has no test), power(hi) unknown.
  while simulated_power(hi) < power:
    lo, hi = hi, 2 * hi
    if lo >= max_seeds:
      raise ValueError(f"power {power} needs more than max_seeds={max_seeds} seeds per arm")
    hi = min(hi, max_seeds)
  while hi - lo > 1:
    mid = (lo + hi) // 2
    if simulated_power(mid) >= power:
      hi = mid
    else:
      lo = mid
  return hi
