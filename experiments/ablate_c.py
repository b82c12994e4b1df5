"""Which UCT exploration constant c? Optimized MCTS, and MCTS with Policy at two budgets.

Groups: Optimized MCTS on 4x4 and 8x8, and MCTS with Policy on 4x4 and 8x8 at each of
`policy_simulations` simulations per move. Every value of c of a group is one arm with an
`Until` budget, all arms of a group share their seed keys (common random numbers), and the
group is a `study.Race`: after every batch of seeds the leader is compared with each other value
still in the race by a paired difference sequence (Bonferroni over the group's pairs), and a
value decided worse takes no more seeds, so the seeds go to the contenders, up to `max_seeds`.

The score: the control-variate twin of the success rate (`lakejax.stats.twins`), which scores
every decision by its exact loss under the known model: the same mean as the raw success,
without the slip noise. Optimized MCTS learns over thousands of episodes: its score is the twin
of the final success (the last 10% of episodes), and a second race scores it by the exact
success of its greedy policy after the last episode. MCTS with Policy plans before every move
and succeeds from its first episodes, and its runs are short (tens of episodes, each costing a
search per step): its score is the twin of the success over all the run's episodes.

Per group the report gives the best c (the leader) with its confidence sequence, the set of c
values not decided worse than it, the place of the paper's c = 1.4 (and of sqrt(2), when the
grid holds it: the two are the same c to two digits) in that set, the best's difference from
each, and, for a value not decided worse, the seeds per value its measured difference would
need. The figure `success_vs_c` draws the score against c with 95% bands, one panel per group.

Most of the default's time is MCTS with Policy (its page gives the wall time), whose cost per
episode grows with the simulations and, on 8x8, with episodes about 7 times longer; raise
`policy_max_seeds` for a sharper answer.

Examples:
  python -m experiments.ablate_c                 # every group (make results runs it)
  python -m experiments.ablate_c --quick         # a smoke run
  python -m experiments.ablate_c --maps 4x4 --policy-maps 4x4 --grid 0.5 1 1.4 2
"""

from __future__ import annotations

import dataclasses
import math
import os

import lakejax
from lakejax import agents
from lakejax import study

ALGORITHMS = ("optimized_mcts", "mcts_with_policy")
LABELS = {"optimized_mcts": "Optimized MCTS", "mcts_with_policy": "MCTS with Policy"}
SQRT2 = math.sqrt(2.0)
PAPER_C = 1.4
# Each agent's score (see the module docstring): a metric of `study.Until`.
METRICS = {"optimized_mcts": "final_success_cv", "mcts_with_policy": "success_all_episodes_cv"}
# Optimized MCTS's second answer: the exact success of its greedy policy after the last episode.
GREEDY = "greedy_success"
METRIC_LABELS = {"final_success_cv": "final success (twin)",
                 "success_all_episodes_cv": "success over all episodes (twin)",
                 GREEDY: "exact greedy success"}
LEARNED_FRACTION = 0.1  # below this fraction of the exact optimum, no value of c has learned


@dataclasses.dataclass(frozen=True)
class AblateCConfig(study.Launch):
  """The c ablation of both MCTS agents, seeds sized by precision."""

  out: str = "results/ablate_c"
  grid: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 1.4, 2.0, 4.0, 8.0)
  """values of the UCT exploration constant c (the paper's 1.4 stands for sqrt(2) too: the same
  c to two digits)"""
  maps: tuple[str, ...] = ("4x4", "8x8")
  """maps for Optimized MCTS: 4x4 (FrozenLake-v1, 100 steps), 8x8 (FrozenLake8x8-v1, 200)"""
  max_seeds: int = 256
  """the most seeds per value of c (Optimized MCTS)"""
  batch: int = 64
  """seeds added per look (Optimized MCTS)"""
  episodes_4x4: int = 10_000
  """episodes per seed on 4x4 (Optimized MCTS)"""
  episodes_8x8: int = 5_000
  """episodes per seed on 8x8 (Optimized MCTS)"""
  log_every: int = 100
  """episodes per window (Optimized MCTS)"""
  policy_maps: tuple[str, ...] = ("4x4", "8x8")
  """maps for MCTS with Policy (none: leave it out)"""
  policy_simulations: tuple[int, ...] = (25, 100)
  """simulations per real move of MCTS with Policy, one group per count"""
  policy_max_seeds: int = 32
  """the most seeds per value of c (MCTS with Policy)"""
  policy_batch: int = 16
  """seeds added per look (MCTS with Policy)"""
  policy_episodes_4x4: int = 20
  """episodes per seed on 4x4 (MCTS with Policy)"""
  policy_episodes_8x8: int = 5
  """episodes per seed on 8x8 (MCTS with Policy: a planner that succeeds from its first
  episodes, at about 13 times the cost per episode of 4x4)"""
  policy_log_every: int = 1
  """episodes per window (MCTS with Policy)"""
  smooth_windows: int = 10
  """windows in the trailing moving average of the learning curves"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("max_seeds", "batch", "episodes_4x4", "episodes_8x8", "log_every",
                             "policy_max_seeds", "policy_batch", "policy_episodes_4x4",
                             "policy_episodes_8x8",
                             "policy_log_every", "smooth_windows")
    self.check_grid("grid")
    if len(self.grid) < 2:
      raise ValueError(f"grid must hold at least two values of c, got {list(self.grid)}")
    self.check_choices("maps", study.ENV_IDS, allow_empty=True)
    self.check_choices("policy_maps", study.ENV_IDS, allow_empty=True)
    self.check_counts("policy_simulations")
    if not self.maps and not self.policy_maps:
      raise ValueError("maps and policy_maps are both empty: nothing to run")
    for seeds, batch in (("max_seeds", "batch"), ("policy_max_seeds", "policy_batch")):
      if getattr(self, batch) > getattr(self, seeds):
        raise ValueError(f"{batch} ({getattr(self, batch)}) must be at most {seeds} "
                         f"({getattr(self, seeds)})")


PRESETS = {"quick": dict(grid=(0.5, 1.4, SQRT2, 4.0), max_seeds=32, batch=16, episodes_4x4=500,
                         episodes_8x8=300, policy_maps=("4x4",), policy_simulations=(5,),
                         policy_max_seeds=4, policy_batch=2, policy_episodes_4x4=4)}


def group_name(map_name: str, algo: str, sims: int | None) -> str:
  return f"{map_name}_{algo}" + (f"_{sims}" if sims is not None else "")


def group_label(map_name: str, algo: str, sims: int | None) -> str:
  return f"{LABELS[algo]} {map_name}" + (f", {sims} sims" if sims is not None else "")


def c_id(c: float) -> str:
  """File-safe, distinct for 1.4 and sqrt(2): `c1.4`, `c1.41421`."""
  return f"c{c:.6g}"


def make_study(config: AblateCConfig) -> study.Study:
  groups = [(m, "optimized_mcts", None) for m in config.maps] + [
      (m, "mcts_with_policy", s) for m in config.policy_maps for s in config.policy_simulations]
  arms, races = [], []
  for g, (map_name, algo, sims) in enumerate(groups):
    if algo == "optimized_mcts":
      episodes = config.episodes_4x4 if map_name == "4x4" else config.episodes_8x8
      budget = study.Budget(study.Until(None, METRICS[algo], max_seeds=config.max_seeds,
                                        batch=config.batch), episodes, config.log_every)
    else:
      budget = study.Budget(
          study.Until(None, METRICS[algo], max_seeds=config.policy_max_seeds,
                      batch=config.policy_batch),
          config.policy_episodes_4x4 if map_name == "4x4" else config.policy_episodes_8x8,
          config.policy_log_every)
    names = []
    for c in config.grid:
      c = float(c)
      agent = (agents.optimized_mcts(c=c) if algo == "optimized_mcts"
               else agents.mcts_with_policy(c=c, num_simulations=sims))
      arms.append(study.Arm(
          f"{group_name(map_name, algo, sims)}_{c_id(c)}", agent,
          lakejax.make(study.ENV_IDS[map_name]), budget,
          label=f"{group_label(map_name, algo, sims)}, c = {c:.6g}",
          tags={"group": group_name(map_name, algo, sims), "map": map_name, "algorithm": algo,
                "simulations": sims or 0, "c": c},
          key_path=(g,)))  # one key path per group: every c of it sees the same seeds
      names.append(arms[-1].name)
    races.append(study.Race(tuple(names), metric=METRICS[algo]))
    if algo == "optimized_mcts":
      races.append(study.Race(tuple(names), metric=GREEDY))
  grid = ", ".join(f"{c:.6g}" for c in config.grid)
  return study.Study(
      "ablate_c", tuple(arms), comparisons=(), races=tuple(races), seed=config.seed,
      smooth_windows=config.smooth_windows, figures=(),
      title="Which c? The UCT exploration constant of both MCTS agents",
      intro=f"Grid c = {grid}. Each group (agent, map, simulations) is a race over its values "
            "of c on one set of seed keys: after every batch of seeds the leader is compared "
            "with each other value still in the race by a paired difference sequence, and a "
            "value decided worse takes no more seeds. The score is the control-variate twin of "
            "the success rate (Optimized MCTS: final success, and a second race on its exact "
            "greedy success; MCTS with Policy: success over all episodes). The answer depends "
            "on the episode budget: a larger c explores longer, so its success rises later.")


# ------------------------------------------------------------------------------------------------
# The answer per group.


def metric(a: study.ArmResult) -> str:
  return METRICS[a.tags["algorithm"]]


def race_of(summary: dict, names: set[str], metric_name: str) -> dict:
  """The race of the arms `names` on `metric_name`, from `summary["races"]`."""
  return next(r for r in summary["races"]
              if set(r["arms"]) == names and r["metric"] == metric_name)


def answer(race: dict, arms: list[study.ArmResult]) -> dict:
  """One race's answer in c: `best_c`, the rows per c (`c`, `score`, `n`, `best_minus_c`,
  `decided_worse`, `seeds_needed`) and `not_decided_worse`."""
  c_of = {a.arm.name: a.tags["c"] for a in arms}
  by_name = {a.arm.name: a for a in arms}
  rows = []
  for r in race["rows"]:
    a = by_name[r["arm"]]
    cs = (a.block.get("stopping") or {}).get("confidence_sequence")
    score = cs if race["metric"] == a.block["stopping"]["rule"]["metric"] else None
    rows.append({"c": c_of[r["arm"]], "score": score or a.block[race["metric"]],
                 "n": r["num_seeds"], "best_minus_c": r["leader_minus_arm"],
                 "decided_worse": r["status"] == "decided worse",
                 "seeds_needed": r["seeds_needed"]})
  rows.sort(key=lambda row: row["c"])
  return {"best_c": c_of[race["leader"]], "values": rows,
          "not_decided_worse": sorted(c_of[n] for n in race["not_decided_worse"]),
          "reason": race["reason"], "pair_level": race["pair_level"]}


def answer_group(arms: list[study.ArmResult], summary: dict) -> dict:
  """The best c of one group (its race's leader), the values not decided worse than it, and
  the places of c = 1.4 and sqrt(2) (None when the grid lacks one).

  Args:
    arms: the group's arms, one per value of c (tag `c`), with common seed keys.
    summary: the study's summary (its `races`).

  Returns:
    `{"best_c", "metric" (the group's score), "best" (its confidence sequence), "values": [{c,
    score, n, best_minus_c (the race's paired difference sequence), decided_worse,
    seeds_needed}], "not_decided_worse": [c], "paper_c": {...}, "sqrt2": {...}}`, and for
    Optimized MCTS `"greedy"`: the answer of its race on exact greedy success, with `agrees`.
  """
  arms = sorted(arms, key=lambda a: a.tags["c"])
  names = {a.arm.name for a in arms}
  m = metric(arms[0])
  main = answer(race_of(summary, names, m), arms)
  rows = main["values"]
  best = next(a for a in arms if a.tags["c"] == main["best_c"])
  means = [float(r["score"]["estimate"]) for r in rows]

  def place(c: float) -> dict | None:
    i = next((i for i, r in enumerate(rows) if math.isclose(r["c"], c, rel_tol=0, abs_tol=1e-9)),
             None)
    if i is None:
      return None
    row = rows[i]
    return {"c": c, "is_best": row["c"] == main["best_c"], "in_set": not row["decided_worse"],
            "rank": 1 + sorted(means, reverse=True).index(means[i]),
            "best_minus_c": row["best_minus_c"]}

  out = {"label": group_label(best.tags["map"], best.tags["algorithm"],
                              best.tags["simulations"] or None),
         "map": best.tags["map"], "algorithm": best.tags["algorithm"],
         "simulations": best.tags["simulations"] or None,
         "optimal_success": float(best.optimum), **main, "metric": m,
         "nothing_learned": bool(max(means) < LEARNED_FRACTION * float(best.optimum)),
         "best": best.block["stopping"]["confidence_sequence"],
         "paper_c": place(PAPER_C), "sqrt2": place(SQRT2)}
  if best.tags["algorithm"] == "optimized_mcts":
    greedy = answer(race_of(summary, names, GREEDY), arms)
    greedy["agrees"] = greedy["best_c"] in main["not_decided_worse"] and (
        main["best_c"] in greedy["not_decided_worse"])
    out["greedy"] = greedy
  return out


def _fmt_c(c: float) -> str:
  return "sqrt(2)" if math.isclose(c, SQRT2) else f"{c:g}"


def group_lines(g: dict) -> list[str]:
  fi = study.format_interval
  score = METRIC_LABELS[g["metric"]]
  if g["nothing_learned"]:
    return [f"## {g['label']}", "",
            f"No value of c learned within the budget: every {score} is below "
            f"{LEARNED_FRACTION:.0%} of the exact optimum {g['optimal_success']:.4f} (the best, "
            f"c = {_fmt_c(g['best_c'])}, {fi(g['best'], 3)}). Nothing is ranked; raise the "
            "episodes.", ""]
  lines = [f"## {g['label']}", "",
           f"Best c = {_fmt_c(g['best_c'])}: {score} {fi(g['best'], 3)} (exact optimum "
           f"{g['optimal_success']:.4f}). Not decided worse than it: c in "
           f"{{{', '.join(_fmt_c(c) for c in g['not_decided_worse'])}}}.", ""]
  if len(g["not_decided_worse"]) == len(g["values"]) > 1:
    widest = max((r["best_minus_c"]["high"] - r["best_minus_c"]["low"]) / 2
                 for r in g["values"] if r["best_minus_c"] is not None)
    flag = "--policy-max-seeds" if g["algorithm"] == "mcts_with_policy" else "--max-seeds"
    lines += [f"Nothing is decided at these seeds: the paired difference sequences are up to "
              f"+-{widest:.2f} wide. They are valid at any stopping time, so they are wider than "
              f"the figure's bootstrap bands, which hold only at a number of seeds fixed in "
              f"advance; more seeds (`{flag}`) sharpen the answer.", ""]
  needed = [r["seeds_needed"] for r in g["values"] if r.get("seeds_needed")]
  if needed:
    lines += [f"The values not decided worse would need {min(needed):,} to {max(needed):,} seeds "
              "each to be decided at their measured differences from the best (the asymptotic "
              "sequence's width at the race's level; none where the measured difference is 0).",
              ""]
  for key in ("paper_c", "sqrt2"):
    p = g[key]
    if p is None:
      continue
    where = ("the best" if p["is_best"] else "in the set" if p["in_set"]
             else "decided worse than the best")
    diff = "" if p["best_minus_c"] is None else (
        f"; best minus it {study.format_difference(p['best_minus_c'], 3)}")
    lines.append(f"- c = {_fmt_c(p['c'])}: rank {p['rank']} of {len(g['values'])}, {where}{diff}")
  greedy = g.get("greedy")
  if greedy is not None:
    lines += ["", f"By exact greedy success after the last episode: best c = "
              f"{_fmt_c(greedy['best_c'])}, not decided worse: c in "
              f"{{{', '.join(_fmt_c(c) for c in greedy['not_decided_worse'])}}}; "
              + ("the two scores agree (each best lies in the other's set)." if greedy["agrees"]
                 else "the two scores pick different c (a best lies outside the other's set).")]
  lines += ["", f"| c | {score} (sequence) | seeds | best minus c (paired sequence) "
            "| decided worse |",
            "|---|---|---|---|---|"]
  for r in g["values"]:
    diff = "-" if r["best_minus_c"] is None else study.format_difference(r["best_minus_c"], 3)
    lines.append(f"| {_fmt_c(r['c'])} | {fi(r['score'], 3)} | {r['n']} | {diff} | "
                 f"{'yes' if r['decided_worse'] else 'no'} |")
  return lines + [""]


def moves(groups: list[dict]) -> list[str]:
  """Plain lines where the best c of one agent differs between its groups (maps, budgets): the
  best c "moves" when each group's best is decided worse in the other group, else it differs
  only within the noise (one of the two bests is not decided worse in the other group)."""
  lines = []
  by_agent = {}
  for g in groups:
    by_agent.setdefault(g["algorithm"], []).append(g)
  for agent_groups in by_agent.values():
    for i, a in enumerate(agent_groups):
      for b in agent_groups[i + 1:]:
        if a["best_c"] == b["best_c"] or a["nothing_learned"] or b["nothing_learned"]:
          continue
        moved = (a["best_c"] not in b["not_decided_worse"]
                 and b["best_c"] not in a["not_decided_worse"])
        lines.append(
            f"- The best c {'moves' if moved else 'differs, within the noise,'} between "
            f"{a['label']} (c = {_fmt_c(a['best_c'])}) and {b['label']} (c = "
            f"{_fmt_c(b['best_c'])})" + (": each is decided worse than the other's best." if moved
                                         else ": one of them lies in the other's set."))
  return lines


def analyse(done: study.StudyResult, config: AblateCConfig) -> study.Extra:
  """Per group the best c and its set (`which_c`), the report's tables, `success_vs_c`."""
  del config  # everything is read off the arms' tags
  groups = {name: answer_group(arms, done.summary)
            for name, arms in done.group("group").items()}
  lines = ["", "Each interval is a confidence sequence (valid at the seeds the arm stopped at; "
           "asymptotically for the twins). A value is decided worse when the paired difference "
           "sequence of the leader minus it lies above 0, at the level that splits 5% over the "
           "group's pairs (Bonferroni), so every 'decided worse' of a group holds together with "
           "probability at least 95%.", ""]
  shifts = moves(list(groups.values()))
  if shifts:
    lines += ["## Does the best c move with the map or the budget?", "", *shifts, ""]
  for g in groups.values():
    lines += group_lines(g)

  def figures(out):
    from lakejax import plots  # matplotlib on demand

    panels = {}
    for name, arms in done.group("group").items():
      arms = sorted(arms, key=lambda a: a.tags["c"])
      band = [a.block[metric(a)] for a in arms]
      ends = ([b[k] for b in band] for k in ("estimate", "low", "high"))
      g = groups[name]
      panels[f"{g['label']}\n{METRIC_LABELS[g['metric']]}"] = {
          LABELS[g["algorithm"]]: ([a.tags["c"] for a in arms], *ends)}
    plots.score_vs_param(panels, os.path.join(out, "success_vs_c"),
                         xlabel="exploration constant c (symlog scale)", xscale="symlog",
                         ticks_at_values=False,  # 1.4 and sqrt(2) would overlap
                         title="Score against c (mean and 95% bootstrap band over seeds)")

  return study.Extra(summary={"which_c": groups}, report="\n".join(lines), figures=figures)


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(AblateCConfig, make_study, analyse=analyse, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
