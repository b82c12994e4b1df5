"""Control-variate twins of success scores, from the exact decision gaps of a known model.

On a known model every real decision has an exact loss, `gap_t = V*_t(s_t) - Q*_t(s_t, a_t) >=
0`, and the performance difference identity gives, for any policy (adaptive or not) and every
episode,

    Y = V*_0(s_0) - sum_t gap_t + sum_t M_t,   M_t = r_t + V*_{t+1}(s_{t+1}) - Q*_t(s_t, a_t),

where `Y` is the episode's success and `E[M_t | past] = 0`. Averaged over a seed's episodes,
with `V*` the start distribution's optimum (its difference from `V*_0(s_0)` has mean zero too):

* `z = V* - mean gap` is the *gap score*: the same mean as `Y`, without the slip noise;
* `c = Y - z` is the *control variate*: mean zero for any policy;
* `Y - beta c` is the *twin* of `Y`: the same mean for every fixed `beta`, and the smallest
  variance at `beta = Cov(Y, c) / Var(c)`. `beta = 1` gives `z`; `beta = 0` gives `Y`.

`runner.advance` records `decision_gap`, the per-window mean of each episode's summed gaps, so a
twin is linear in the window means like the raw score. A fitted `beta` over the same seeds makes
the twin's sample variance at most the raw score's (least squares); `variance_ratio` reports
`Var(Y) / Var(twin)`. For a valid interval at a data-dependent stopping time, `predictable_twin`
fits the `beta` of each batch of seeds on the earlier batches only (`beta = 1` for the first), so
that the twins stay a martingale difference sequence around the common mean; twins are not
bounded in [0, 1], so their sequences are the asymptotic (time-uniform CLT) confidence sequences
of `lakejax.stats.sequential` (`method="clt"`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = (
    "control_variate",
    "fitted_beta",
    "gap_score",
    "predictable_twin",
    "twin",
    "variance_ratio",
)


def gap_score(decision_gap, optimum) -> np.ndarray:
  """`V* - decision_gap`: per-seed mean success estimated from the exact decision gaps.

  Args:
    decision_gap: `[...]` mean summed decision gap per episode (the same episodes as the raw
      score it stands beside).
    optimum: `V*`, broadcastable to `decision_gap` (a number, or one per run).
  """
  return np.asarray(optimum, np.float64) - np.asarray(decision_gap, np.float64)


def control_variate(success, decision_gap, optimum) -> np.ndarray:
  """`c = success - (V* - decision_gap)`, mean zero for every policy (`[...]`, float64)."""
  return np.asarray(success, np.float64) - gap_score(decision_gap, optimum)


def fitted_beta(y, c) -> float:
  """`Cov(y, c) / Var(c)` over seeds (`[n]` each): the `beta` of least variance for `y - beta
  c`; 1 where it is undefined (fewer than 2 seeds, or `c` constant)."""
  y, c = np.asarray(y, np.float64).reshape(-1), np.asarray(c, np.float64).reshape(-1)
  if y.shape[0] < 2:
    return 1.0
  dc = c - c.mean()
  var = float(np.dot(dc, dc))
  if not var > 1e-300:
    return 1.0
  return float(np.dot(y - y.mean(), dc) / var)


def twin(y, c, beta: float | None = None) -> np.ndarray:
  """`y - beta c` per seed; `beta=None` fits it on these seeds (`fitted_beta`)."""
  y, c = np.asarray(y, np.float64), np.asarray(c, np.float64)
  if beta is None:
    beta = fitted_beta(y, c)
  return y - beta * c


def predictable_twin(y, c, batch_sizes: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
  """Twins whose `beta` for each batch of seeds is fitted on the earlier batches only.

  Args:
    y: `[n]` raw per-seed scores, in arrival order.
    c: `[n]` their control variates (`control_variate`).
    batch_sizes: the seeds of each batch, in order; they sum to at least `n` (a last batch may
      be cut at `n`, as a pair of arms is compared on its common seeds).

  Returns:
    `(twins [n], betas [n])`: seed i's twin and the `beta` it used (1 for the first batch).
  """
  y, c = np.asarray(y, np.float64).reshape(-1), np.asarray(c, np.float64).reshape(-1)
  n = y.shape[0]
  if sum(batch_sizes) < n:
    raise ValueError(f"batch_sizes {list(batch_sizes)} cover fewer than the {n} seeds")
  betas = np.ones(n)
  start = 0
  for size in batch_sizes:
    if start >= n:
      break
    betas[start:start + size] = fitted_beta(y[:start], c[:start]) if start else 1.0
    start += size
  return y - betas * c, betas


def variance_ratio(y, twin_scores) -> float | None:
  """`Var(y) / Var(twin)` over seeds: how many times fewer seeds the twin needs for the same
  interval. None where the twin has zero variance but `y` has not (infinitely many; JSON has no
  infinity), 1 where both are constant, and None with fewer than 2 seeds."""
  y, t = np.asarray(y, np.float64).reshape(-1), np.asarray(twin_scores, np.float64).reshape(-1)
  if y.shape[0] < 2:
    return None
  vy, vt = float(np.var(y, ddof=1)), float(np.var(t, ddof=1))
  if vt <= 1e-30 * max(1.0, vy):
    return 1.0 if vy <= 1e-30 else None
  return vy / vt
