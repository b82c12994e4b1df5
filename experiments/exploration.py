"""Exploration with exact regret: the paper's explorers against principled ones.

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

The default (256 seeds x 1000 episodes on 4x4, 32 x 200 on 8x8) is sized by cost: recording
regret evaluates a time-dependent policy exactly once per episode and the model-based agents plan
by DP once per episode, so UCB Q-learning and PSRL cost tens of times Q-learning per
seed-episode; the 8x8 budget is long enough for PSRL to learn the lake. Raise `--seeds-4x4`,
`--seeds-8x8` or the episodes where more time is available.

Examples:
  python -m experiments.exploration           # 256 seeds x 1000 episodes (4x4), 32 x 200 (8x8)
  python -m experiments.exploration --quick   # a smoke run
  python -m experiments.exploration --maps 4x4 --seeds-4x4 1000
"""

from __future__ import annotations

import dataclasses

import numpy as np

import lakejax
from lakejax import agents
from lakejax import study

ALGORITHMS = ("q_learning", "optimized_mcts", "ucb_q_learning", "psrl", "ucbvi")
LABELS = {"q_learning": "Q-learning", "optimized_mcts": "Optimized MCTS",
          "ucb_q_learning": "UCB Q-learning", "psrl": "PSRL", "ucbvi": "UCBVI"}
PRINCIPLED = ("ucb_q_learning", "psrl", "ucbvi")
BUDGET_FRACTIONS = (0.1, 0.25, 0.5, 1.0)  # where the leader is read off


@dataclasses.dataclass(frozen=True)
class ExplorationConfig(study.Launch):
  """Explorers compared by exact regret on FrozenLake 4x4 and 8x8."""

  out: str = "results/exploration"
  maps: tuple[str, ...] = ("4x4", "8x8")
  """maps: 4x4 (FrozenLake-v1, 100 steps), 8x8 (FrozenLake8x8-v1, 200 steps)"""
  seeds_4x4: int = 256
  """seeds per arm (per swept value) on 4x4; for the unswept arms, the most seeds"""
  episodes_4x4: int = 1_000
  """episodes per seed on 4x4"""
  seeds_8x8: int = 32
  """seeds per arm (per swept value) on 8x8; for the unswept arms, the most seeds"""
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
  regret_halfwidth: float = 0.01
  """the unswept arms (Q-learning, PSRL, UCBVI) add seeds in batches of a quarter of their most
  seeds until their regret per episode over the run is known to this half-width"""
  threshold: float = 0.95
  """'episodes to threshold': first evaluation whose exact greedy success reaches this fraction
  of the optimum"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("seeds_4x4", "episodes_4x4", "seeds_8x8", "episodes_8x8",
                             "log_every")
    self.check_choices("maps", study.ENV_IDS)
    self.check_grid("mcts_c")
    self.check_grid("ucb_q_c")
    self.check_multiple("log_every", "episodes_4x4", "episodes_8x8")
    self.check_range("psrl_prior", 0, include_low=False)
    self.check_range("ucbvi_c", 0)
    self.check_range("regret_halfwidth", 0, 1, include_low=False, include_high=False)
    self.check_range("threshold", 0, 1, include_low=False)


PRESETS = {"quick": dict(maps=("4x4",), seeds_4x4=16, episodes_4x4=100, seeds_8x8=4,
                         episodes_8x8=50)}


def make_study(config: ExplorationConfig) -> study.Study:
  arms, pairs = [], []
  for map_name in config.maps:
    env = lakejax.make(study.ENV_IDS[map_name])
    seeds = config.seeds_4x4 if map_name == "4x4" else config.seeds_8x8
    episodes = config.episodes_4x4 if map_name == "4x4" else config.episodes_8x8
    made = {
        "q_learning": (agents.q_learning(), None),
        "optimized_mcts": (agents.optimized_mcts(c=config.mcts_c[0]),
                           {"c": [float(c) for c in config.mcts_c]}),
        "ucb_q_learning": (agents.ucb_q_learning(c=config.ucb_q_c[0]),
                           {"c": [float(c) for c in config.ucb_q_c]}),
        "psrl": (agents.psrl(prior=config.psrl_prior), None),
        "ucbvi": (agents.ucbvi(c=config.ucbvi_c), None),
    }
    until = study.Until(config.regret_halfwidth, "mean_regret", max_seeds=seeds,
                        batch=max(1, seeds // 4))
    for algo in ALGORITHMS:
      agent, sweep = made[algo]
      arms.append(study.Arm(
          f"{map_name}_{algo}", agent, env,
          study.Budget(seeds if sweep else until, episodes, config.log_every),
          label=f"{LABELS[algo]} {map_name}", tags={"map": map_name, "algorithm": algo},
          sweep=sweep, regret=True,
          key_path=(list(study.ENV_IDS).index(map_name),)))  # a map's arms share seed keys
    plain = [f"{map_name}_{a}" for a in ALGORITHMS if made[a][1] is None]
    pairs += [(x, y) for i, x in enumerate(plain) for y in plain[i + 1:]]
  return study.Study(
      "exploration", tuple(arms), comparisons=tuple(pairs), seed=config.seed,
      title="Exploration with exact regret: the paper's explorers against principled ones",
      figures=[f for f in study.FIGURES if f != "regret_curves"],  # per map, by `analyse`
      intro="Per episode k the exact regret is V*(s0) - V^pi_k(s0), the optimal success "
            "probability within the time limit minus that of the policy the agent follows in "
            "episode k (finite-horizon DP). Every arm of one map ran with the same seed keys. "
            "Optimized MCTS and UCB Q-learning are swept arms (one compiled program for all "
            "their values; their wall time covers all values).")


# ------------------------------------------------------------------------------------------------
# The analysis: per-series scores, leaders per budget, the paper's explorer vs principled ones.


def cumulative(s) -> np.ndarray:
  """`[seeds, windows]` cumulative exact regret of a series."""
  log_every = s.block["num_episodes"] // np.shape(s.result.regret)[1]
  return study.cumulative_regret_curve(s.result, log_every)


def leader_at(series, window: int, layout) -> dict:
  """Lowest mean cumulative regret at `window`, against the runner-up."""
  at = study.leader(series, lambda s: cumulative(s)[:, window], lower_is_better=True)
  # runner-up - leader (> 0: the leader has less regret); P(runner-up's regret > leader's)
  return {"episodes": int(layout.window_episodes()[window]), "leader": at.best.label,
          "leader_regret": at.best_score, "runner_up": at.runner_up.label,
          "runner_up_regret": at.runner_up_score, **at.margin}


def lead_since(series, layout) -> int:
  """Episodes after which the final leader (by mean cumulative regret) leads to the end."""
  leaders = np.argmin(np.stack([cumulative(s).mean(0) for s in series]), axis=0)
  changed = np.nonzero(leaders != leaders[-1])[0]
  return int(layout.window_episodes()[0 if changed.size == 0 else int(changed[-1]) + 1])


def best_of(series, algos):
  """The series of `algos` with the lowest mean cumulative regret over the run."""
  return study.leader([s for s in series if s.tags["algorithm"] in algos],
                      lambda s: cumulative(s)[:, -1], lower_is_better=True).best


def analyse(done: study.StudyResult, config: ExplorationConfig) -> study.Extra:
  """Per-map tables, the leader at each budget, Optimized MCTS against the best principled
  explorer, and the per-map figures `cumulative_regret_<map>` and `greedy_curves_<map>`."""
  fraction, ci, diff = config.threshold, study.format_interval, study.format_difference
  summary, lines, answer = {}, [], ["", "## Answer", ""]
  for map_name, series in done.group("map", done.series()).items():
    arm = done.select(map=map_name)[0]
    layout = lakejax.make_layout(arm.arm.budget.num_episodes, config.log_every)
    optimum, random_rate = float(arm.optimum), study.random_policy_regret(arm.arm.env)
    rows = [{"label": s.label, "algorithm": s.tags["algorithm"],
             "cumulative_regret": s.block["cumulative_regret"],
             "final_regret": s.block["final_regret"], "greedy_success": s.block["greedy_success"],
             "episodes_to_threshold": study.threshold_episodes(
                 s.result.greedy_success, fraction * optimum, layout.eval_episodes())}
            for s in series]
    windows = sorted({max(0, int(round(f * layout.num_windows)) - 1) for f in BUDGET_FRACTIONS})
    leaders = [leader_at(series, w, layout) for w in windows]
    mcts, principled = best_of(series, ("optimized_mcts",)), best_of(series, PRINCIPLED)
    regret_cmp = study.compare(cumulative(mcts)[:, -1], cumulative(principled)[:, -1])
    greedy = lambda s: study.final_scores(s.result, "greedy_success")
    greedy_cmp = study.compare(greedy(mcts), greedy(principled))
    competitive = regret_cmp["difference"]["low"] <= 0.0
    winner = next(s for s in series if s.label == leaders[-1]["leader"])
    lowest = min(series, key=lambda s: s.block["final_regret"]["estimate"])
    final_cmp = None if lowest is winner else study.compare(
        study.final_scores(winner.result, "final_regret"),
        study.final_scores(lowest.result, "final_regret"))
    summary[map_name] = {
        "optimal_success": optimum, "random_policy_regret_per_episode": random_rate,
        "series": rows, "leaders": leaders, "winner": winner.label,
        "winner_leads_from_episode": lead_since(series, layout),
        "lowest_final_regret": {"label": lowest.label, "winner_minus_it": final_cmp},
        "mcts_vs_principled": {"mcts": mcts.label, "principled": principled.label,
                               "cumulative_regret": regret_cmp, "greedy_success": greedy_cmp,
                               "competitive": bool(competitive)}}
    lines += ["", f"## {map_name}: regret and success per arm", "",
              f"{layout.num_episodes:,} episodes per seed; exact "
              f"optimum {optimum:.4f}; the uniformly random policy's regret is {random_rate:.3f} "
              f"per episode ({random_rate * layout.num_episodes:,.0f} over the run).", ""]
    lines += study.table(
        ["arm", "seeds", "cumulative regret", "final regret (last 10%)", "exact greedy success",
         f"episodes to {fraction:.0%} of the optimum (greedy; median)"],
        [[r["label"], r["cumulative_regret"]["n"], ci(r["cumulative_regret"], 1),
          ci(r["final_regret"]), ci(r["greedy_success"]),
          study.format_reached(r["episodes_to_threshold"])] for r in rows])
    lines += ["", "Episodes to threshold: the first exact evaluation of the greedy policy at or "
              "above the threshold, median over seeds (a seed that never reaches it counts as "
              "infinite). Wall times are in the arms' table above.", "",
              f"## {map_name}: who leads at each episode budget", ""]
    lines += study.table(
        ["episodes", "leader (lowest cumulative regret)", "its regret", "runner-up",
         "runner-up's regret", "difference runner-up - leader", "P(runner-up's regret > leader's)"],
        [[f"{r['episodes']:,}", r["leader"], ci(r["leader_regret"], 1), r["runner_up"],
          ci(r["runner_up_regret"], 1), diff(r["difference"], 2), ci(r["poi"])] for r in leaders])
    d = regret_cmp["difference"]
    verdict = (f"competitive: the difference in cumulative regret, {diff(d, 1)}, does not show "
               "it worse" if competitive else f"not competitive: {diff(d, 1)} more cumulative "
               f"regret than {principled.label}")
    lines += ["", f"## {map_name}: the paper's Optimized MCTS against principled exploration", "",
              f"Best Optimized MCTS (lowest mean cumulative regret): {mcts.label}; best "
              f"principled explorer: {principled.label}.", ""]
    lines += study.table(["metric", "difference (MCTS - principled)", "P(MCTS > principled)"], [
        ["cumulative regret (lower is better)", diff(d, 1), ci(regret_cmp["poi"])],
        ["exact greedy success (higher is better)", diff(greedy_cmp["difference"]),
         ci(greedy_cmp["poi"])]])
    lines += ["", f"Verdict on {map_name}: Optimized MCTS is {verdict}. (P(MCTS > principled) for "
              "regret is how often a random MCTS run has more regret; for success, how often it "
              "succeeds more; ties between exactly equal scores count half.)"]
    last = leaders[-1]
    lowest_text = (" It also has the lowest final regret (last 10% of episodes)."
                   if final_cmp is None
                   else f" But {lowest.label} has the lowest final regret (last 10% of episodes; "
                   f"the winner's minus it: {diff(final_cmp['difference'])}, P(winner's > its) "
                   f"{ci(final_cmp['poi'])}).")
    answer.append(
        f"- {map_name}: **{winner.label}** has the lowest cumulative regret after "
        f"{last['episodes']:,} episodes ({ci(last['leader_regret'], 1)} against "
        f"{ci(last['runner_up_regret'], 1)} for {last['runner_up']}; P(runner-up has more "
        f"regret) {ci(last['poi'])}) and leads on the mean curve from episode "
        f"{summary[map_name]['winner_leads_from_episode']:,} on.{lowest_text} The paper's "
        f"Optimized MCTS (best: {mcts.label}) is "
        f"{'competitive' if competitive else 'not competitive'} "
        f"with {principled.label}: cumulative regret difference {diff(d, 1)}.")

  def figures(out):
    for map_name in summary:  # the standard curves of a map's arms, sweep values apart
      study.curve_figures(done, done.select(map=map_name), {
          "regret_curves": f"cumulative_regret_{map_name}",
          "greedy_curves": f"greedy_curves_{map_name}"}, title=map_name, out=out)

  return study.Extra(summary={"exploration": summary}, report="\n".join(answer + lines) + "\n",
                     figures=figures)


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(ExplorationConfig, make_study, analyse=analyse, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
