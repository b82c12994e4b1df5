"""experiments/planners.py: MCTS with Policy vs mctx's planners on lakejax.study."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import lakejax
from experiments import planners
from lakejax import study
from script_runner import run


def _config(**kwargs):
  base = dict(maps=("4x4", "8x8"), simulations_4x4=(8, 32), simulations_8x8=(8,), seeds=6,
              episodes=10, log_every=2, oracle_simulations=(4, 16), oracle_seeds=7,
              oracle_episodes=3)
  base.update(kwargs)
  return planners.PlannersConfig(**base)


def test_study_arms_budgets_and_comparisons():
  s = planners.make_study(_config())
  arms = {a.name: a for a in s.arms}
  # Per map and simulation count: MCTS with Policy and 3 searches x 2 leaves; then the oracle,
  # root rule on and off, at every oracle count on each map.
  assert len(arms) == len(s.arms) == (2 + 1) * (1 + 3 * 2) + 2 * 2 * 2
  assert "8x8_stochastic_muzero_learned_8" in arms and "4x4_mcts_with_policy_32" in arms
  assert "8x8_muzero_rollout_32" not in arms  # 8x8 has its own counts
  assert ("4x4_mcts_with_policy_32", "4x4_gumbel_muzero_rollout_32") in s.comparisons
  assert len(s.comparisons) == 3 * 6
  # One budget for every comparison arm, one for the oracle (a single window: it does not learn).
  # Comparison arms: seeds in batches (min(64, seeds) = 6 here) until each Decide stops.
  assert {a.budget for a in s.arms if "oracle" not in a.name} == {
      study.Budget(study.Until(max_seeds=6, batch=6), 10, 2)}
  assert len(s.decide) == len(s.comparisons) and all(
      d.paired and (d.x, d.y) in s.comparisons for d in s.decide)
  assert {a.budget for a in s.arms if "oracle" in a.name} == {study.Budget(7, 3, 3)}
  # Common random numbers within a map, keyed by the map's name: 8x8 alone keeps its keys.
  assert {a.key_path for a in s.arms if a.name.startswith("8x8")} == {(1,)}
  alone = planners.make_study(_config(maps=("8x8",)))
  assert {a.key_path for a in alone.arms} == {(1,)}
  assert {a.env.max_episode_steps for a in s.arms if a.name.startswith("8x8")} == {200}
  # Dozens of arms: the all-arms standard figures are replaced by per-map ones.
  assert s.figures == () and s.figure_stems() == {}
  # What each arm is, as tags (never parsed from its name).
  assert arms["8x8_stochastic_muzero_learned_8"].tags == {
      "map": "8x8", "simulations": 8, "family": "comparison",
      "planner": "stochastic_muzero (learned)"}
  assert arms["4x4_oracle_puct_only_16"].tags == {
      "map": "4x4", "simulations": 16, "family": "oracle", "rule": "PUCT only"}


def test_oracle_arms_are_the_stochastic_search_with_exact_leaves():
  s = planners.make_study(_config(maps=("4x4",), oracle_simulations=(4,)))
  arms = {a.name: a for a in s.arms}
  env = lakejax.make()
  import jax  # noqa: PLC0415
  on = arms["4x4_oracle_root_rule_4"].agent.init(jax.random.PRNGKey(0), env)
  off = arms["4x4_oracle_puct_only_4"].agent.init(jax.random.PRNGKey(0), env)
  assert bool(on.params.expand_root_first) and not bool(off.params.expand_root_first)
  np.testing.assert_allclose(on.optimal_values, lakejax.optimal_success(env).values)


@pytest.mark.parametrize("argv, field", [
    (["--maps", "5x5"], "maps"), (["--simulations-4x4", "0"], "simulations_4x4"),
    (["--simulations-8x8", "8", "8"], "simulations_8x8"),
    (["--oracle-simulations", "0"], "oracle_simulations"),
    (["--searches", "alphazero"], "searches"), (["--leaves", "optimal"], "leaves"),
    (["--seeds", "0"], "seeds"), (["--oracle-seeds", "0"], "oracle_seeds"),
    (["--episodes", "3", "--log-every", "2"], "log_every"),
])
def test_bad_config_is_refused_before_running(argv, field, tmp_path, capsys):
  with pytest.raises((SystemExit, ValueError)) as e:
    run(planners, ["--quick", "--no-progress", "--out", str(tmp_path)] + argv)
  # The error names the script's flag, not the config field behind it.
  assert "--" + field.replace("_", "-") in str(e.value) + capsys.readouterr().err
  assert not (tmp_path / "summary.json").exists()


def _fake_result(rng, rate, num_seeds, num_windows, model_steps):
  success = rng.binomial(10, rate, size=(num_seeds, num_windows)) / 10.0
  length = np.full((num_seeds, num_windows), 20.0)
  return lakejax.TrainResult(
      success=success, episode_return=success, episode_length=length,
      greedy_success=np.full((num_seeds, 1), rate), env_steps=np.full((num_seeds,), 200),
      model_steps=np.full((num_seeds,), model_steps), agent_state=None)


@pytest.mark.slow  # a small planners study run whole: 15 CPU s cold, 5 s warm
def test_analysis_names_the_best_planner_at_each_count_and_its_margin(tmp_path):
  # Planted rates: MCTS with Policy 0.5 at 8 sims and 0.7 at 32; gumbel (rollout) 0.3 at 32, the
  # runner-up there; every other mctx arm 0.05. The analysis must rank by them.
  config = _config(maps=("4x4",), oracle_simulations=(4,), searches=("muzero", "gumbel_muzero"))
  s = planners.make_study(config)
  rng = np.random.default_rng(0)
  rates = {"4x4_mcts_with_policy_8": 0.5, "4x4_mcts_with_policy_32": 0.7,
           "4x4_gumbel_muzero_rollout_32": 0.3, "4x4_oracle_root_rule_4": 0.74,
           "4x4_oracle_puct_only_4": 0.2, "4x4_muzero_learned_8": 0.0}
  arms = {}
  for arm in s.arms:
    b = arm.budget
    result = _fake_result(rng, rates.get(arm.name, 0.05), 200, b.num_episodes // b.log_every,
                          model_steps=2000)
    arms[arm.name] = study.summarise_arm(arm, result, lakejax.Timing(1.0, 2.0), 0.7442, 10)
  done = study.StudyResult(s, str(tmp_path), {}, arms, {})
  extra = planners.analyse(done, config)
  out = extra.summary["planners"]["4x4"]
  best = {row["simulations"]: row for row in out["best_at_each_count"]}
  assert best[8]["best"] == best[32]["best"] == planners.POLICY
  assert best[32]["runner_up"] == "gumbel_muzero (rollout)"
  d = best[32]["best_minus_runner_up"]["difference"]
  assert 0.35 < d["estimate"] < 0.45 and d["low"] > 0.3
  cheapest = out["cheapest_policy_vs_every_mctx_arm"]
  assert cheapest["policy_simulations"] == 8
  assert cheapest["closest_mctx_arm"] == "gumbel_muzero (rollout), 32 sims"
  assert 0.15 < cheapest["difference"]["estimate"] < 0.25
  assert abs(out["oracle"]["root_rule"]["4"]["estimate"] - 0.74) < 0.03
  assert cheapest["policy"] == "4x4_mcts_with_policy_8"
  assert cheapest["closest"] == "4x4_gumbel_muzero_rollout_32"
  assert "planners" not in out  # each arm's numbers are its own block in summary.json
  assert "10 model calls / step" in extra.report  # 2000 model calls per 200 real steps
  assert "## 4x4: the best planner at each count" in extra.report
  assert "## 4x4: the oracle" in extra.report
  # All-zero arms get the exact binomial bound over their 200 seeds x 2 final episodes.
  zero = arms["4x4_muzero_learned_8"].block["final_success"]
  assert zero["method"] == "clopper_pearson" and zero["high"] == pytest.approx(0.0092, abs=1e-4)
  assert "0.0000 [0.0000, 0.0092]<br>" in extra.report  # two significant digits below 0.01
  extra.figures(str(tmp_path))
  # The cheapest-policy paragraph reads both arms' wall times: 1e6 us x 2 s / (200 x 200 steps).
  assert extra.report.count("10 model calls and 50 us of wall time per real step") == 2
  for stem in ("success_vs_simulations_4x4", "success_vs_compute_4x4", "success_vs_wall_time_4x4",
               "learning_curves_4x4",
               "success_vs_env_steps_4x4", "oracle_4x4"):
    assert (tmp_path / f"{stem}.png").is_file(), stem


@pytest.mark.slow
def test_quick_end_to_end_with_one_mctx_arm(tmp_path):
  out = str(tmp_path)
  # No oracle arms (an empty list is allowed): their analysis is checked above on planted data.
  # 4 seeds x 4 windows: the sample shape of tests/test_experiments.py's studies, whose
  # bootstrap programs the persistent compilation cache then serves.
  run(planners, ["--quick", "--no-progress", "--out", out, "--searches", "gumbel_muzero",
                 "--leaves", "learned", "--seeds", "4", "--episodes", "4",
                 "--oracle-simulations"])
  for name in ("summary.json", "curves.npz", "REPORT.md", "success_vs_simulations_4x4.png",
               "learning_curves_4x4.png"):
    assert os.path.isfile(os.path.join(out, name)), name
  summary = json.load(open(os.path.join(out, "summary.json")))
  text = json.dumps(summary)
  assert "4x4_gumbel_muzero_learned_4" in text and "4x4_mcts_with_policy_4" in text
  assert "model_steps" in text  # both arms plan: their model calls are reported
  assert "oracle" not in summary["planners"]["4x4"]
  assert summary["planners"]["4x4"]["best_at_each_count"][0]["simulations"] == 4
