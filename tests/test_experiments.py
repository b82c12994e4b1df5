"""The study scripts in experiments/, end to end at sizes below `--quick`, plus each script's own
science on hand-made numbers, and the rules of the folder: no script imports another, nothing
outside lakejax uses lakejax's private names.

Compiles dominate: the whole file stays around a minute on one core. So the studies run here
share one sample shape wherever their assertions allow: 4 seeds (or 2 maps x 2 seeds) and 4
windows per arm (exploration's leaders at 10, 20 and 40 episodes need its 4), so that the
summary's bootstrap programs (compiled once per sample shape) are compiled once for all arms
and tests, not once per arm of another size.
"""

from __future__ import annotations

import ast
import json
import os
import pathlib

import matplotlib.image
import numpy as np
import pytest

from experiments import ablate_c
from experiments import ablate_simulations
from experiments import epsilon_schedules
from experiments import exploration
from experiments import paper
from experiments import random_maps
from experiments import thts
from script_runner import run

ROOT = pathlib.Path(__file__).resolve().parent.parent
SCRIPTS = sorted(p for p in (ROOT / "experiments").glob("*.py") if p.name != "__init__.py")


def _outputs(out, figures):
  for name in ("summary.json", "curves.npz", "REPORT.md"):
    assert os.path.isfile(os.path.join(out, name)), name
  for stem in figures:
    image = matplotlib.image.imread(os.path.join(out, f"{stem}.png"))
    assert image.ndim == 3 and min(image.shape[:2]) > 100 and image[..., :3].std() > 0.01, stem
    assert open(os.path.join(out, f"{stem}.pdf"), "rb").read(5) == b"%PDF-", stem
  assert not [n for n in os.listdir(out) if ".tmp" in n]
  summary = json.load(open(os.path.join(out, "summary.json")))
  return (summary, open(os.path.join(out, "REPORT.md")).read(),
          np.load(os.path.join(out, "curves.npz")))


def _interval_ok(d):
  assert d["low"] - 1e-9 <= d["estimate"] <= d["high"] + 1e-9, d


# ------------------------------------------------------------------------------------------------
# The folder's rules.


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_scripts_import_no_script_and_no_private_name(script):
  siblings = {p.stem for p in SCRIPTS}
  for node in ast.walk(ast.parse(script.read_text())):
    if isinstance(node, ast.Import):
      names = [a.name for a in node.names]
    elif isinstance(node, ast.ImportFrom):
      names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
    elif (isinstance(node, ast.Attribute) and node.attr.startswith("_")
          and not node.attr.startswith("__")):
      pytest.fail(f"{script.name} uses a private name .{node.attr}")
    else:
      continue
    for name in names:
      parts = name.split(".")
      assert parts[0] not in siblings and not (parts[0] == "experiments" and parts[1:]), \
          f"{script.name} imports {name}"
      assert not any(part.startswith("_") and part != "__future__" for part in name.split(".")
                     if name.startswith("lakejax")), f"{script.name} imports {name}"


# ------------------------------------------------------------------------------------------------
# paper.py


# Every arm 4 seeds x 4 windows of 10 episodes: one sample shape for all their statistics.
PAPER_ARGV = ["--quick", "--no-progress", "--seeds", "4", "--episodes", "40", "--log-every", "10",
              "--policy-seeds", "4", "--policy-episodes", "40", "--simulations", "4",
              "--baseline-seconds", "0.05"]


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
  out = str(tmp_path_factory.mktemp("paper"))
  done = run(paper, PAPER_ARGV + ["--out", out])
  return out, done


@pytest.mark.xdist_group("paper_run")  # both tests read one run: made once, on one worker
@pytest.mark.slow  # a whole study end to end: its compiles dominate (1-6 CPU min)
def test_paper_writes_its_figures_summary_and_verdicts(paper_run):
  out, done = paper_run
  summary, report, curves = _outputs(out, [
      "fig1_average_reward", "fig2_steps_per_episode", "fig3_success_rate", "fig4_greedy_success",
      "fig5_execution_time", "fig6_policy_maps", "fig7_final_success_distribution",
      "fig8_success_vs_env_steps"])
  assert summary["optimal_success"] == pytest.approx(0.744190, abs=1e-6)
  assert set(summary["arms"]) == set(paper.ALGORITHMS)
  for name, block in summary["arms"].items():
    for key in ("final_success", "average_reward", "steps_per_episode", "greedy_success"):
      _interval_ok(block[key])
    # Under reward 1 at the goal an episode's return is its success.
    assert block["average_reward"]["estimate"] == pytest.approx(block["final_success"]["estimate"])
    assert block["wall_time_s"] > 0 and summary["plain_loops"][name]["extrapolated_seconds"] > 0
  assert summary["arms"]["mcts_with_policy"]["model_steps"] > 0
  assert curves["q_learning/success"].shape == (4, 4)  # 40 episodes, windows of 10
  assert curves["mcts_with_policy/success"].shape == (4, 4)
  assert report.count("| not reproduced | impossible") == 2  # the two 0.8 average rewards
  assert "not comparable" in report and "0.744190" in report
  # Learning curves of 500 and 20 episodes share a log x axis; of 500 and 400 a linear one.
  assert paper.study.curve_xscale([500, 500, 20]) == "log"
  assert paper.study.curve_xscale([500, 400]) == "linear"


@pytest.mark.xdist_group("paper_run")
@pytest.mark.slow  # a whole study end to end: its compiles dominate (1-6 CPU min)
def test_paper_rerun_reports_without_recomputing(paper_run):
  out, done = paper_run
  again = run(paper, PAPER_ARGV + ["--out", out])
  for name, block in again.summary["arms"].items():
    # The times are those of the run that did the work, not of the rerun.
    assert block["compile_time_s"] == done.summary["arms"][name]["compile_time_s"]
    assert block["wall_time_s"] == done.summary["arms"][name]["wall_time_s"]
  # The plain loops were timed once, for this folder.
  assert again.summary["plain_loops"] == done.summary["plain_loops"]


def _ci(estimate, low, high):
  return {"estimate": estimate, "low": low, "high": high}


def test_paper_verdicts():
  opt = 0.744
  assert paper.verdict("final_success", 0.70, _ci(0.70, 0.68, 0.72), opt)[0] == "reproduced"
  assert paper.verdict("final_success", 0.70, _ci(0.60, 0.58, 0.62), opt)[0] == "not reproduced"
  assert paper.verdict("final_success", 0.70, _ci(0.66, 0.64, 0.655), opt)[0] == "reproduced"
  v, reason = paper.verdict("average_reward", 0.8, _ci(0.8, 0.79, 0.81), opt)
  assert v == "not reproduced" and "impossible" in reason
  assert paper.verdict("wall_time_s", 48.41, 3.0, opt)[0] == "not comparable"
  assert paper.verdict("final_success", 0.7, None, opt)[0] == "not comparable"
  plateau = {"median": _ci(9000.0, 8000.0, 9500.0)}
  assert paper.verdict("episodes_to_plateau", 10_000, plateau, opt)[0] == "reproduced"
  plateau = {"median": _ci(900.0, 800.0, 1000.0)}
  assert paper.verdict("episodes_to_plateau", 10_000, plateau, opt)[0] == "not reproduced"
  plateau = {"median": _ci(None, 800.0, None)}
  assert paper.verdict("episodes_to_plateau", 10_000, plateau, opt)[0] == "not comparable"
  assert paper.verdict("steps_per_episode", 40, _ci(35, 33, 37), opt)[0] == "reproduced"


@pytest.mark.parametrize("argv, field", [
    (["--map-name", "5x5"], "map_name"), (["--episodes", "150"], "num_episodes"),
    (["--seeds", "0"], "seeds"), (["--algorithms", "sarsa"], "algorithms"),
    (["--c", "-1"], "c must be"), (["--simulations", "0"], "simulations"),
    (["--policy-batch", "2"], "policy_batch needs policy_halfwidth"),
])
def test_paper_bad_config_is_refused_before_running(argv, field, tmp_path, capsys):
  with pytest.raises((SystemExit, ValueError)) as e:
    run(paper, ["--quick", "--no-progress", "--out", str(tmp_path)] + argv)
  assert field in str(e.value) + capsys.readouterr().err
  assert not (tmp_path / "summary.json").exists()


# ------------------------------------------------------------------------------------------------
# The ablations, random maps and epsilon schedules.


@pytest.mark.slow  # a whole study end to end: its compiles dominate (1-6 CPU min)
def test_ablate_c_end_to_end(tmp_path):
  out = str(tmp_path)
  grid = [0.0, 1.4, 2 ** 0.5, 8.0]
  run(ablate_c, ["--out", out, "--maps", "4x4", "--grid", *map(repr, grid), "--max-seeds", "4",
                 "--batch", "4", "--episodes-4x4", "40", "--log-every", "10",
                 "--policy-maps", "4x4", "--policy-simulations", "2", "--policy-max-seeds", "4",
                 "--policy-batch", "4", "--policy-episodes-4x4", "4", "--policy-log-every", "1",
                 "--no-progress"])
  summary, report, curves = _outputs(out, ["success_vs_c"])
  assert sorted(summary["which_c"]) == ["4x4_mcts_with_policy_2", "4x4_optimized_mcts"]
  for name, group in summary["which_c"].items():
    values = group["values"]
    assert [v["c"] for v in values] == grid  # 1.4 and sqrt(2) are two arms
    assert group["metric"] == ablate_c.METRICS[group["algorithm"]]
    means = [v["score"]["estimate"] for v in values]
    assert group["best_c"] == grid[int(np.argmax(means))]
    assert group["best_c"] in group["not_decided_worse"]
    assert group["paper_c"]["c"] == 1.4 and group["sqrt2"]["c"] == 2 ** 0.5
    for v in values:
      if v["c"] != group["best_c"]:
        _interval_ok(v["best_minus_c"])
        assert v["decided_worse"] == (v["best_minus_c"]["low"] > 0)
        assert (v["c"] in group["not_decided_worse"]) != v["decided_worse"]
    assert curves[f"{name}_c1.4/success"].shape == (4, 4)  # [seeds, windows]
  assert "## Optimized MCTS 4x4" in report and "## MCTS with Policy 4x4, 2 sims" in report


def test_ablate_c_says_when_nothing_is_decided():
  ci = lambda e, lo, hi: {"estimate": e, "low": lo, "high": hi}
  row = lambda c, worse, diff, need=None: {"c": c, "score": ci(0.5, 0.3, 0.7), "n": 32,
                                           "best_minus_c": diff, "decided_worse": worse,
                                           "seeds_needed": need}
  group = dict(label="MCTS with Policy 4x4, 25 sims", algorithm="mcts_with_policy", best_c=1.0,
               metric="success_all_episodes_cv", optimal_success=0.7442, nothing_learned=False,
               best=ci(0.5, 0.3, 0.7), paper_c=None, sqrt2=None,
               values=[row(0.0, False, ci(0.4, -0.02, 0.82), 1234), row(1.0, False, None)],
               not_decided_worse=[0.0, 1.0])
  text = "\n".join(ablate_c.group_lines(group))
  assert ("Nothing is decided at these seeds: the paired difference sequences are up to +-0.42"
          in text)
  assert "`--policy-max-seeds`" in text
  assert "would need 1,234 to 1,234 seeds each" in text
  group.update(values=[row(0.0, True, ci(0.4, 0.1, 0.7)), row(1.0, False, None)],
               not_decided_worse=[1.0])
  assert "Nothing is decided" not in "\n".join(ablate_c.group_lines(group))


def test_ablate_c_says_when_the_best_c_moves():
  group = lambda label, best, kept: dict(label=label, algorithm="optimized_mcts", best_c=best,
                                         not_decided_worse=kept, nothing_learned=False)
  moved = ablate_c.moves([group("4x4", 1.0, [1.0]), group("8x8", 4.0, [4.0])])
  assert len(moved) == 1 and moved[0].startswith("- The best c moves between 4x4 (c = 1)")
  noise = ablate_c.moves([group("4x4", 1.0, [1.0, 4.0]), group("8x8", 4.0, [4.0])])
  assert len(noise) == 1 and "within the noise" in noise[0]
  assert not ablate_c.moves([group("4x4", 1.0, [1.0]), group("8x8", 1.0, [1.0])])


@pytest.mark.slow  # a whole study end to end: its compiles dominate (1-6 CPU min)
def test_ablate_simulations_end_to_end_and_best_settings(tmp_path):
  out = str(tmp_path)
  run(ablate_simulations, ["--out", out, "--simulations", "2", "4", "--grid", "0.5", "4",
                           "--seeds", "4", "--episodes", "4", "--no-progress"])
  summary, report, curves = _outputs(out, ["success_vs_simulations", "cost_vs_simulations"])
  assert [(r["simulations"], r["c"]) for r in summary["settings"]] == [(2, 0.5), (2, 4.0),
                                                                       (4, 0.5), (4, 4.0)]
  assert curves["simulations_4/model_steps"].shape == (2, 4)  # [c values, seeds]
  assert "## Best settings" in report
  rows = [{"simulations": s, "c": 1.0, "attributed_seconds_per_episode": t,
           "greedy_success": _ci(m, m - 0.05, m + 0.05), "final_success": _ci(m, m, m),
           "success_all_episodes": _ci(m, m, m)} for s, t, m in ((10, 0.1, 0.60), (50, 0.5, 0.62),
                                                                 (200, 2.0, 0.70))]
  best = ablate_simulations.best_settings(rows)["greedy_success"]
  assert best["best"]["simulations"] == 200
  assert best["cheapest_within_ci"]["simulations"] == 200  # 0.62 < 0.70 - 0.05
  rows[2]["greedy_success"] = _ci(0.64, 0.58, 0.70)
  best = ablate_simulations.best_settings(rows)["greedy_success"]
  assert best["cheapest_within_ci"]["simulations"] == 10


@pytest.mark.slow  # a whole study end to end: its compiles dominate (1-6 CPU min)
def test_random_maps_end_to_end(tmp_path):
  out = str(tmp_path)
  run(random_maps, ["--out", out, "--num-maps", "2", "--size", "4", "--seeds", "2",
                    "--episodes", "200", "--log-every", "50", "--policy-maps", "1",
                    "--policy-seeds", "4", "--policy-episodes", "4", "--policy-simulations", "2",
                    "--policy-log-every", "1", "--no-progress"])
  summary, report, curves = _outputs(out, ["performance_profile", "per_map"])
  assert curves["q_learning/success"].shape == (2, 2, 4)  # [maps, seeds, windows]
  assert curves["mcts_with_policy/success"].shape == (1, 4, 4)
  optimum = curves["q_learning/optimal_success"]
  assert optimum.shape == (2,) and (optimum > 0).all()
  np.testing.assert_allclose(
      summary["normalised"]["q_learning"]["greedy_success"]["per_map_mean"],
      (curves["q_learning/greedy_success"][..., -1] / optimum[:, None]).mean(1))
  assert {p["metric"] for p in summary["comparisons_normalised"]} == {"final_success",
                                                                       "greedy_success"}
  assert "optimality gap" in report and len(summary["maps"]) == 2


@pytest.mark.slow  # a whole study end to end: its compiles dominate (1-6 CPU min)
def test_epsilon_schedules_end_to_end(tmp_path):
  out = str(tmp_path)
  run(epsilon_schedules, ["--out", out, "--seeds", "4", "--episodes", "400", "--fractions",
                          "0.1", "0.9", "--no-progress"])
  summary, report, curves = _outputs(out, ["learning_curves", "greedy_curves"])
  assert set(summary["arms"]) == {"linear_0.1", "linear_0.9", "exponential"}
  assert summary["arms"]["linear_0.1"]["optimal_success"] == pytest.approx(0.913220, abs=1e-6)
  assert curves["exponential/success"].shape == (4, 4)
  assert "linear over 10%" in report


@pytest.mark.slow  # a whole study end to end: its compiles dominate (1-6 CPU min)
def test_exploration_end_to_end(tmp_path, capsys):
  out = str(tmp_path)
  with pytest.raises((SystemExit, ValueError)) as e:  # refused before anything runs
    run(exploration, ["--out", out, "--episodes-4x4", "45", "--log-every", "10", "--no-progress"])
  assert "must be a multiple of" in str(e.value) + capsys.readouterr().err
  assert not (tmp_path / "summary.json").exists()
  run(exploration, ["--out", out, "--maps", "4x4", "--seeds-4x4", "4", "--episodes-4x4", "40",
                    "--log-every", "10", "--mcts-c", "1.4", "4", "--ucb-q-c", "1e-4",
                    "--no-progress"])
  summary, report, curves = _outputs(out, [
      "cumulative_regret_4x4", "greedy_curves_4x4", "learning_curves",
      "learning_curves_4x4_optimized_mcts"])
  names = {f"4x4_{a}" for a in exploration.ALGORITHMS}
  assert set(summary["arms"]) == names
  assert curves["4x4_psrl/regret"].shape == (4, 4)  # [seeds, windows]
  assert curves["4x4_optimized_mcts/regret"].shape == (2, 4, 4)  # [c values, seeds, windows]
  optimum = summary["arms"]["4x4_psrl"]["optimal_success"]
  for name in names:  # exact regret: never below 0, never above the optimum
    regret = curves[f"{name}/regret"]
    assert regret.min() >= -1e-5 and regret.max() <= optimum + 1e-5, name
  result = summary["exploration"]["4x4"]
  random_rate = result["random_policy_regret_per_episode"]
  assert 0.7 < random_rate < optimum  # the random policy almost never reaches the goal
  psrl = summary["arms"]["4x4_psrl"]["cumulative_regret"]
  np.testing.assert_allclose(psrl["estimate"], curves["4x4_psrl/regret"].sum(1).mean() * 10,
                             rtol=1e-5)
  # PSRL learns the 4x4 lake within tens of episodes: far below the random policy's regret.
  assert psrl["high"] < 0.7 * random_rate * 40
  rows = {r["label"]: r for r in result["series"]}
  assert len(rows) == 6
  assert rows["PSRL 4x4"]["cumulative_regret"]["estimate"] == pytest.approx(psrl["estimate"])
  assert [row["episodes"] for row in result["leaders"]] == [10, 20, 40]
  assert result["mcts_vs_principled"]["principled"].split()[0] in ("UCB", "PSRL", "UCBVI")
  for r in rows.values():
    _interval_ok(r["cumulative_regret"])
    _interval_ok(r["greedy_success"])
  assert "## Answer" in report and "4x4: the paper's Optimized MCTS" in report


# ------------------------------------------------------------------------------------------------
# thts.py


@pytest.mark.slow  # a whole study end to end: two tuning sweeps and two arms compile
def test_thts_end_to_end_answers_with_regret_and_model_calls(tmp_path):
  out = str(tmp_path)
  run(thts, ["--quick", "--no-progress", "--out", out, "--planners", "mcts_with_policy", "dp_uct",
             "--no-ablations"])
  summary, report, _ = _outputs(out, ["success_vs_simulations_4x4", "success_vs_model_calls_4x4"])
  block = summary["thts"]["4x4"]
  optimum = block["optimal_success"]
  assert optimum == pytest.approx(0.744190, abs=1e-6)
  planners = {row["planner"] for row in block["arms"]}
  assert planners == {"mcts_with_policy", "dp_uct"}
  for row in block["arms"]:
    arm = summary["arms"][row["arm"]]
    # The score is the success over all episodes; the regret is the optimum minus it.
    assert row["success"] == arm["success_all_episodes"]
    assert row["regret"] == pytest.approx(optimum - row["success"]["estimate"])
    assert row["model_calls_per_real_step"] > 0
  decisions = summary["decisions"]
  assert decisions and {d["metric"] for d in decisions} == {thts.SCORE}
  assert all(d["x"] == "4x4_mcts_with_policy_4" for d in decisions)
  assert summary["answer"].startswith("Answer: on 4x4 at 4 simulations per move ")
  assert summary["answer"] in report


def test_thts_ablations_are_dp_uct_without_labels_and_with_sampled_outcomes():
  config = thts.THTSConfig(maps=("4x4",), simulations=(4,), planners=("mcts_with_policy", "dp_uct"),
                           tuning_maps=0)
  s = thts.make_study(config)
  arms = {a.name: a for a in s.arms}
  assert sorted(arms) == ["4x4_dp_uct_4", "4x4_dp_uct_no_labels_4", "4x4_dp_uct_sampled_outcomes_4",
                          "4x4_mcts_with_policy_4"]
  assert arms["4x4_dp_uct_no_labels_4"].tags["family"] == "ablation"
  # Every arm is decided against MCTS with Policy on the study's score, seed by seed.
  assert {(d.x, d.y, d.metric, d.paired) for d in s.decide} == {
      ("4x4_mcts_with_policy_4", name, thts.SCORE, True) for name in arms
      if name != "4x4_mcts_with_policy_4"}
