"""What a user sees when a study is rerun or resumed, learns nothing, or reports small values.

A finished study rerun writes nothing (its files stay byte for byte), says so per arm, and keeps
each arm's own compile time; a summary written by older code is rebuilt from the checkpoints
without running a seed; a resumed run says what it found; a study that learns nothing says so.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys

import numpy as np
import pytest

import _study_worker
import lakejax
from helpers.interrupt import interrupted_after_saves
from lakejax import agents
from lakejax import checkpoint
from lakejax import study
from lakejax._src import programs
from lakejax.study import report as report_lib
from lakejax.study import summary as summary_lib

cli_lib = sys.modules["lakejax.study.cli"]  # `study.cli` is the function of that name
pytestmark = pytest.mark.xdist_group("study")
OUTPUTS = ("summary.json", "REPORT.md", "curves.npz")


def _bytes(out):
  return {name: open(os.path.join(out, name), "rb").read() for name in OUTPUTS}


ARMS = ("q", "omcts", "mwp")


def _run(out, **config):
  make = _study_worker.make_study(_study_worker.WorkerConfig(out=out, **config))
  return study.run_study(make, out, progress=False)


@pytest.fixture(scope="module")
def first(finished):
  """The session's finished run of the worker's study: `(out, its output bytes, summary)`."""
  out, summary, _ = finished
  return out, _bytes(out), summary


def _copy(first, tmp_path):
  copy = str(tmp_path / "copy")
  shutil.copytree(first[0], copy)
  return copy


def _no_compute(monkeypatch):
  def refuse(*_, **__):
    raise AssertionError("a seed ran")
  monkeypatch.setattr(programs, "compiled_advance", refuse)


def test_a_finished_study_rerun_writes_nothing_and_says_so(first, tmp_path, monkeypatch, capsys):
  copy = _copy(first, tmp_path)
  _no_compute(monkeypatch)
  capsys.readouterr()
  done = _run(copy)
  lines = capsys.readouterr().out.splitlines()
  assert lines[:3] == [f"{name}: finished: nothing to run" for name in ARMS]
  assert "up to date; nothing written" in lines[3] and len(lines) == 4
  assert _bytes(copy) == first[1]
  assert done.summary == json.loads(first[1]["summary.json"])
  # A second rerun is as quiet.
  _run(copy)
  assert _bytes(copy) == first[1]


def test_the_files_of_older_code_are_rebuilt_without_running_a_seed(first, tmp_path,
                                                                     monkeypatch, capsys):
  # As the code before the format marker wrote them: a summary without `format`, checkpoints
  # without a compile time (here q's).
  copy = _copy(first, tmp_path)
  path = os.path.join(copy, "summary.json")
  old = json.load(open(path))
  del old["format"]
  open(path, "w").write(json.dumps(old))
  q = os.path.join(copy, "checkpoints", "q.npz")
  arrays, meta = checkpoint.load_arrays(q)
  del meta["compile_s"]
  checkpoint.save_arrays(q, arrays, meta)
  _no_compute(monkeypatch)
  capsys.readouterr()
  done = _run(copy)
  printed = capsys.readouterr().out
  rebuilt = json.load(open(path))
  assert rebuilt["format"] == study.running.SUMMARY_FORMAT
  assert done.summary["arms"].keys() == set(ARMS)
  # Not recorded is None, never 0; the other arms keep the compile times their runs recorded.
  assert rebuilt["arms"]["q"]["compile_time_s"] is None
  assert "Q-learning: " in printed and "s run + compile not recorded" in printed
  for name in ARMS:
    ours, theirs = rebuilt["arms"][name], first[2]["arms"][name]
    if name != "q":
      assert ours["compile_time_s"] == theirs["compile_time_s"] > 0, name
    assert ours["wall_time_s"] == theirs["wall_time_s"], name
  assert open(os.path.join(copy, "curves.npz"), "rb").read() == first[1]["curves.npz"]
  # Rebuilt by this code, it is up to date: the next rerun writes nothing.
  before = _bytes(copy)
  _run(copy)
  assert _bytes(copy) == before


def test_a_changed_checkpoint_or_config_is_not_up_to_date(first, tmp_path):
  copy = _copy(first, tmp_path)
  make = lambda **c: _study_worker.make_study(_study_worker.WorkerConfig(out=copy, **c))
  fingerprint = lambda s, c=None: study.running.inputs_fingerprint(s, c or {}, copy)
  assert study.running.up_to_date(copy, fingerprint(make())) is not None
  assert study.running.up_to_date(copy, fingerprint(make(), {"seeds": 7})) is None
  assert study.running.up_to_date(copy, fingerprint(make(episodes=700))) is None
  os.remove(os.path.join(copy, "checkpoints", "mwp.npz"))
  assert study.running.up_to_date(copy, fingerprint(make())) is None


def test_a_resumed_run_says_what_it_found_once_per_arm(tmp_path, monkeypatch, capsys):
  out = str(tmp_path)
  with interrupted_after_saves(monkeypatch, 2):  # the q arm's second of six chunks is on disk
    _run(out, arms=("q",))
  capsys.readouterr()
  _run(out, arms=("q",))
  lines = capsys.readouterr().out.splitlines()
  assert lines[0] == ("q: resumed 2 of 6 chunks (200 of 600 episodes per seed) from its "
                      "checkpoint; 4 chunks left to run")
  assert sum(line.startswith("q:") for line in lines) == 1, lines  # once


def test_each_arm_reports_its_own_compile_time_whichever_compiled_first(tmp_path):
  # Two arms of one program (the worker's q, likely still in this process's cache): the one that
  # finds it compiled reports what compiling it took, not 0.
  env = lakejax.make("FrozenLake-v1")
  budget = study.Budget(6, 600, log_every=20, chunk_episodes=100)
  arms = tuple(study.Arm(name, agents.q_learning(), env, budget, key_path=(i,))
               for i, name in enumerate(("one", "two")))
  done = study.run_study(study.Study("same", arms, figures=()), str(tmp_path), progress=False)
  one, two = (done.summary["arms"][n]["compile_time_s"] for n in ("one", "two"))
  assert one == two > 0


def test_a_study_that_learns_nothing_says_so_and_ranks_nothing(tmp_path):
  env = lakejax.make("FrozenLake8x8-v1")
  budget = study.Budget(2, 40, log_every=5)
  arms = tuple(study.Arm(name, agents.q_learning(), env, budget, f"Q-learning, keys {i}",
                         key_path=(i,)) for i, name in enumerate(("q", "q2")))  # one compile
  done = study.run_study(study.Study("flat", arms, figures=()), str(tmp_path), progress=False)
  summary = json.load(open(tmp_path / "summary.json"))
  assert summary["nothing_learned"] is True
  assert "raise the episodes" in summary["nothing_learned_message"]
  report = open(tmp_path / "REPORT.md").read()
  assert "**No arm learned within the budget" in report.splitlines()[4]
  assert "## Comparisons" not in report and "P(x > y)" not in report
  for name in ("q", "q2"):
    block = summary["arms"][name]
    assert block["final_success"]["estimate"] < 0.1 * block["optimal_success"]
    assert block["episodes_to_plateau"]["median"]["estimate"] is None
    assert block["episodes_to_plateau"]["fraction_reached"] == 0.0
    for f in ("0.5", "0.9"):
      assert block["greedy_milestones"][f]["fraction_reached"] == 0.0
      assert block["greedy_milestones"][f]["estimate"] is None
  assert done.summary["nothing_learned"] is True


def test_a_study_that_learns_is_not_flagged_and_gets_milestones(first):
  summary = first[2]
  assert summary["nothing_learned"] is False and summary["nothing_learned_message"] is None
  m = summary["arms"]["q"]["greedy_milestones"]
  assert set(m) == {"0.5", "0.9"}
  assert set(m["0.5"]) == {"estimate", "low", "high", "level", "method", "n", "fraction_reached"}
  assert 0 < m["0.5"]["estimate"] <= m["0.9"]["estimate"] <= 600
  assert "## Comparisons" in first[1]["REPORT.md"].decode()


def test_milestones_and_plateau_on_hand_made_curves():
  greedy = np.array([[0.0, 0.2, 0.4, 0.6, 0.7], [0.0, 0.5, 0.6, 0.7, 0.7], [0.0] * 5])
  m = summary_lib.greedy_milestones(greedy, 500, 0.74)
  # Seed 0 reaches 0.35 at 300 and 0.63 at 500; seed 1 at 200 and 400; seed 2 never (flat).
  assert m["0.5"]["fraction_reached"] == pytest.approx(2 / 3)
  assert m["0.5"]["estimate"] == 300.0 and m["0.9"]["estimate"] == 500.0
  flat = summary_lib.plateau_episodes(np.zeros((3, 20)), 10, 3, optimum=0.74)
  assert flat["median"]["estimate"] is None and flat["fraction_reached"] == 0.0
  assert "flat curve" in flat["definition"]


def test_small_values_get_significant_digits():
  small = {"estimate": 0.0014, "low": 0.0, "high": 0.003}
  assert study.format_interval(small) == "0.0014 [0.0000, 0.0030]"
  assert study.format_interval({"estimate": 0.615, "low": 0.6, "high": 0.63}) == \
      "0.615 [0.600, 0.630]"
  assert study.format_difference({"estimate": -0.0004, "low": -0.0021, "high": 0.0012}) == \
      "-0.00040 [-0.00210, +0.00120]"
  assert study.format_interval({"estimate": 0.0, "low": 0.0, "high": 0.0}) == \
      "0.000 [0.000, 0.000]"


def test_a_much_wider_valid_interval_is_explained_in_one_line():
  line = report_lib.wide_line([
      ("arm", {"low": 0.0, "high": 0.08}, {"low": 0.0, "high": 0.005}, 96, 0.95),
      ("x vs y", {"low": -0.1, "high": 0.1}, {"low": 0.0, "high": 0.0}, 96, 0.95),
      ("fine", {"low": 0.7, "high": 0.8}, {"low": 0.72, "high": 0.78}, 96, 0.95)])
  assert line.startswith("Valid intervals much wider than the bootstrap's (arm: 16x; x vs y: 0.2 "
                         "wide against 0): ")
  assert "log(2/alpha)/n = 0.038 at n = 96" in line and "\n" not in line and "fine" not in line
  assert report_lib.wide_line([("fine", {"low": 0.7, "high": 0.8},
                                 {"low": 0.72, "high": 0.78}, 96, 0.95)]) is None


@dataclasses.dataclass(frozen=True)
class _Config(study.Launch):
  seeds: int = 0
  episodes: int = 100


def test_a_library_error_names_the_scripts_flag():
  message = "arm 'a': budget.num_seeds (Until): max_seeds must be an int >= 1, got 0"
  assert cli_lib.name_flags(message, _Config()) == f"--seeds (0): {message}"
  assert cli_lib.name_flags("nothing to map", _Config()) == "nothing to map"
  with pytest.raises(ValueError, match="^--episodes must be an int >= 1, got 0$"):
    _Config(episodes=0).check_positive_ints("episodes")
