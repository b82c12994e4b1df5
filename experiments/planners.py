"""Planners at equal simulations per move: MCTS with Policy vs mctx's searches (issue 12).

On each map and at each simulation count, MCTS with Policy (persistent UCT tables, rollouts)
against `agents.mctx_planner` with each mctx search (`stochastic_muzero` over the exact slip
outcomes, `muzero` and `gumbel_muzero` with one sampled outcome per edge), each with uniform
rollout leaves and with learned tabular leaves. Beside them, the oracle check: the stochastic
search with the exact leaf values `V*[t, s]`, with and without the root rule, at every count.
Every arm of a map uses the same seed keys (common random numbers; a map's keys do not depend on
which other maps run).

The budgets are sized for 95% intervals of about +-0.02 on the final success (the last 10% of
episodes, 5 per seed at 50 episodes): a rate p over n final episodes has a binomial half-width
of 1.96 sqrt(p (1 - p) / n), and a learning agent's seeds also differ from each other (MCTS with
Policy's spread makes its interval about 1.3 times the binomial one), so every comparison arm
runs 640 seeds (3200 final episodes: +-0.017 binomial at p = 0.5). Fewer seeds would do for the
mctx arms that stay near 3% success, but not for `stochastic_muzero` with learned leaves, which
learns (4x4, 128 simulations: 0.27 [0.23, 0.32] at 128 seeds; 8x8, 32 simulations: 0.12
[0.06, 0.19] at 64). The oracle arms run 400 x 5 episodes (+-0.019 at p = 0.74). On 8x8 MCTS
with Policy costs 60 ms per seed-episode at 32 simulations on one core and 128 simulations
about five times that (about 2 hours more here), so 8x8 runs 8 and 32 simulations.

Examples:
  python experiments/planners.py           # the default above (about an hour on 2 cores)
  python experiments/planners.py --quick   # a smoke run
"""

from __future__ import annotations

import dataclasses
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _cpu  # noqa: E402,F401  (before JAX: one CPU device per core)

import numpy as np  # noqa: E402

import lakejax  # noqa: E402
from lakejax import agents  # noqa: E402
from lakejax import plots  # noqa: E402
from lakejax import study  # noqa: E402

ENV_IDS = {"4x4": "FrozenLake-v1", "8x8": "FrozenLake8x8-v1"}
MAP_INDEX = {name: i for i, name in enumerate(ENV_IDS)}  # seed keys by map, not by position
SEARCHES = ("stochastic_muzero", "muzero", "gumbel_muzero")
LEAVES = ("rollout", "learned")
POLICY = "MCTS with Policy"


@dataclasses.dataclass(frozen=True)
class PlannersConfig(study.Launch):
  """MCTS with Policy vs mctx's planners at equal simulations per move."""

  out: str = "results/planners"
  maps: tuple[str, ...] = ("4x4", "8x8")
  """maps: 4x4 (FrozenLake-v1, 100 steps) and/or 8x8 (FrozenLake8x8-v1, 200 steps)"""
  simulations_4x4: tuple[int, ...] = (8, 32, 128)
  """simulations per real move on 4x4 (each count compiles once per arm)"""
  simulations_8x8: tuple[int, ...] = (8, 32)
  """simulations per real move on 8x8"""
  searches: tuple[str, ...] = SEARCHES
  """mctx searches"""
  leaves: tuple[str, ...] = LEAVES
  """mctx leaf values (rollout, learned)"""
  seeds: int = 640
  """seeds of every comparison arm"""
  episodes: int = 50
  """episodes per seed (every comparison arm)"""
  log_every: int = 5
  """episodes per window"""
  oracle_simulations: tuple[int, ...] = (4, 8, 16, 32, 64, 128)
  """simulations of the oracle arms (stochastic search, exact leaves); empty: none"""
  oracle_seeds: int = 400
  """seeds per oracle arm"""
  oracle_episodes: int = 5
  """episodes per oracle seed (one window: the oracle does not learn)"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("seeds", "episodes", "log_every", "oracle_seeds", "oracle_episodes")
    if not self.maps or not set(self.maps) <= set(ENV_IDS) or len(set(self.maps)) != len(self.maps):
      raise ValueError(f"maps must be distinct names of {sorted(ENV_IDS)}, got {list(self.maps)}")
    for name in ("simulations_4x4", "simulations_8x8", "oracle_simulations"):
      counts = getattr(self, name)
      if (name != "oracle_simulations" and not counts) or len(set(counts)) != len(counts) or any(
          not isinstance(s, int) or isinstance(s, bool) or s < 1 for s in counts):
        empty = "" if name != "oracle_simulations" else " (or none)"
        raise ValueError(f"{name} must be distinct ints >= 1{empty}, got {list(counts)}")
    if not set(self.searches) <= set(SEARCHES) or len(set(self.searches)) != len(self.searches):
      raise ValueError(f"searches must be distinct names of {list(SEARCHES)}, got {list(self.searches)}")
    if not set(self.leaves) <= set(LEAVES) or len(set(self.leaves)) != len(self.leaves):
      raise ValueError(f"leaves must be distinct names of {list(LEAVES)}, got {list(self.leaves)}")
    if self.episodes % self.log_every:
      raise ValueError(f"log_every must divide episodes ({self.episodes}), got {self.log_every}")

  def simulations(self, map_name: str) -> tuple[int, ...]:
    return tuple(sorted(getattr(self, f"simulations_{map_name}")))


QUICK = dict(maps=("4x4",), simulations_4x4=(4,), seeds=2, episodes=2, log_every=1,
             oracle_simulations=(4,), oracle_seeds=2, oracle_episodes=2)


def planner_label(search: str | None, leaf: str | None) -> str:
  return POLICY if search is None else f"{search} ({leaf})"


def make_study(config: PlannersConfig) -> study.Study:
  arms, comparisons = [], []
  for map_name in config.maps:
    env, key_path = lakejax.make(ENV_IDS[map_name]), (MAP_INDEX[map_name],)
    budget = study.Budget(config.seeds, config.episodes, config.log_every)
    for sims in config.simulations(map_name):
      base_name = f"{map_name}_mcts_with_policy_{sims}"
      arms.append(study.Arm(base_name, agents.mcts_with_policy(num_simulations=sims), env,
                            budget, label=f"{map_name} {POLICY}, {sims} sims",
                            key_path=key_path))
      for search in config.searches:
        for leaf in config.leaves:
          name = f"{map_name}_{search}_{leaf}_{sims}"
          arms.append(study.Arm(
              name, agents.mctx_planner(search, leaf, num_simulations=sims), env, budget,
              label=f"{map_name} {planner_label(search, leaf)}, {sims} sims", key_path=key_path))
          comparisons.append((base_name, name))
  for map_name in config.maps:
    env, key_path = lakejax.make(ENV_IDS[map_name]), (MAP_INDEX[map_name],)
    budget = study.Budget(config.oracle_seeds, config.oracle_episodes, config.oracle_episodes)
    for sims in sorted(config.oracle_simulations):
      for root_rule in (True, False):
        rule = "root_rule" if root_rule else "puct_only"
        arms.append(study.Arm(
            f"{map_name}_oracle_{rule}_{sims}",
            agents.mctx_planner("stochastic_muzero", "optimal", num_simulations=sims,
                                expand_root_first=root_rule), env, budget,
            label=f"{map_name} oracle ({'root rule' if root_rule else 'PUCT only'}), {sims} sims",
            key_path=key_path))
  counts = {m: list(config.simulations(m)) for m in config.maps}
  return study.Study(
      "planners", tuple(arms), comparisons=tuple(comparisons), seed=config.seed,
      title="Planners at equal simulations per move: MCTS with Policy vs mctx",
      intro=(f"Simulations per move: {counts}. {config.seeds} seeds x {config.episodes} episodes "
             "per arm; every arm of a map with the same seed keys. mctx builds a fresh tree per move; MCTS with Policy keeps its "
             "tables across moves and episodes. Oracle arms: the stochastic search with the exact "
             f"leaf values, {config.oracle_seeds} seeds x {config.oracle_episodes} episodes."),
      # Dozens of arms: the per-map figures below replace the all-arms standard ones.
      figure_names={k: None for k in (
          "learning_curves", "average_reward", "steps_per_episode", "compute_curves",
          "regret_curves", "greedy_curves", "final_success_distribution", "policy_maps",
          "execution_time")})


# ------------------------------------------------------------------------------------------------
# The analysis: per-map tables, the answer at each count, the oracle, the figures.


def _parse(arm_name: str):
  """`(map, planner label, sims)` of a comparison arm, or `(map, None, sims, rule)` of an oracle."""
  parts = arm_name.split("_")
  map_name, sims = parts[0], int(parts[-1])
  rest = "_".join(parts[1:-1])
  if rest.startswith("oracle_"):
    return map_name, None, sims, rest[len("oracle_"):]
  if rest == "mcts_with_policy":
    return map_name, POLICY, sims, None
  for search in SEARCHES:
    if rest.startswith(search + "_"):
      return map_name, planner_label(search, rest[len(search) + 1:]), sims, None
  raise ValueError(f"not a planners arm: {arm_name!r}")


def _fmt(d, digits=3):
  return f"{d['mean']:.{digits}f} [{d['ci_low']:.{digits}f}, {d['ci_high']:.{digits}f}]"


def _signed(d, digits=3):
  return (f"{d['estimate']:+.{digits}f} [{d['ci_low']:+.{digits}f}, {d['ci_high']:+.{digits}f}]")


def _wall_us_per_step(block) -> float:
  """Wall time per real env step, in microseconds (all seeds of the arm, compile excluded)."""
  return 1e6 * block["wall_time_s"] / max(1, block["env_steps"])


def _band(r: dict, key: str):
  """`(x [P], mean [P], low [P], high [P])` of `block[key]` over `{sims: ArmResult}`, by sims."""
  counts = sorted(r)
  return (np.array(counts, np.float64),) + tuple(
      np.array([r[s].block[key][f] for s in counts]) for f in ("mean", "ci_low", "ci_high"))


def _collect(done: study.StudyResult):
  """map -> {"optimum": float, "rows": {planner: {sims: ArmResult}},
  "oracle": {rule: {sims: ArmResult}}}."""
  by_map = {}
  for name, a in done.arms.items():
    map_name, planner, sims, rule = _parse(name)
    entry = by_map.setdefault(map_name, {"optimum": float(a.optimum), "rows": {}, "oracle": {}})
    if planner is None:
      entry["oracle"].setdefault(rule, {})[sims] = a
    else:
      entry["rows"].setdefault(planner, {})[sims] = a
  return by_map


def analyse(done: study.StudyResult) -> study.Extra:
  """Final and exact greedy success per planner and count, the best planner at each count with
  its margin over the runner-up, the oracle's success at every count, and the per-map figures."""
  summary, lines = {}, []
  by_map = _collect(done)
  for map_name, entry in by_map.items():
    rows, oracle, optimum = entry["rows"], entry["oracle"], entry["optimum"]
    out = summary[map_name] = {"optimal_success": optimum}
    if rows:
      counts = sorted({s for r in rows.values() for s in r})
      table = {p: {str(s): {
          "final_success": a.block["final_success"], "greedy_success": a.block["greedy_success"],
          "model_steps_per_env_step": a.block.get("model_steps_per_env_step"),
          "wall_us_per_env_step": _wall_us_per_step(a.block),
          "num_seeds": a.block["num_seeds"], "wall_time_s": a.block["wall_time_s"]}
          for s, a in r.items()} for p, r in rows.items()}
      answers = []
      for sims in counts:
        at = {p: r[sims] for p, r in rows.items() if sims in r}
        ranked = sorted(at, key=lambda p: -at[p].block["final_success"]["mean"])
        best, second = ranked[0], ranked[1] if len(ranked) > 1 else None
        row = {"simulations": sims, "best": best,
               "best_final_success": at[best].block["final_success"]}
        if second is not None:
          row["runner_up"] = second
          row["best_minus_runner_up"] = study.compare(
              study.final_scores(at[best].result, "final_success"),
              study.final_scores(at[second].result, "final_success"))
        answers.append(row)
      out.update(planners=table, best_at_each_count=answers)
      # The cheapest MCTS with Policy arm against every mctx arm at every count.
      if POLICY in rows and len(rows) > 1:
        cheapest = min(rows[POLICY])
        policy = rows[POLICY][cheapest]
        policy_scores = study.final_scores(policy.result, "final_success")
        margins = [(study.compare(policy_scores, study.final_scores(a.result, "final_success")),
                    f"{p}, {s} sims", a)
                   for p, r in rows.items() if p != POLICY for s, a in r.items()]
        margin, closest_label, closest = min(margins, key=lambda t: t[0]["difference"]["ci_low"])
        per_step = lambda a: a.block.get("model_steps_per_env_step")
        out["cheapest_policy_vs_every_mctx_arm"] = {
            "policy_simulations": cheapest, "closest_mctx_arm": closest_label,
            "difference": margin["difference"],
            "policy_model_steps_per_env_step": per_step(policy),
            "closest_model_steps_per_env_step": per_step(closest),
            "policy_wall_us_per_env_step": _wall_us_per_step(policy.block),
            "closest_wall_us_per_env_step": _wall_us_per_step(closest.block)}
      lines += _map_tables(map_name, optimum, rows, counts, answers, out)
    if oracle:
      out["oracle"] = {rule: {str(s): a.block["final_success"] for s, a in sorted(r.items())}
                       for rule, r in oracle.items()}
      lines += _oracle_table(map_name, optimum, oracle)

  def figures(out_dir):
    made = {}
    for map_name, entry in by_map.items():
      made.update(_map_figures(out_dir, map_name, entry))
    return made

  return study.Extra(summary={"planners": summary}, report="\n".join(lines), figures=figures)


def _map_tables(map_name, optimum, rows, counts, answers, out) -> list[str]:
  head = " | ".join(f"{s} sims" for s in counts)
  lines = ["", f"## {map_name}: final success per planner (exact optimum {optimum:.4f})", "",
           "Final success: success rate over the last 10% of episodes, mean and 95% CI over "
           "seeds; under it the exact greedy success (mean [95% CI]) and simulated env steps per "
           "real step.", "", f"| planner | seeds | {head} |", "|---|---|" + "---|" * len(counts)]
  for p, r in rows.items():
    cells = []
    for s in counts:
      if s not in r:
        cells.append("")
        continue
      b = r[s].block
      ratio = b.get("model_steps_per_env_step")
      steps = "" if ratio is None else f"<br>{ratio:.0f} sim steps / step"
      cells.append(f"{_fmt(b['final_success'])}<br>greedy {_fmt(b['greedy_success'])}{steps}")
    seeds = next(iter(r.values())).block["num_seeds"]
    lines.append(f"| {p} | {seeds} | " + " | ".join(cells) + " |")
  widest = max(a.block["final_success"]["ci_high"] - a.block["final_success"]["ci_low"]
               for r in rows.values() for a in r.values()) / 2
  lines += ["", f"Widest 95% half-width of a final success here: {widest:.3f}."]
  # A bootstrap over seeds that all scored 0 is the degenerate [0, 0]; the exact binomial
  # bound over the pooled final episodes says how small the rate must be.
  zero = [(f"{p}, {s} sims", r[s].block) for p, r in rows.items() for s in sorted(r)
          if r[s].block["final_success"]["ci_high"] == 0.0]
  if zero:
    notes = [f"{label} ({b['num_seeds'] * b['final_episodes_per_seed']} episodes: below "
             f"{1 - 0.025 ** (1 / (b['num_seeds'] * b['final_episodes_per_seed'])):.4f})"
             for label, b in zero]
    lines += ["", "No final episode succeeded in " + "; ".join(notes) + " (exact one-sided "
              "binomial 97.5% bounds; the bootstrap interval over seeds is then [0, 0])."]
  lines += ["",
            f"## {map_name}: the best planner at each count", "",
            "| simulations | best | its final success | runner-up | best - runner-up [95% CI] | "
            "P(best > runner-up) |", "|---|---|---|---|---|---|"]
  for row in answers:
    if "runner_up" in row:
      d = row["best_minus_runner_up"]
      poi = d["poi"]
      lines.append(f"| {row['simulations']} | {row['best']} | {_fmt(row['best_final_success'])} "
                   f"| {row['runner_up']} | {_signed(d['difference'])} | "
                   f"{poi['estimate']:.2f} [{poi['ci_low']:.2f}, {poi['ci_high']:.2f}] |")
  if "cheapest_policy_vs_every_mctx_arm" in out:
    c = out["cheapest_policy_vs_every_mctx_arm"]
    ratio = lambda v: "no" if v is None else f"{v:.0f}"
    lines += ["", f"{POLICY} at its fewest simulations ({c['policy_simulations']}: "
              f"{ratio(c['policy_model_steps_per_env_step'])} simulated steps and "
              f"{c['policy_wall_us_per_env_step']:.0f} us of wall time per real step) against "
              f"the closest mctx arm at any count ({c['closest_mctx_arm']}: "
              f"{ratio(c['closest_model_steps_per_env_step'])} and "
              f"{c['closest_wall_us_per_env_step']:.0f} us): {_signed(c['difference'])} final "
              "success (difference of means, 95% CI). Simulated steps count sampled env steps "
              "only; the exact expectations of learned leaves and chance nodes cost tree work "
              "instead, which the wall time includes."]
  lines += ["", f"## {map_name}: wall time per arm (s, compile excluded; in brackets us per real "
            "step)", "", "| planner | " + " | ".join(f"{s} sims" for s in counts) + " |",
            "|---|" + "---|" * len(counts)]
  for p, r in rows.items():
    lines.append(f"| {p} | " + " | ".join(
        f"{r[s].block['wall_time_s']:.1f} ({_wall_us_per_step(r[s].block):.0f})" if s in r
        else "" for s in counts) + " |")
  return lines


def _oracle_table(map_name, optimum, oracle) -> list[str]:
  counts = sorted({s for r in oracle.values() for s in r})
  lines = ["", f"## {map_name}: the oracle (stochastic search, exact leaf values)", "",
           f"Success per episode, mean and 95% CI over seeds; exact optimum {optimum:.4f}. With "
           "the root rule, 4 simulations expand each root action once with its exact Q*; more "
           "simulations mix in mctx's running means (see `agents.mctx_planner`).", "",
           "| root | " + " | ".join(f"{s} sims" for s in counts) + " |",
           "|---|" + "---|" * len(counts)]
  for rule, r in oracle.items():
    label = "root rule" if rule == "root_rule" else "PUCT only"
    lines.append(f"| {label} | " + " | ".join(
        _fmt(r[s].block["final_success"]) if s in r else "" for s in counts) + " |")
  return lines


def _map_figures(out_dir, map_name, entry) -> dict:
  made = {}
  rows, oracle, optimum = entry["rows"], entry["oracle"], entry["optimum"]
  if rows:
    panels = {"final success (last 10% of episodes)": {}, "exact greedy success": {}}
    compute, wall = {}, {}
    for p, r in rows.items():
      counts = sorted(r)
      for panel, key in zip(panels, ("final_success", "greedy_success")):
        panels[panel][p] = _band(r, key)
      steps = [r[s].block.get("model_steps_per_env_step") or 0.0 for s in counts]
      final = panels["final success (last 10% of episodes)"][p][1:]
      compute[p] = (np.maximum(np.array(steps), 1.0),) + final
      wall[p] = (np.array([_wall_us_per_step(r[s].block) for s in counts]),) + final
    stem = f"success_vs_simulations_{map_name}"
    made[stem] = plots.score_vs_param(
        panels, os.path.join(out_dir, stem), xlabel="simulations per real move (log scale)",
        xscale="log", optimum=optimum, title=f"{map_name}: planners at equal simulations")
    stem = f"success_vs_compute_{map_name}"
    made[stem] = plots.score_vs_param(
        {"final success": compute}, os.path.join(out_dir, stem),
        xlabel="simulated env steps per real step (log scale)", xscale="log", optimum=optimum,
        ticks_at_values=False,
        title=f"{map_name}: final success against planning compute")
    stem = f"success_vs_wall_time_{map_name}"
    made[stem] = plots.score_vs_param(
        {"final success": wall}, os.path.join(out_dir, stem),
        xlabel="wall time per real step, us (all seeds, log scale)", xscale="log",
        optimum=optimum, ticks_at_values=False,
        title=f"{map_name}: final success against wall time")
    top = {p: r[max(r)] for p, r in rows.items()}
    curves = {f"{p}, {max(rows[p])} sims": np.asarray(a.result.success) for p, a in top.items()}
    log_every = next(iter(top.values())).arm.budget.log_every
    stem = f"learning_curves_{map_name}"
    made[stem] = plots.success_curves(curves, log_every, os.path.join(out_dir, stem),
                                      optimum=optimum, title=f"{map_name}: success per episode "
                                      "at the most simulations")
    steps = {f"{p}, {max(rows[p])} sims": study.compute_x(a.result, log_every).mean(0)
             for p, a in top.items()}
    stem = f"success_vs_env_steps_{map_name}"
    made[stem] = plots.success_curves(
        curves, None, os.path.join(out_dir, stem), x=steps, xscale="log", optimum=optimum,
        xlabel="env steps, real + simulated (log scale)",
        title=f"{map_name}: success per env step at the most simulations")
  if oracle:
    series = {"root rule" if rule == "root_rule" else "PUCT only": _band(r, "final_success")
              for rule, r in oracle.items()}
    stem = f"oracle_{map_name}"
    made[stem] = plots.score_vs_param(
        {"success per episode": series}, os.path.join(out_dir, stem),
        xlabel="simulations per real move (log scale)", xscale="log",
        optimum=optimum,
        title=f"{map_name}: stochastic search with exact leaf values")
  return made


def main(argv=None) -> study.StudyResult:
  config = study.cli(PlannersConfig, argv, presets={"quick": QUICK}, description=__doc__)
  return study.run_study(make_study(config), config.out, config=study.launch_config(config),
                         analyse=analyse, resume=config.resume, progress=config.progress)


if __name__ == "__main__":
  study.main(main)
