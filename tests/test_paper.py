"""End-to-end test of the paper reproduction (`experiments/paper.py --quick`) and its verdicts."""

import json
import os
import sys

import matplotlib.image
import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "experiments"))

import paper  # noqa: E402

QUICK = ["--quick", "--no-progress", "--seeds", "8", "--episodes", "500", "--policy-seeds", "2",
         "--policy-episodes", "20", "--simulations", "4", "--baseline-seconds", "0.05"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
  out = tmp_path_factory.mktemp("paper")
  summary, figures = paper.main(QUICK + ["--out", str(out)])
  return out, summary, figures


def test_quick_run_writes_every_file(quick_run):
  out, _, _ = quick_run
  for name in ("summary.json", "curves.npz", "REPORT.md"):
    assert (out / name).is_file(), name
  stems = ["fig1_average_reward", "fig2_steps_per_episode", "fig3_success_rate",
           "fig4_greedy_success", "fig5_execution_time", "fig6_policy_maps",
           "fig7_final_success_distribution"]
  for stem in stems:
    image = matplotlib.image.imread(out / f"{stem}.png")
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100, stem
    assert (out / f"{stem}.pdf").read_bytes().startswith(b"%PDF"), stem
  assert not [p for p in os.listdir(out) if p.startswith(".tmp")], "temporary files left behind"


def test_summary_schema(quick_run):
  out, summary, _ = quick_run
  on_disk = json.loads((out / "summary.json").read_text())
  assert on_disk["optimal_success"] == pytest.approx(0.744190, abs=1e-5)
  assert set(on_disk["algorithms"]) == set(paper.ALGORITHMS)
  for name, block in on_disk["algorithms"].items():
    for key in ("final_success", "average_reward", "steps_per_episode", "greedy_success"):
      ci = block[key]
      assert ci["ci_low"] <= ci["mean"] <= ci["ci_high"], (name, key)
    assert block["greedy_success"]["ci_high"] <= on_disk["optimal_success"] + 1e-5
    # Under the reward schedule (1, 0, 0) the return of an episode is its success.
    assert block["average_reward"]["mean"] == pytest.approx(block["final_success"]["mean"])
    for key in ("wall_time_s", "compile_time_s", "time_per_seed_s", "env_steps"):
      assert block[key] >= 0, (name, key)
    assert block["plain_loop"]["extrapolated_seconds"] > 0
    assert "median" in block["episodes_to_plateau"]
  assert on_disk["config"]["seeds"] == 8 and on_disk["versions"]["jax"]
  assert {"x", "y", "poi", "diff"} <= set(on_disk["comparisons"][0])
  curves = np.load(out / "curves.npz", allow_pickle=False)
  assert curves["q_learning/success"].shape == (8, 5)
  assert curves["mcts_with_policy/success"].shape == (2, 2)  # 20 episodes, windows of 10


def test_figures_have_one_line_per_algorithm_and_the_optimum(quick_run):
  _, _, figures = quick_run
  n = len(paper.ALGORITHMS)
  assert len(figures["fig1_average_reward"].axes[0].lines) == n + 1
  assert len(figures["fig2_steps_per_episode"].axes[0].lines) == n
  assert len(figures["fig3_success_rate"].axes[0].lines) == n + 1
  assert len(figures["fig4_greedy_success"].axes[0].lines) == n + 1


def test_report_states_the_impossibility(quick_run):
  out, _, _ = quick_run
  report = (out / "REPORT.md").read_text()
  assert "0.744190" in report
  assert report.count("| not reproduced | impossible") == 2  # the two 0.8 average rewards
  assert "not comparable" in report  # execution times


def _ci(mean, low, high):
  return {"mean": mean, "ci_low": low, "ci_high": high}


def test_verdicts():
  opt = 0.744
  assert paper.verdict("final_success", 0.70, _ci(0.70, 0.68, 0.72), opt, True)[0] == "reproduced"
  assert paper.verdict("final_success", 0.70, _ci(0.60, 0.58, 0.62), opt, True)[0] == "not reproduced"
  # Within the +-5 point precision of a quoted two-digit rate.
  assert paper.verdict("final_success", 0.70, _ci(0.66, 0.64, 0.655), opt, True)[0] == "reproduced"
  v, reason = paper.verdict("average_reward", 0.8, _ci(0.8, 0.79, 0.81), opt, True)
  assert v == "not reproduced" and "impossible" in reason
  v, reason = paper.verdict("final_success", 0.9, _ci(0.9, 0.89, 0.91), opt, False)
  assert v == "not reproduced" and "optimum" in reason
  assert paper.verdict("wall_time_s", 48.41, 3.0, opt, True)[0] == "not comparable"
  assert paper.verdict("final_success", 0.7, None, opt, True)[0] == "not comparable"
  plateau = {"median": 9000.0, "ci_low": 8000.0, "ci_high": 9500.0}
  assert paper.verdict("episodes_to_plateau", 10_000, plateau, opt, True)[0] == "reproduced"
  plateau = {"median": 900.0, "ci_low": 800.0, "ci_high": 1000.0}
  assert paper.verdict("episodes_to_plateau", 10_000, plateau, opt, True)[0] == "not reproduced"
  plateau = {"median": None, "ci_low": 800.0, "ci_high": None}
  assert paper.verdict("episodes_to_plateau", 10_000, plateau, opt, True)[0] == "not comparable"
  assert paper.verdict("steps_per_episode", 40, _ci(35, 33, 37), opt, True)[0] == "reproduced"


@pytest.mark.parametrize("argv, field", [
    (["--map-name", "5x5"], "map_name"),
    (["--episodes", "150"], "episodes"),
    (["--seeds", "0"], "seeds"),
    (["--algorithms", "sarsa"], "algorithms"),
    (["--c", "-1"], "c"),
    (["--simulations", "0"], "simulations"),
])
def test_bad_config_is_refused_before_running(argv, field, tmp_path):
  with pytest.raises(ValueError, match=field):
    paper.main(["--quick", "--no-progress", "--out", str(tmp_path)] + argv)
  assert not (tmp_path / "summary.json").exists()
