"""lakejax.study.adaptive: `Until` arms extended batch by batch equal a run launched with their
seeds, bit for bit; an interrupted extension reruns to the same result; `Decide` pairs stop on
their difference; bad targets are refused before anything runs."""

from __future__ import annotations

import os

import numpy as np
import pytest

import lakejax
from lakejax import agents
from lakejax import checkpoint
from lakejax import driver
from lakejax import stats
from lakejax import study
from lakejax._src import carry

# The module's tests share the `fixed` run (and their compiled programs): one worker runs them all.
pytestmark = pytest.mark.xdist_group("test_study_adaptive")

ENV = lakejax.make("FrozenLake-v1")
EPISODES, LOG_EVERY = 100, 10
AGENT = agents.q_learning()


def _until(**kwargs):
  return study.Budget(study.Until(**{"max_seeds": 24, "batch": 8, **kwargs}), EPISODES, LOG_EVERY)


def _study(*arms, decide=()):
  return study.Study("adaptive", tuple(arms), decide=decide)


def _fields(result):
  return {k: np.asarray(getattr(result, k))
          for k in ("success", "episode_return", "episode_length", "greedy_success", "env_steps",
                    "decision_gap")}


def _curves(done, name):
  return _fields(done.arms[name].result)


@pytest.fixture(scope="module")
def fixed():
  """24 seeds launched at once (one `run_experiment`, no study around it: its summary and
  figures are not what the tests compare), with the keys of the key path the `Until` arms below
  use: `study.arm_keys` of a 24-seed arm is `split(key, 24)`, as an `Until(max_seeds=24)` arm's."""
  arm = study.Arm("q", AGENT, ENV, study.Budget(24, EPISODES, LOG_EVERY), key_path=(0,))
  keys = study.arm_keys(_study(arm), 0, arm)
  result, _ = driver.run_experiment(AGENT, ENV, keys, EPISODES, log_every=LOG_EVERY,
                                        progress=False)
  return _fields(result)


@pytest.mark.slow  # studies of 24 seeds in batches: compiles dominate
def test_an_extended_arm_equals_a_run_launched_with_its_seeds(fixed, tmp_path):
  # A target no 24 seeds reach: three batches of 8, stopped by max_seeds.
  arm = study.Arm("q", AGENT, ENV, _until(halfwidth=0.001), key_path=(0,))
  done = study.run_study(_study(arm), str(tmp_path), progress=False)
  stopping = done.arms["q"].block["stopping"]
  assert (stopping["reason"], stopping["num_seeds"], stopping["batches"]) == ("max_seeds", 24, 3)
  for k, v in _curves(done, "q").items():
    np.testing.assert_array_equal(v, fixed[k], err_msg=k)
  assert sorted(os.listdir(tmp_path / "checkpoints" / "q")) == [
      "seeds_0-8.npz", "seeds_16-24.npz", "seeds_8-16.npz"]
  # The sequence at the stop is the time-uniform one, beside the fixed-n bootstrap.
  cs, boot = stopping["confidence_sequence"], stopping["fixed_n_interval"]
  assert cs["method"] == "betting" and boot["method"] == "bootstrap" and cs["n"] == 24
  assert cs["low"] <= boot["low"] <= boot["high"] <= cs["high"]


@pytest.mark.slow  # studies of 24 seeds in batches: compiles dominate
def test_a_target_met_early_stops_at_a_prefix_of_the_seeds(fixed, tmp_path):
  arm = study.Arm("q", AGENT, ENV, _until(halfwidth=0.45), key_path=(0,))
  done = study.run_study(_study(arm), str(tmp_path), progress=False)
  stopping = done.arms["q"].block["stopping"]
  n = stopping["num_seeds"]
  assert stopping["reason"] == "target_met" and n < 24 and n % 8 == 0
  assert stopping["halfwidth_reached"] <= 0.45
  assert done.arms["q"].block["num_seeds"] == n and stopping["seeds_not_run"] == 24 - n
  for k, v in _curves(done, "q").items():
    np.testing.assert_array_equal(v, fixed[k][:n], err_msg=k)
  assert "## Seeds sized by precision" in open(tmp_path / "REPORT.md").read()


@pytest.mark.slow  # studies of 24 seeds in batches: compiles dominate
def test_an_interrupted_extension_reruns_to_the_same_result(fixed, tmp_path, monkeypatch, capsys):
  arm = study.Arm("q", AGENT, ENV, _until(halfwidth=0.001), key_path=(0,))
  saves = []
  real = carry.save_checkpoint

  def save_then_interrupt(path, *args):
    real(path, *args)
    saves.append(path)
    if "seeds_8-16" in path:  # the second batch's first chunk is on disk
      raise KeyboardInterrupt

  monkeypatch.setattr(carry, "save_checkpoint", save_then_interrupt)
  with pytest.raises(KeyboardInterrupt):
    study.run_study(_study(arm), str(tmp_path), progress=False)
  monkeypatch.setattr(carry, "save_checkpoint", real)
  capsys.readouterr()
  done = study.run_study(_study(arm), str(tmp_path), progress=False)
  for k, v in _curves(done, "q").items():
    np.testing.assert_array_equal(v, fixed[k], err_msg=k)
  # It says what it found, first and once.
  lines = capsys.readouterr().out.splitlines()
  assert lines[0].startswith("q: resumed 1 of at most 3 batches (8 seeds) and 1 of ")
  assert lines[0].endswith(" chunks of the next from checkpoints; at most 2 batches left to run, "
                           "as its stopping rule decides")
  assert sum(line.startswith("q:") for line in lines) == 1
  # Its batches share one program: its compile time counts it once, as the first batch recorded.
  _, meta = checkpoint.load_arrays(tmp_path / "checkpoints" / "q" / "seeds_0-8.npz")
  assert done.arms["q"].block["compile_time_s"] == meta["compile_s"] > 0


@pytest.mark.slow  # studies of 24 seeds in batches: compiles dominate
def test_a_decide_pair_runs_both_arms_in_step_until_its_difference_is_known(tmp_path):
  # Q-learning against a copy of itself with other seeds: no difference to find, so the pair
  # runs to max_seeds; its sequence must then contain 0 (and the bootstrap it is shown beside).
  x = study.Arm("x", AGENT, ENV, _until(), key_path=(0,))
  y = study.Arm("y", AGENT, ENV, _until(), key_path=(1,))
  done = study.run_study(_study(x, y, decide=(study.Decide("x", "y", halfwidth=0.01),)),
                         str(tmp_path), progress=False)
  [d] = done.summary["decisions"]
  assert d["reason"] == "max_seeds" and d["num_seeds"] == 24
  assert d["difference_sequence"]["low"] < 0 < d["difference_sequence"]["high"]
  assert all(a.block["stopping"]["num_seeds"] == 24 for a in done.arms.values())


@pytest.mark.slow  # a study of 24 seeds in batches
def test_a_twin_arm_stops_on_predictable_twins(fixed, tmp_path):
  """An `Until` on a twin: its sequence is the asymptotic one over twins whose `beta` per batch
  comes from the earlier batches, recomputed here from the launched run's curves."""
  arm = study.Arm("q", AGENT, ENV, _until(halfwidth=0.001, metric="final_success_cv"),
                  key_path=(0,))
  done = study.run_study(_study(arm), str(tmp_path), progress=False)
  stopping = done.arms["q"].block["stopping"]
  assert stopping["rule"]["method"] == "clt" and stopping["num_seeds"] == 24
  cs = stopping["confidence_sequence"]
  assert cs["method"] == "clt" and "asymptotically" in cs["valid"]
  tail = slice(-1, None)  # the last 10% of 10 windows
  y = fixed["success"][:, tail].mean(1)
  gap = fixed["decision_gap"][:, tail].mean(1)
  c = stats.control_variate(y, gap, float(study.exact_optimum(ENV)))
  twins, _ = stats.predictable_twin(y, c, [8, 8, 8])
  np.testing.assert_allclose(cs["estimate"], twins.mean(), rtol=1e-6)
  assert cs["estimate"] != pytest.approx(stats.twin(y, c).mean(), abs=1e-9)
  block = done.arms["q"].block["final_success_cv"]
  assert block["variance_ratio"] >= 1.0 and block["n"] == 24


@pytest.mark.parametrize("budget, message", [
    (study.Until(halfwidth=1.5), "halfwidth must be a number in"),
    (study.Until(metric="final_regret"), "metric must be one of .*the regrets need regret=True"),
    (study.Until(batch=0), "batch must be an int >= 1"),
    (study.Until(batch=64, max_seeds=32), "batch \\(64\\) must be at most max_seeds"),
    (study.Until(method="naive"), "method must be"),
    (study.Until(metric="final_success_cv", method="betting"),
     "metric 'final_success_cv' is not bounded in \\[0, 1\\], so method must be 'clt' or None"),
])
def test_bad_targets_are_refused_naming_the_arm(budget, message):
  arm = study.Arm("q", AGENT, ENV, study.Budget(budget, EPISODES, LOG_EVERY))
  with pytest.raises(ValueError, match=f"arm 'q': budget.num_seeds \\(Until\\): {message}"):
    study.check_study(_study(arm))


def test_decide_needs_two_until_arms():
  a = study.Arm("a", AGENT, ENV, _until())
  b = study.Arm("b", AGENT, ENV, study.Budget(4, EPISODES, LOG_EVERY))
  with pytest.raises(ValueError, match="must name two different arms with Until budgets"):
    study.check_study(_study(a, b, decide=(study.Decide("a", "b"),)))
