"""lakejax.study.races: best-arm elimination over `Until` arms seeded in step, on fixed policies
whose exact success DP gives (so the right leader is known); bad races are refused."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from lakejax import agents
from lakejax import study
from lakejax.stats import sequential
from lakejax.study import races

ENV = lakejax.make("FrozenLake-v1", max_episode_steps=20)
OPT = lakejax.optimal_success(ENV)
GREEDY = jax.nn.one_hot(OPT.policy[0], 4)
POLICIES = {"optimal": jax.nn.one_hot(OPT.policy, 4, dtype=jnp.float32),
            "eps0.3": jnp.broadcast_to(0.7 * GREEDY + 0.3 / 4, (20, 16, 4)),
            "uniform": jnp.full((20, 16, 4), 0.25)}


def _arm(name, pi, max_seeds=64):
  budget = study.Budget(study.Until(metric="success_all_episodes_cv", max_seeds=max_seeds,
                                    batch=16), 10, 10)
  return study.Arm(name, agents.fixed_policy(pi, name), ENV, budget, key_path=(0,))


def test_a_race_keeps_the_best_and_stops_the_others_early(tmp_path):
  arms = tuple(_arm(n, p) for n, p in POLICIES.items())
  s = study.Study("race", arms, figures=(), races=(study.Race(tuple(POLICIES),
                                                  metric="success_all_episodes_cv"),))
  done = study.run_study(s, str(tmp_path), progress=False)
  [r] = done.summary["races"]
  assert r["leader"] == "optimal" and r["not_decided_worse"] == ["optimal"]
  assert r["reason"] == "decided" and r["method"] == "clt"
  rows = {row["arm"]: row for row in r["rows"]}
  for name in ("eps0.3", "uniform"):
    assert rows[name]["status"] == "decided worse"
    assert rows[name]["leader_minus_arm"]["low"] > 0
    # Decided worse arms took no seeds after the look that decided them.
    assert rows[name]["num_seeds"] == rows[name]["decided_at"]
  # The optimal policy's twin is V* exactly: the leader stops once the others are out.
  assert rows["optimal"]["num_seeds"] == max(rows[n]["decided_at"] for n in ("eps0.3", "uniform"))
  assert rows["optimal"]["score"] == pytest.approx(float(OPT.success), abs=1e-6)
  assert r["pair_level"] == pytest.approx(1 - 0.05 / 3)
  assert all(done.arms[n].block["stopping"]["reason"] == "decided" for n in POLICIES)
  report = (tmp_path / "REPORT.md").read_text()
  assert "## Race on success_all_episodes_cv: optimal leads" in report


def test_equal_arms_are_not_decided_and_need_no_finite_seeds(tmp_path):
  """Two arms of one policy on one key path: every difference is exactly 0, so the race runs to
  max_seeds and neither is decided worse."""
  arms = (_arm("a", POLICIES["eps0.3"], 32), _arm("b", POLICIES["eps0.3"], 32))
  s = study.Study("tie", arms, figures=(),
                  races=(study.Race(("a", "b"), metric="success_all_episodes"),))
  [r] = study.run_study(s, str(tmp_path), progress=False).summary["races"]
  assert r["reason"] == "max_seeds" and sorted(r["not_decided_worse"]) == ["a", "b"]
  other = next(row for row in r["rows"] if row["status"] != "leader")
  assert other["status"] == "not decided worse" and other["seeds_needed"] is None


def test_seeds_needed_is_where_the_margin_first_falls_below_the_difference():
  d = np.random.default_rng(0).normal(0.02, 0.3, 400)
  n = races.seeds_needed(d, 0.95)
  mean, sd = abs(d.mean()), d.std(ddof=1)
  assert sd * sequential.clt_margin(n, 0.05) < mean <= sd * sequential.clt_margin(n - 1, 0.05)
  assert races.seeds_needed(np.zeros(10), 0.95) is None


@pytest.mark.parametrize("race, message", [
    (study.Race(("a",)), "must name at least two different arms with Until budgets"),
    (study.Race(("a", "zz")), "must name at least two different arms"),
    (study.Race(("a", "b"), metric="success"), "metric must be one of"),
    (study.Race(("a", "b"), keep=2), r"keep must be an int in \[1, 1\]"),
    (study.Race(("a", "c")), "must share one key_path"),
    ((study.Race(("a", "b")), study.Race(("b", "a"))), "the same arms race twice"),
])
def test_bad_races_are_refused(race, message):
  arms = (_arm("a", POLICIES["uniform"]), _arm("b", POLICIES["uniform"]),
          study.Arm("c", agents.fixed_policy(POLICIES["uniform"]), ENV,
                    study.Budget(study.Until(max_seeds=64, batch=16), 10, 10), key_path=(1,)))
  with pytest.raises(ValueError, match=message):
    study.check_study(study.Study("bad", arms, races=race if isinstance(race, tuple) else (race,)))


def test_an_arm_in_two_races_runs_until_both_are_over(tmp_path):
  """On exact greedy success the optimal and epsilon-greedy policies tie (one greedy policy), so
  that race runs to max_seeds. Uniform is out of the twins' race at the first look, but a
  bounded sequence needs 64 seeds to exclude even a constant difference of 0.197 at the race's
  level: within 32 nothing leaves the greedy race, so every arm runs its 32."""
  arms = tuple(_arm(n, p, 32) for n, p in POLICIES.items())
  s = study.Study("two", arms, figures=(), races=(
      study.Race(tuple(POLICIES), metric="success_all_episodes_cv"),
      study.Race(tuple(POLICIES), metric="greedy_success")))
  done = study.run_study(s, str(tmp_path), progress=False)
  twin, greedy = done.summary["races"]
  assert twin["not_decided_worse"] == ["optimal"]
  assert greedy["reason"] == "max_seeds" and len(greedy["not_decided_worse"]) == 3
  assert {row["arm"]: row["decided_at"] for row in twin["rows"]}["uniform"] == 16
  assert all(done.arms[n].block["stopping"]["num_seeds"] == 32 for n in POLICIES)
