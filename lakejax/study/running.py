"""Running a study: the output folder and its lock, seed keys, exact optima, every arm's run.

`run_study(study, out)` checks every arm (the study's own checks, then each arm's run through
`driver.prepare_run`) before anything compiles, runs one `run_experiment` per arm with its
checkpoint file under `OUT/checkpoints/`, and writes `summary.json`, `curves.npz`, the figures
and `REPORT.md`, each atomically. Interrupting is safe at any point: a rerun finishes what was
left, bit for bit, and says once per arm what it found on disk. A finished study reruns in
seconds and writes nothing (`up_to_date`): `summary.json` records the format of the code that
wrote it (`SUMMARY_FORMAT`) and a fingerprint of the study's inputs and checkpoint files, so a
summary written by other code, for other arms or over other checkpoints is rebuilt from the
checkpoints, no seed run again. One study runs per output folder at a time.

The exact optimum is computed once per distinct env, in float64 (`exact_optimum`): the summary
reports it and an arm with regret measures its regret from it (rounded once to float32, the
dtype of the curves), so the two never disagree by the float32 DP's rounding.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fractions
import hashlib
import importlib.metadata
import json
import os
from typing import Callable

import jax
import numpy as np

from lakejax import checkpoint
from lakejax import driver
from lakejax import env as env_lib
from lakejax import solve
from lakejax._src import carry
from lakejax._src import identity
from lakejax.study import adaptive
from lakejax.study import figures as figures_lib
from lakejax.study import report as report_lib
from lakejax.study import summary as summary_lib
from lakejax.study.results import ArmResult
from lakejax.study.results import Extra
from lakejax.study.results import StudyResult
from lakejax.study.spec import Arm
from lakejax.study.spec import Study
from lakejax.study.spec import Until
from lakejax.study.spec import check_study

__all__ = (
    "CURVE_FIELDS",
    "SUMMARY_FORMAT",
    "arm_keys",
    "check_out",
    "exact_optimum",
    "folder_lock",
    "random_policy_regret",
    "run_study",
    "save_curves",
    "up_to_date",
    "write_json",
)

# The format of the `summary.json` this code writes (its key `format`). A summary without it, or
# with another, was written by other code: a rerun rebuilds it from the checkpoints.
SUMMARY_FORMAT = "lakejax.study/3"

CURVE_FIELDS = ("success", "episode_return", "episode_length", "greedy_success", "env_steps",
                "model_steps", "regret", "realized_regret", "decision_gap")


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
    raise ValueError(f"cannot create output folder {out!r} ({e.strerror}); pass another "
                     "--out") from None
  if not os.access(out, os.W_OK | os.X_OK):
    raise ValueError(f"output folder {out!r} is not writable; pass another --out")
  return out


@contextlib.contextmanager
def folder_lock(out: str):
  """Holds `OUT/.lock` (an exclusive `flock`) or refuses: one study per folder at a time. The
  kernel drops the lock when its process dies, so a killed run never leaves a stale lock."""
  import fcntl  # POSIX only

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


# One jitted DP for every env (a fresh `jit` per call would compile again each time).
_optimum_of_maps = jax.jit(jax.vmap(lambda e: solve.optimal_success(e).success))


def _widened(x) -> float:
  """A float32 parameter as float64: the simplest fraction (denominator <= 1000) that rounds to
  it, else its exact value. A slip rate of 1/3 is stored as 0.33333334 and widened to 1/3."""
  x32 = np.float32(x)
  simple = fractions.Fraction(float(x32)).limit_denominator(1000)
  return float(simple) if np.float32(float(simple)) == x32 else float(x32)


def exact_optimum(env: env_lib.FrozenLake):
  """The exact optimum in float64 (a float, or `[maps]` for a batch of maps), computed from the
  env's own arrays under x64 with its float32 parameters widened by `_widened`."""
  batched = env.tiles.ndim == 3
  with solve.enable_x64():
    widen = np.vectorize(_widened, otypes=[np.float64])
    env64 = env_lib.FrozenLake(
        tiles=np.asarray(env.tiles), is_slippery=np.asarray(env.is_slippery),
        success_rate=widen(np.asarray(env.success_rate)),
        reward_schedule=widen(np.asarray(env.reward_schedule)),
        max_episode_steps=env.max_episode_steps)
    if not batched:
      env64 = jax.tree.map(lambda x: x[None], env64)
    success = np.asarray(_optimum_of_maps(jax.tree.map(jax.numpy.asarray, env64)), np.float64)
  return success if batched else float(success[0])


def random_policy_regret(env: env_lib.FrozenLake) -> float:
  """The exact regret per episode of the uniformly random policy on one (unbatched) env:
  `exact_optimum(env)` minus the random policy's exact success within the time limit (a
  success probability, so regret over `n` episodes is `n` times it)."""
  uniform = np.full((env.num_states, env.num_actions), 1.0 / env.num_actions, np.float32)
  return float(exact_optimum(env) - solve.evaluate_policy(env, uniform).success)


def _optima(arms) -> dict[str, object]:
  """Arm name -> exact optimum, one DP per distinct env (arms of one map share it)."""
  by_env, out = {}, {}
  for arm in arms:
    fingerprint = (identity.fingerprint(arm.env), arm.env.max_episode_steps)
    if fingerprint not in by_env:
      by_env[fingerprint] = exact_optimum(arm.env)
    out[arm.name] = by_env[fingerprint]
  return out


def inputs_fingerprint(study: Study, config: dict, out: str) -> str:
  """A hash of what a study's outputs are made from: this code's `SUMMARY_FORMAT` and lakejax
  version, the study's definition (arms: names, agents' names, envs, where their seed keys come
  from, budgets, sweeps, tags; comparisons, decisions, text), the script's `config`, and the
  bytes of every checkpoint file under `OUT/checkpoints/`. It runs nothing on a device and reads
  no agent program: an agent changed in code under the same name and config is caught by a
  `--no-resume` run (or by deleting `summary.json`)."""
  spec = {
      "format": SUMMARY_FORMAT, "lakejax": importlib.metadata.version("lakejax"), "config": config,
      "study": [study.name, study.title, study.intro, study.smooth_windows, study.seed,
                repr(study.comparisons), repr(study.decide),
                repr(study.figure_stems())],
      # An arm's keys come from (study.seed, its key path or index) or are its own `keys`.
      "arms": [[arm.name, arm.display, arm.agent.name, identity.fingerprint(arm.env),
                arm.env.max_episode_steps, i, repr(arm.key_path),
                None if arm.keys is None else identity.fingerprint(arm.keys),
                repr(arm.budget), repr(arm.sweep), repr(dict(arm.tags)), arm.regret,
                arm.num_maps, repr(arm.reference)] for i, arm in enumerate(study.arms)],
  }
  digest = hashlib.sha256(json.dumps(spec, sort_keys=True, default=repr).encode())
  root = os.path.join(out, "checkpoints")
  for folder, _, files in sorted(os.walk(root)):
    for name in sorted(f for f in files if not f.startswith(".tmp-")):
      path = os.path.join(folder, name)
      digest.update(os.path.relpath(path, root).encode() + b"\0")
      with open(path, "rb") as f:
        for block in iter(lambda f=f: f.read(1 << 20), b""):
          digest.update(block)
  return digest.hexdigest()[:32]


def up_to_date(out: str, fingerprint: str) -> dict | None:
  """The summary in `out` when it, `REPORT.md` and `curves.npz` were written by this code
  (`SUMMARY_FORMAT`) from the inputs of `fingerprint` (`inputs_fingerprint`); else None."""
  try:
    with open(os.path.join(out, "summary.json")) as f:
      summary = json.load(f)
  except (OSError, ValueError):
    return None
  if not isinstance(summary, dict) or summary.get("format") != SUMMARY_FORMAT or summary.get(
      "inputs_fingerprint") != fingerprint:
    return None
  if not all(os.path.isfile(os.path.join(out, f)) for f in ("REPORT.md", "curves.npz")):
    return None
  return summary


def _say_resumed(study: Study, out: str, resume: bool) -> None:
  """Prints, once per arm with checkpoints on disk, what a resumed run found and what is left."""
  if not resume:
    return
  for arm in study.arms:
    u = arm.budget.num_seeds
    if not isinstance(u, Until):
      found = carry.checkpoint_progress(os.path.join(out, "checkpoints", f"{arm.name}.npz"))
      if found is None:
        continue
      done, total = found
      if done >= total:
        print(f"{arm.name}: finished: nothing to run", flush=True)
      else:
        per = arm.budget.num_episodes // total
        print(f"{arm.name}: resumed {done} of {total} chunks ({done * per:,} of "
              f"{arm.budget.num_episodes:,} episodes per seed) from its checkpoint; "
              f"{total - done} chunks left to run", flush=True)
      continue
    complete, partial, lo = 0, None, 0
    while lo < u.max_seeds:
      hi = min(lo + u.batch, u.max_seeds)
      found = carry.checkpoint_progress(
          os.path.join(out, "checkpoints", arm.name, f"seeds_{lo}-{hi}.npz"))
      if found is None:
        break
      if found[0] < found[1]:
        partial = found
        break
      complete, lo = complete + 1, hi
    if not complete and partial is None:
      continue
    batches = -(-u.max_seeds // u.batch)
    text = f"{arm.name}: resumed {complete} of at most {batches} batches ({lo} seeds)"
    if partial is not None:
      text += f" and {partial[0]} of {partial[1]} chunks of the next"
    left = batches - complete
    if not left:
      print(f"{arm.name}: finished: nothing to run (all {u.max_seeds} seeds on disk)", flush=True)
    else:
      print(f"{text} from checkpoints; at most {left} batches left to run, as its stopping rule "
            "decides", flush=True)


def nothing_learned(arms: dict[str, ArmResult],
                    fraction: float = summary_lib.LEARNED_FRACTION) -> bool:
  """Whether every arm's final success (each series', a batch of maps' mean) is below `fraction`
  of its exact optimum (the mean optimum over maps); False when no arm has an optimum above 0."""
  judged = False
  for a in arms.values():
    optimum = float(np.mean(a.optimum))
    if optimum <= 0:
      continue
    judged = True
    if any(s.block["final_success"]["estimate"] >= fraction * optimum for s in a.series):
      return False
  return judged


NOTHING_LEARNED = ("no arm learned within the budget (every final success is below 10% of its "
                   "exact optimum): raise the episodes")


def arm_keys(study: Study, index: int, arm: Arm) -> jax.Array:
  """The arm's seed keys (see `Arm.key_path`); for an `Until` budget, `[max_seeds, 2]` of which
  a run takes the first ones."""
  if arm.keys is not None:
    return arm.keys
  key = jax.random.PRNGKey(study.seed)
  for i in arm.key_path if arm.key_path is not None else (index,):
    key = jax.random.fold_in(key, i)
  if isinstance(arm.budget.num_seeds, Until):
    return jax.random.split(key, arm.budget.num_seeds.max_seeds)
  if arm.num_maps is None:
    return jax.random.split(key, arm.budget.num_seeds)
  # Map m's keys depend only on (key, m): a map's runs do not change with the number of maps.
  return jax.vmap(lambda m: jax.random.split(jax.random.fold_in(key, m), arm.budget.num_seeds))(
      np.arange(arm.num_maps))


def _prepare(study: Study, out: str, resume: bool, progress: bool, optima: dict | None = None):
  """`(arm, keys, checkpoint file under OUT/checkpoints/) -> driver.PreparedRun`: every
  check of the arm's run, before anything compiles; `ValueError` naming the arm. With `optima`
  (arm name -> `exact_optimum`), an arm with regret measures it from that `V*`, the one its
  summary reports (rounded once to float32), not from the runner's own float32 DP."""

  def prepare(arm: Arm, keys, path: str):
    b, path = arm.budget, os.path.join(out, "checkpoints", path)
    if driver.writes_files():
      os.makedirs(os.path.dirname(path), exist_ok=True)
    description = arm.display
    if isinstance(b.num_seeds, Until):
      description = f"{arm.display}, {len(keys)} seeds"
    try:
      return driver.prepare_run(arm.agent, arm.env, keys, driver.RunConfig(
          b.num_episodes, log_every=b.log_every, eval_every=b.eval_every,
          chunk_episodes=b.chunk_episodes, checkpoint_path=path, resume=resume,
          config={"study": study.name, "arm": arm.name}, progress=progress,
          description=description, sweep=dict(arm.sweep) if arm.sweep else None,
          regret=arm.regret,
          optimal_value=optima[arm.name] if arm.regret and optima is not None else None))
    except ValueError as e:
      raise ValueError(f"arm {arm.name!r}: {e}") from None

  return prepare


def run_study(study: Study, out: str, *, config: dict | None = None,
              analyse: Callable[[StudyResult], Extra] | None = None, resume: bool = True,
              progress: bool = True, provenance: dict | None = None) -> StudyResult:
  """Runs (or resumes) every arm and writes `summary.json`, `curves.npz`, figures, `REPORT.md`.

  Args:
    study: the `Study`.
    out: the output folder (created; refused if it is a file or not writable, or while another
      study holds it).
    config: the script's config, recorded in `summary.json` (JSON values).
    analyse: the study's own analysis, `StudyResult -> Extra`, run after the standard summary.
    resume: continue from `OUT/checkpoints/`; False starts every arm over.
    progress: a progress bar with ETA per arm.
    provenance: `{"command", "commit"}` recorded in `summary.json` (default:
      `summary.provenance()` of this process).

  Returns:
    The `StudyResult`; its `summary` is what `summary.json` holds (`analyse` saw it without its
    own part).
  """
  check_study(study)
  writer = driver.writes_files()
  out = check_out(out) if writer else os.fspath(out)
  config = json.loads(json.dumps(config or {}))
  # A finished study is found before any JAX work (seed keys, checks, optima). With several
  # processes every one runs every arm (their collectives must match), so only a lone process
  # may find it finished and skip it.
  if writer and resume and jax.process_count() == 1:
    with folder_lock(out):
      found = up_to_date(out, inputs_fingerprint(study, config, out))
    if found is not None:
      for arm in study.arms:
        print(f"{arm.name}: finished: nothing to run", flush=True)
      print(f"{out}: summary.json, REPORT.md and curves.npz are up to date; nothing written",
            flush=True)
      return StudyResult(study=study, out=out, config=config, arms={}, summary=found)
  check = _prepare(study, out, resume, progress)
  keys = {arm.name: arm_keys(study, i, arm) for i, arm in enumerate(study.arms)}
  until = [arm for arm in study.arms if isinstance(arm.budget.num_seeds, Until)]
  fixed = [arm for arm in study.arms if not isinstance(arm.budget.num_seeds, Until)]
  prepared = {arm.name: check(arm, keys[arm.name], f"{arm.name}.npz") for arm in fixed}
  for arm in until:  # the first batch stands for all (one shape)
    check(arm, keys[arm.name][:arm.budget.num_seeds.batch],
          os.path.join(arm.name, f"seeds_0-{arm.budget.num_seeds.batch}.npz"))
  with folder_lock(out) if writer else contextlib.nullcontext():
    if writer:
      _say_resumed(study, out, resume)
    optima = _optima(study.arms)  # one DP per distinct env, for the summary and the regret
    runs = {arm.name: driver.run_prepared(driver.with_optimal_value(
        prepared[arm.name], optima[arm.name] if arm.regret else None)) + (None,) for arm in fixed}
    prepare = _prepare(study, out, resume, progress, optima)  # Until arms' batches
    decisions, race_blocks = [], []
    if until:
      adaptive_runs, decisions, race_blocks = adaptive.run_until_arms(study, until, keys, prepare,
                                                                      optima)
      runs.update(adaptive_runs)
    arms = {}
    for arm in study.arms:
      result, timing, stopping = runs[arm.name]
      arms[arm.name] = summary_lib.summarise_arm(arm, result, timing, optima[arm.name],
                                                 study.smooth_windows, stopping=stopping)
      _print_arm(arms[arm.name])
    flat = nothing_learned(arms)
    summary = {
        "format": SUMMARY_FORMAT, "study": study.name, "config": config,
        "versions": summary_lib.versions(),
        "provenance": provenance or summary_lib.provenance(),
        "arms": {name: a.block for name, a in arms.items()},
        "comparisons": summary_lib.comparisons(study, arms),
        **({"decisions": decisions} if study.decide else {}),
        **({"races": race_blocks} if study.races else {}),
        "nothing_learned": flat, "nothing_learned_message": NOTHING_LEARNED if flat else None,
    }
    done = StudyResult(study=study, out=out, config=config, arms=arms, summary=summary)
    extra = analyse(done) if analyse is not None else Extra()
    if writer:
      save_curves(os.path.join(out, "curves.npz"), arms)
      figures_lib.standard_figures(done)
      if extra.figures is not None:
        extra.figures(out)
      checkpoint.atomic_write_text(os.path.join(out, "REPORT.md"),
                                   report_lib.build_report(done) + extra.report)
      # Last, with the fingerprint of the checkpoints as they now are: a summary on disk with
      # this code's format means every output beside it is complete.
      write_json(os.path.join(out, "summary.json"),
                 {**summary, **extra.summary,
                  "inputs_fingerprint": inputs_fingerprint(study, config, out)})
      print(f"wrote {out}/summary.json, curves.npz, REPORT.md and figures", flush=True)
  return dataclasses.replace(done, summary={**summary, **extra.summary})


def _print_arm(a: ArmResult) -> None:
  for s in a.series:
    f, g = s.block["final_success"], s.block["greedy_success"]
    print(f"  {s.label}: final success {report_lib.format_interval(f, 4)}, exact greedy "
          f"{g['estimate']:.4f}", flush=True)
  compile_s = a.timing.compile_s
  compiled = "compile not recorded" if compile_s is None else f"{compile_s:.1f} s compile"
  print(f"  {a.arm.display}: {a.timing.run_s:.1f} s run + {compiled}", flush=True)


def write_json(path: str, obj) -> None:
  checkpoint.atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def save_curves(path: str, arms: dict[str, ArmResult]) -> None:
  """Every arm's curves in one `.npz` (`<arm>/<field>`; a sweep's leading axis is its values,
  listed in `<arm>/<param>`; a batch of maps leads with `[maps]`, its `<arm>/tiles` and
  `<arm>/optimal_success` beside), atomically."""
  arrays = {}
  for name, a in arms.items():
    for field in CURVE_FIELDS:
      value = getattr(a.result, field)
      if value is not None:  # regret and model steps only where recorded
        arrays[f"{name}/{field}"] = np.asarray(value, np.int64 if field == "model_steps" else None)
    for param, values in (a.arm.sweep or {}).items():
      arrays[f"{name}/{param}"] = np.asarray(values, np.float32)
    if a.arm.num_maps is not None:
      arrays[f"{name}/tiles"] = np.asarray(a.arm.env.tiles)
      arrays[f"{name}/optimal_success"] = np.asarray(a.optimum)
  checkpoint.save_arrays(path, arrays)
