"""Planners at equal simulations per move: MCTS with Policy vs mctx's searches.

On each map and at each simulation count, MCTS with Policy (persistent UCT tables, rollouts)
against `agents.mctx_planner` with each mctx search (`stochastic_muzero` over the exact slip
outcomes, `muzero` and `gumbel_muzero` with one sampled outcome per edge), each with uniform
rollout leaves and with learned tabular leaves. Beside them, the oracle check: the stochastic
search with the exact leaf values `V*[t, s]`, with and without the root rule, at every count.
Every arm of a map uses the same seed keys (common random numbers; a map's keys do not depend on
which other maps run).

The question at each count is "which planner is best, and by how much?". Seeds are sized by
it: every comparison arm gets seeds in batches of 64 (up to 256) until the paired confidence
sequence of MCTS with Policy's difference from it excludes 0 (`study.Decide`): a wide margin is
decided in one batch, a close one takes more seeds, and a pair still undecided at 256 seeds is
reported as such (on 8x8 both planners can sit near 0 after 50 episodes). The oracle arms keep a
fixed 400 x 5 episodes (+-0.019 at p = 0.74) at 4 to 32 simulations: the stochastic search's cost
per simulation grows with its tree, so 64 and 128 simulations would cost more than the rest of
the study together on 2 cores (`--oracle-simulations 4 8 16 32 64 128` runs them). 8x8 runs 8
and 32 simulations: MCTS with Policy's cost grows with both.

Examples:
  python -m experiments.planners           # the default above
  python -m experiments.planners --quick   # a smoke run
"""

from __future__ import annotations

import dataclasses
import os

import lakejax
from lakejax import agents
from lakejax import plots
from lakejax import study

SEARCHES = ("stochastic_muzero", "muzero", "gumbel_muzero")
LEAVES = ("rollout", "learned")
POLICY = "MCTS with Policy"
RULES = {"root rule": "root_rule", "PUCT only": "puct_only"}  # oracle label -> id
SIMS = lambda s: f"{s} sims"  # a table's column header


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
  seeds: int = 256
  """the most seeds of a comparison arm (its Until budget's max_seeds)"""
  batch: int | None = None
  """seeds added to a comparison arm per look until MCTS with Policy's difference from it is
  decided (its confidence sequence excludes 0); default min(64, seeds)"""
  episodes: int = 50
  """episodes per seed (every comparison arm)"""
  log_every: int = 5
  """episodes per window"""
  oracle_simulations: tuple[int, ...] = (4, 8, 16, 32)
  """simulations of the oracle arms (stochastic search, exact leaves); empty: none"""
  oracle_seeds: int = 400
  """seeds per oracle arm"""
  oracle_episodes: int = 5
  """episodes per oracle seed (one window: the oracle does not learn)"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("seeds", "episodes", "log_every", "oracle_seeds", "oracle_episodes")
    if self.batch is not None and (not isinstance(self.batch, int)
                                   or not 1 <= self.batch <= self.seeds):
      raise ValueError(f"batch must be an int in [1, seeds = {self.seeds}], got {self.batch!r}")
    self.check_choices("maps", study.ENV_IDS)
    self.check_counts("simulations_4x4", "simulations_8x8")
    self.check_counts("oracle_simulations", allow_empty=True)
    self.check_choices("searches", SEARCHES)
    self.check_choices("leaves", LEAVES)
    self.check_multiple("log_every", "episodes")

  @property
  def seeds_per_look(self) -> int:
    return min(64, self.seeds) if self.batch is None else self.batch

  def simulations(self, map_name: str) -> tuple[int, ...]:
    return tuple(sorted(getattr(self, f"simulations_{map_name}")))


PRESETS = {"quick": dict(maps=("4x4",), simulations_4x4=(4,), seeds=2, episodes=2, log_every=1,
                         oracle_simulations=(4,), oracle_seeds=2, oracle_episodes=2)}


def make_study(config: PlannersConfig) -> study.Study:
  arms, decide = [], []
  for map_name in config.maps:
    env = lakejax.make(study.ENV_IDS[map_name])
    key_path = (list(study.ENV_IDS).index(map_name),)  # seed keys by map, not by position
    budget = study.Budget(study.Until(max_seeds=config.seeds, batch=config.seeds_per_look),
                          config.episodes, config.log_every)
    for sims in config.simulations(map_name):
      planners = {POLICY: ("mcts_with_policy", agents.mcts_with_policy(num_simulations=sims))} | {
          f"{search} ({leaf})": (f"{search}_{leaf}", agents.mctx_planner(
              search, leaf, num_simulations=sims)) for search in config.searches
          for leaf in config.leaves}
      made = [study.Arm(f"{map_name}_{planner_id}_{sims}", agent, env, budget, key_path=key_path,
                        label=f"{map_name} {planner}, {sims} sims", tags={
                            "map": map_name, "simulations": sims, "family": "comparison",
                            "planner": planner})
              for planner, (planner_id, agent) in planners.items()]
      arms += made  # MCTS with Policy first, against every mctx arm at its count
      decide += [study.Decide(made[0].name, a.name, paired=True) for a in made[1:]]
    oracle = study.Budget(config.oracle_seeds, config.oracle_episodes, config.oracle_episodes)
    for sims in sorted(config.oracle_simulations):
      for rule, rule_id in RULES.items():
        arms.append(study.Arm(
            f"{map_name}_oracle_{rule_id}_{sims}",
            agents.mctx_planner("stochastic_muzero", "optimal", num_simulations=sims,
                                expand_root_first=rule == "root rule"), env, oracle,
            label=f"{map_name} oracle ({rule}), {sims} sims",
            tags={"map": map_name, "simulations": sims, "family": "oracle", "rule": rule},
            key_path=key_path))
  counts = {m: list(config.simulations(m)) for m in config.maps}
  return study.Study(
      "planners", tuple(arms), comparisons=tuple((d.x, d.y) for d in decide), decide=tuple(decide),
      seed=config.seed,
      title="Planners at equal simulations per move: MCTS with Policy vs mctx",
      intro=(f"Simulations per move: {counts}. Seeds are added {config.seeds_per_look} at a time "
             f"(up to {config.seeds}, {config.episodes} episodes each) until MCTS with Policy's "
             "difference from each mctx arm at its count is decided; every arm of a map with "
             "the same seed keys, so the differences are paired. mctx builds a fresh tree per "
             "move; MCTS with Policy keeps its tables across moves and episodes. Oracle arms: the "
             f"stochastic search with the exact leaf values, {config.oracle_seeds} seeds x "
             f"{config.oracle_episodes} episodes."),
      figures=())  # dozens of arms: the per-map figures of `analyse` instead


# ------------------------------------------------------------------------------------------------
# The analysis: per-map tables, the answer at each count, the oracle, the figures.


final = lambda a: study.final_scores(a.result, "final_success")  # [seeds] of an arm


def analyse(done: study.StudyResult, config: PlannersConfig) -> study.Extra:
  """Final and exact greedy success per planner and count, the best planner at each count with
  its margin over the runner-up, the oracle's success at every count, and the per-map figures.
  Each arm's own numbers are its block in summary.json (tags `planner`, `simulations`)."""
  del config  # everything is read off the arms' tags
  summary, lines, drawn = {}, [], {}
  for map_name, arms in done.group("map").items():
    comparison = done.select(map=map_name, family="comparison")
    rows = done.group("planner", comparison)
    oracle = done.group("rule", done.select(map=map_name, family="oracle"))
    optimum = float(arms[0].optimum)
    drawn[map_name] = (rows, oracle, optimum)
    out = summary[map_name] = {"optimal_success": optimum}
    if rows:
      out["best_at_each_count"] = []
      for sims, at_count in sorted(done.group("simulations", comparison).items()):
        at = study.leader(at_count, final)
        row = {"simulations": sims, "best": at.best.tags["planner"],
               "best_final_success": at.best.block["final_success"]}
        if at.runner_up is not None:
          row.update(runner_up=at.runner_up.tags["planner"], best_minus_runner_up=at.margin)
        out["best_at_each_count"].append(row)
      cheapest = None
      if POLICY in rows and len(rows) > 1:  # the cheapest MCTS with Policy vs every mctx arm
        policy = min(rows[POLICY], key=lambda a: a.tags["simulations"])
        margin, closest = min(((study.compare(final(policy), final(a)), a) for p, r in rows.items()
                               if p != POLICY for a in r),
                              key=lambda t: t[0]["difference"]["low"])
        cheapest = (policy, closest)
        out["cheapest_policy_vs_every_mctx_arm"] = {
            "policy": policy.arm.name, "policy_simulations": policy.tags["simulations"],
            "closest_mctx_arm": f"{closest.tags['planner']}, {closest.tags['simulations']} sims",
            "closest": closest.arm.name, "difference": margin["difference"]}
      lines += map_tables(map_name, optimum, rows, out, cheapest)
    if oracle:
      out["oracle"] = {RULES[rule]: {str(a.tags["simulations"]): a.block["final_success"]
                                     for a in r} for rule, r in oracle.items()}
      lines += ["", f"## {map_name}: the oracle (stochastic search, exact leaf values)", "",
                f"Success per episode, mean and 95% CI over seeds; exact optimum {optimum:.4f}. "
                "With the root rule, 4 simulations expand each root action once with its exact "
                "Q*; more simulations mix in mctx's running means (see `agents.mctx_planner`).",
                ""] + study.pivot("root", oracle, "simulations", lambda a: study.format_interval(
                    a.block["final_success"]), header=SIMS)

  figures = lambda out_dir: [map_figures(done, out_dir, m, *args) for m, args in drawn.items()]
  return study.Extra(summary={"planners": summary}, report="\n".join(lines), figures=figures)


def map_tables(map_name, optimum, rows, out, cheapest) -> list[str]:
  steps = lambda a: a.block.get("model_steps_per_env_step")  # None: the arm does not plan
  cell = lambda a: (f"{study.format_interval(a.block['final_success'])}<br>greedy "
                    f"{study.format_interval(a.block['greedy_success'])}"
                    + ("" if steps(a) is None else f"<br>{steps(a):.0f} model calls / step"))
  lines = ["", f"## {map_name}: final success per planner (exact optimum {optimum:.4f})", "",
           "Final success: success rate over the last 10% of episodes, mean and 95% CI over "
           "seeds; under it the exact greedy success (mean [95% CI]) and model calls per real "
           "step (one read of the model's row at (s, a), `agents.thts`).", ""]
  lines += study.pivot("planner", {f"{p} ({r[0].block['num_seeds']} seeds)": r
                                   for p, r in rows.items()}, "simulations", cell, header=SIMS)
  widest = max(a.block["final_success"]["high"] - a.block["final_success"]["low"]
               for r in rows.values() for a in r) / 2
  lines += ["", f"Widest 95% half-width of a final success here: {widest:.3f} (exact "
            "Clopper-Pearson over the pooled episodes where no final episode succeeded).", "",
            f"## {map_name}: the best planner at each count", ""]
  lines += study.table(
      ["simulations", "best", "its final success", "runner-up", "best - runner-up [95% CI]",
       "P(best > runner-up)"],
      [[row["simulations"], row["best"], study.format_interval(row["best_final_success"]),
        row["runner_up"], study.format_difference(row["best_minus_runner_up"]["difference"]),
        study.format_interval(row["best_minus_runner_up"]["poi"], 2)]
       for row in out["best_at_each_count"] if "runner_up" in row])
  if cheapest is not None:
    c = out["cheapest_policy_vs_every_mctx_arm"]
    cost = lambda a: (f"{'no' if steps(a) is None else f'{steps(a):.0f}'} model calls and "
                      f"{a.block['wall_us_per_env_step']:.0f} us of wall time per real step")
    lines += ["", f"{POLICY} at its fewest simulations ({c['policy_simulations']}: "
              f"{cost(cheapest[0])}) against the closest mctx arm at any count "
              f"({c['closest_mctx_arm']}: {cost(cheapest[1])}): "
              f"{study.format_difference(c['difference'])} final success (difference of means, "
              "95% CI). A model call is one read of the model's row at (s, a): a sampled step, or "
              "an afterstate's outcomes in the stochastic search; learned leaves read tables, "
              "not the model, and cost tree work instead, which the wall time includes."]
  return lines  # wall times: the arms' table above


def map_figures(done, out_dir, map_name, rows, oracle, optimum) -> None:
  path = lambda stem: os.path.join(out_dir, f"{stem}_{map_name}")
  along = lambda groups, key, x=None: {p: study.band(r, key, "simulations", x)
                                       for p, r in groups.items()}
  if rows:
    plots.score_vs_param(
        {"final success (last 10% of episodes)": along(rows, "final_success"),
         "exact greedy success": along(rows, "greedy_success")},
        path("success_vs_simulations"), xlabel="simulations per real move (log scale)",
        xscale="log", optimum=optimum, title=f"{map_name}: planners at equal simulations")
    for stem, x, xlabel, title in (
        ("success_vs_compute", lambda a: max(a.block.get("model_steps_per_env_step") or 0.0, 1.0),
         "simulated env steps per real step (log scale)", "final success against planning compute"),
        ("success_vs_wall_time", lambda a: a.block["wall_us_per_env_step"],
         "wall time per real step, us (all seeds, log scale)", "final success against wall time")):
      plots.score_vs_param({"final success": along(rows, "final_success", x)}, path(stem),
                           xlabel=xlabel, xscale="log", optimum=optimum, ticks_at_values=False,
                           title=f"{map_name}: {title}")
    top = [max(r, key=lambda a: a.tags["simulations"]) for r in rows.values()]
    study.curve_figures(done, top, {"learning_curves": f"learning_curves_{map_name}",
                                    "compute_curves": f"success_vs_env_steps_{map_name}"},
                        title=map_name, out=out_dir)
  if oracle:
    plots.score_vs_param(
        {"success per episode": along(oracle, "final_success")}, path("oracle"),
        xlabel="simulations per real move (log scale)", xscale="log", optimum=optimum,
        title=f"{map_name}: stochastic search with exact leaf values")


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(PlannersConfig, make_study, analyse=analyse, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
