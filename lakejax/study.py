"""Studies: arms with their budgets, run, resumed and reported by one call.

A study is the methods section of an experiment:

* an `Arm` is a name, an agent, an env (or a batch of maps), its own `Budget` (seeds, episodes,
  window and evaluation sizes) and optionally a sweep over the agent's hyperparameters (one
  compile for every value; the values share seed keys);
* a `Study` is arms plus the comparisons to report.

`run_study(study, out)` runs one `run_experiment` per arm, with the arm's checkpoint file under
`OUT/checkpoints/`, and writes, each file atomically:

* `summary.json`: one block per arm (per sweep value) with 95% intervals over seeds, the
  comparisons, the exact optimum of every env, the study's own extra analysis;
* `curves.npz`: every arm's `[seeds, windows]` curves and `[seeds, evals]` greedy success;
* figures (PNG and PDF): learning curves (log x when the arms' budgets differ tenfold),
  success against real plus simulated env steps where an arm plans, exact greedy success,
  the final-success distribution over seeds, and wall times;
* `REPORT.md`: the arms' table and the pairwise comparisons, then the study's own sections.

Interrupting is safe at any point: a rerun of the same study finishes what was left, its curves
bit for bit those of an uninterrupted run, and each arm's wall time is the total over every
process that worked on it; a finished study reruns in seconds and rewrites its outputs. An arm
whose definition changed is refused with the checkpoint's name. One study runs per output
folder at a time (a lock; the lock dies with its process, even under `kill -9`).

With several processes (`jax.distributed`), every process runs the arms and process 0 alone
writes. `cli` parses a study's typed config (tyro), applies presets such as `--quick`, and starts
`jax.distributed` from `--coordinator-address`, `--num-processes`, `--process-id` or
`--distributed`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import math
import os
import re
import sys
from typing import Any, Callable, Mapping, Sequence

import jax
import numpy as np

from lakejax import checkpoint
from lakejax import env as env_lib
from lakejax import experiment
from lakejax import layout as layout_lib
from lakejax import solve
from lakejax import stats
from lakejax.agents.base import Agent
from lakejax.runner import Timing
from lakejax.runner import TrainResult

FINAL_FRACTION = 0.1  # "final" = the last 10% of a run's windows
CURVE_FIELDS = ("success", "episode_return", "episode_length", "greedy_success", "env_steps",
                "regret", "realized_regret")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


# ------------------------------------------------------------------------------------------------
# What a study is.


@dataclasses.dataclass(frozen=True)
class Budget:
  """How much one arm runs.

  Attributes:
    num_seeds: independent runs (per sweep value, per map).
    num_episodes: episodes per run.
    log_every: episodes per window of the learning curves.
    eval_every: episodes between exact evaluations of the greedy policy (default: at most 100).
    chunk_episodes: episodes between checkpoint saves (default: about 10 chunks).
  """

  num_seeds: int
  num_episodes: int
  log_every: int = 100
  eval_every: int | None = None
  chunk_episodes: int | None = None


@dataclasses.dataclass(frozen=True)
class Arm:
  """One agent on one env (or a batch of maps) with its budget.

  Attributes:
    name: file-safe id (letters, digits, `_.-`): the checkpoint's and the curves' name.
    agent: the agent (hyperparameters baked in, or swept).
    env: an unbatched `FrozenLake`, or one batched over maps (`tiles: [maps, nrow, ncol]`, one
      shape and time limit): every (map, seed) pair is then one run.
    budget: its `Budget`.
    label: display name in figures and the report (default: `name`).
    sweep: `{param: [P] values}` over the agent's params (`run_experiment(sweep=...)`).
    reference: with a sweep, `{param: value}` of the grid the best value is compared with.
    key_path: the arm's seed keys are `split(fold_in(...fold_in(root, key_path[0])...), seeds)`
      from the study's root key (default: `(position of the arm,)`); for a batch of maps, map m
      gets `split(fold_in(that key, m), seeds)`. Arms with one key path share seed keys (common
      random numbers).
    keys: explicit keys instead (`[seeds, 2]`, or `[maps, seeds, 2]` for a batch of maps).
    regret: record the exact regret of every episode (`run_experiment(regret=True)`; the agent
      must give `episode_policy`); the summary then has cumulative and final regret.
  """

  name: str
  agent: Agent
  env: env_lib.FrozenLake
  budget: Budget
  label: str | None = None
  sweep: Mapping[str, Sequence[float]] | None = None
  reference: Mapping[str, float] | None = None
  key_path: tuple[int, ...] | None = None
  keys: Any = None
  regret: bool = False

  @property
  def display(self) -> str:
    return self.label or self.name

  @property
  def num_maps(self) -> int | None:
    return None if self.env.tiles.ndim == 2 else int(self.env.tiles.shape[0])


@dataclasses.dataclass(frozen=True)
class Study:
  """Arms plus what to report.

  Attributes:
    name: the study's name (the report's title unless `title` is given).
    arms: the arms, run in this order.
    comparisons: pairs of arm names compared on final and exact greedy success (difference of
      means and P(X > Y), each with a 95% CI); None: every pair of unswept arms.
    seed: the root PRNG seed of `key_path`.
    title: the report's title.
    intro: markdown placed under the title.
    figure_names: standard figure -> file stem, to rename them (keys: `learning_curves`,
      `average_reward`, `steps_per_episode`, `compute_curves`, `regret_curves`, `greedy_curves`,
      `final_success_distribution`, `policy_maps` (when the unswept arms share one map),
      `execution_time`; a stem of None leaves that figure out).
    smooth_windows: trailing mean, in windows, of the learning curves and of the plateau rule.
  """

  name: str
  arms: tuple[Arm, ...]
  comparisons: tuple[tuple[str, str], ...] | None = None
  seed: int = 0
  title: str | None = None
  intro: str = ""
  figure_names: Mapping[str, str | None] = dataclasses.field(default_factory=dict)
  smooth_windows: int = 10


@dataclasses.dataclass
class ArmResult:
  """An arm's outcome. `result` arrays lead with `[P]` for a sweep and `[maps]` for maps."""

  arm: Arm
  result: TrainResult
  timing: Timing
  optimum: Any  # float, or [maps] for a batch of maps
  block: dict  # the arm's summary.json block

  def series(self) -> dict[str, TrainResult]:
    """Display label -> `TrainResult` with `[seeds, ...]` arrays: one per sweep value (maps
    and seeds flattened into runs for a batch of maps)."""
    arm, result = self.arm, self.result
    if arm.num_maps is not None:
      return {arm.display: jax.tree.map(lambda x: np.reshape(x, (-1,) + np.shape(x)[2:]), result)}
    if not arm.sweep:
      return {arm.display: result}
    return {f"{arm.display}, {value_label(arm.sweep, p)}": jax.tree.map(lambda x: x[p], result)
            for p in range(sweep_size(arm.sweep))}


@dataclasses.dataclass
class StudyResult:
  """What `run_study` hands to the study's `analyse` hook and returns."""

  study: Study
  out: str
  config: dict
  arms: dict[str, ArmResult]
  summary: dict


@dataclasses.dataclass
class Extra:
  """A study's own analysis: merged into `summary.json`, appended to `REPORT.md`, figures made by
  `figures(out)` (returning `{stem: Figure}`) after the standard ones."""

  summary: dict = dataclasses.field(default_factory=dict)
  report: str = ""
  figures: Callable[[str], dict] | None = None


def sweep_size(sweep) -> int:
  return len(next(iter(sweep.values()))) if sweep else 1


def value_label(sweep: Mapping[str, Sequence[float]], p: int) -> str:
  return ", ".join(f"{k} = {float(v[p]):g}" for k, v in sweep.items())


# ------------------------------------------------------------------------------------------------
# Checks, before anything compiles.


def check_study(study: Study) -> None:
  """`ValueError` naming the arm and field for anything `run_study` would refuse later."""
  if not isinstance(study, Study):
    raise ValueError(f"study must be a lakejax.study.Study, got {type(study).__name__}")
  if not study.arms:
    raise ValueError("study.arms must hold at least one Arm")
  names = [a.name for a in study.arms]
  for arm in study.arms:
    if not isinstance(arm, Arm):
      raise ValueError(f"study.arms must hold Arms, got {type(arm).__name__}")
    if not isinstance(arm.name, str) or not _NAME.match(arm.name):
      raise ValueError(f"arm name {arm.name!r} must be letters, digits and _.- (it names files)")
    layout_lib.check_agent(arm.agent)
    if not isinstance(arm.env, env_lib.FrozenLake) or arm.env.tiles.ndim not in (2, 3):
      raise ValueError(f"arm {arm.name!r}: env must be a FrozenLake, or one batched over maps")
    b = arm.budget
    if not isinstance(b, Budget):
      raise ValueError(f"arm {arm.name!r}: budget must be a Budget, got {type(b).__name__}")
    if not layout_lib.is_int(b.num_seeds) or b.num_seeds < 1:
      raise ValueError(f"arm {arm.name!r}: budget.num_seeds must be an int >= 1, got {b.num_seeds!r}")
    try:
      layout = layout_lib.make_layout(b.num_episodes, b.log_every, b.eval_every)
      experiment.chunk_evals_of(layout, b.chunk_episodes)
    except ValueError as e:
      raise ValueError(f"arm {arm.name!r}: budget: {e}") from None
    if arm.num_maps is not None and arm.sweep:
      raise ValueError(f"arm {arm.name!r}: a batch of maps cannot also sweep; make one arm per value")
    if arm.reference is not None:
      if not arm.sweep or set(arm.reference) != set(arm.sweep):
        raise ValueError(f"arm {arm.name!r}: reference must name the swept params {sorted(arm.sweep or {})}")
      if not any(all(math.isclose(float(arm.sweep[k][p]), float(v)) for k, v in arm.reference.items())
                 for p in range(sweep_size(arm.sweep))):
        raise ValueError(f"arm {arm.name!r}: reference {dict(arm.reference)} is not a value of the sweep")
    if arm.key_path is not None and (not isinstance(arm.key_path, tuple)
                                     or not all(layout_lib.is_int(i) and i >= 0 for i in arm.key_path)):
      raise ValueError(f"arm {arm.name!r}: key_path must be a tuple of ints >= 0, got {arm.key_path!r}")
  duplicated = sorted({n for n in names if names.count(n) > 1})
  if duplicated:
    raise ValueError(f"arm names must be unique, repeated: {duplicated}")
  for pair in study.comparisons or ():
    if len(pair) != 2 or not set(pair) <= set(names) or pair[0] == pair[1]:
      raise ValueError(f"comparison {pair!r} must name two different arms of {names}")
  if not layout_lib.is_int(study.smooth_windows) or study.smooth_windows < 1:
    raise ValueError(f"smooth_windows must be an int >= 1, got {study.smooth_windows!r}")


def check_out(out) -> str:
  """The output folder, created if needed; `ValueError` saying what to do if it cannot be."""
  if not isinstance(out, (str, os.PathLike)) or not os.fspath(out):
    raise ValueError(f"out must be a folder path, got {out!r}")
  out = os.fspath(out)
  if os.path.exists(out) and not os.path.isdir(out):
    raise ValueError(f"output folder {out!r} is an existing file; pass another --out")
  try:
    os.makedirs(os.path.join(out, "checkpoints"), exist_ok=True)
  except OSError as e:
    raise ValueError(f"cannot create output folder {out!r} ({e.strerror}); pass another --out") from None
  if not os.access(out, os.W_OK | os.X_OK):
    raise ValueError(f"output folder {out!r} is not writable; pass another --out")
  return out


@contextlib.contextmanager
def folder_lock(out: str):
  """Holds `OUT/.lock` (an exclusive `flock`) or refuses: one study per folder at a time. The
  kernel drops the lock when its process dies, so a killed run never leaves a stale lock."""
  import fcntl  # pylint: disable=g-import-not-at-top

  path = os.path.join(out, ".lock")
  with open(path, "a+") as f:
    try:
      fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
      if e.errno not in (errno.EAGAIN, errno.EACCES):
        raise
      f.seek(0)
      holder = f.read().strip() or "another process"
      raise ValueError(f"output folder {out!r} is in use by {holder}; wait for it to finish or "
                       "pass another --out") from None
    f.seek(0)
    f.truncate()
    f.write(f"process {os.getpid()}")
    f.flush()
    try:
      yield
    finally:
      fcntl.flock(f, fcntl.LOCK_UN)


# ------------------------------------------------------------------------------------------------
# Running.


# One jitted DP for every arm (a fresh `jit` per call would compile again each time).
_optimum_of_maps = jax.jit(jax.vmap(lambda e: solve.optimal_success(e).success))


def exact_optimum(env: env_lib.FrozenLake):
  """The exact optimum in float64 (a float, or `[maps]` for a batch of maps). Each env is made
  again from its parameters under x64, so a slip rate of 1/3 is 1/3 to double precision."""
  batched = env.tiles.ndim == 3
  one = [jax.tree.map(lambda x: x[i], env) for i in range(env.tiles.shape[0])] if batched else [env]
  with solve.enable_x64():
    made = [env_lib.make(desc=env_lib.to_desc(e), is_slippery=bool(e.is_slippery),
                         success_rate=float(e.success_rate),
                         reward_schedule=tuple(float(r) for r in np.asarray(e.reward_schedule)),
                         max_episode_steps=e.max_episode_steps) for e in one]
    env64 = jax.tree.map(lambda *x: np.stack(x), *made)
    success = np.asarray(_optimum_of_maps(env64))
  return success if batched else float(success[0])


def arm_keys(study: Study, index: int, arm: Arm) -> jax.Array:
  if arm.keys is not None:
    return arm.keys
  key = jax.random.PRNGKey(study.seed)
  for i in arm.key_path if arm.key_path is not None else (index,):
    key = jax.random.fold_in(key, i)
  if arm.num_maps is None:
    return jax.random.split(key, arm.budget.num_seeds)
  # Map m's keys depend only on (key, m): a map's runs do not change with the number of maps.
  return jax.vmap(lambda m: jax.random.split(jax.random.fold_in(key, m), arm.budget.num_seeds))(
      np.arange(arm.num_maps))


def run_arm(study: Study, index: int, arm: Arm, out: str, *, resume: bool = True,
            progress: bool = True) -> tuple[TrainResult, Timing]:
  """One arm's `run_experiment`, checkpointed at `OUT/checkpoints/<arm>.npz`."""
  b = arm.budget
  keys = arm_keys(study, index, arm)
  return experiment.run_experiment(
      arm.agent, arm.env, keys, b.num_episodes, log_every=b.log_every, eval_every=b.eval_every,
      chunk_episodes=b.chunk_episodes,
      checkpoint_path=os.path.join(out, "checkpoints", f"{arm.name}.npz"), resume=resume,
      config={"study": study.name, "arm": arm.name}, progress=progress, description=arm.display,
      sweep=dict(arm.sweep) if arm.sweep else None, regret=arm.regret)


def run_study(study: Study, out: str, *, config: dict | None = None,
              analyse: Callable[[StudyResult], Extra] | None = None, resume: bool = True,
              progress: bool = True) -> StudyResult:
  """Runs (or resumes) every arm and writes `summary.json`, `curves.npz`, figures, `REPORT.md`.

  Args:
    study: the `Study`.
    out: the output folder (created; refused if it is a file or not writable, or while another
      study holds it).
    config: the script's config, recorded in `summary.json` (JSON values).
    analyse: the study's own analysis, `StudyResult -> Extra`, run after the standard summary.
    resume: continue from `OUT/checkpoints/`; False starts every arm over.
    progress: a progress bar with ETA per arm.

  Returns:
    The `StudyResult` (`summary` is what `summary.json` holds).
  """
  check_study(study)
  writer = experiment.writes_files()
  out = check_out(out) if writer else os.fspath(out)
  config = json.loads(json.dumps(config or {}))
  with folder_lock(out) if writer else contextlib.nullcontext():
    arms = {}
    for index, arm in enumerate(study.arms):
      result, timing = run_arm(study, index, arm, out, resume=resume, progress=progress)
      optimum = exact_optimum(arm.env)
      arms[arm.name] = ArmResult(arm, result, timing, optimum, {})
      arms[arm.name].block = arm_block(arms[arm.name], study.smooth_windows)
      _print_arm(arms[arm.name])
    summary = {
        "study": study.name, "config": config, "versions": versions(),
        "arms": {name: a.block for name, a in arms.items()},
        "comparisons": comparisons(study, arms),
    }
    done = StudyResult(study=study, out=out, config=config, arms=arms, summary=summary)
    extra = analyse(done) if analyse is not None else Extra()
    summary.update(extra.summary)
    if writer:
      save_curves(os.path.join(out, "curves.npz"), arms)
      standard_figures(done)
      if extra.figures is not None:
        extra.figures(out)
      write_json(os.path.join(out, "summary.json"), summary)
      checkpoint.atomic_write_text(os.path.join(out, "REPORT.md"),
                                   build_report(done) + extra.report)
      print(f"wrote {out}/summary.json, curves.npz, REPORT.md and figures", flush=True)
  return done


def _print_arm(a: ArmResult) -> None:
  for label, block in series_blocks(a).items():
    f, g = block["final_success"], block["greedy_success"]
    print(f"  {label}: final success {f['mean']:.4f} [{f['ci_low']:.4f}, {f['ci_high']:.4f}], "
          f"exact greedy {g['mean']:.4f}", flush=True)
  print(f"  {a.arm.display}: {a.timing.run_s:.1f} s run + {a.timing.compile_s:.1f} s compile",
        flush=True)


# ------------------------------------------------------------------------------------------------
# Summaries: one uniform block per arm (per sweep value).


def versions() -> dict:
  import lakejax  # pylint: disable=g-import-not-at-top

  return {"lakejax": lakejax.__version__, "jax": jax.__version__, "numpy": np.__version__,
          "devices": [str(d) for d in jax.devices()], "processes": jax.process_count()}


def interval(x, method: str = "bootstrap") -> dict:
  """Mean and 95% CI over seeds of a `[seeds]` array, as JSON-ready floats."""
  x = np.asarray(x, np.float64)
  ci = stats.mean_ci(x, method=method)
  return {"mean": float(ci.estimate), "ci_low": float(ci.low), "ci_high": float(ci.high),
          "n": int(x.shape[0]), "method": ci.method}


def _finite(x):
  x = float(x)
  return x if np.isfinite(x) else None


def plateau_episodes(success: np.ndarray, log_every: int, smooth_windows: int,
                     fraction: float = 0.95) -> dict:
  """Episodes until each seed's smoothed success first reaches `fraction` of its own plateau
  (the mean of its last 10% of windows); median over seeds with a 95% bootstrap CI."""
  smoothed = stats.smooth(success, smooth_windows)
  plateau = stats.tail_mean(smoothed, FINAL_FRACTION)
  result = stats.episodes_to_threshold(smoothed, fraction * plateau, episodes_per_window=log_every)
  median = result.median
  return {"median": _finite(median.estimate), "ci_low": _finite(median.low),
          "ci_high": _finite(median.high), "fraction_reached": float(result.fraction_reached),
          "definition": f"first window whose trailing {smooth_windows}-window mean of success "
                        f"reaches {fraction:.0%} of the seed's own plateau (mean of its last 10% "
                        "of windows)"}


def model_steps_of(result: TrainResult):
  """`[seeds]` simulated env steps of a planner's runs, or None for an agent that does not plan."""
  steps = getattr(result.agent_state, "model_steps", None)
  return None if steps is None else np.asarray(steps, np.int64)


def series_block(result: TrainResult, log_every: int, smooth_windows: int, optimum) -> dict:
  """The uniform summary of one series of runs (`[seeds, ...]` arrays)."""
  success = np.asarray(result.success)
  num_windows = success.shape[1]
  final_windows = max(1, math.ceil(FINAL_FRACTION * num_windows - 1e-9))  # as stats.tail_mean
  block = {
      "num_seeds": int(success.shape[0]),
      "num_episodes": int(num_windows * log_every),
      "final_success": interval(stats.tail_mean(success, FINAL_FRACTION)),
      "final_episodes_per_seed": int(final_windows * log_every),
      "average_reward": interval(stats.tail_mean(result.episode_return, FINAL_FRACTION)),
      "steps_per_episode": interval(stats.tail_mean(result.episode_length, FINAL_FRACTION)),
      "success_all_episodes": interval(success.mean(1)),
      "average_reward_all_episodes": interval(np.asarray(result.episode_return).mean(1)),
      "steps_per_episode_all_episodes": interval(np.asarray(result.episode_length).mean(1)),
      "greedy_success": interval(np.asarray(result.greedy_success)[:, -1]),
      "episodes_to_plateau": plateau_episodes(success, log_every, smooth_windows),
      "env_steps": int(np.asarray(result.env_steps, np.int64).sum()),
  }
  if result.regret is not None:
    total = np.asarray(result.regret, np.float64).sum(1) * log_every  # [seeds], over the run
    block["cumulative_regret"] = interval(total)
    block["final_regret"] = interval(stats.tail_mean(result.regret, FINAL_FRACTION))
    block["final_realized_regret"] = interval(stats.tail_mean(result.realized_regret,
                                                              FINAL_FRACTION))
  model_steps = model_steps_of(result)
  if model_steps is not None:
    block["model_steps"] = int(model_steps.sum())
    block["model_steps_per_env_step"] = block["model_steps"] / max(1, block["env_steps"])
  if np.ndim(optimum) == 0:
    block["above_optimum"] = above_optimum_note(block, float(optimum))
  return block


def above_optimum_note(block: dict, optimum: float) -> str | None:
  """Why a sampled mean can lie above the exact optimum, with its sample size; None if not."""
  f = block["final_success"]
  if f["mean"] <= optimum:
    return None
  episodes = block["num_seeds"] * block["final_episodes_per_seed"]
  se = math.sqrt(optimum * (1 - optimum) / episodes)
  z = (f["mean"] - optimum) / se if se > 0 else float("inf")
  return (f"final success {f['mean']:.3f} lies above the exact optimum {optimum:.3f}: sampling "
          f"noise of {block['num_seeds']} seeds x {block['final_episodes_per_seed']} final "
          f"episodes = {episodes} episodes (standard error at the optimum {se:.3f}, "
          f"{z:.1f} SE above it); no policy can beat the optimum in expectation")


def arm_block(a: ArmResult, smooth_windows: int) -> dict:
  arm, b = a.arm, a.arm.budget
  block = {"label": arm.display, "num_seeds": b.num_seeds, "num_episodes": b.num_episodes,
           "log_every": b.log_every,
           "wall_time_s": float(a.timing.run_s), "compile_time_s": float(a.timing.compile_s),
           "time_per_seed_s": float(a.timing.run_s) / (b.num_seeds * sweep_size(arm.sweep)
                                                       * (arm.num_maps or 1))}
  if arm.num_maps is not None:
    block["num_maps"] = arm.num_maps
    block["optimal_success"] = np.asarray(a.optimum).tolist()
  else:
    block["optimal_success"] = float(a.optimum)
  blocks = {label: series_block(r, b.log_every, smooth_windows, a.optimum)
            for label, r in a.series().items()}
  if not arm.sweep:
    block.update(next(iter(blocks.values())))
  else:
    block["sweep"] = {k: [float(v) for v in vs] for k, vs in arm.sweep.items()}
    block["values"] = list(blocks.values())
    if arm.reference is not None:
      block["best"] = {m: best_value(a, m) for m in ("final_success", "greedy_success")}
  block["env_steps"] = int(np.asarray(a.result.env_steps, np.int64).sum())
  block["env_steps_per_s"] = block["env_steps"] / max(float(a.timing.run_s), 1e-9)
  return block


def series_blocks(a: ArmResult) -> dict[str, dict]:
  """Display label -> the series' summary block."""
  if a.arm.sweep:
    return {label: v for label, v in zip(a.series(), a.block["values"])}
  return {a.arm.display: a.block}


def final_scores(result: TrainResult, metric: str) -> np.ndarray:
  """`[..., seeds]` per-run scores: `final_success` (last 10% of windows) or `greedy_success`
  (the last exact evaluation)."""
  if metric == "final_success":
    return stats.tail_mean(result.success, FINAL_FRACTION)
  if metric == "greedy_success":
    return np.asarray(result.greedy_success, np.float64)[..., -1]
  raise ValueError(f"metric must be final_success or greedy_success, got {metric!r}")


def _ci_dict(ci) -> dict:
  return {"estimate": float(ci.estimate), "ci_low": float(ci.low), "ci_high": float(ci.high)}


def compare(x: np.ndarray, y: np.ndarray, paired: bool = False) -> dict:
  """Difference of means and P(X > Y), each with a 95% CI; with `paired` (common random numbers)
  also the mean per-seed difference."""
  out = {"difference": _ci_dict(stats.difference_ci(x, y)),
         "poi": _ci_dict(stats.probability_of_improvement(x, y))}
  if paired:
    out["paired_difference"] = _ci_dict(stats.mean_ci(np.asarray(x) - np.asarray(y)))
  return out


def best_value(a: ArmResult, metric: str) -> dict:
  """The sweep value with the highest mean `metric`, compared with the arm's reference value.
  Ties in the mean go to the first value. Every value ran with the same seed keys, so the
  paired difference is reported too."""
  arm = a.arm
  scores = final_scores(a.result, metric)  # [P, seeds]
  num_values = scores.shape[0]
  ref = next(p for p in range(num_values)
             if all(math.isclose(float(arm.sweep[k][p]), float(v)) for k, v in arm.reference.items()))
  best = int(np.argmax(scores.mean(axis=1)))
  return {"best": value_label(arm.sweep, best), "best_index": best,
          "best_values": {k: float(v[best]) for k, v in arm.sweep.items()},
          "best_score": interval(scores[best]), "reference": value_label(arm.sweep, ref),
          "reference_score": interval(scores[ref]), "best_is_reference": best == ref,
          **compare(scores[best], scores[ref], paired=True)}


def comparisons(study: Study, arms: dict[str, ArmResult]) -> list[dict]:
  pairs = study.comparisons
  if pairs is None:
    plain = [a.name for a in study.arms if not a.sweep]
    pairs = [(x, y) for i, x in enumerate(plain) for y in plain[i + 1:]]
  out = []
  for x, y in pairs:
    row = {"x": x, "y": y}
    for metric in ("final_success", "greedy_success"):
      sx = final_scores(arms[x].result, metric).reshape(-1)
      sy = final_scores(arms[y].result, metric).reshape(-1)
      row[metric] = compare(sx, sy)
    out.append(row)
  return out


# ------------------------------------------------------------------------------------------------
# Writing.


def write_json(path: str, obj) -> None:
  checkpoint.atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def save_curves(path: str, arms: dict[str, ArmResult]) -> None:
  """Every arm's curves in one `.npz` (`<arm>/<field>`; a sweep's leading axis is its values,
  listed in `<arm>/<param>`; a batch of maps leads with `[maps]`, its `<arm>/tiles` and
  `<arm>/optimal_success` beside), atomically."""
  arrays = {}
  for name, a in arms.items():
    for field in CURVE_FIELDS:
      if getattr(a.result, field) is not None:  # regret only where it was recorded
        arrays[f"{name}/{field}"] = np.asarray(getattr(a.result, field))
    model_steps = model_steps_of(a.result)
    if model_steps is not None:
      arrays[f"{name}/model_steps"] = model_steps
    for param, values in (a.arm.sweep or {}).items():
      arrays[f"{name}/{param}"] = np.asarray(values, np.float32)
    if a.arm.num_maps is not None:
      arrays[f"{name}/tiles"] = np.asarray(a.arm.env.tiles)
      arrays[f"{name}/optimal_success"] = np.asarray(a.optimum)
  checkpoint.save_arrays(path, arrays)


def _fmt(d: dict, key: str = "mean", digits: int = 3) -> str:
  return f"{d[key]:.{digits}f} [{d['ci_low']:.{digits}f}, {d['ci_high']:.{digits}f}]"


def _signed(d: dict) -> str:
  return f"{d['estimate']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"


def build_report(done: StudyResult) -> str:
  """The standard part of `REPORT.md`: the arms' table, comparisons and caveats."""
  study = done.study
  lines = [f"# {study.title or study.name}", ""]
  if study.intro:
    lines += [study.intro.strip(), ""]
  lines += [
      "Intervals are 95% percentile-bootstrap CIs over seeds. 'Final' is the last 10% of each "
      "run's episodes (exploration included); 'exact greedy' is the exact success probability of "
      "the greedy policy after the last episode (finite-horizon DP, no sampling noise).", "",
      "## Arms", "",
      "| arm | seeds x episodes | final success | exact greedy success | exact optimum | steps per "
      "episode (final) | wall time (s) | env steps | simulated steps |",
      "|---|---|---|---|---|---|---|---|---|"]
  notes = []
  for a in done.arms.values():
    optimum = a.block["optimal_success"]
    opt_text = f"{optimum:.4f}" if np.ndim(optimum) == 0 else (
        f"{np.min(optimum):.3f} to {np.max(optimum):.3f} ({len(optimum)} maps)")
    for label, block in series_blocks(a).items():
      model = f"{block['model_steps']:,}" if "model_steps" in block else "-"
      lines.append(
          f"| {label} | {block['num_seeds']} x {block['num_episodes']:,} | "
          f"{_fmt(block['final_success'])} | {_fmt(block['greedy_success'])} | {opt_text} | "
          f"{_fmt(block['steps_per_episode'], digits=1)} | {a.block['wall_time_s']:.1f} | "
          f"{block['env_steps']:,} | {model} |")
      if block.get("above_optimum"):
        notes.append(f"- {label}: {block['above_optimum']}.")
  sweeps = [a for a in done.arms.values() if a.arm.sweep]
  if any(len(series_blocks(a)) > 1 for a in sweeps):
    lines += ["", "A swept arm's wall time covers all its values (one compiled program)."]
  if notes:
    lines += ["", "Sampled means above the exact optimum:", ""] + notes
  rows = done.summary["comparisons"]
  if rows:
    lines += ["", "## Comparisons", "",
              "| x vs y | metric | difference of means x - y | P(x > y) |", "|---|---|---|---|"]
    labels = {a.arm.name: a.arm.display for a in done.arms.values()}
    for row in rows:
      for metric in ("final_success", "greedy_success"):
        c = row[metric]
        lines.append(f"| {labels[row['x']]} vs {labels[row['y']]} | {metric} | "
                     f"{_signed(c['difference'])} | {c['poi']['estimate']:.3f} "
                     f"[{c['poi']['ci_low']:.3f}, {c['poi']['ci_high']:.3f}] |")
    lines += ["", "A difference whose CI contains 0, or a P(x > y) whose CI contains 0.5, is no "
              "evidence of a difference. P(x > y) is how often a random run of x beats a random "
              "run of y; with bimodal per-seed scores it can sit at 0.5 while the means differ."]
  for a in sweeps:
    if "best" not in a.block:
      continue
    lines += ["", f"## {a.arm.display}: best value against {a.block['best']['final_success']['reference']}",
              "", "| metric | best | best: mean [95% CI] | reference: mean [95% CI] | P(best > "
              "reference) | difference of means | paired difference |", "|---|---|---|---|---|---|---|"]
    for metric, best in a.block["best"].items():
      lines.append(f"| {metric} | {best['best']} | {_fmt(best['best_score'])} | "
                   f"{_fmt(best['reference_score'])} | {best['poi']['estimate']:.3f} "
                   f"[{best['poi']['ci_low']:.3f}, {best['poi']['ci_high']:.3f}] | "
                   f"{_signed(best['difference'])} | {_signed(best['paired_difference'])} |")
    lines += ["", "The best value is picked on the same data it is compared on, so its advantage "
              "is biased upwards (winner's curse); every value ran with the same seed keys, so "
              "the paired difference uses the common random numbers."]
  return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# The standard figures.


def compute_x(result: TrainResult, log_every: int) -> np.ndarray:
  """`[seeds, windows]` real plus simulated env steps spent by the end of each window.

  Real steps per window are exact (`episode_length` window means x `log_every`); a planner's
  simulated steps are spread over its windows in proportion to its real steps, which is exact
  at the end of the run and assumes a constant ratio in between (planning effort per real step
  changes little over a run at a fixed number of simulations)."""
  real = np.cumsum(np.asarray(result.episode_length, np.float64) * log_every, axis=1)
  model_steps = model_steps_of(result)
  if model_steps is None:
    return real
  ratio = model_steps / np.maximum(np.asarray(result.env_steps, np.float64), 1.0)
  return real * (1.0 + ratio[:, None])


def standard_figures(done: StudyResult) -> dict:
  """Writes the standard figures into `done.out`; returns `{stem: Figure}`.

  The unswept arms share one figure of each kind; a swept arm gets its own learning and greedy
  curves, one curve per value (`learning_curves_<arm>`, `greedy_curves_<arm>`)."""
  from lakejax import plots  # pylint: disable=g-import-not-at-top  (matplotlib on demand)

  names = {"learning_curves": "learning_curves", "average_reward": "average_reward",
           "steps_per_episode": "steps_per_episode", "compute_curves": "success_vs_env_steps",
           "regret_curves": "cumulative_regret", "greedy_curves": "greedy_curves",
           "final_success_distribution": "final_success_distribution",
           "policy_maps": "policy_maps", "execution_time": "execution_time"}
  names.update(done.study.figure_names)
  figures = {}
  plain = [a for a in done.arms.values() if not a.arm.sweep]
  if plain:
    figures.update(_curve_figures(done, plain, names, plots))
  one_map = plain and all(a.arm.num_maps is None and np.array_equal(
      np.asarray(a.arm.env.tiles), np.asarray(plain[0].arm.env.tiles)) for a in plain)
  if one_map and names.get("policy_maps"):
    figures[names["policy_maps"]] = _policy_maps(plain, os.path.join(done.out, names["policy_maps"]),
                                                 plots)
  for a in done.arms.values():
    if a.arm.sweep:
      own = {"learning_curves": f"learning_curves_{a.arm.name}",
             "regret_curves": f"cumulative_regret_{a.arm.name}",
             "greedy_curves": f"greedy_curves_{a.arm.name}"}
      colors = plots.sequential_colors(list(a.series()))
      figures.update(_curve_figures(done, [a], own, plots, colors=colors, title=a.arm.display))
  if names.get("execution_time"):
    figures[names["execution_time"]] = plots.execution_times(
        {"lakejax, all seeds": {a.arm.display: a.block["wall_time_s"] for a in done.arms.values()}},
        os.path.join(done.out, names["execution_time"]), paper=None,
        subtitle="each arm's wall time, compile excluded")
  return figures


def _policy_maps(arms: list[ArmResult], path: str, plots):
  """Each arm's most common final greedy policy across seeds on the shared map, with the exact
  success from every state and how many seeds agree."""
  env = arms[0].arm.env
  policies, values, notes = {}, {}, {}
  for a in arms:
    greedy = np.asarray(jax.vmap(a.arm.agent.greedy_policy)(
        jax.tree.map(jax.numpy.asarray, a.result.agent_state)))
    modal, agreement = stats.modal_policy(greedy)
    evaluation = solve.evaluate_policy(env, jax.numpy.asarray(modal))
    policies[a.arm.display] = modal
    values[a.arm.display] = np.asarray(evaluation.success_by_state)
    notes[a.arm.display] = (f"success {float(evaluation.success):.3f}, "
                            f"{100 * float(np.mean(agreement)):.0f}% agree")
  return plots.policy_maps(np.asarray(env.tiles), policies, values, path,
                           value_label="exact success from state", annotations=notes, vmin=0.0,
                           vmax=1.0, title="Most common greedy policy across seeds")


def _curve_figures(done: StudyResult, arms: list[ArmResult], names: dict, plots, colors=None,
                   title: str | None = None) -> dict:
  series = {}  # label -> (result [seeds, ...], layout)
  for a in arms:
    b = a.arm.budget
    layout = layout_lib.make_layout(b.num_episodes, b.log_every, b.eval_every)
    for label, r in a.series().items():
      series[label] = (r, layout)
  optima = [a.optimum for a in arms if np.ndim(a.optimum) == 0]
  optimum = optima[0] if len(optima) == len(arms) and np.allclose(optima, optima[0]) else None
  lengths = [lay.num_episodes for _, lay in series.values()]
  xscale = "log" if max(lengths) >= 10 * min(lengths) else "linear"
  colors = colors or plots.algorithm_colors(list(series))
  smooth = min([done.study.smooth_windows] + [max(1, lay.num_windows // 5)
                                               for _, lay in series.values()])
  field = lambda f: {k: np.asarray(getattr(r, f)) for k, (r, _) in series.items()}
  windows = {k: lay.window_episodes() for k, (_, lay) in series.items()}
  prefix = f"{title}: " if title else ""
  stem = lambda key: os.path.join(done.out, names[key])
  common = dict(x=windows, colors=colors, xscale=xscale, smooth_window=smooth)
  figures = {}
  if names.get("learning_curves"):
    figures[names["learning_curves"]] = plots.success_curves(
        field("success"), None, stem("learning_curves"), optimum=optimum,
        title=f"{prefix}success rate while learning" if prefix else "Success rate while learning",
        **common)
  if names.get("average_reward"):
    figures[names["average_reward"]] = plots.reward_curves(
        field("episode_return"), None, stem("average_reward"), optimum=optimum, **common)
  if names.get("steps_per_episode"):
    figures[names["steps_per_episode"]] = plots.steps_curves(
        field("episode_length"), None, stem("steps_per_episode"), **common)
  planners = [k for k, (r, _) in series.items() if model_steps_of(r) is not None]
  if planners and names.get("compute_curves"):
    # Each seed has its own x (steps spent); the band is drawn along the mean x over seeds.
    steps = {k: compute_x(r, lay.log_every).mean(0) for k, (r, lay) in series.items()}
    figures[names["compute_curves"]] = plots.success_curves(
        field("success"), None, stem("compute_curves"), x=steps, optimum=optimum, colors=colors,
        xscale="log", smooth_window=smooth, xlabel="env steps, real + simulated (log scale)",
        title=f"{prefix}success rate per env step (real + simulated)")
  with_regret = {k: np.cumsum(np.asarray(r.regret, np.float64), 1) * lay.log_every
                 for k, (r, lay) in series.items() if r.regret is not None}
  if with_regret and names.get("regret_curves"):
    stem_name = names["regret_curves"]
    figures[stem_name] = plots.learning_curves(
        with_regret, None, x={k: windows[k] for k in with_regret}, xscale=xscale,
        colors=colors, path=os.path.join(done.out, stem_name),
        ylabel="cumulative exact regret (success probability)",
        title=f"{prefix}cumulative exact regret, sum of V*(s0) - V^pi_k(s0)")
  if names.get("greedy_curves"):
    figures[names["greedy_curves"]] = plots.greedy_success_curves(
        field("greedy_success"), {k: lay.eval_episodes() for k, (_, lay) in series.items()},
        stem("greedy_curves"), optimum=optimum, colors=colors, xscale=xscale,
        title=f"{prefix}greedy policy, exact success" if prefix else "Greedy policy, exact success")
  if names.get("final_success_distribution"):
    figures[names["final_success_distribution"]] = plots.final_success_distribution(
        {k: final_scores(r, "final_success") for k, (r, _) in series.items()},
        stem("final_success_distribution"), optimum=optimum, colors=colors)
  return figures


# ------------------------------------------------------------------------------------------------
# The command line.


@dataclasses.dataclass(frozen=True)
class Launch:
  """Options every study script takes besides its science.

  Attributes:
    out: output folder (created; one run per folder at a time).
    resume: continue from OUT/checkpoints (a changed arm is refused); --no-resume starts over.
    progress: progress bars with ETA.
    quick: the smoke-run preset (few seeds and episodes); flags given beside it still win.
    coordinator_address: HOST:PORT of process 0, to run on several hosts (jax.distributed).
    num_processes: processes in a multi-host run.
    process_id: this process's index, 0 .. num_processes - 1.
    distributed: start jax.distributed from a cluster manager JAX detects (e.g. SLURM).
  """

  out: str = ""
  resume: bool = True
  progress: bool = True
  quick: bool = False
  coordinator_address: str | None = None
  num_processes: int | None = None
  process_id: int | None = None
  distributed: bool = False

  def check_positive_ints(self, *names: str) -> None:
    """For a subclass's `__post_init__`: `ValueError` naming the first field that is not an
    int >= 1."""
    for name in names:
      value = getattr(self, name)
      if not layout_lib.is_int(value) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}")


def cli(config_cls, argv: Sequence[str] | None = None, *, presets: Mapping[str, dict] | None = None,
        description: str | None = None):
  """Parses a study's config: a frozen dataclass (subclassing `Launch`) whose fields are flags.

  `presets` maps a bool field (e.g. `"quick"`) to the values it sets; flags given on the command
  line override them. Validation errors from `config_cls.__post_init__` (a `ValueError`) end the
  program with the message, not a traceback. Starts `jax.distributed` when asked.
  """
  import tyro  # pylint: disable=g-import-not-at-top

  argv = list(sys.argv[1:] if argv is None else argv)
  try:
    default = None
    for flag, values in (presets or {}).items():
      if f"--{flag.replace('_', '-')}" in argv:
        default = config_cls(**{**(dataclasses.asdict(default) if default else {}), flag: True,
                                **values})
    config = tyro.cli(config_cls, args=argv, default=default, description=description)
  except ValueError as e:
    raise SystemExit(f"error: {e}") from None
  start_distributed(config)
  return config


def main(fn: Callable[[], Any]):
  """Runs a study script's `fn`, turning a refusal (`ValueError`: a bad value, a folder in use, a
  checkpoint of another run) into a one-line error and Ctrl-C into a hint to rerun."""
  try:
    return fn()
  except ValueError as e:
    raise SystemExit(f"error: {e}") from None
  except KeyboardInterrupt:
    raise SystemExit("interrupted: rerun the same command to continue where it stopped") from None


def start_distributed(config: Launch) -> None:
  """`jax.distributed.initialize` from the launch options; nothing when none is given."""
  explicit = (config.coordinator_address, config.num_processes, config.process_id)
  if config.distributed:
    jax.distributed.initialize()
  elif any(v is not None for v in explicit):
    if any(v is None for v in explicit):
      raise SystemExit("error: --coordinator-address, --num-processes and --process-id go "
                       "together (or use --distributed under a cluster manager)")
    if not 0 <= config.process_id < config.num_processes:
      raise SystemExit(f"error: --process-id must be in [0, {config.num_processes}), got "
                       f"{config.process_id}")
    jax.distributed.initialize(config.coordinator_address, config.num_processes,
                               config.process_id)


def launch_config(config) -> dict:
  """The config as recorded in `summary.json`: everything but where and how it ran."""
  drop = {f.name for f in dataclasses.fields(Launch)} - {"quick"}
  return {k: v for k, v in dataclasses.asdict(config).items() if k not in drop}
