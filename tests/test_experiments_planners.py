"""experiments/planners.py: MCTS with Policy vs mctx's planners on lakejax.study."""

from __future__ import annotations

import json
import os
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import planners  # noqa: E402


def test_study_arms_and_comparisons():
  config = planners.PlannersConfig(maps=("4x4", "8x8"), simulations=(8, 32), seeds=2, episodes=2)
  study = planners.make_study(config)
  names = [a.name for a in study.arms]
  # Per map and simulation count: MCTS with Policy and 3 searches x 2 leaves.
  assert len(names) == 2 * 2 * (1 + 3 * 2) and len(set(names)) == len(names)
  assert "8x8_stochastic_muzero_learned_32" in names and "4x4_mcts_with_policy_8" in names
  assert ("4x4_mcts_with_policy_32", "4x4_gumbel_muzero_rollout_32") in study.comparisons
  assert len(study.comparisons) == 2 * 2 * 6
  # Common random numbers within a map.
  assert {a.key_path for a in study.arms if a.name.startswith("8x8")} == {(1,)}
  assert {a.env.max_episode_steps for a in study.arms if a.name.startswith("8x8")} == {200}


@pytest.mark.parametrize("argv, field", [
    (["--maps", "5x5"], "maps"), (["--simulations", "0"], "simulations"),
    (["--searches", "alphazero"], "searches"), (["--leaves", "optimal"], "leaves"),
    (["--seeds", "0"], "seeds"), (["--episodes", "3", "--log-every", "2"], "log_every"),
])
def test_bad_config_is_refused_before_running(argv, field, tmp_path, capsys):
  with pytest.raises((SystemExit, ValueError)) as e:
    planners.main(["--quick", "--no-progress", "--out", str(tmp_path)] + argv)
  assert field in str(e.value) + capsys.readouterr().err
  assert not (tmp_path / "summary.json").exists()


@pytest.mark.slow
def test_quick_end_to_end_with_one_mctx_arm(tmp_path):
  out = str(tmp_path)
  planners.main(["--quick", "--no-progress", "--out", out, "--searches", "gumbel_muzero",
                 "--leaves", "learned"])
  for name in ("summary.json", "curves.npz", "REPORT.md"):
    assert os.path.isfile(os.path.join(out, name)), name
  summary = json.load(open(os.path.join(out, "summary.json")))
  text = json.dumps(summary)
  assert "4x4_gumbel_muzero_learned_4" in text and "4x4_mcts_with_policy_4" in text
  assert "model_steps" in text  # both arms plan: simulated steps are reported
