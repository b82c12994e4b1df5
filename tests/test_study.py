"""lakejax.study: the harness's pieces on hand-made numbers, its refusals, and a study used the way
a user does: killed (SIGKILL) at random points and rerun, rerun when finished, started twice on
one folder, given a damaged checkpoint or an output path that is a file.

The subprocess tests run `tests/_study_worker.py` with a persistent compilation cache shared by
the test's processes, so each rerun compiles nothing new.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np
import pytest

import _study_worker
import lakejax
from _run_worker import worker_env
from helpers.interrupt import interrupted_after_saves
from lakejax import agents
from lakejax import checkpoint
from lakejax import driver
from lakejax import study

WORKER = os.path.abspath(_study_worker.__file__)
# test_study_rerun and test_multihost share the session's `finished` reference run (conftest.py):
# one worker runs the three files.
pytestmark = pytest.mark.xdist_group("study")
ENV = lakejax.make("FrozenLake-v1")


def _arm(name="a", **kwargs):
  return study.Arm(name, kwargs.pop("agent", agents.q_learning()), kwargs.pop("env", ENV),
                   kwargs.pop("budget", study.Budget(2, 100, log_every=10)), **kwargs)


# ------------------------------------------------------------------------------------------------
# Pieces, on hand-made numbers.


def test_compare_and_best_value_on_hand_made_scores():
  x, y = np.full(6, 0.6), np.full(6, 0.4)
  c = study.compare(x, y, paired=True)
  assert c["difference"]["estimate"] == pytest.approx(0.2)
  assert c["poi"]["estimate"] == 1.0 and c["paired_difference"]["estimate"] == pytest.approx(0.2)
  assert study.compare(y, x)["poi"]["estimate"] == 0.0
  # A swept arm whose second value is better: best c = 2, compared with the reference c = 1.4.
  success = np.stack([np.full((6, 10), 0.4), np.full((6, 10), 0.6)])  # [P, seeds, windows]
  result = lakejax.TrainResult(success=success, episode_return=success, episode_length=success,
                               greedy_success=success, env_steps=np.ones((2, 6)), agent_state=None)
  arm = _arm(sweep={"c": [1.4, 2.0]}, reference={"c": 1.4}, tags={"algorithm": "omcts"})
  a = study.summarise_arm(arm, result, lakejax.Timing(0.0, 1.0), 0.74, 10)
  best = a.block["best"]["final_success"]
  assert (best["best"] == "c = 2" and best["reference"] == "c = 1.4"
          and not best["best_is_reference"])
  assert best["difference"]["estimate"] == pytest.approx(0.2)
  # Each sweep value is a series with the arm's tags plus its value, and a block in one schema.
  assert [s.tags for s in a.series] == [{"algorithm": "omcts", "c": 1.4},
                                        {"algorithm": "omcts", "c": 2.0}]
  assert set(a.series[1].block["final_success"]) == {"estimate", "low", "high", "level", "method",
                                                     "n"}
  assert a.series[1].block["final_success"]["estimate"] == pytest.approx(0.6)


def test_select_and_group_by_tags():
  result = lakejax.TrainResult(success=np.full((3, 10), 0.5), episode_return=np.zeros((3, 10)),
                               episode_length=np.ones((3, 10)), greedy_success=np.zeros((3, 1)),
                               env_steps=np.ones(3), agent_state=None)
  arms = {}
  for name, tags in (("a", {"map": "4x4", "algo": "q"}), ("b", {"map": "8x8", "algo": "q"}),
                     ("c", {"map": "4x4", "algo": "mcts"})):
    arms[name] = study.summarise_arm(_arm(name, tags=tags), result, lakejax.Timing(0.0, 1.0), 0.7,
                                     10)
  done = study.StudyResult(study.Study("s", tuple(a.arm for a in arms.values())), "", {}, arms, {})
  assert [a.arm.name for a in done.select(map="4x4")] == ["a", "c"]
  assert [a.arm.name for a in done.select(map="4x4", algo="q")] == ["a"]
  assert done.select(map="5x5") == []
  assert {k: [a.arm.name for a in v] for k, v in done.group("map").items()} == {
      "4x4": ["a", "c"], "8x8": ["b"]}
  assert [s.label for s in done.series(algo="mcts")] == ["c"]


def test_all_zero_success_gets_the_exact_binomial_interval():
  zero = study.rate_interval(np.zeros(40), episodes_per_seed=5)  # 200 episodes, none succeeded
  assert zero["method"] == "clopper_pearson" and zero["low"] == 0.0
  assert zero["high"] == pytest.approx(1 - 0.025 ** (1 / 200))
  one = study.rate_interval(np.ones(40), episodes_per_seed=5)
  assert one["low"] == pytest.approx(0.025 ** (1 / 200)) and one["high"] == 1.0
  mixed = study.rate_interval(np.r_[np.zeros(39), 1.0], episodes_per_seed=5)
  assert mixed["method"] == "bootstrap"


def test_a_sampled_mean_above_the_optimum_is_explained_with_its_sample_size():
  block = {"final_success": {"estimate": 0.775}, "num_seeds": 8, "final_episodes_per_seed": 5}
  note = study.above_optimum_note(block, 0.744)
  assert "sampling noise" in note and "8 seeds x 5 final episodes = 40 episodes" in note
  assert study.above_optimum_note({**block, "final_success": {"estimate": 0.7}}, 0.744) is None


@pytest.mark.parametrize("arms, message", [
    ((), "at least one Arm"),
    ((_arm("a"), _arm("a")), "unique"),
    ((_arm("no spaces"),), "letters, digits"),
    ((_arm(budget=study.Budget(0, 100)),), "arm 'a': budget.num_seeds"),
    ((_arm(sweep={"c": [1.0]}, reference={"c": 2.0}, agent=agents.optimized_mcts()),),
     "not a value of the sweep"),
    ((_arm(tags={"map": None}),), "arm 'a': tags must map str to"),
    ((_arm(tags={"c": "x"}, sweep={"c": [1.0]}, agent=agents.optimized_mcts()),),
     "tags \\['c'\\] are swept params"),
])
def test_bad_studies_are_refused_naming_the_arm(arms, message):
  with pytest.raises(ValueError, match=message):
    study.check_study(study.Study("s", arms))


def test_unknown_figures_are_refused():
  with pytest.raises(ValueError, match="not standard figures"):
    study.check_study(study.Study("s", (_arm(),), figures=["learning_curve"]))
  assert study.Study("s", (), figures=["learning_curves"]).figure_stems() == {
      "learning_curves": "learning_curves"}
  assert study.Study("s", ()).figure_stems() == study.FIGURES


def test_a_bad_budget_is_refused_naming_the_arm_before_any_compute(tmp_path, monkeypatch):
  monkeypatch.setattr(driver, "run_prepared", lambda *a, **k: pytest.fail("computed"))
  s = study.Study("s", (_arm("ok"), _arm(budget=study.Budget(2, 100, log_every=30))))
  with pytest.raises(ValueError, match="arm 'a': num_episodes"):
    study.run_study(s, str(tmp_path), progress=False)


def test_a_sweep_over_a_parameter_the_agent_ignores_is_refused(tmp_path):
  s = study.Study("s", (_arm(agent=agents.q_learning(epsilon=lambda k: 0.1),
                             sweep={"epsilon": [0.1, 0.2]}),))
  with pytest.raises(ValueError, match="not read by this q_learning"):
    study.run_study(s, str(tmp_path), progress=False)


# The child after `fork` runs only syscalls and `check_out`, then `os._exit`: no JAX, no threads.
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
def test_output_paths_that_cannot_be_written_are_refused_before_any_compute(tmp_path, monkeypatch):
  monkeypatch.setattr(driver, "run_prepared", lambda *a, **k: pytest.fail("computed"))
  a_file = tmp_path / "file"
  a_file.write_text("")
  s = study.Study("s", (_arm(),))
  with pytest.raises(ValueError, match="is an existing file; pass another --out"):
    study.run_study(s, str(a_file))
  with pytest.raises(ValueError, match="cannot create output folder"):
    study.run_study(s, str(a_file / "below"))
  # A folder that exists (with its checkpoints/) but cannot be written to. Root ignores
  # permissions (and CI runs as root), so the check runs in a child that drops to `nobody`.
  parent = tempfile.mkdtemp(prefix="lakejax-ro-")
  try:
    os.chmod(parent, 0o755)
    locked = os.path.join(parent, "ro")
    os.makedirs(os.path.join(locked, "checkpoints"))
    os.chmod(locked, 0o555)
    if os.geteuid() != 0:
      with pytest.raises(ValueError, match="not writable"):
        study.run_study(s, locked)
      return
    pid = os.fork()
    if pid == 0:  # the child: only syscalls and Python, then exit without cleanup
      code = 3
      try:
        os.setgid(65534)
        os.setuid(65534)
        study.check_out(locked)
        code = 1  # accepted: the check is broken
      except ValueError as e:
        code = 0 if "is not writable; pass another --out" in str(e) else 2
      finally:
        os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, "the unwritable folder was not refused"
  finally:
    shutil.rmtree(parent, ignore_errors=True)


def test_the_folder_lock_refuses_a_second_holder(tmp_path):
  with study.folder_lock(str(tmp_path)):
    with pytest.raises(ValueError, match=f"in use by process {os.getpid()}"):
      with study.folder_lock(str(tmp_path)):
        pass
  with study.folder_lock(str(tmp_path)):  # released on exit
    pass


def test_cli_presets_flags_and_launch_errors(capsys):
  config = study.cli(_study_worker.WorkerConfig, ["--quick", "--seeds", "3"],
                     presets={"quick": {"seeds": 2, "episodes": 100}})
  assert (config.quick, config.seeds, config.episodes) == (True, 3, 100)  # the flag wins
  with pytest.raises(SystemExit, match="go together"):
    study.cli(_study_worker.WorkerConfig, ["--num-processes", "2"])
  with pytest.raises(SystemExit, match=r"--process-id must be in \[0, 2\)"):
    study.cli(_study_worker.WorkerConfig, ["--coordinator-address", "localhost:1",
                                           "--num-processes", "2", "--process-id", "2"])


# ------------------------------------------------------------------------------------------------
# In one process: interruptions at chosen points.


def assert_same_curves(out, reference, arms=None):
  """`out`'s curves equal the reference run's: all of them, or those of `arms` (names)."""
  curves = _study_worker.read_curves(out)
  if arms is not None:
    reference = {k: v for k, v in reference.items() if k.split("/")[0] in arms}
  assert curves.keys() == reference.keys()
  for k, v in reference.items():
    np.testing.assert_array_equal(curves[k], v, err_msg=k)


@pytest.mark.slow  # a study interrupted in a subprocess, then rerun
def test_ctrl_c_mid_arm_then_rerun_reports_the_whole_wall_time(finished, tmp_path, monkeypatch):
  _, _, reference = finished
  out = str(tmp_path)
  make = lambda: _study_worker.make_study(_study_worker.WorkerConfig(out=out))
  with interrupted_after_saves(monkeypatch, 3) as saves:  # the q arm's third of six chunks
    study.run_study(make(), out, progress=False)
  _, meta = checkpoint.load_arrays(saves[-1])
  partial = meta["run_s"]
  assert meta["chunks_done"] == 3 and partial > 0
  done = study.run_study(make(), out, progress=False)
  assert_same_curves(out, reference)
  _, meta = checkpoint.load_arrays(saves[-1])
  assert done.summary["arms"]["q"]["wall_time_s"] == meta["run_s"] > partial


@pytest.mark.slow  # a study interrupted in a subprocess, then rerun
def test_interrupted_report_writing_then_rerun(finished, tmp_path, monkeypatch):
  _, _, reference = finished
  out = str(tmp_path)
  make = lambda: _study_worker.make_study(_study_worker.WorkerConfig(out=out))

  def interrupt(*_):
    raise KeyboardInterrupt

  monkeypatch.setattr(study.running, "write_json", interrupt)
  with pytest.raises(KeyboardInterrupt):
    study.run_study(make(), out, progress=False)
  assert not os.path.exists(os.path.join(out, "summary.json"))
  monkeypatch.undo()
  study.run_study(make(), out, progress=False)
  assert_same_curves(out, reference)
  assert json.load(open(os.path.join(out, "summary.json")))["arms"].keys() == {"q", "omcts", "mwp"}
  assert not [n for n in os.listdir(out) if n.startswith(".tmp")]


def test_a_finished_study_reruns_without_recomputing(finished, tmp_path):
  out, summary, reference = finished
  copy = str(tmp_path / "copy")
  shutil.copytree(out, copy)
  os.remove(os.path.join(copy, "REPORT.md"))
  done = study.run_study(_study_worker.make_study(_study_worker.WorkerConfig(out=copy)), copy,
                         progress=False)
  for name, block in done.summary["arms"].items():
    # Nothing ran or compiled: the compile time is the one its checkpoint recorded.
    assert block["compile_time_s"] == summary["arms"][name]["compile_time_s"] > 0, name
    assert block["wall_time_s"] == summary["arms"][name]["wall_time_s"], name
  assert_same_curves(copy, reference)
  assert os.path.isfile(os.path.join(copy, "REPORT.md"))


def test_a_damaged_checkpoint_names_the_file_and_what_to_do(finished, tmp_path):
  out, _, _ = finished
  copy = str(tmp_path / "copy")
  shutil.copytree(out, copy)
  path = os.path.join(copy, "checkpoints", "omcts.npz")
  data = open(path, "rb").read()
  open(path, "wb").write(data[: len(data) // 2])
  with pytest.raises(ValueError, match=f"{path}.*(delete it|damaged)"):
    study.run_study(_study_worker.make_study(_study_worker.WorkerConfig(out=copy)), copy,
                    progress=False)


def test_a_changed_arm_is_refused_with_its_checkpoint(finished, tmp_path):
  out, _, _ = finished
  copy = str(tmp_path / "copy")
  shutil.copytree(out, copy)
  with pytest.raises(ValueError, match="checkpoints/q.npz was written for another run"):
    study.run_study(_study_worker.make_study(_study_worker.WorkerConfig(out=copy, seeds=7)), copy,
                    progress=False)


# ------------------------------------------------------------------------------------------------
# As a user runs it: a script, killed with SIGKILL, rerun, started twice.


def study_worker_env(cache):
  env = worker_env()
  env["JAX_COMPILATION_CACHE_DIR"] = str(cache)
  env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
  return env


def _start(out, cache, *flags):
  return subprocess.Popen([sys.executable, WORKER, "--out", str(out), "--no-progress", *flags],
                          env=study_worker_env(cache), stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)


def _finish(proc, timeout=300):
  stdout, stderr = proc.communicate(timeout=timeout)
  assert proc.returncode == 0, stderr[-3000:]
  return stdout


@pytest.mark.slow
@pytest.mark.timeout(900)  # three whole runs of the worker study, each a fresh process
def test_sigkill_at_random_points_then_rerun_gives_the_same_curves(finished, tmp_path,
                                                                   compile_cache):
  _, _, reference = finished
  cache = compile_cache
  t0 = time.perf_counter()
  _finish(_start(tmp_path / "warm", cache))  # times a whole run (its programs are in the cache)
  duration = time.perf_counter() - t0
  rng = np.random.default_rng(0)
  # One kill in each half of a run (compiles and early arms; late arms and the report), then a
  # plain rerun finishes it.
  for i, (low, high) in enumerate(((0.05, 0.5), (0.5, 0.98))):
    out = tmp_path / f"kill{i}"
    proc = _start(out, cache)
    time.sleep(rng.uniform(low, high) * duration)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    _finish(_start(out, cache))
    assert_same_curves(str(out), reference)
    summary = json.load(open(out / "summary.json"))
    assert all(b["wall_time_s"] > 0 for b in summary["arms"].values())


@pytest.mark.slow
def test_two_runs_on_one_folder_the_second_refuses(finished, tmp_path, compile_cache):
  _, _, reference = finished
  cache, out = compile_cache, tmp_path / "out"
  first = _start(out, cache)
  lock = out / ".lock"
  deadline = time.time() + 120
  while not (lock.exists() and lock.read_text().startswith("process")) and time.time() < deadline:
    time.sleep(0.05)
  second = _start(out, cache)
  _, stderr = second.communicate(timeout=120)
  assert second.returncode != 0 and "Traceback" not in stderr
  assert stderr.strip().splitlines()[-1].startswith(
      f"error: output folder '{out}' is in use by process")
  _finish(first)
  assert_same_curves(str(out), reference)


@pytest.mark.slow
def test_bad_input_from_the_command_line_is_one_line(tmp_path, compile_cache):
  a_file = tmp_path / "file"
  a_file.write_text("")
  proc = _start(a_file, compile_cache)
  _, stderr = proc.communicate(timeout=120)
  assert proc.returncode != 0 and "Traceback" not in stderr
  assert stderr.strip() == (
      f"error: output folder '{a_file}' is an existing file; pass another --out")
