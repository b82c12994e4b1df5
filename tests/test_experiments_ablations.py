"""End-to-end and unit tests of experiments/ablate_c.py, ablate_simulations.py, random_maps.py.

The end-to-end runs use sizes even smaller than `--quick` (set through the CLI flags), so the
whole file stays within about a minute and a half on one core; compiles dominate.
"""

import json
import os
import sys

import jax
import matplotlib.image
import numpy as np
import pytest

import lakejax
from lakejax import run
from lakejax.agents.optimized_mcts import optimized_mcts

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                "experiments"))

import ablate_c  # noqa: E402
import ablate_simulations  # noqa: E402
import random_maps  # noqa: E402


def _check_figure(stem):
  png, pdf = f"{stem}.png", f"{stem}.pdf"
  assert os.path.isfile(png) and os.path.isfile(pdf), stem
  image = matplotlib.image.imread(png)
  assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
  assert image[..., :3].std() > 0.01  # not a blank canvas
  with open(pdf, "rb") as f:
    assert f.read(5) == b"%PDF-"


def _check_outputs(out, figures):
  for name in ("summary.json", "curves.npz", "REPORT.md"):
    assert os.path.isfile(os.path.join(out, name)), name
  for stem in figures:
    _check_figure(os.path.join(out, stem))
  with open(os.path.join(out, "summary.json")) as f:
    summary = json.load(f)
  with open(os.path.join(out, "REPORT.md")) as f:
    report = f.read()
  assert {"config", "versions"} <= set(summary)
  assert [n for n in os.listdir(out) if ".tmp" in n] == []
  return summary, report, np.load(os.path.join(out, "curves.npz"))


def _interval_ok(d):
  assert {"mean", "ci_low", "ci_high", "n"} <= set(d)
  assert d["ci_low"] - 1e-9 <= d["mean"] <= d["ci_high"] + 1e-9


# ------------------------------------------------------------------------------------------------
# ablate_c


def test_ablate_c_end_to_end(tmp_path):
  out = str(tmp_path / "ablate_c")
  summary = ablate_c.main([
      "--out", out, "--maps", "4x4", "--grid", "0", "1.4", "8", "--seeds", "4",
      "--episodes-4x4", "100", "--log-every", "10", "--policy-seeds", "1",
      "--policy-episodes", "2", "--policy-simulations", "2", "--policy-log-every", "1",
      "--no-progress"])
  on_disk, report, curves = _check_outputs(out, [
      "success_vs_c_4x4", "learning_curves_4x4_optimized_mcts", "greedy_curves_4x4_optimized_mcts",
      "learning_curves_4x4_mcts_with_policy", "greedy_curves_4x4_mcts_with_policy"])
  assert on_disk["best_c_table"] == json.loads(json.dumps(summary["best_c_table"]))
  m = on_disk["maps"]["4x4"]
  assert m["optimal_success"] == pytest.approx(0.744190, abs=1e-4)
  assert set(m["algorithms"]) == {"optimized_mcts", "mcts_with_policy"}
  for algo, block in m["algorithms"].items():
    assert block["c"] == [0.0, 1.4, 8.0]
    for metric in ("final_success", "greedy_success", "steps_per_episode"):
      assert len(block[metric]) == 3
      for d in block[metric]:
        _interval_ok(d)
    for metric in ablate_c.METRICS:
      best = block["best"][metric]
      assert {"best_c", "best", "reference_c", "reference", "poi", "difference",
              "paired_difference", "best_is_reference"} <= set(best)
      # The best c is the argmax of the per-c means reported beside it.
      assert best["best_c"] == block["c"][int(np.argmax([d["mean"] for d in block[metric]]))]
      assert best["reference_c"] == 1.4
    # One sweep, one compile: the trace count is the same for every (map, algorithm).
    assert block["update_traces"] == m["algorithms"]["optimized_mcts"]["update_traces"]
    assert block["compiles"] == 1
  assert len(on_disk["best_c_table"]) == 2 * len(ablate_c.METRICS)
  assert curves["4x4/optimized_mcts/success"].shape == (3, 4, 10)  # [P, seeds, windows]
  assert curves["4x4/mcts_with_policy/success"].shape == (3, 1, 2)
  # Greedy success is exact, so it can never exceed the optimum.
  assert curves["4x4/optimized_mcts/greedy_success"].max() <= m["optimal_success"] + 1e-5
  assert "## Best c" in report and "| 4x4 | Optimized MCTS | final_success |" in report


def test_sweep_compiles_once():
  """The c sweep is one program: the agent's update is traced, and the backend compiles, as often
  for 4 values of c as for 1 (a loop over c would multiply both by 4)."""
  env = lakejax.make("FrozenLake-v1")
  keys = jax.random.split(jax.random.PRNGKey(3), 4)
  compiles = []

  def listener(name, *_, **__):
    if name == "/jax/core/compile/backend_compile_duration":
      compiles.append(name)

  def counts(grid):
    compiles.clear()
    result, _, traces = ablate_c.run_sweep(optimized_mcts(), env, keys, grid, 20, 10,
                                           progress=False)
    return result, traces, len(compiles)

  jax.monitoring.register_event_duration_secs_listener(listener)
  try:
    counts([0.5, 2.0])  # warm-up: compiles whatever does not depend on the batch size
    one, traces_one, compiles_one = counts([1.4])
    four, traces_four, compiles_four = counts([0.0, 0.5, 1.4, 8.0])
  finally:
    jax.monitoring.unregister_event_duration_listener(listener)
  assert traces_one >= 1
  assert traces_four == traces_one
  assert compiles_four == compiles_one
  assert np.asarray(four.success).shape == (4, 4, 2)
  # The values of c really ran: the visit tables differ between c = 0 and c = 8.
  n = np.asarray(four.agent_state.n)
  assert not np.array_equal(n[0], n[3])
  # Common random numbers: the c = 1.4 row of the sweep is the single-value run.
  np.testing.assert_array_equal(np.asarray(four.agent_state.n)[2], np.asarray(one.agent_state.n)[0])


def test_best_c_on_hand_made_numbers():
  grid = [0.0, 1.4, 2.0, 4.0]
  base = np.linspace(0.0, 0.1, 10)
  scores = np.stack([base + 0.1, base + 0.5, base + 0.7, base + 0.7])  # 2 and 4 tie
  best = ablate_c.best_c(grid, scores, 1.4)
  assert best["best_c"] == 2.0 and best["best_index"] == 2  # ties go to the first in grid order
  assert not best["best_is_reference"]
  assert best["best"]["mean"] == pytest.approx(0.75)
  assert best["reference"]["mean"] == pytest.approx(0.55)
  # Every seed of c = 2 beats every seed of c = 1.4: x_i = b_i + 0.7 > y_j = b_j + 0.5 since
  # |b_j - b_i| <= 0.1.
  assert best["poi"]["estimate"] == pytest.approx(1.0)
  assert best["difference"]["estimate"] == pytest.approx(0.2)
  assert best["difference"]["ci_low"] <= 0.2 <= best["difference"]["ci_high"]
  # Paired differences are all exactly 0.2: a zero-width interval.
  assert best["paired_difference"]["estimate"] == pytest.approx(0.2)
  assert best["paired_difference"]["ci_high"] - best["paired_difference"]["ci_low"] < 1e-6
  # Overlapping groups: x = b + 0.05 vs y = b: P(x > y) is the fraction of pairs with
  # b_i + 0.05 > b_j, counted by hand.
  scores = np.stack([base, base + 0.05])
  poi = ablate_c.best_c([1.4, 3.0], scores, 1.4)["poi"]["estimate"]
  expected = np.mean((base[:, None] + 0.05) > base[None, :])
  assert poi == pytest.approx(expected)
  same = ablate_c.best_c([1.4, 3.0], scores[::-1], 1.4)
  assert same["best_is_reference"] and same["poi"]["estimate"] == pytest.approx(0.5)
  assert same["difference"]["estimate"] == pytest.approx(0.0, abs=1e-6)
  with pytest.raises(ValueError, match="reference_c"):
    ablate_c.best_c([0.5, 2.0], scores, 1.4)
  with pytest.raises(ValueError, match="scores"):
    ablate_c.best_c([0.5, 1.4, 2.0], scores, 1.4)


def test_ablate_c_report_on_hand_made_summary():
  interval = lambda m: {"mean": m, "ci_low": m - 0.01, "ci_high": m + 0.01, "n": 5}
  best = ablate_c.best_c([1.0, 1.4], np.stack([np.full(5, 0.6), np.full(5, 0.4)]), 1.4)
  block = {"c": [1.0, 1.4], "num_seeds": 5, "num_episodes": 100,
           "final_success": [interval(0.6), interval(0.4)],
           "greedy_success": [interval(0.7), interval(0.5)],
           "steps_per_episode": [interval(30.0), interval(20.0)],
           "best": {"final_success": best, "greedy_success": best},
           "wall_time_s": 1.0, "compile_time_s": 2.0, "env_steps": 10, "update_traces": 3,
           "compiles": 1}
  summary = {"config": {"grid": [1.0, 1.4], "reference_c": 1.4, "policy_simulations": 5},
             "maps": {"4x4": {"env": {"max_episode_steps": 100}, "optimal_success": 0.744,
                              "algorithms": {"optimized_mcts": block}}}}
  summary["best_c_table"] = ablate_c.best_c_rows(summary)
  report = ablate_c.build_report(summary)
  row = ("| 4x4 | Optimized MCTS | final_success | 1 | 0.600 [0.600, 0.600] | 0.400 [0.400, 0.400] "
         "| 1.000 [1.000, 1.000] | +0.200 [+0.200, +0.200] | +0.200 [+0.200, +0.200] |")
  assert row in report
  assert "| 1.4 | 0.400 [0.390, 0.410] | 0.500 [0.490, 0.510] | 20.0 [20.0, 20.0] |" in report


@pytest.mark.parametrize("argv, field", [
    (["--grid", "-1", "1.4"], "grid"),
    (["--grid", "0.5", "2"], "reference_c"),
    (["--grid", "1.4", "1.4"], "grid"),
    (["--maps", "5x5"], "maps"),
    (["--episodes-4x4", "150"], "episodes_4x4"),
    (["--seeds", "0"], "seeds"),
    (["--policy-episodes", "7"], "policy_episodes"),
])
def test_ablate_c_validates_before_compiling(argv, field, tmp_path):
  with pytest.raises(ValueError, match=field):
    ablate_c.main(argv + ["--out", str(tmp_path), "--no-progress"])
  assert not os.path.exists(os.path.join(tmp_path, "checkpoints"))


# ------------------------------------------------------------------------------------------------
# ablate_simulations


def test_ablate_simulations_end_to_end(tmp_path):
  out = str(tmp_path / "sims")
  summary = ablate_simulations.main([
      "--out", out, "--simulations", "3", "2", "--grid", "0.5", "4", "--seeds", "2",
      "--episodes", "2", "--no-progress"])
  on_disk, report, curves = _check_outputs(out, ["success_vs_simulations", "cost_vs_simulations"])
  assert on_disk["simulations"] == [2, 3]  # sorted
  assert on_disk["c"] == [0.5, 4.0]
  assert len(on_disk["settings"]) == 4
  for row in on_disk["settings"]:
    for metric in ("final_success", "greedy_success", "success_all_episodes"):
      _interval_ok(row[metric])
    # A real step plans with at least one model step per simulation (unless its state is done).
    assert row["model_steps_per_real_step"] >= 1.0
  for s in ("2", "3"):
    t = on_disk["timing"][s]
    assert {"wall_time_s", "compile_time_s", "env_steps", "model_steps", "seconds_per_episode",
            "update_traces"} <= set(t)
    attributed = sum(r["attributed_wall_time_s"] for r in on_disk["settings"]
                     if r["simulations"] == int(s))
    assert attributed == pytest.approx(t["wall_time_s"], rel=1e-6)
  # More simulations, more model steps per real step (each simulation takes at least one step).
  per = {r["simulations"]: r["model_steps_per_real_step"] for r in on_disk["settings"]
         if r["c"] == 0.5}
  assert per[3] > per[2]
  for metric in ablate_simulations.METRICS:
    assert {"best", "cheapest_within_ci"} <= set(on_disk["best"][metric])
  assert curves["simulations_2/success"].shape == (2, 2, 2)
  assert "| simulations | wall time (s) |" in report
  assert summary["optimal_success"] == pytest.approx(0.744190, abs=1e-4)
  # Run again: everything resumes from the checkpoints, the measured wall times are kept.
  again = ablate_simulations.main([
      "--out", out, "--simulations", "3", "2", "--grid", "0.5", "4", "--seeds", "2",
      "--episodes", "2", "--no-progress"])
  for s in ("2", "3"):
    assert again["timing"][s]["compile_time_s"] == 0.0
    assert again["timing"][s]["wall_time_s"] == pytest.approx(summary["timing"][s]["wall_time_s"])
  assert again["settings"] == summary["settings"]


def test_ablate_simulations_validation(tmp_path):
  for argv, field in ((["--simulations", "0"], "simulations"),
                      (["--simulations", "5", "5"], "simulations"),
                      (["--grid", "-0.5"], "grid"),
                      (["--map-name", "3x3"], "map_name"),
                      (["--episodes", "5", "--log-every", "2"], "episodes")):
    with pytest.raises(ValueError, match=field):
      ablate_simulations.main(argv + ["--out", str(tmp_path), "--no-progress"])


def test_best_settings_on_hand_made_numbers():
  row = lambda s, c, m, cost: {
      "simulations": s, "c": c, "attributed_seconds_per_episode": cost,
      "final_success": {"mean": m, "ci_low": m - 0.1, "ci_high": m + 0.1},
      "greedy_success": {"mean": m, "ci_low": m - 0.1, "ci_high": m + 0.1}}
  settings = [row(10, 1.4, 0.55, 1.0), row(100, 1.4, 0.6, 10.0), row(10, 4.0, 0.2, 1.0),
              row(50, 0.5, 0.45, 5.0)]
  best = ablate_simulations.best_settings(settings)["greedy_success"]
  assert (best["best"]["simulations"], best["best"]["c"]) == (100, 1.4)
  # 0.55 lies inside [0.5, 0.7], and it is the cheapest such setting; 0.45 does not.
  assert (best["cheapest_within_ci"]["simulations"], best["cheapest_within_ci"]["c"]) == (10, 1.4)


# ------------------------------------------------------------------------------------------------
# random_maps


RANDOM_MAPS_ARGS = ["--num-maps", "3", "--size", "4", "--seeds", "2", "--episodes", "20",
                    "--log-every", "10", "--maps-per-group", "2", "--policy-maps", "1",
                    "--policy-seeds", "1", "--policy-episodes", "2", "--policy-simulations", "2",
                    "--policy-log-every", "1", "--profile-points", "11", "--no-progress"]


def test_random_maps_end_to_end_and_resume(tmp_path):
  out = str(tmp_path / "maps")
  summary = random_maps.main(["--out", out] + RANDOM_MAPS_ARGS)
  on_disk, report, curves = _check_outputs(out, ["performance_profile", "aggregates", "per_map"])
  assert set(on_disk["algorithms"]) == {"q_learning", "optimized_mcts", "mcts_with_policy"}
  optimum = np.asarray(on_disk["maps"]["optimal_success"])
  assert optimum.shape == (3,) and np.all(optimum > 0) and np.all(optimum <= 1 + 1e-6)
  # The recorded maps are valid and their optima are the DP optima of those very maps.
  for desc, opt in zip(on_disk["maps"]["desc"], optimum):
    env = lakejax.make("FrozenLake-v1", desc=desc, max_episode_steps=100)
    assert float(lakejax.optimal_success(env).success) == pytest.approx(opt, abs=1e-6)
  for algo, block in on_disk["algorithms"].items():
    maps_run = 1 if algo == "mcts_with_policy" else 3
    assert block["num_maps"] == maps_run
    for metric in random_maps.METRICS:
      agg = block["aggregate"][metric]
      for key in ("iqm", "mean", "mean_over_maps"):
        _interval_ok(agg[key])
      prof = block["profile"][metric]
      assert len(prof["tau"]) == 11 and prof["estimate"][0] == 1.0  # every score >= 0
      assert np.all(np.diff(prof["estimate"]) <= 1e-12)  # a profile never rises
    # Exact greedy success cannot beat its own map's optimum: normalisation is per map.
    greedy = curves[f"{algo}/greedy_success"][:, :, -1] / optimum[:maps_run, None]
    assert greedy.max() <= 1 + 1e-5
    assert block["groups_run"] == (1 if algo == "mcts_with_policy" else 2)
  assert curves["q_learning/success"].shape == (3, 2, 2)  # [maps, seeds, windows]
  assert "IQM" in report

  # Resume: every group is loaded, nothing is recomputed, the numbers are the same.
  again = random_maps.main(["--out", out] + RANDOM_MAPS_ARGS)
  for algo, block in again["algorithms"].items():
    assert block["groups_run"] == 0 and block["groups_loaded"] >= 1
    assert block["aggregate"] == summary["algorithms"][algo]["aggregate"]
  # A group written for another configuration is refused.
  changed = [("40" if a == "20" else a) for a in RANDOM_MAPS_ARGS]
  with pytest.raises(ValueError, match="another configuration"):
    random_maps.main(["--out", out] + changed)


def test_random_maps_keys_and_maps_do_not_depend_on_grouping():
  key = jax.random.PRNGKey(5)
  envs, tiles, optimum = random_maps.make_maps(key, 4, 4, 0.8, 100)
  assert tiles.shape == (4, 4, 4) and optimum.shape == (4,)
  whole = random_maps.map_keys(key, np.arange(4), 3)
  part = random_maps.map_keys(key, np.array([2, 3]), 3)
  np.testing.assert_array_equal(np.asarray(whole)[2:], np.asarray(part))
  assert len({tuple(np.asarray(k).ravel()) for k in np.asarray(whole).reshape(-1, 2)}) == 12


def test_profile_and_aggregate_on_hand_made_numbers():
  normalised = np.array([[0.0, 0.5], [1.0, 1.0]])
  prof = random_maps.performance_profile(normalised, np.array([0.0, 0.5, 0.75, 1.0]))
  np.testing.assert_allclose(prof["estimate"], [1.0, 0.75, 0.5, 0.5])
  for est, lo, hi in zip(prof["estimate"], prof["ci_low"], prof["ci_high"]):
    assert lo - 1e-9 <= est <= hi + 1e-9
  agg = random_maps.aggregate(np.array([[0.0, 0.5], [1.0, 1.0], [0.2, 0.9], [0.4, 0.6]]))
  runs = np.array([0.0, 0.5, 1.0, 1.0, 0.2, 0.9, 0.4, 0.6])
  # IQM drops the 2 lowest and 2 highest of 8: mean of 0.4, 0.5, 0.6, 0.9.
  assert agg["iqm"]["mean"] == pytest.approx(0.6)
  assert agg["mean"]["mean"] == pytest.approx(runs.mean())
  assert agg["mean_over_maps"]["n"] == 4 and agg["mean"]["n"] == 8
  assert agg["fraction_at_least_0.9"] == pytest.approx(3 / 8)
  with pytest.raises(ValueError, match="positive optimum"):
    random_maps.normalise(np.ones((2, 2)), np.array([0.5, 0.0]))
  np.testing.assert_allclose(random_maps.normalise(np.ones((2, 2)), np.array([0.5, 1.0])),
                             [[2.0, 2.0], [1.0, 1.0]])


def test_random_maps_validation(tmp_path):
  for argv, field in ((["--p", "0"], "p"), (["--algorithms", "sarsa"], "algorithms"),
                      (["--size", "1"], "size"), (["--episodes", "150"], "episodes"),
                      (["--maps-per-group", "0"], "maps_per_group")):
    with pytest.raises(ValueError, match=field):
      random_maps.main(argv + ["--out", str(tmp_path), "--no-progress"])
