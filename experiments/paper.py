"""Reproduces "Optimized MCTS for Enhanced Decision Making in the FrozenLake Environment".

Q-learning, Optimized MCTS and MCTS with Policy on slippery FrozenLake with the paper's protocol,
over many seeds; the paper's claims beside our measurements (95% CIs) with verdicts.

Examples:
  python -m experiments.paper            # the default run (make paper)
  python -m experiments.paper --quick    # a smoke run, under a minute
  python -m experiments.paper --seeds 1000 --policy-seeds 512 --policy-halfwidth 0.04 \
      --out results/paper1000
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

import lakejax
from lakejax import agents
from lakejax import driver
from lakejax import plain_loops
from lakejax import study

ALGORITHMS = ("q_learning", "optimized_mcts", "mcts_with_policy")
LABELS = {"q_learning": "Q-learning", "optimized_mcts": "Optimized MCTS",
          "mcts_with_policy": "MCTS with Policy"}
# Execution times the paper reports: seconds for 100,000 episodes, one run, on its machine.
PAPER_SECONDS = {"q_learning": 42.74, "optimized_mcts": 48.41, "mcts_with_policy": 1758.52}


@dataclasses.dataclass(frozen=True)
class PaperConfig(study.Launch):
  """The paper's protocol on slippery FrozenLake (100-step limit, reward 1 at the goal)."""

  out: str = "results/paper"
  seeds: int = 128
  """seeds for Q-learning and Optimized MCTS: 128 pin Q-learning's final success to well under
  +-0.01 and Optimized MCTS's (whose seeds split into groups of different plateaus) to about
  +-0.02, enough to rank them; their cost grows with the seeds, and `make paper` is to finish
  in 10 minutes on 2 cores with MCTS with Policy's seeds taking most of them"""
  episodes: int = 100_000
  """episodes per seed for Q-learning and Optimized MCTS"""
  policy_seeds: int = 96
  """seeds for MCTS with Policy (it plans `simulations` rollouts before every real step, so its
  seeds are the bulk of the run's time). Its 100-episode runs score 0 to 1 in steps of 0.1 with
  a per-seed standard deviation of about 0.19 (a default run's final success), so 96 seeds fixed
  in advance give a bootstrap half-width of about 1.96 x 0.19 / sqrt(96) = 0.038, inside the
  +-0.05 the verdicts need, and `make paper` stays within 10 minutes on 2 cores. With
  `policy_halfwidth` they are the most seeds instead"""
  policy_halfwidth: float | None = None
  """target half-width of MCTS with Policy's final success: seeds run in batches until a
  confidence sequence (valid at the stopping time) is that narrow, or to `policy_seeds`; None:
  all `policy_seeds`, a fixed design. A sequence is wider than the fixed-n bootstrap, so +-0.05
  takes about 190 seeds, twice the default's time"""
  policy_batch: int | None = None
  """seeds added to MCTS with Policy per look (default min(32, policy_seeds))"""
  policy_episodes: int = 100
  """episodes per seed for MCTS with Policy"""
  map_name: str = "4x4"
  """4x4 or 8x8 (FrozenLake-v1 keeps its 100-step limit on 8x8, as in gymnasium)"""
  c: float = 1.4
  """UCT exploration constant of both MCTS agents"""
  simulations: int = 100
  """simulations per real move (MCTS with Policy)"""
  alpha: float = 0.1
  """Q-learning step size"""
  gamma: float = 0.99
  """Q-learning discount"""
  log_every: int = 100
  """episodes per window (Q-learning, Optimized MCTS)"""
  policy_log_every: int = 10
  """episodes per window (MCTS with Policy)"""
  smooth_windows: int = 10
  """windows in the trailing moving average of the curves"""
  seed: int = 0
  """root PRNG seed"""
  algorithms: tuple[str, ...] = ALGORITHMS
  """which algorithms to run"""
  baseline_seconds: float = 3.0
  """seconds to time each plain NumPy + gymnasium loop for the timing table"""

  def __post_init__(self):
    self.check_positive_ints("seeds", "episodes", "policy_seeds", "policy_episodes", "simulations",
                             "log_every", "policy_log_every", "smooth_windows")
    if self.map_name not in lakejax.MAPS:
      raise ValueError(f"map_name must be one of {sorted(lakejax.MAPS)}, got {self.map_name!r}")
    if not self.algorithms or not set(self.algorithms) <= set(ALGORITHMS):
      raise ValueError(f"algorithms must be a non-empty subset of {list(ALGORITHMS)}, got "
                       f"{list(self.algorithms)}")
    if self.policy_halfwidth is not None and not 0 < self.policy_halfwidth < 1:
      raise ValueError(f"policy_halfwidth must be in (0, 1) or None, got {self.policy_halfwidth!r}")
    if self.policy_batch is not None and (not isinstance(self.policy_batch, int)
                                          or not 1 <= self.policy_batch <= self.policy_seeds):
      raise ValueError(f"policy_batch must be an int in [1, policy_seeds = {self.policy_seeds}], "
                       f"got {self.policy_batch!r}")
    if self.policy_batch is not None and self.policy_halfwidth is None:
      raise ValueError("policy_batch needs policy_halfwidth (without a target MCTS with Policy "
                       f"runs all policy_seeds = {self.policy_seeds} at once), got "
                       f"policy_batch={self.policy_batch!r}")
    if not self.baseline_seconds > 0:
      raise ValueError(f"baseline_seconds must be > 0, got {self.baseline_seconds!r}")


PRESETS = {"quick": dict(seeds=16, episodes=1_000, policy_seeds=4, policy_episodes=20,
                         simulations=10, baseline_seconds=0.2)}


def make_study(config: PaperConfig) -> study.Study:
  env = lakejax.make("FrozenLake-v1", map_name=config.map_name, is_slippery=True)
  budget = study.Budget(config.seeds, config.episodes, config.log_every)
  arms = {
      "q_learning": study.Arm("q_learning", agents.q_learning(config.alpha, config.gamma), env,
                              budget, LABELS["q_learning"], tags={"algorithm": "q_learning"},
                              key_path=(0,)),
      "optimized_mcts": study.Arm("optimized_mcts", agents.optimized_mcts(config.c), env, budget,
                                  LABELS["optimized_mcts"], tags={"algorithm": "optimized_mcts"},
                                  key_path=(1,)),
      "mcts_with_policy": study.Arm(
          "mcts_with_policy", agents.mcts_with_policy(config.c, config.simulations), env,
          study.Budget(config.policy_seeds if config.policy_halfwidth is None else study.Until(
              config.policy_halfwidth, max_seeds=config.policy_seeds,
              batch=config.policy_batch or min(32, config.policy_seeds)),
                       config.policy_episodes, config.policy_log_every),
          LABELS["mcts_with_policy"], tags={"algorithm": "mcts_with_policy"}, key_path=(2,)),
  }
  # The paper's figure numbers; fig5 (execution time beside the paper's and the plain loop's)
  # is drawn by `analyse`.
  figures = {"average_reward": "fig1_average_reward", "steps_per_episode": "fig2_steps_per_episode",
             "learning_curves": "fig3_success_rate", "greedy_curves": "fig4_greedy_success",
             "final_success_distribution": "fig7_final_success_distribution",
             "policy_maps": "fig6_policy_maps", "compute_curves": "fig8_success_vs_env_steps"}
  return study.Study(
      "paper", tuple(arms[a] for a in ALGORITHMS if a in config.algorithms), seed=config.seed,
      title="Reproduction report: Optimized MCTS on FrozenLake", figures=figures,
      smooth_windows=config.smooth_windows,
      intro=f"Slippery FrozenLake {config.map_name}, time limit {env.max_episode_steps} steps, "
            "reward 1 at the goal.")


# ------------------------------------------------------------------------------------------------
# The paper's claims beside our numbers.

# (algorithm, metric in its summary block, the paper's value, how the paper phrases it)
CLAIMS = (
    ("optimized_mcts", "final_success", 0.70, "success rate of 70%"),
    ("optimized_mcts", "average_reward", 0.8, "average reward of 0.8"),
    ("optimized_mcts", "episodes_to_plateau", 10_000, "stabilises after about 10,000 episodes"),
    ("optimized_mcts", "steps_per_episode", 40, "about 40 steps per episode (conclusion)"),
    ("optimized_mcts", "wall_time_s", 48.41, "48.41 s for 100,000 episodes"),
    ("mcts_with_policy", "final_success", 0.35, "success rate of 35%"),
    ("mcts_with_policy", "average_reward", 0.4, "average reward of 0.4"),
    ("mcts_with_policy", "steps_per_episode", 30, "about 30 steps per episode"),
    ("mcts_with_policy", "wall_time_s", 1758.52, "1,758.52 s for 100,000 episodes"),
    ("q_learning", "final_success", 0.60, "success rate of 60%"),
    ("q_learning", "average_reward", 0.8, "average reward of 0.8"),
    ("q_learning", "episodes_to_plateau", 40_000, "stabilises after about 40,000 episodes"),
    ("q_learning", "steps_per_episode", 50, "about 50 steps per episode"),
    ("q_learning", "wall_time_s", 42.74, "42.74 s for 100,000 episodes"),
)
RATE_TOLERANCE = 0.05  # a rate quoted to two digits ("70%") covers +-5 points
APPROX_TOLERANCE = 0.25  # "about N" covers +-25%


def verdict(metric: str, claimed: float, measured, optimum: float) -> tuple[str, str]:
  """`(verdict, reason)`: reproduced when our 95% CI meets the claim's own precision (+-5 points
  for a rate, +-25% for "about N"); a claim above the exact optimum is impossible whatever we
  measure (under reward 1 at the goal, average reward and success rate are one number)."""
  if measured is None:
    return "not comparable", "not run in this configuration"
  if metric == "wall_time_s":
    return "not comparable", ("different hardware, language and seed count; see the timing table "
                              "for our wall time and a plain loop timed on this machine")
  if metric in ("final_success", "average_reward") and claimed > optimum:
    return "not reproduced", (f"impossible: {claimed} exceeds the exact optimum {optimum:.4f} "
                              "(average reward = success rate under reward 1 at the goal)")
  if metric == "episodes_to_plateau":
    measured = measured["median"]
  low, high = measured["low"], measured["high"]
  rate = metric in ("final_success", "average_reward")
  tol = RATE_TOLERANCE if rate else APPROX_TOLERANCE * claimed
  if low is None or high is None:
    return "not comparable", "the interval is unbounded (too few seeds reach the plateau)"
  if high >= claimed - tol and low <= claimed + tol:
    return "reproduced", f"95% CI [{low:.4g}, {high:.4g}] meets {claimed:g} +- {tol:.3g}"
  return "not reproduced", f"95% CI [{low:.4g}, {high:.4g}] misses {claimed:g} +- {tol:.3g}"


def shown(metric: str, m) -> str:
  if m is None:
    return "-"
  if metric == "wall_time_s":
    return f"{m:.1f} s (all seeds)"
  if metric == "episodes_to_plateau":
    return f"{study.format_interval(m['median'], 0, thousands=True)} (median)"
  return study.format_interval(m, 4)


def plain_loop_seconds(done: study.StudyResult, config: PaperConfig) -> dict:
  """One seed of each algorithm as a plain NumPy + gymnasium loop, extrapolated to a lakejax
  seed's env steps. Measured once per output folder (kept with the checkpoints)."""
  path = os.path.join(done.out, "checkpoints", "plain_loops.json")
  kept = json.load(open(path)) if os.path.exists(path) else {}
  loops = {
      "q_learning": lambda n: plain_loops.q_learning_numpy(
          n, seed=0, alpha=config.alpha, gamma=config.gamma, map_name=config.map_name).length.sum(),
      "optimized_mcts": lambda n: plain_loops.optimized_mcts_numpy(
          n, seed=0, c=config.c, map_name=config.map_name).length.sum(),
      "mcts_with_policy": lambda n: plain_loops.run_reference(
          n, seed=0, c=config.c, num_simulations=config.simulations,
          env_kwargs={"map_name": config.map_name})["length"].sum(),
  }
  out = {}
  for name, a in done.arms.items():
    target_steps = float(np.mean(np.asarray(a.result.env_steps, np.float64)))
    key = json.dumps([dataclasses.asdict(config)[k] for k in ("map_name", "c", "alpha", "gamma",
                                                               "simulations", "baseline_seconds")])
    if kept.get(name, {}).get("key") != key:
      timed = plain_loops.time_per_step(loops[name], config.baseline_seconds,
                                        a.arm.budget.num_episodes)
      kept[name] = {"key": key, **timed}
    out[name] = {**kept[name],
                 "extrapolated_seconds": kept[name]["seconds_per_step"] * target_steps}
  if driver.writes_files():
    study.write_json(path, kept)
  return out


def analyse(done: study.StudyResult, config: PaperConfig) -> study.Extra:
  optimum = float(next(iter(done.arms.values())).optimum)
  with lakejax.solve.enable_x64():
    env64 = lakejax.make("FrozenLake-v1", map_name=config.map_name, is_slippery=True)
    stationary = float(lakejax.evaluate_policy(
        env64, lakejax.value_iteration(env64, 0.9999, 5000).policy).success)
  plain = plain_loop_seconds(done, config)
  lines = ["", "## The paper's claims", "",
           f"Exact optimum (finite-horizon DP): **{optimum:.6f}**; best stationary policy: "
           f"{stationary:.6f}. Training-time success includes exploration.", "",
           "| algorithm | paper claims | our measurement (95% CI) | verdict | reason |",
           "|---|---|---|---|---|"]
  claims = []
  for algo, metric, claimed, phrase in CLAIMS:
    block = done.summary["arms"].get(algo)
    measured = None if block is None else block[metric]
    v, reason = verdict(metric, claimed, measured, optimum)
    lines.append(f"| {LABELS[algo]} | {phrase} | {shown(metric, measured)} | {v} | {reason} |")
    claims.append({"algorithm": algo, "metric": metric, "claimed": claimed, "phrase": phrase,
                   "verdict": v})
  lines += ["", "## Execution time", "",
            "| algorithm | paper, 100,000 episodes (s) | lakejax, all seeds (s) "
            "| seeds x episodes "
            "| plain NumPy + gymnasium loop, extrapolated to one lakejax seed's env steps (s) |",
            "|---|---|---|---|---|"]
  for name, a in done.arms.items():
    compiled = a.block["compile_time_s"]
    compiled = "compile not recorded" if compiled is None else f"+{compiled:.1f} compile"
    lines.append(f"| {LABELS[name]} | {PAPER_SECONDS[name]:,.2f} | {a.block['wall_time_s']:.1f} "
                 f"({compiled}) | {a.block['num_seeds']} x "
                 f"{a.block['num_episodes']:,} | {plain[name]['extrapolated_seconds']:.1f} |")

  def figures(out):
    from lakejax import plots  # matplotlib, imported only when figures are drawn

    blocks = done.summary["arms"]
    plots.execution_times(
        {"lakejax, all seeds": {LABELS[n]: b["wall_time_s"] for n, b in blocks.items()},
         "lakejax, per seed": {LABELS[n]: b["time_per_seed_s"] for n, b in blocks.items()},
         "plain loop (extrapolated)": {LABELS[n]: plain[n]["extrapolated_seconds"]
                                       for n in blocks}},
        os.path.join(out, "fig5_execution_time"),
        paper={LABELS[n]: PAPER_SECONDS[n] for n in ALGORITHMS},
        subtitle="paper: one run of 100,000 episodes")

  return study.Extra(summary={"optimal_success": optimum, "best_stationary_success": stationary,
                              "plain_loops": plain, "paper_seconds": PAPER_SECONDS,
                              "paper_claims": claims},
                     report="\n".join(lines) + "\n", figures=figures)


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(PaperConfig, make_study, analyse=analyse, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
