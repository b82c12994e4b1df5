"""Summaries: one uniform block per arm (and per sweep value), comparisons, the best swept value.

Every interval in `summary.json` has one schema (`interval`): `{"estimate", "low", "high",
"level", "method", "n"}`, the keys of `stats.Interval.to_dict()` plus the number of seeds. The
blocks are documented field by field in `lakejax.study` (the package docstring).

A series block's `greedy_milestones` is a budget table's row: `{"0.5": m, "0.9": m}`, where `m`
is an interval (`estimate`, `low`, `high`, `level`, `method`, `n`) of the median over seeds of
the episodes at which the seed's exact greedy success first reaches 50% (90%) of its own final
exact greedy success, plus `fraction_reached`, the fraction of seeds that reach it. A seed whose
final exact greedy success is below 10% of the exact optimum (`LEARNED_FRACTION`) learned
nothing and never reaches a milestone (it counts as infinite), so an arm that learned nothing
gives `estimate` None and `fraction_reached` 0. The episodes are those of the evaluations
(multiples of `eval_every`). `episodes_to_plateau` treats such a flat curve the same way.
"""

from __future__ import annotations

import importlib.metadata
import math
import os
import platform
import shlex
import subprocess
import sys
from typing import Any, Callable, NamedTuple, Sequence

import jax
import numpy as np

from lakejax import stats
from lakejax.runner import TrainResult
from lakejax.stats import twins as twins_lib
from lakejax.study.results import ArmResult
from lakejax.study.results import Series
from lakejax.study.results import flatten_maps
from lakejax.study.spec import FINAL_FRACTION
from lakejax.study.spec import sweep_size
from lakejax.study.spec import value_label

__all__ = (
    "SAMPLED_RATES",
    "TWINS",
    "Leader",
    "LEARNED_FRACTION",
    "MILESTONES",
    "above_optimum_note",
    "best_value",
    "compare",
    "comparisons",
    "cumulative_regret_curve",
    "final_scores",
    "greedy_milestones",
    "interval",
    "leader",
    "plateau_episodes",
    "provenance",
    "rate_interval",
    "series_block",
    "summarise_arm",
    "threshold_episodes",
    "twin_block",
    "twin_parts",
    "versions",
)

# Block fields that are sampled success rates (a mean of 0/1 episodes): where every seed's rate
# is 0 (or 1) the bootstrap is the degenerate [0, 0], so they get the exact binomial interval
# over the pooled episodes instead.
SAMPLED_RATES = ("final_success", "success_all_episodes")
# The control-variate twin of each sampled success rate (`lakejax.stats.twins`): the
# same mean, scored from the exact decision gaps. Runs without decision gaps have none.
TWINS = {"final_success_cv": "final_success", "success_all_episodes_cv": "success_all_episodes"}


def interval(x, method: str = "bootstrap") -> dict:
  """Mean and 95% CI over seeds of a `[seeds]` array: `{estimate, low, high, level, method, n}`."""
  x = np.asarray(x, np.float64)
  return {**stats.mean_ci(x, method=method).to_dict(), "n": int(x.shape[0])}


def rate_interval(rates, episodes_per_seed: int) -> dict:
  """`interval` of per-seed success rates, each over `episodes_per_seed` episodes; where every
  rate is 0 (or every rate 1) the exact Clopper-Pearson interval of the pooled episodes."""
  rates = np.asarray(rates, np.float64)
  if np.all(rates == 0.0) or np.all(rates == 1.0):
    trials = int(rates.shape[0]) * int(episodes_per_seed)
    successes = int(round(float(rates.sum()) * episodes_per_seed))
    return {**stats.binomial_ci(successes, trials).to_dict(), "n": int(rates.shape[0])}
  return interval(rates)


def versions() -> dict:
  return {"lakejax": importlib.metadata.version("lakejax"), "jax": jax.__version__,
          "numpy": np.__version__, "devices": [str(d) for d in jax.devices()],
          "processes": jax.process_count()}


def provenance(argv=None) -> dict:
  """The command that ran (`python SCRIPT ARGS`, or `python -m MODULE ARGS` under `-m`), the
  git commit of the code, with `+dirty` when the work tree has changes (None outside a git
  checkout), and the `machine`."""
  argv = list(sys.argv if argv is None else argv)
  spec = getattr(sys.modules.get("__main__"), "__spec__", None)  # set under `python -m MODULE`
  if spec is not None and argv and argv[0] == sys.argv[0]:
    script = ["-m", spec.name]
  else:
    script = [os.path.relpath(argv[0]) if argv[0].endswith(".py") else argv[0]] if argv else []
  here = os.path.dirname(os.path.abspath(__file__))
  try:
    commit = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                            text=True, timeout=10, check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    commit += "+dirty" if dirty else ""
  except (OSError, subprocess.SubprocessError):
    commit = None
  return {"command": shlex.join(["python", *script] + argv[1:]), "commit": commit,
          "machine": _machine()}


def _machine() -> dict:
  """Where the run ran, read at run time: `cores` (`os.cpu_count()`), `cpu` (the model name of
  `/proc/cpuinfo`, else `platform.processor()`, else None) and `load_1min` (the 1-minute load
  average as the run starts, None where the platform has none), so that a wall time can be read
  against the machine and how busy it was."""
  cpu = None
  try:
    with open("/proc/cpuinfo", encoding="utf-8") as f:
      cpu = next((line.split(":", 1)[1].strip() for line in f
                  if line.lower().startswith("model name")), None)
  except OSError:
    pass
  try:
    load = round(os.getloadavg()[0], 2)
  except (AttributeError, OSError):
    load = None
  return {"cores": os.cpu_count(), "cpu": cpu or platform.processor() or None, "load_1min": load}


# A seed whose final level is below this fraction of its exact optimum learned nothing: its
# curve is flat, and it has no plateau or milestone to reach (`plateau_episodes`).
LEARNED_FRACTION = 0.1

# Fractions of a seed's final exact greedy success whose first episode `greedy_milestones` gives.
MILESTONES = (0.5, 0.9)

# A threshold no success rate reaches (they lie in [0, 1]; `episodes_to_threshold` takes only
# finite thresholds): a seed given it counts as never reaching.
_NEVER = 2.0


def _per_seed(optimum, num_seeds: int) -> np.ndarray:
  """`[seeds]` exact optimum of each seed's run (a batch of maps' runs are map-major)."""
  optimum = np.asarray(optimum, np.float64)
  return np.broadcast_to(optimum, (num_seeds,)) if optimum.ndim == 0 else np.repeat(
      optimum, num_seeds // optimum.shape[0])


def plateau_episodes(success: np.ndarray, log_every: int, smooth_windows: int,
                     fraction: float = 0.95, optimum=None) -> dict:
  """Episodes until each seed's smoothed success first reaches `fraction` of its own plateau
  (the mean of its last 10% of windows): the median over seeds as an interval (bounds None where
  they fall on seeds that never reach it), and the fraction of seeds that reach it.

  With `optimum` (a number, or `[maps]` for map-major runs), a seed whose plateau is below
  `LEARNED_FRACTION` of its exact optimum has a flat curve and never reaches a plateau (it counts
  as infinite): curves that stay flat give `median` None and `fraction_reached` 0, not the first
  window."""
  smoothed = stats.smooth(success, smooth_windows)
  plateau = stats.tail_mean(smoothed, FINAL_FRACTION)
  threshold = fraction * plateau
  flat = ""
  if optimum is not None:
    threshold = np.where(plateau < LEARNED_FRACTION * _per_seed(optimum, success.shape[0]),
                         _NEVER, threshold)
    flat = (f"; a seed whose plateau is below {LEARNED_FRACTION:.0%} of the exact optimum "
            "(a flat curve) never reaches it")
  result = stats.episodes_to_threshold(smoothed, threshold, episodes_per_window=log_every)
  return {"median": {**result.median.to_dict(), "n": int(success.shape[0])},
          "fraction_reached": float(result.fraction_reached),
          "definition": f"first window whose trailing {smooth_windows}-window mean of success "
                        f"reaches {fraction:.0%} of the seed's own plateau (mean of its last 10% "
                        f"of windows){flat}"}


def greedy_milestones(greedy: np.ndarray, num_episodes: int, optimum) -> dict:
  """Per fraction f of `MILESTONES`: the episodes at which each seed's exact greedy success first
  reaches f times its final exact greedy success (its last evaluation), as the median over seeds
  with its CI, and the fraction of seeds that reach it.

  Args:
    greedy: `[seeds, evals]` exact greedy success at each evaluation (evenly spaced, the last at
      `num_episodes`).
    num_episodes: episodes per run.
    optimum: the exact optimum (a number, or `[maps]` for map-major runs). A seed whose final
      exact greedy success is below `LEARNED_FRACTION` of it learned nothing and never reaches a
      milestone (it counts as infinite).

  Returns:
    `{"0.5": {estimate, low, high, level, method, n, fraction_reached}, "0.9": {...}}`; the
    estimate or bounds are None where they fall on seeds that never reach it.
  """
  greedy = np.asarray(greedy, np.float64)
  seeds, evals = greedy.shape
  episodes = (np.arange(1, evals + 1) * (num_episodes // evals)).astype(np.float64)
  final = greedy[:, -1]
  learned = final >= LEARNED_FRACTION * _per_seed(optimum, seeds)
  out = {}
  for f in MILESTONES:
    threshold = np.where(learned, f * final, _NEVER)
    result = stats.episodes_to_threshold(greedy, threshold, episodes=episodes)
    out[f"{f:g}"] = {**result.median.to_dict(), "n": int(seeds),
                     "fraction_reached": float(result.fraction_reached)}
  return out


def threshold_episodes(curves, threshold, episodes) -> dict:
  """Episodes until each seed's curve first reaches `threshold`, as `plateau_episodes` gives it.

  Args:
    curves: `[seeds, points]`, e.g. the exact greedy success at each evaluation.
    threshold: a number, or `[seeds]`; a point qualifies when its value is `>= threshold`.
    episodes: `[points]`, the episode count at each point (e.g. `RunLayout.eval_episodes()`).

  Returns:
    `{"median", "fraction_reached"}`: the median over seeds as an interval (seeds that never
    reach it count as infinite, so its bounds, or all of it, can be None) and the fraction of
    seeds that reach it.
  """
  result = stats.episodes_to_threshold(np.asarray(curves), threshold, episodes=episodes)
  return {"median": {**result.median.to_dict(), "n": int(np.shape(curves)[0])},
          "fraction_reached": float(result.fraction_reached)}


def cumulative_regret_curve(result: TrainResult, log_every: int) -> np.ndarray:
  """`[..., seeds, windows]` float64 exact regret summed over every episode up to the end of
  each window (`result.regret` holds window means of `log_every` episodes each)."""
  return np.cumsum(np.asarray(result.regret, np.float64), axis=-1) * log_every


class Leader(NamedTuple):
  """The item with the best mean score against its runner-up (`leader`).

  Attributes:
    best: the arm or series with the best mean score (ties go to the first).
    runner_up: the next best; None when there is one item.
    best_score: `interval` of the best's `[seeds]` scores.
    runner_up_score: the same of the runner-up (None without one).
    margin: `compare` oriented to favour the leader (None without a runner-up): `difference` is
      best - runner-up when higher scores are better and runner-up - best when lower are (> 0:
      the leader is better either way), `poi` the probability that a random run of the leader
      is better than one of the runner-up (ties half).
  """

  best: Any
  runner_up: Any
  best_score: dict
  runner_up_score: dict | None
  margin: dict | None


def leader(items: Sequence, score: Callable[[Any], Any], lower_is_better: bool = False) -> Leader:
  """Ranks `items` (arms or series) by the mean of `score(item)`, `[seeds]` per-run scores,
  and compares the best with the runner-up (unpaired: `compare`)."""
  scores = [np.asarray(score(i), np.float64) for i in items]
  order = sorted(range(len(items)), key=lambda i: scores[i].mean() * (1 if lower_is_better else -1))
  best = order[0]
  if len(order) == 1:
    return Leader(items[best], None, interval(scores[best]), None, None)
  second = order[1]
  x, y = (second, best) if lower_is_better else (best, second)  # x - y > 0: the leader is better
  return Leader(items[best], items[second], interval(scores[best]), interval(scores[second]),
                compare(scores[x], scores[y]))


def final_windows(num_windows: int) -> int:
  return max(1, math.ceil(FINAL_FRACTION * num_windows - 1e-9))  # as stats.tail_mean


def series_block(result: TrainResult, log_every: int, smooth_windows: int, optimum) -> dict:
  """The uniform summary of one series of runs (`[seeds, ...]` arrays)."""
  success = np.asarray(result.success)
  num_windows = success.shape[1]
  final_episodes = final_windows(num_windows) * log_every
  block = {
      "num_seeds": int(success.shape[0]),
      "num_episodes": int(num_windows * log_every),
      "final_success": rate_interval(stats.tail_mean(success, FINAL_FRACTION), final_episodes),
      "final_episodes_per_seed": int(final_episodes),
      "average_reward": interval(stats.tail_mean(result.episode_return, FINAL_FRACTION)),
      "steps_per_episode": interval(stats.tail_mean(result.episode_length, FINAL_FRACTION)),
      "success_all_episodes": rate_interval(success.mean(1), num_windows * log_every),
      "average_reward_all_episodes": interval(np.asarray(result.episode_return).mean(1)),
      "steps_per_episode_all_episodes": interval(np.asarray(result.episode_length).mean(1)),
      "greedy_success": interval(np.asarray(result.greedy_success)[:, -1]),
      "episodes_to_plateau": plateau_episodes(success, log_every, smooth_windows,
                                              optimum=optimum),
      "greedy_milestones": greedy_milestones(result.greedy_success, num_windows * log_every,
                                             optimum),
      "env_steps": int(np.asarray(result.env_steps, np.int64).sum()),
  }
  if result.regret is not None:
    total = np.asarray(result.regret, np.float64).sum(1) * log_every  # [seeds], over the run
    block["cumulative_regret"] = interval(total)
    block["final_regret"] = interval(stats.tail_mean(result.regret, FINAL_FRACTION))
    block["final_realized_regret"] = interval(stats.tail_mean(result.realized_regret,
                                                              FINAL_FRACTION))
  if result.model_steps is not None:
    block["model_steps"] = int(np.asarray(result.model_steps, np.int64).sum())
    block["model_steps_per_env_step"] = block["model_steps"] / max(1, block["env_steps"])
  if result.decision_gap is not None:
    for name in TWINS:
      block[name] = twin_block(*twin_parts(result, name, optimum))
  if np.ndim(optimum) == 0:
    block["above_optimum"] = above_optimum_note(block, float(optimum))
  return block


def twin_parts(result: TrainResult, metric: str, optimum) -> tuple[np.ndarray, np.ndarray]:
  """`(y, c)`, each `[..., seeds]`: the raw per-seed score of a twin `metric` (a key of
  `TWINS`) and its control variate `y - (V* - mean decision gap)` over the same episodes.
  `optimum`: `V*`, a number or, for a batch of maps' flat runs, `[maps]` (map-major)."""
  if result.decision_gap is None:
    raise ValueError(f"metric {metric!r} needs the run's decision gaps (runs without them "
                     "have no twin)")
  base = TWINS[metric]
  y = final_scores(result, base)
  gap = (stats.tail_mean(result.decision_gap, FINAL_FRACTION) if base == "final_success"
         else np.asarray(result.decision_gap, np.float64).mean(-1))
  v = np.asarray(optimum, np.float64)
  if v.ndim == 1 and y.ndim == 1:  # flat map-major runs
    v = _per_seed(v, y.shape[0])
  elif v.ndim == 1:  # [maps, seeds]
    v = v.reshape((-1,) + (1,) * (y.ndim - 1))
  return y, twins_lib.control_variate(y, gap, v)


def twin_block(y, c) -> dict:
  """A twin's block: the interval of `y - beta c` over seeds with `beta` fitted on them
  (`twins_lib.fitted_beta`; fixed-n, as every block interval), `beta`, and
  `variance_ratio` (raw per-seed variance over the twin's; None where the twin's is 0 and the
  raw one's is not)."""
  beta = twins_lib.fitted_beta(y, c)
  scores = y - beta * c
  return {**interval(scores), "beta": beta,
          "variance_ratio": twins_lib.variance_ratio(y, scores)}


def above_optimum_note(block: dict, optimum: float) -> str | None:
  """Why a sampled mean can lie above the exact optimum, with its sample size; None if not."""
  f = block["final_success"]
  if f["estimate"] <= optimum:
    return None
  episodes = block["num_seeds"] * block["final_episodes_per_seed"]
  se = math.sqrt(optimum * (1 - optimum) / episodes)
  z = (f["estimate"] - optimum) / se if se > 0 else float("inf")
  return (f"final success {f['estimate']:.3f} lies above the exact optimum {optimum:.3f}: "
          f"sampling noise of {block['num_seeds']} seeds x {block['final_episodes_per_seed']} "
          f"final episodes = {episodes} episodes (standard error at the optimum {se:.3f}, "
          f"{z:.1f} SE above it); no policy can beat the optimum in expectation")


def final_scores(result: TrainResult, metric: str, optimum=None) -> np.ndarray:
  """`[..., seeds]` per-run scores: `final_success` (last 10% of windows),
  `success_all_episodes` (every window), `greedy_success` (the last exact evaluation), with
  regret `final_regret` (last 10% of windows) or `mean_regret` (over the run: cumulative regret /
  episodes), all in [0, 1]; or, with `optimum` (`V*`), a twin `final_success_cv` or
  `success_all_episodes_cv` with `beta` fitted over the seeds (not bounded)."""
  if metric in TWINS:
    if optimum is None:
      raise ValueError(f"metric {metric!r} needs the exact optimum")
    y, c = twin_parts(result, metric, optimum)
    flat_y, flat_c = y.reshape(-1, y.shape[-1]), c.reshape(-1, c.shape[-1])
    betas = np.array([twins_lib.fitted_beta(a, b) for a, b in zip(flat_y, flat_c)])
    return (flat_y - betas[:, None] * flat_c).reshape(y.shape)
  if metric == "final_success":
    return stats.tail_mean(result.success, FINAL_FRACTION)
  if metric == "success_all_episodes":
    return np.asarray(result.success, np.float64).mean(-1)
  if metric == "greedy_success":
    return np.asarray(result.greedy_success, np.float64)[..., -1]
  if metric == "final_regret" and result.regret is not None:
    return stats.tail_mean(result.regret, FINAL_FRACTION)
  if metric == "mean_regret" and result.regret is not None:  # cumulative regret / episodes
    return np.asarray(result.regret, np.float64).mean(-1)
  raise ValueError("metric must be final_success, success_all_episodes, greedy_success, "
                   f"{', '.join(TWINS)} or (with regret) final_regret or mean_regret, got "
                   f"{metric!r}")


def compare(x, y, paired: bool = False) -> dict:
  """x against y: the difference of means x - y and P(X > Y), each with a 95% CI (`stats`
  schema); with `paired` (common random numbers) also the mean per-seed difference."""
  out = {"difference": stats.difference_ci(x, y).to_dict(),
         "poi": stats.probability_of_improvement(x, y).to_dict()}
  if paired:
    out["paired_difference"] = stats.mean_ci(np.asarray(x) - np.asarray(y)).to_dict()
  return out


def best_value(scores: np.ndarray, sweep, reference) -> dict:
  """The sweep value with the highest mean score (`scores: [P, seeds]`) against the reference
  value. Ties in the mean go to the first value. Every value ran with the same seed keys, so
  the paired difference is reported too."""
  num_values = scores.shape[0]
  ref = next(p for p in range(num_values)
             if all(math.isclose(float(sweep[k][p]), float(v)) for k, v in reference.items()))
  best = int(np.argmax(scores.mean(axis=1)))
  return {"best": value_label(sweep, best), "best_index": best,
          "best_values": {k: float(v[best]) for k, v in sweep.items()},
          "best_score": interval(scores[best]), "reference": value_label(sweep, ref),
          "reference_score": interval(scores[ref]), "best_is_reference": best == ref,
          **compare(scores[best], scores[ref], paired=True)}


def summarise_arm(arm, result: TrainResult, timing, optimum, smooth_windows: int,
                  stopping: dict | None = None):
  """The arm's `ArmResult`, built whole: its summary block (with `stopping`, how an `Until`
  budget stopped) and one `Series` per sweep value."""
  b = arm.budget
  num_seeds = int(np.shape(result.success)[-2])  # the seeds run (an `Until` budget decides)
  runs = num_seeds * sweep_size(arm.sweep) * (arm.num_maps or 1)
  block = {"label": arm.display, "tags": dict(arm.tags), "num_seeds": num_seeds,
           "num_episodes": b.num_episodes, "log_every": b.log_every,
           "wall_time_s": float(timing.run_s),
           "compile_time_s": None if timing.compile_s is None else float(timing.compile_s),
           "time_per_seed_s": float(timing.run_s) / runs}
  if arm.num_maps is not None:
    block["num_maps"] = arm.num_maps
    block["optimal_success"] = np.asarray(optimum).tolist()
    parts = [(arm.display, dict(arm.tags), flatten_maps(result))]
  else:
    block["optimal_success"] = float(optimum)
    if not arm.sweep:
      parts = [(arm.display, dict(arm.tags), result)]
    else:
      parts = [(f"{arm.display}, {value_label(arm.sweep, p)}",
                {**arm.tags, **{k: float(v[p]) for k, v in arm.sweep.items()}},
                jax.tree.map(lambda x, p=p: x[p], result))
               for p in range(sweep_size(arm.sweep))]
  series = tuple(Series(label, tags, r, series_block(r, b.log_every, smooth_windows, optimum))
                 for label, tags, r in parts)
  if not arm.sweep:
    block.update(series[0].block)
  else:
    block["sweep"] = {k: [float(v) for v in vs] for k, vs in arm.sweep.items()}
    block["values"] = [s.block for s in series]
    if arm.reference is not None:
      block["best"] = {m: best_value(final_scores(result, m, optimum), arm.sweep, arm.reference)
                       for m in _compared_metrics(result)}
  block["env_steps"] = int(np.asarray(result.env_steps, np.int64).sum())
  block["env_steps_per_s"] = block["env_steps"] / max(float(timing.run_s), 1e-9)
  block["wall_us_per_env_step"] = 1e6 * float(timing.run_s) / max(1, block["env_steps"])
  if stopping is not None:
    block["stopping"] = stopping
  return ArmResult(arm=arm, result=result, timing=timing, optimum=optimum, block=block,
                   series=series)


def _compared_metrics(*results: TrainResult) -> tuple[str, ...]:
  """`final_success` and `greedy_success`, and `final_success_cv` where every run has decision
  gaps."""
  twins = all(r.decision_gap is not None for r in results)
  return ("final_success", "greedy_success") + (("final_success_cv",) if twins else ())


def comparisons(study, arms: dict) -> list[dict]:
  """`study.comparisons` (default: every pair of unswept arms), in order: `{x, y,
  final_success: compare(x, y), greedy_success: compare(x, y)}` over all runs of each arm, and
  `final_success_cv` where both have decision gaps (each arm's `beta` fitted on its runs)."""
  pairs = study.comparisons
  if pairs is None:
    plain = [a.name for a in study.arms if not a.sweep]
    pairs = [(x, y) for i, x in enumerate(plain) for y in plain[i + 1:]]
  out = []
  for x, y in pairs:
    row = {"x": x, "y": y}
    for metric in _compared_metrics(arms[x].result, arms[y].result):
      row[metric] = compare(final_scores(arms[x].result, metric, arms[x].optimum).reshape(-1),
                            final_scores(arms[y].result, metric, arms[y].optimum).reshape(-1))
    out.append(row)
  return out
