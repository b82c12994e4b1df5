"""lakejax.study's analysis pieces that the scripts share, on hand-made numbers: `leader` against
its runner-up, `threshold_episodes`, `cumulative_regret_curve`, `random_policy_regret` (against a
closed form on a one-row map), `format_reached`, `band(..., x=)`, the arm block's
`wall_us_per_env_step`, and `Launch`'s `check_range`, `check_grid`, `check_multiple` and
`check_counts`.

Every test is fast: numpy inputs, and only the small bootstrap and DP programs compile.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import lakejax
from lakejax import agents
from lakejax import study


def _result(success, **kwargs):
  """A `TrainResult` of `[seeds, windows]` arrays, success standing in for every curve."""
  success = np.asarray(success, np.float32)
  fields = dict(success=success, episode_return=success, episode_length=success,
                greedy_success=success, env_steps=np.ones(success.shape[:-1], np.int32),
                agent_state=None)
  return lakejax.TrainResult(**{**fields, **kwargs})


def _series(label, block=None, **tags):
  return study.Series(label, tags, None, block or {})


# ------------------------------------------------------------------------------------------------
# leader / Leader.

SCORES = {"a": np.array([0.30, 0.32, 0.28, 0.30]),
          "b": np.array([0.52, 0.48, 0.50, 0.50]),
          "c": np.array([0.41, 0.39, 0.43, 0.37])}


def test_leader_higher_is_better_best_runner_up_and_margin():
  at = study.leader(["a", "b", "c"], SCORES.get)
  assert isinstance(at, study.Leader)
  assert at.best == "b" and at.runner_up == "c"
  assert at.best_score == study.interval(SCORES["b"])
  assert at.runner_up_score == study.interval(SCORES["c"])
  assert at.best_score["estimate"] == pytest.approx(0.50) and at.best_score["n"] == 4
  # best - runner-up, > 0 with its whole interval; the unpaired comparison of the two.
  assert at.margin == study.compare(SCORES["b"], SCORES["c"])
  assert at.margin["difference"]["estimate"] == pytest.approx(0.10)
  assert 0 < at.margin["difference"]["low"] <= 0.10 <= at.margin["difference"]["high"]
  assert at.margin["poi"]["estimate"] == 1.0  # every run of b beats every run of c


def test_leader_lower_is_better_margin_favours_the_leader():
  # Regret: lowest is best; the margin is runner-up - best, still > 0 for the leader.
  at = study.leader(["a", "b", "c"], SCORES.get, lower_is_better=True)
  assert at.best == "a" and at.runner_up == "c"
  assert at.best_score == study.interval(SCORES["a"])
  assert at.runner_up_score == study.interval(SCORES["c"])
  assert at.margin == study.compare(SCORES["c"], SCORES["a"])
  assert at.margin["difference"]["estimate"] == pytest.approx(0.10)
  assert 0 < at.margin["difference"]["low"] <= 0.10 <= at.margin["difference"]["high"]
  # P(runner-up's regret > leader's): the leader's every run has less regret.
  assert at.margin["poi"]["estimate"] == 1.0


def test_leader_poi_counts_ties_half():
  at = study.leader(["x", "y"], {"x": np.array([1.0, 1.0, 0.0, 0.0]), "y": np.zeros(4)}.get)
  # Of the 16 pairs (x, y), 8 are (1, 0), better, and 8 are (0, 0), tied: (8 + 8 / 2) / 16.
  assert at.best == "x" and at.margin["poi"]["estimate"] == pytest.approx(0.75)


@pytest.mark.parametrize("lower_is_better", [False, True])
def test_leader_ties_go_to_the_first(lower_is_better):
  tied = np.full(4, 0.5)
  other = np.full(4, 0.9 if lower_is_better else 0.1)  # worse either way
  scores = {"p": other, "q": tied, "r": tied, "s": tied}
  at = study.leader(["p", "q", "r", "s"], scores.get, lower_is_better=lower_is_better)
  assert (at.best, at.runner_up) == ("q", "r")
  at = study.leader(["p", "s", "r", "q"], scores.get, lower_is_better=lower_is_better)
  assert (at.best, at.runner_up) == ("s", "r")
  assert at.margin["difference"]["estimate"] == 0.0 and at.margin["poi"]["estimate"] == 0.5


def test_leader_of_one_item_has_no_runner_up():
  scores = np.array([0.2, 0.4, 0.3, 0.1])
  at = study.leader(["only"], lambda _: scores, lower_is_better=True)
  assert at == study.Leader("only", None, study.interval(scores), None, None)


def test_leader_ranks_series_by_a_score_of_the_series():
  series = [_series(f"s{i}", block={"v": np.full(4, v)}) for i, v in enumerate((0.2, 0.7, 0.5))]
  at = study.leader(series, lambda s: s.block["v"])
  assert at.best is series[1] and at.runner_up is series[2]


# ------------------------------------------------------------------------------------------------
# threshold_episodes.


def test_threshold_episodes_median_and_fraction_reached():
  curves = np.array([[0.1, 0.5, 0.9, 0.9],    # reaches 0.5 at the 2nd point (value == threshold)
                     [0.6, 0.7, 0.8, 0.8],    # at the 1st
                     [0.0, 0.2, 0.4, 0.3]])   # never
  t = study.threshold_episodes(curves, 0.5, episodes=[10, 20, 40, 80])
  assert set(t) == {"median", "fraction_reached"}
  assert t["fraction_reached"] == pytest.approx(2 / 3)
  # Episodes per seed (10 or 20 from the `episodes` counts, not point indices): 20, 10, inf.
  assert t["median"]["estimate"] == 20.0 and t["median"]["n"] == 3
  assert t["median"]["low"] == 10.0 and t["median"]["high"] is None  # inf: never-reached seeds
  assert set(t["median"]) == {"estimate", "low", "high", "level", "method", "n"}


def test_threshold_episodes_per_seed_threshold_and_unreached_median():
  curves = np.array([[0.1, 0.5, 0.9, 0.9], [0.6, 0.7, 0.8, 0.8], [0.0, 0.2, 0.4, 0.3]])
  # Seed 0 needs 0.9 (point 3), seed 1 0.65 (point 2), seed 2 0.4 (point 3): 40, 20, 40.
  t = study.threshold_episodes(curves, np.array([0.9, 0.65, 0.4]), episodes=[10, 20, 40, 80])
  assert t["fraction_reached"] == 1.0 and t["median"]["estimate"] == 40.0
  assert t["median"]["n"] == 3
  # Two of three seeds never reach 0.85: the median itself is infinite (None).
  t = study.threshold_episodes(curves, 0.85, episodes=[10, 20, 40, 80])
  assert t["fraction_reached"] == pytest.approx(1 / 3) and t["median"]["estimate"] is None


# ------------------------------------------------------------------------------------------------
# cumulative_regret_curve.


def test_cumulative_regret_curve_sums_episodes_not_window_means():
  regret = np.array([[0.5, 0.25, 0.0, 0.125], [1.0, 1.0, 0.5, 0.0]], np.float32)
  r = _result(np.zeros((2, 4)), regret=regret, realized_regret=regret)
  curve = study.cumulative_regret_curve(r, log_every=10)
  assert curve.dtype == np.float64 and curve.shape == (2, 4)
  np.testing.assert_allclose(curve, [[5.0, 7.5, 7.5, 8.75], [10.0, 20.0, 25.0, 25.0]])
  # Its last column is the summary block's cumulative regret per seed.
  block = study.series_block(r, 10, 1, 1.0)
  assert block["cumulative_regret"]["estimate"] == pytest.approx(curve[:, -1].mean())
  # Leading axes (a sweep's values) are kept: the sum runs over windows only.
  swept = _result(np.zeros((3, 2, 4)), regret=np.stack([regret] * 3))
  np.testing.assert_allclose(study.cumulative_regret_curve(swept, 10), np.stack([curve] * 3))


# ------------------------------------------------------------------------------------------------
# random_policy_regret.


@pytest.mark.parametrize("steps", [1, 5])
def test_random_policy_regret_on_a_one_row_map(steps):
  # Map "SG": from S only a move right reaches G. Not slippery: 1 of the 4 actions does, so the
  # uniform policy succeeds within T steps with 1 - (3/4)^T and the optimum is 1.
  env = lakejax.make(desc=["SG"], is_slippery=False, max_episode_steps=steps)
  assert study.random_policy_regret(env) == pytest.approx(0.75**steps, abs=1e-6)
  # Slippery (1/3 each for the intended move and its two perpendicular ones): left never moves
  # right, the other three actions do with 1/3, so uniform reaches G with 1/4 per step, the
  # optimum (always right) with 1/3: regret (1 - (2/3)^T) - (1 - (3/4)^T).
  env = lakejax.make(desc=["SG"], is_slippery=True, max_episode_steps=steps)
  assert study.exact_optimum(env) == pytest.approx(1 - (2 / 3)**steps, abs=1e-12)
  regret = study.random_policy_regret(env)
  assert isinstance(regret, float)
  assert regret == pytest.approx(0.75**steps - (2 / 3)**steps, abs=1e-6)


# ------------------------------------------------------------------------------------------------
# format_reached.


def test_format_reached():
  reached = {"median": {"estimate": 12000.0, "low": 9000.0, "high": None, "level": 0.95,
                        "method": "bootstrap", "n": 4}, "fraction_reached": 0.75}
  assert study.format_reached(reached) == "12,000 [9,000, inf] (75% reached)"
  missed = {"median": {"estimate": None, "low": 9000.0, "high": None}, "fraction_reached": 1 / 3}
  assert study.format_reached(missed) == "not reached by the median seed (33% reached)"
  # As threshold_episodes gives it.
  t = study.threshold_episodes(np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]), 0.5,
                               episodes=[1000, 2000])
  assert study.format_reached(t) == "not reached by the median seed (33% reached)"


# ------------------------------------------------------------------------------------------------
# band.


def _interval_block(v):
  return {"final_success": {"estimate": v, "low": v - 0.1, "high": v + 0.05}}


def test_band_along_a_tag_and_placed_by_x():
  items = [_series(f"n{n}", _interval_block(v), simulations=n, wall=w)
           for n, v, w in ((64, 0.7, 30.0), (4, 0.2, 5.0), (16, 0.5, 40.0))]
  x, est, low, high = study.band(items, "final_success", "simulations")
  for a in (x, est, low, high):
    assert a.dtype == np.float64 and a.shape == (3,)
  np.testing.assert_array_equal(x, [4, 16, 64])  # sorted by the tag
  np.testing.assert_allclose(est, [0.2, 0.5, 0.7])
  np.testing.assert_allclose(low, [0.1, 0.4, 0.6])
  np.testing.assert_allclose(high, [0.25, 0.55, 0.75])
  # x= places each point, the points still in the tag's order (not sorted by x).
  x, est, low, high = study.band(items, "final_success", "simulations", x=lambda s: s.tags["wall"])
  np.testing.assert_array_equal(x, [5.0, 40.0, 30.0])
  np.testing.assert_allclose(est, [0.2, 0.5, 0.7])
  np.testing.assert_allclose(high, [0.25, 0.55, 0.75])


# ------------------------------------------------------------------------------------------------
# wall_us_per_env_step in the arm block.


def test_wall_us_per_env_step_excludes_compile_and_counts_every_seed():
  env = lakejax.make("FrozenLake-v1")
  arm = study.Arm("a", agents.q_learning(), env, study.Budget(4, 100, log_every=10))
  r = _result(np.full((4, 10), 0.5), env_steps=np.array([1000, 2000, 3000, 4000], np.int32))
  block = study.summarise_arm(arm, r, lakejax.Timing(compile_s=7.0, run_s=2.5), 0.74, 10).block
  assert block["env_steps"] == 10_000
  assert block["wall_us_per_env_step"] == pytest.approx(1e6 * 2.5 / 10_000)  # 250 us
  assert block["env_steps_per_s"] == pytest.approx(4000.0)
  assert block["wall_us_per_env_step"] == pytest.approx(1e6 / block["env_steps_per_s"])
  # A swept arm: every value's seeds.
  arm = study.Arm("b", agents.q_learning(), env, study.Budget(4, 100, log_every=10),
                  sweep={"alpha": [0.1, 0.5]})
  r = _result(np.full((2, 4, 10), 0.5), env_steps=np.full((2, 4), 500, np.int32))
  block = study.summarise_arm(arm, r, lakejax.Timing(0.0, 2.0), 0.74, 10).block
  assert block["wall_us_per_env_step"] == pytest.approx(1e6 * 2.0 / 4000)
  # No steps at all: a finite number, not a division by zero.
  r = _result(np.full((4, 10), 0.5), env_steps=np.zeros(4, np.int32))
  arm = study.Arm("c", agents.q_learning(), env, study.Budget(4, 100, log_every=10))
  block = study.summarise_arm(arm, r, lakejax.Timing(0.0, 1e-3), 0.74, 10).block
  assert math.isfinite(block["wall_us_per_env_step"])


# ------------------------------------------------------------------------------------------------
# Launch's checks.


@dataclasses.dataclass(frozen=True)
class _Config(study.Launch):
  prior: float = 1.0
  rate: float = 0.5
  log_every: int = 10
  episodes: int = 100
  episodes_8x8: int = 200
  sims: tuple = (4, 16)
  oracle_sims: tuple = (8,)


@pytest.mark.parametrize("value,low,high,include_low,include_high,bounds", [
    (0.0, 0, math.inf, False, True, "(0, inf)"),
    (-0.5, 0, math.inf, True, True, "[0, inf)"),
    (1.0, 0, 1, True, False, "[0, 1)"),
    (0.0, 0, 1, False, False, "(0, 1)"),
    (1.5, 0, 1, False, True, "(0, 1]"),
    (math.nan, 0, 1, True, True, "[0, 1]"),
    (math.inf, 0, math.inf, True, True, "[0, inf)"),
    (True, 0, 1, True, True, "[0, 1]"),
    ("0.5", 0, 1, True, True, "[0, 1]"),
])
def test_check_range_refuses_naming_the_field_and_range(value, low, high, include_low,
                                                        include_high, bounds):
  config = _Config(rate=value)
  with pytest.raises(ValueError) as e:
    config.check_range("rate", low, high, include_low=include_low, include_high=include_high)
  assert str(e.value) == f"--rate must be a finite number in {bounds}, got {value!r}"


def test_check_range_accepts_values_in_range():
  for value in (0.0, 1.0, 0.5, 1, 2.5e6):
    _Config(rate=value).check_range("rate", 0)
  _Config(rate=1.0).check_range("rate", 0, 1)  # both ends included by default
  _Config(rate=0.0).check_range("rate", 0, 1, include_high=False)
  _Config(rate=1e-9).check_range("rate", 0, 1, include_low=False, include_high=False)
  # NumPy numbers are numbers too (a config built in Python), as the int checks take np.int64.
  for value in (np.float32(0.5), np.float64(0.5), np.int64(1)):
    _Config(rate=value).check_range("rate", 0, 1)
  with pytest.raises(ValueError, match=r"^--rate must be a finite number in \[0, 1\], got "):
    _Config(rate=np.float32(np.nan)).check_range("rate", 0, 1)
  with pytest.raises(ValueError, match=r"^--rate must be a finite number in \[0, 1\], got "):
    _Config(rate=np.True_).check_range("rate", 0, 1)


def test_check_grid_takes_numpy_numbers():
  _Config(sims=(0, 1.5, np.float32(2.5), np.int64(4))).check_grid("sims")
  for bad in ((), (1.0, 1.0), (-1.0,), (math.inf,), (True,), (np.True_,)):
    with pytest.raises(ValueError, match=r"^--sims must be distinct finite numbers >= 0, got "):
      _Config(sims=bad).check_grid("sims")


def test_check_multiple_names_the_first_field_that_is_not_a_multiple():
  _Config(log_every=10, episodes=100, episodes_8x8=200).check_multiple(
      "log_every", "episodes", "episodes_8x8")
  config = _Config(log_every=10, episodes=100, episodes_8x8=205)
  with pytest.raises(ValueError, match=r"^--episodes-8x8 \(205\) must be a multiple of "
                                       r"--log-every \(10\)$"):
    config.check_multiple("log_every", "episodes", "episodes_8x8")
  config = _Config(log_every=10, episodes=105, episodes_8x8=205)
  with pytest.raises(ValueError, match=r"^--episodes \(105\) must be a multiple"):
    config.check_multiple("log_every", "episodes", "episodes_8x8")


@pytest.mark.parametrize("sims,oracle_sims,message", [
    ((4, 16), (0,), "--oracle-sims must be distinct ints >= 1, got [0]"),
    ((4, 4), (8,), "--sims must be distinct ints >= 1, got [4, 4]"),
    ((4, 2.0), (8,), "--sims must be distinct ints >= 1, got [4, 2.0]"),
    ((), (8,), "--sims must be distinct ints >= 1, got []"),
    ((4, 16), (True,), "--oracle-sims must be distinct ints >= 1, got [True]"),
])
def test_check_counts_names_the_failing_field(sims, oracle_sims, message):
  config = _Config(sims=sims, oracle_sims=oracle_sims)
  with pytest.raises(ValueError) as e:
    config.check_counts("sims", "oracle_sims")
  assert str(e.value) == message


def test_check_counts_accepts_distinct_counts_and_empty_when_allowed():
  _Config(sims=(1, 4, np.int64(16)), oracle_sims=(8,)).check_counts("sims", "oracle_sims")
  config = _Config(sims=(4,), oracle_sims=())
  config.check_counts("sims", "oracle_sims", allow_empty=True)
  with pytest.raises(ValueError, match=r"^--oracle-sims must be distinct ints >= 1 \(or none\), "
                                       r"got \[0\]$"):
    _Config(oracle_sims=(0,)).check_counts("sims", "oracle_sims", allow_empty=True)


def test_the_scores_of_a_run_read_the_windows_they_name():
  # 20 windows: success 0 except the last two (the final 10%) at 1, and one early window at 1.
  success = np.zeros((2, 20))
  success[:, -2:] = 1.0
  success[1, 0] = 1.0
  result = _result(success)
  np.testing.assert_allclose(study.final_scores(result, "final_success"), [1.0, 1.0])
  np.testing.assert_allclose(study.final_scores(result, "success_all_episodes"), [0.1, 0.15])
  with pytest.raises(ValueError, match="success_all_episodes"):
    study.final_scores(result, "success")
