"""Which UCT exploration constant c? Optimized MCTS, and MCTS with Policy at two budgets.

Groups: Optimized MCTS on 4x4 and 8x8, and MCTS with Policy on 4x4 and 8x8 at each of
`policy_simulations` simulations per move. Every value of c of a group is one arm with an
`Until` budget (seeds added a batch at a time until its score is known to `halfwidth`, or to
`max_seeds`), and all arms of a group share their seed keys (common random numbers), so any two
values of c compare seed by seed.

The score. Optimized MCTS learns over thousands of episodes: its score is the final success
(the last 10% of episodes). MCTS with Policy plans before every move and succeeds from its
first episodes, and its runs are short (tens of episodes, each costing a search per step): its
score is the success over all the run's episodes, the same question of the whole budget with a
tenth of the final success's sampling variance (the last 10% of 20 episodes is 2 episodes).

Per group the report gives the best c (the highest mean score) with its confidence
sequence, the set of c values not decided worse than it (a value is decided worse when the paired
difference sequence of the best minus it, `lakejax.stats.sequential.difference_sequence`, lies
above 0; the sequences are time-uniform, so they stay valid at the seeds the arms stopped at), the
place of the paper's c = 1.4 and of sqrt(2) in that set, and the best's difference from each.
The figure `success_vs_c` draws the score against c with 95% bands, one panel per group.

Most of the default's time is MCTS with Policy (its page gives the wall time), whose cost per
episode grows with the simulations and, on 8x8, with episodes about 7 times longer: its arms run
at most 32 seeds of 20 episodes (4x4) or 5 (8x8), so their half-width target is rarely met;
raise `policy_max_seeds` for a sharper answer.

Examples:
  python -m experiments.ablate_c                 # every group (make results runs it)
  python -m experiments.ablate_c --quick         # a smoke run
  python -m experiments.ablate_c --maps 4x4 --policy-maps 4x4 --grid 0.5 1 1.4 2
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

import lakejax
from lakejax import agents
from lakejax import study
from lakejax.stats import sequential

ALGORITHMS = ("optimized_mcts", "mcts_with_policy")
LABELS = {"optimized_mcts": "Optimized MCTS", "mcts_with_policy": "MCTS with Policy"}
SQRT2 = math.sqrt(2.0)
PAPER_C = 1.4
# Each agent's score (see the module docstring): a metric of `study.Until`.
METRICS = {"optimized_mcts": "final_success", "mcts_with_policy": "success_all_episodes"}
METRIC_LABELS = {"final_success": "final success",
                 "success_all_episodes": "success over all episodes"}
LEARNED_FRACTION = 0.1  # below this fraction of the exact optimum, no value of c has learned


@dataclasses.dataclass(frozen=True)
class AblateCConfig(study.Launch):
  """The c ablation of both MCTS agents, seeds sized by precision."""

  out: str = "results/ablate_c"
  grid: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 1.4, SQRT2, 2.0, 4.0, 8.0)
  """values of the UCT exploration constant c (1.4, the paper's, and sqrt(2) are distinct)"""
  maps: tuple[str, ...] = ("4x4", "8x8")
  """maps for Optimized MCTS: 4x4 (FrozenLake-v1, 100 steps), 8x8 (FrozenLake8x8-v1, 200)"""
  halfwidth: float = 0.02
  """target half-width of each arm's final success (Optimized MCTS)"""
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
  policy_halfwidth: float = 0.1
  """target half-width of each arm's success over all episodes (MCTS with Policy)"""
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
    for name in ("halfwidth", "policy_halfwidth"):
      self.check_range(name, 0.0, 1.0, include_low=False)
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
  arms = []
  for g, (map_name, algo, sims) in enumerate(groups):
    if algo == "optimized_mcts":
      episodes = config.episodes_4x4 if map_name == "4x4" else config.episodes_8x8
      budget = study.Budget(study.Until(config.halfwidth, METRICS[algo], max_seeds=config.max_seeds,
                                        batch=config.batch), episodes, config.log_every)
    else:
      budget = study.Budget(
          study.Until(config.policy_halfwidth, METRICS[algo], max_seeds=config.policy_max_seeds,
                      batch=config.policy_batch),
          config.policy_episodes_4x4 if map_name == "4x4" else config.policy_episodes_8x8,
          config.policy_log_every)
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
  grid = ", ".join(f"{c:.6g}" for c in config.grid)
  return study.Study(
      "ablate_c", tuple(arms), comparisons=(), seed=config.seed,
      smooth_windows=config.smooth_windows, figures=(),
      title="Which c? The UCT exploration constant of both MCTS agents",
      intro=f"Grid c = {grid}. Each value of c is one arm whose seeds are added a batch at a "
            "time until its score (Optimized MCTS: final success; MCTS with Policy: success "
            "over all episodes) is known to the target half-width or its seed cap; "
            "every value of a group (agent, map, simulations) uses the same seed keys, so the "
            "best c is compared with each other value by a paired difference sequence. The "
            "answer depends on the episode budget: a larger c explores longer, so its success "
            "rises later.")


# ------------------------------------------------------------------------------------------------
# The answer per group.


def metric(a: study.ArmResult) -> str:
  return METRICS[a.tags["algorithm"]]


def scores(a: study.ArmResult) -> np.ndarray:
  return np.asarray(study.final_scores(a.result, metric(a)), np.float64)


def interval_dict(seq, n: int) -> dict:
  """The last row of a `sequential` Interval as the summary's interval schema."""
  return {"estimate": float(seq.estimate[-1]), "low": float(seq.low[-1]),
          "high": float(seq.high[-1]), "level": seq.level, "method": seq.method, "n": int(n),
          "valid": "at the stopping time (time-uniform paired difference sequence)"}


def answer_group(arms: list[study.ArmResult]) -> dict:
  """The best c of one group, the values not decided worse than it, and c = 1.4 and sqrt(2).

  Args:
    arms: the group's arms, one per value of c (tag `c`), with common seed keys.

  Returns:
    `{"best_c", "metric" (the group's score), "best" (its confidence sequence), "values": [{c,
    score, n,
    best_minus_c (paired difference sequence over the seeds both ran), decided_worse}],
    "not_decided_worse": [c], "paper_c": {...}, "sqrt2": {...}}`.
  """
  arms = sorted(arms, key=lambda a: a.tags["c"])
  means = [float(scores(a).mean()) for a in arms]
  best = arms[int(np.argmax(means))]
  x = scores(best)
  rows = []
  for a in arms:
    y = scores(a)
    n = min(len(x), len(y))
    cs = (a.block.get("stopping") or {}).get("confidence_sequence")
    row = {"c": a.tags["c"], "score": cs or a.block[metric(a)], "n": int(len(y))}
    if a is not best:
      diff = sequential.difference_sequence(x[:n], y[:n], paired=True)
      row["best_minus_c"] = interval_dict(diff, n)
      row["decided_worse"] = bool(row["best_minus_c"]["low"] > 0.0)
    else:
      row["best_minus_c"] = None
      row["decided_worse"] = False
    rows.append(row)
  stopping = best.block.get("stopping") or {}
  kept = [r["c"] for r in rows if not r["decided_worse"]]

  def place(c: float) -> dict | None:
    row = next((r for r in rows if math.isclose(r["c"], c, rel_tol=0, abs_tol=1e-9)), None)
    if row is None:
      return None
    return {"c": c, "is_best": row["best_minus_c"] is None, "in_set": not row["decided_worse"],
            "rank": 1 + sorted(means, reverse=True).index(float(scores(
                next(a for a in arms if a.tags["c"] == row["c"])).mean())),
            "best_minus_c": row["best_minus_c"]}

  return {"label": group_label(best.tags["map"], best.tags["algorithm"],
                               best.tags["simulations"] or None),
          "map": best.tags["map"], "algorithm": best.tags["algorithm"],
          "simulations": best.tags["simulations"] or None,
          "optimal_success": float(best.optimum), "best_c": best.tags["c"], "metric": metric(best),
          "nothing_learned": bool(max(means) < LEARNED_FRACTION * float(best.optimum)),
          "best": stopping.get("confidence_sequence") or best.block[metric(best)],
          "values": rows, "not_decided_worse": kept, "paper_c": place(PAPER_C),
          "sqrt2": place(SQRT2)}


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
  for key in ("paper_c", "sqrt2"):
    p = g[key]
    if p is None:
      continue
    where = ("the best" if p["is_best"] else "in the set" if p["in_set"]
             else "decided worse than the best")
    diff = "" if p["best_minus_c"] is None else (
        f"; best minus it {study.format_difference(p['best_minus_c'], 3)}")
    lines.append(f"- c = {_fmt_c(p['c'])}: rank {p['rank']} of {len(g['values'])}, {where}{diff}")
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
  groups = {name: answer_group(arms) for name, arms in done.group("group").items()}
  lines = ["", "Each interval is a confidence sequence (95%, valid at the seeds the arm "
           "stopped at). A value is decided worse when the paired difference sequence of the "
           "best minus it lies above 0; each value is compared with the best on its own, with no "
           "correction for the number of values.", ""]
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
