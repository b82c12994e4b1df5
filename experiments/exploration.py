"""Exploration with exact regret: the paper's explorers against principled ones (issue 13).

On 4x4 (FrozenLake-v1, 100-step limit) and 8x8 (FrozenLake8x8-v1, 200 steps): Q-learning
(epsilon-greedy, the paper's default schedule), Optimized MCTS (UCT bonus, c = 1.4 and 4, one
swept arm), UCB-Hoeffding Q-learning (a c sweep around its default), PSRL and UCBVI. Every arm
of one map uses the same seed keys (`key_path=(map index,)`) and records the exact regret of
every episode, `V*(s0) - V^pi_k(s0)` with `pi_k` the policy the agent follows in episode k
(finite-horizon DP, no sampling noise). The report gives, per map and arm, cumulative and final
regret, final exact greedy success and the episodes until the greedy policy reaches 95% of the
optimum, each with a 95% CI; which explorer leads at which episode budget; and whether the
paper's Optimized MCTS is competitive with the best principled explorer (difference of means and
P(X > Y), with CIs).

Why the default is not 1000 seeds x 1000 episodes on both maps: recording regret evaluates a
time-dependent policy exactly once per episode, and the model-based agents plan by DP once per
episode. Measured in the default run on this project's 2-core CPU (shared with other work, load
about 6), one seed-episode cost about 0.018 ms (Q-learning), 0.024 ms (Optimized MCTS, per c),
0.54 ms (UCB Q-learning, per c), 0.35 ms (PSRL) and 0.12 ms (UCBVI) on 4x4, and on 8x8 (64
states, 200 steps) 0.9, 0.7, 6.3, 5.5 and 3.0 ms. The 4x4 arms took 549 s for 256 seeds, so 1000
seeds x 1000 episodes on 4x4 alone would take about 36 minutes. The default keeps the 4x4 budget
long enough for the best explorers to reach near-zero regret (1000 episodes) with 256 seeds, and
runs 8x8 with 32 seeds x 200 episodes: enough for PSRL to learn the 8x8 lake, while the others
have not left the random policy's regret yet. The whole default run took 14 min 9 s.
Raise `--seeds-4x4`, `--seeds-8x8` or the episodes where more time is available.

Examples:
  python experiments/exploration.py           # 256 seeds x 1000 episodes (4x4), 32 x 200 (8x8)
  python experiments/exploration.py --quick   # a smoke run
  python experiments/exploration.py --maps 4x4 --seeds-4x4 1000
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
from lakejax import layout as layout_lib  # noqa: E402
from lakejax import stats  # noqa: E402
from lakejax import study  # noqa: E402

ENV_IDS = {"4x4": "FrozenLake-v1", "8x8": "FrozenLake8x8-v1"}  # 100 and 200 steps
ALGORITHMS = ("q_learning", "optimized_mcts", "ucb_q_learning", "psrl", "ucbvi")
LABELS = {"q_learning": "Q-learning", "optimized_mcts": "Optimized MCTS",
          "ucb_q_learning": "UCB Q-learning", "psrl": "PSRL", "ucbvi": "UCBVI"}
PAPER = ("q_learning", "optimized_mcts")  # the paper's explorers
PRINCIPLED = ("ucb_q_learning", "psrl", "ucbvi")
BUDGET_FRACTIONS = (0.1, 0.25, 0.5, 1.0)  # where the leader is read off


@dataclasses.dataclass(frozen=True)
class ExplorationConfig(study.Launch):
  """Explorers compared by exact regret on FrozenLake 4x4 and 8x8."""

  out: str = "results/exploration"
  maps: tuple[str, ...] = ("4x4", "8x8")
  """maps: 4x4 (FrozenLake-v1, 100 steps), 8x8 (FrozenLake8x8-v1, 200 steps)"""
  seeds_4x4: int = 256
  """seeds per arm (per swept value) on 4x4"""
  episodes_4x4: int = 1_000
  """episodes per seed on 4x4"""
  seeds_8x8: int = 32
  """seeds per arm (per swept value) on 8x8"""
  episodes_8x8: int = 200
  """episodes per seed on 8x8"""
  log_every: int = 10
  """episodes per window (curves and regret are window means)"""
  mcts_c: tuple[float, ...] = (1.4, 4.0)
  """Optimized MCTS: values of the UCT constant c (one swept arm)"""
  ucb_q_c: tuple[float, ...] = (3e-5, 1e-4, 3e-4)
  """UCB Q-learning: values of the bonus constant c (one swept arm; default 1e-4)"""
  psrl_prior: float = 1.0
  """PSRL: Dirichlet prior concentration per support tile"""
  ucbvi_c: float = 0.003
  """UCBVI: bonus constant c"""
  threshold: float = 0.95
  """'episodes to threshold': first evaluation whose exact greedy success reaches this fraction
  of the optimum"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("seeds_4x4", "episodes_4x4", "seeds_8x8", "episodes_8x8",
                             "log_every")
    if not self.maps or not set(self.maps) <= set(ENV_IDS) or len(set(self.maps)) != len(self.maps):
      raise ValueError(f"maps must be distinct names of {sorted(ENV_IDS)}, got {list(self.maps)}")
    for name in ("episodes_4x4", "episodes_8x8"):
      if getattr(self, name) % self.log_every:
        raise ValueError(f"{name} ({getattr(self, name)}) must be a multiple of log_every "
                         f"({self.log_every})")
    for name in ("mcts_c", "ucb_q_c"):
      values = np.asarray(getattr(self, name), np.float64)
      if values.size < 1 or not np.all(np.isfinite(values)) or np.any(values < 0) or \
          len(set(getattr(self, name))) != values.size:
        raise ValueError(f"{name} must be distinct finite numbers >= 0, got "
                         f"{list(getattr(self, name))}")
    if not np.isfinite(self.psrl_prior) or self.psrl_prior <= 0:
      raise ValueError(f"psrl_prior must be finite and > 0, got {self.psrl_prior}")
    if not np.isfinite(self.ucbvi_c) or self.ucbvi_c < 0:
      raise ValueError(f"ucbvi_c must be finite and >= 0, got {self.ucbvi_c}")
    if not 0 < self.threshold <= 1:
      raise ValueError(f"threshold must be in (0, 1], got {self.threshold}")


QUICK = dict(maps=("4x4",), seeds_4x4=16, episodes_4x4=100, seeds_8x8=4, episodes_8x8=50)


def make_study(config: ExplorationConfig) -> study.Study:
  arms, pairs = [], []
  for map_name in config.maps:
    index = list(ENV_IDS).index(map_name)
    env = lakejax.make(ENV_IDS[map_name])
    seeds = config.seeds_4x4 if map_name == "4x4" else config.seeds_8x8
    episodes = config.episodes_4x4 if map_name == "4x4" else config.episodes_8x8
    budget = study.Budget(seeds, episodes, config.log_every)
    made = {
        "q_learning": (agents.q_learning(), None),
        "optimized_mcts": (agents.optimized_mcts(c=config.mcts_c[0]),
                           {"c": [float(c) for c in config.mcts_c]}),
        "ucb_q_learning": (agents.ucb_q_learning(c=config.ucb_q_c[0]),
                           {"c": [float(c) for c in config.ucb_q_c]}),
        "psrl": (agents.psrl(prior=config.psrl_prior), None),
        "ucbvi": (agents.ucbvi(c=config.ucbvi_c), None),
    }
    for algo in ALGORITHMS:
      agent, sweep = made[algo]
      arms.append(study.Arm(f"{map_name}_{algo}", agent, env, budget,
                            label=f"{LABELS[algo]} {map_name}", sweep=sweep,
                            key_path=(index,),  # every arm of a map: the same seed keys
                            regret=True))
    plain = [f"{map_name}_{a}" for a in ALGORITHMS if made[a][1] is None]
    pairs += [(x, y) for i, x in enumerate(plain) for y in plain[i + 1:]]
  return study.Study(
      "exploration", tuple(arms), comparisons=tuple(pairs), seed=config.seed,
      title="Exploration with exact regret: the paper's explorers against principled ones",
      figure_names={"regret_curves": None},  # drawn per map by `analyse`
      intro="Per episode k the exact regret is V*(s0) - V^pi_k(s0), the optimal success "
            "probability within the time limit minus that of the policy the agent follows in "
            "episode k (finite-horizon DP). Every arm of one map ran with the same seed keys. "
            "Optimized MCTS and UCB Q-learning are swept arms (one compiled program for all "
            "their values; their wall time covers all values).")


# ------------------------------------------------------------------------------------------------
# The analysis: per-series scores, leaders per budget, the paper's explorer vs principled ones.


def _series(done: study.StudyResult) -> dict[str, list[dict]]:
  """map -> one entry per series (sweep values apart) with its per-seed scores."""
  by_map = {}
  for a in done.arms.values():
    map_name, algo = a.arm.name.split("_", 1)
    b = a.arm.budget
    layout = layout_lib.make_layout(b.num_episodes, b.log_every, b.eval_every)
    optimum = float(a.optimum)
    for label, r in a.series().items():
      regret = np.asarray(r.regret, np.float64)  # [seeds, windows]
      greedy = np.asarray(r.greedy_success, np.float64)  # [seeds, evals]
      by_map.setdefault(map_name, []).append({
          "label": label, "algo": algo, "arm": a.arm.name, "layout": layout, "optimum": optimum,
          "cumulative": np.cumsum(regret, axis=1) * b.log_every,  # [seeds, windows]
          "final_regret": stats.tail_mean(regret, study.FINAL_FRACTION),
          "greedy_curve": greedy, "greedy": greedy[:, -1],
          "wall_time_s": a.block["wall_time_s"], "swept": bool(a.arm.sweep)})
  return by_map


def _threshold(s: dict, fraction: float) -> dict:
  result = stats.episodes_to_threshold(s["greedy_curve"], fraction * s["optimum"],
                                       episodes=s["layout"].eval_episodes())
  m = result.median
  fin = lambda x: float(x) if np.isfinite(x) else None
  return {"median": fin(m.estimate), "ci_low": fin(m.low), "ci_high": fin(m.high),
          "fraction_reached": float(result.fraction_reached)}


def _random_regret_rate(map_name: str) -> float:
  """Regret per episode of the uniformly random policy (exact)."""
  env = lakejax.make(ENV_IDS[map_name])
  uniform = np.full((env.num_states, env.num_actions), 1.0 / env.num_actions, np.float32)
  return float(study.exact_optimum(env) - lakejax.evaluate_policy(env, uniform).success)


def _leader_at(series: list[dict], window: int) -> dict:
  """Lowest mean cumulative regret at `window`, against the runner-up."""
  order = sorted(series, key=lambda s: s["cumulative"][:, window].mean())
  best, second = order[0], order[1] if len(order) > 1 else order[0]
  episodes = int(best["layout"].window_episodes()[window])
  # difference runner-up - leader (> 0: the leader has less regret); P(runner-up regret > leader's)
  c = study.compare(second["cumulative"][:, window], best["cumulative"][:, window])
  return {"episodes": episodes, "leader": best["label"], "leader_algo": best["algo"],
          "leader_regret": study.interval(best["cumulative"][:, window]),
          "runner_up": second["label"], "runner_up_regret":
          study.interval(second["cumulative"][:, window]), **c}


def _lead_since(series: list[dict]) -> int:
  """Episodes after which the final leader (by mean cumulative regret) leads to the end."""
  means = np.stack([s["cumulative"].mean(0) for s in series])  # [series, windows]
  leaders = np.argmin(means, axis=0)
  changed = np.nonzero(leaders != leaders[-1])[0]
  first = 0 if changed.size == 0 else int(changed[-1]) + 1
  return int(series[0]["layout"].window_episodes()[first])


def _best(series: list[dict], algos) -> dict:
  pool = [s for s in series if s["algo"] in algos]
  return min(pool, key=lambda s: s["cumulative"][:, -1].mean())


def _fmt(d: dict, digits: int = 3) -> str:
  return f"{d['mean']:.{digits}f} [{d['ci_low']:.{digits}f}, {d['ci_high']:.{digits}f}]"


def _signed(d: dict, digits: int = 3) -> str:
  return f"{d['estimate']:+.{digits}f} [{d['ci_low']:+.{digits}f}, {d['ci_high']:+.{digits}f}]"


def _poi(d: dict) -> str:
  return f"{d['estimate']:.3f} [{d['ci_low']:.3f}, {d['ci_high']:.3f}]"


def _episodes_text(t: dict) -> str:
  if t["median"] is None:
    return f"not reached by the median seed ({t['fraction_reached']:.0%} reached)"
  high = "not reached" if t["ci_high"] is None else f"{t['ci_high']:,.0f}"
  return f"{t['median']:,.0f} [{t['ci_low']:,.0f}, {high}] ({t['fraction_reached']:.0%} reached)"


def _final_text(s: dict) -> str:
  """Whether another series learns to lower per-episode regret at the end of the budget."""
  low = s["lowest_final_regret"]
  if low["winner_minus_it"] is None:
    return " It also has the lowest final regret (last 10% of episodes)."
  c = low["winner_minus_it"]
  rows = {r["label"]: r for r in s["series"]}
  gap = rows[low["label"]]["cumulative_regret"]["mean"] - rows[s["winner"]]["cumulative_regret"]["mean"]
  text = (f" But {low['label']} has the lowest final regret (last 10% of episodes; the winner's "
          f"minus it: {_signed(c['difference'])}, P(winner's > its) {_poi(c['poi'])}).")
  if c["difference"]["ci_low"] > 0:
    text += (f" At that gap per episode it would make up its {gap:.1f} more cumulative regret in "
             f"about {gap / c['difference']['estimate']:,.0f} more episodes (an extrapolation, "
             "not measured): at a longer budget it may win.")
  return text


def analyse(done: study.StudyResult) -> study.Extra:
  """Per-map tables, the leader at each budget, Optimized MCTS against the best principled
  explorer, and the per-map figures `cumulative_regret_<map>` and `greedy_curves_<map>`."""
  fraction = float(done.config.get("threshold", 0.95))
  by_map = _series(done)
  summary, lines = {}, []
  for map_name, series in by_map.items():
    optimum, episodes = series[0]["optimum"], series[0]["layout"].num_episodes
    random_rate = _random_regret_rate(map_name)
    rows = []
    for s in series:
      rows.append({"label": s["label"], "algo": s["algo"], "arm": s["arm"],
                   "cumulative_regret": study.interval(s["cumulative"][:, -1]),
                   "final_regret": study.interval(s["final_regret"]),
                   "greedy_success": study.interval(s["greedy"]),
                   "episodes_to_threshold": _threshold(s, fraction),
                   "wall_time_s": s["wall_time_s"]})
    num_windows = series[0]["layout"].num_windows
    windows = sorted({max(0, int(round(f * num_windows)) - 1) for f in BUDGET_FRACTIONS})
    leaders = [_leader_at(series, w) for w in windows]
    mcts, principled = _best(series, ("optimized_mcts",)), _best(series, PRINCIPLED)
    regret_cmp = study.compare(mcts["cumulative"][:, -1], principled["cumulative"][:, -1])
    greedy_cmp = study.compare(principled["greedy"], mcts["greedy"])
    competitive = regret_cmp["difference"]["ci_low"] <= 0.0
    final = leaders[-1]
    lowest_final = min(series, key=lambda s: s["final_regret"].mean())
    winner = next(s for s in series if s["label"] == final["leader"])
    final_cmp = study.compare(winner["final_regret"], lowest_final["final_regret"])
    summary[map_name] = {
        "optimal_success": optimum, "random_policy_regret_per_episode": random_rate,
        "series": rows, "leaders": leaders, "winner": final["leader"],
        "winner_leads_from_episode": _lead_since(series),
        "lowest_final_regret": {"label": lowest_final["label"],
                                "winner_minus_it": final_cmp if lowest_final is not winner else None},
        "mcts_vs_principled": {"mcts": mcts["label"], "principled": principled["label"],
                               "cumulative_regret": regret_cmp, "greedy_success": greedy_cmp,
                               "competitive": bool(competitive)}}

    n = series[0]["cumulative"].shape[0]
    lines += ["", f"## {map_name}: regret and success per arm", "",
              f"{n} seeds x {episodes:,} episodes; exact optimum {optimum:.4f}; the uniformly "
              f"random policy's regret is {random_rate:.3f} per episode "
              f"({random_rate * episodes:,.0f} over the run).", "",
              f"| arm | cumulative regret | final regret (last 10%) | exact greedy success | "
              f"episodes to {fraction:.0%} of the optimum (greedy; median) | wall time (s) |",
              "|---|---|---|---|---|---|"]
    for r in rows:
      lines.append(f"| {r['label']} | {_fmt(r['cumulative_regret'], 1)} | {_fmt(r['final_regret'])} "
                   f"| {_fmt(r['greedy_success'])} | {_episodes_text(r['episodes_to_threshold'])} "
                   f"| {r['wall_time_s']:.1f} |")
    lines += ["", "Wall time of a swept arm covers all its values. Episodes to threshold: the "
              "first exact evaluation of the greedy policy at or above the threshold, median over "
              "seeds (a seed that never reaches it counts as infinite).", "",
              f"## {map_name}: who leads at each episode budget", "",
              "| episodes | leader (lowest cumulative regret) | its regret | runner-up | runner-up's "
              "regret | difference runner-up - leader | P(runner-up's regret > leader's) |",
              "|---|---|---|---|---|---|---|"]
    for row in leaders:
      lines.append(f"| {row['episodes']:,} | {row['leader']} | {_fmt(row['leader_regret'], 1)} | "
                   f"{row['runner_up']} | {_fmt(row['runner_up_regret'], 1)} | "
                   f"{_signed(row['difference'], 2)} | {_poi(row['poi'])} |")
    d = regret_cmp["difference"]
    verdict = (f"competitive: the difference in cumulative regret, {_signed(d, 1)}, does not show "
               "it worse" if competitive else
               f"not competitive: {_signed(d, 1)} more cumulative regret than {principled['label']} "
               f"({mcts['cumulative'][:, -1].mean() / max(principled['cumulative'][:, -1].mean(), 1e-9):.1f}x)")
    lines += ["", f"## {map_name}: the paper's Optimized MCTS against principled exploration", "",
              f"Best Optimized MCTS (lowest mean cumulative regret): {mcts['label']}; best principled "
              f"explorer: {principled['label']}.", "",
              "| metric | difference (MCTS - principled) | P(MCTS > principled) |", "|---|---|---|",
              f"| cumulative regret (lower is better) | {_signed(regret_cmp['difference'], 1)} | "
              f"{_poi(regret_cmp['poi'])} |"]
    g = greedy_cmp  # principled - MCTS: flip signs for the MCTS - principled column
    flip = {"estimate": -g["difference"]["estimate"], "ci_low": -g["difference"]["ci_high"],
            "ci_high": -g["difference"]["ci_low"]}
    poi = {"estimate": 1 - g["poi"]["estimate"], "ci_low": 1 - g["poi"]["ci_high"],
           "ci_high": 1 - g["poi"]["ci_low"]}
    lines += [f"| exact greedy success (higher is better) | {_signed(flip)} | {_poi(poi)} |", "",
              f"Verdict on {map_name}: Optimized MCTS is {verdict}. (P(MCTS > principled) for "
              "regret is how often a random MCTS run has more regret; for success, how often it "
              "succeeds more; ties between exactly equal scores count half.)"]

  # The answer, from the numbers above.
  answer = ["", "## Answer", ""]
  for map_name, s in summary.items():
    last = s["leaders"][-1]
    m = s["mcts_vs_principled"]
    answer.append(
        f"- {map_name}: **{s['winner']}** has the lowest cumulative regret after "
        f"{last['episodes']:,} episodes ({_fmt(last['leader_regret'], 1)} against "
        f"{_fmt(last['runner_up_regret'], 1)} for {last['runner_up']}; P(runner-up has more "
        f"regret) {_poi(last['poi'])}) and leads on the mean curve from episode "
        f"{s['winner_leads_from_episode']:,} on.{_final_text(s)} The paper's Optimized MCTS (best: {m['mcts']}) is "
        f"{'competitive' if m['competitive'] else 'not competitive'} with {m['principled']}: "
        f"cumulative regret difference {_signed(m['cumulative_regret']['difference'], 1)}.")
  report = "\n".join(answer + lines) + "\n"

  def figures(out):
    from lakejax import plots  # pylint: disable=g-import-not-at-top

    figs = {}
    for map_name, series in by_map.items():
      labels = [s["label"] for s in series]
      colors = plots.algorithm_colors(labels)
      stem = os.path.join(out, f"cumulative_regret_{map_name}")
      figs[stem] = plots.learning_curves(
          {s["label"]: s["cumulative"] for s in series}, None,
          x={s["label"]: s["layout"].window_episodes() for s in series}, colors=colors, path=stem,
          ylabel="cumulative exact regret",
          title=f"FrozenLake {map_name}: cumulative exact regret")
      stem = os.path.join(out, f"greedy_curves_{map_name}")
      figs[stem] = plots.greedy_success_curves(
          {s["label"]: s["greedy_curve"] for s in series},
          {s["label"]: s["layout"].eval_episodes() for s in series}, stem,
          optimum=series[0]["optimum"], colors=colors,
          title=f"FrozenLake {map_name}: greedy policy, exact success")
    return figs

  return study.Extra(summary={"exploration": summary}, report=report, figures=figures)


def main(argv=None) -> study.StudyResult:
  config = study.cli(ExplorationConfig, argv, presets={"quick": QUICK}, description=__doc__)
  return study.run_study(make_study(config), config.out, config=study.launch_config(config),
                         analyse=analyse, resume=config.resume, progress=config.progress)


if __name__ == "__main__":
  study.main(main)
