"""Shared pieces of the experiment scripts: typed CLI over a config dataclass, per-algorithm
summaries with 95% intervals, plain-loop timing, and atomic result writing."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import typing
from typing import Any, Callable

import jax
import numpy as np

import lakejax
from lakejax import checkpoint
from lakejax import stats

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The execution times the paper reports for 100,000 episodes of one run, in seconds.
PAPER_SECONDS = {"optimized_mcts": 48.41, "mcts_with_policy": 1758.52, "q_learning": 42.74}
DISPLAY_NAMES = {"optimized_mcts": "Optimized MCTS", "mcts_with_policy": "MCTS with Policy",
                 "q_learning": "Q-learning"}


def parse_config(config_cls, argv=None, description: str = ""):
  """An argparse CLI generated from a dataclass: one `--field-name` per field, typed."""
  parser = argparse.ArgumentParser(description=description or config_cls.__doc__)
  hints = typing.get_type_hints(config_cls)
  for field in dataclasses.fields(config_cls):
    flag = "--" + field.name.replace("_", "-")
    kind = hints[field.name]
    help_text = field.metadata.get("help", "")
    if kind is bool:
      parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=field.default,
                          help=help_text)
    elif typing.get_origin(kind) is tuple:
      inner = typing.get_args(kind)[0]
      parser.add_argument(flag, type=inner, nargs="+", default=field.default, help=help_text)
    else:
      base = kind
      if typing.get_origin(kind) in (typing.Union, getattr(__import__("types"), "UnionType", ())):
        base = next(a for a in typing.get_args(kind) if a is not type(None))
      parser.add_argument(flag, type=base, default=field.default, help=help_text)
  args = parser.parse_args(argv)
  values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in vars(args).items()}
  return config_cls(**values)


def check_positive_int(name: str, value) -> None:
  if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
    raise ValueError(f"{name} must be an int >= 1, got {value!r}")


def versions() -> dict:
  return {"lakejax": lakejax.__version__, "jax": jax.__version__, "numpy": np.__version__,
          "devices": [str(d) for d in jax.devices()]}


def interval_dict(x, method: str = "bootstrap") -> dict:
  """Mean and 95% CI over seeds of a `[seeds]` array, as JSON-ready floats."""
  x = np.asarray(x, np.float64)
  ci = stats.mean_ci(x, method=method)
  return {"mean": float(ci.estimate), "ci_low": float(ci.low), "ci_high": float(ci.high),
          "n": int(x.shape[0]), "method": ci.method}


def plateau_episodes(success: np.ndarray, log_every: int, smooth_windows: int,
                     fraction: float = 0.95) -> dict:
  """Episodes until each seed's smoothed success first reaches `fraction` of its own plateau
  (the mean of its last 10% of windows); median over seeds with a 95% bootstrap CI."""
  smoothed = stats.smooth(success, smooth_windows)
  plateau = stats.tail_mean(smoothed, 0.1)
  result = stats.episodes_to_threshold(smoothed, fraction * plateau, episodes_per_window=log_every)
  median = result.median
  return {"median": _finite(median.estimate), "ci_low": _finite(median.low),
          "ci_high": _finite(median.high), "fraction_reached": float(result.fraction_reached),
          "definition": f"first window whose trailing {smooth_windows}-window mean of success "
                        f"reaches {fraction:.0%} of the seed's own plateau (mean of its last 10% "
                        "of windows)"}


def _finite(x):
  x = float(x)
  return x if np.isfinite(x) else None


def summarize(result, timing, log_every: int, smooth_windows: int) -> dict:
  """The per-algorithm block of `summary.json`."""
  success = np.asarray(result.success)
  return {
      "num_seeds": int(success.shape[0]),
      "num_episodes": int(success.shape[1] * log_every),
      "final_success": interval_dict(stats.tail_mean(success, 0.1)),
      "average_reward": interval_dict(stats.tail_mean(result.episode_return, 0.1)),
      "steps_per_episode": interval_dict(stats.tail_mean(result.episode_length, 0.1)),
      "average_reward_all_episodes": interval_dict(np.asarray(result.episode_return).mean(1)),
      "success_all_episodes": interval_dict(success.mean(1)),
      "steps_per_episode_all_episodes": interval_dict(np.asarray(result.episode_length).mean(1)),
      "greedy_success": interval_dict(np.asarray(result.greedy_success)[:, -1]),
      "episodes_to_plateau": plateau_episodes(success, log_every, smooth_windows),
      "wall_time_s": float(timing.run_s),
      "compile_time_s": float(timing.compile_s),
      "time_per_seed_s": float(timing.run_s) / int(success.shape[0]),
      "env_steps": int(np.asarray(result.env_steps, np.int64).sum()),
      "env_steps_per_s": float(np.asarray(result.env_steps, np.int64).sum() / max(timing.run_s, 1e-9)),
  }


def save_curves(path: str, results: dict[str, Any]) -> None:
  """Writes every algorithm's `[seeds, windows]` curves to one `.npz`, atomically."""
  arrays = {}
  for name, result in results.items():
    for field in ("success", "episode_return", "episode_length", "greedy_success", "env_steps"):
      arrays[f"{name}/{field}"] = np.asarray(getattr(result, field))
  checkpoint.save_arrays(path, arrays)


def write_json(path: str, obj) -> None:
  checkpoint.atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_summary_and_report(out: str, summary: dict, report: str) -> None:
  """`summary.json` and `REPORT.md` in `out`, each written atomically."""
  write_json(os.path.join(out, "summary.json"), summary)
  checkpoint.atomic_write_text(os.path.join(out, "REPORT.md"), report)
  print(f"wrote {out}/summary.json, curves.npz, REPORT.md and figures", flush=True)


def reference_module(name: str = "reference_loops"):
  """A plain NumPy + gymnasium loop module that lives beside the tests (`tests/reference_*.py`).

  They are the tests' independent references; the timing table reuses them so that the "plain
  loop" column times exactly the code the agents are checked against.
  """
  import importlib

  tests_dir = os.path.join(REPO_ROOT, "tests")
  if tests_dir not in sys.path:
    sys.path.insert(0, tests_dir)
  return importlib.import_module(name)


def time_plain_loop(run_fn: Callable[[int], int], budget_s: float, target_episodes: int,
                    target_steps: float) -> dict:
  """Times a plain loop of one seed and extrapolates it to a full run.

  `run_fn(num_episodes)` runs that many episodes and returns the env steps it took; the episode
  count doubles until a run lasts `budget_s`. Early episodes are shorter than late ones (a
  policy that avoids holes survives longer), so the time per env step, not per episode, is
  extrapolated: to `target_steps`, the env steps one lakejax seed took for `target_episodes`.
  """
  episodes = 1
  while True:
    t0 = time.perf_counter()
    steps = int(run_fn(episodes))
    elapsed = time.perf_counter() - t0
    if elapsed >= budget_s or episodes >= target_episodes:
      break
    episodes = min(target_episodes, episodes * 2)
  per_step = elapsed / max(steps, 1)
  return {"episodes_timed": episodes, "steps_timed": steps, "seconds_timed": elapsed,
          "seconds_per_step": per_step, "extrapolated_seconds": per_step * target_steps,
          "note": f"plain NumPy + gymnasium loop of one seed timed for {episodes} episodes "
                  f"({steps} env steps) on this machine; its time per env step times the "
                  f"{target_steps:,.0f} env steps one lakejax seed took for {target_episodes:,} "
                  "episodes"}
