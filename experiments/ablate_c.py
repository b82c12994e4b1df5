"""Ablation of the UCT exploration constant c: Optimized MCTS (and MCTS with Policy).

Every value of c runs with the same seed keys (common random numbers) in ONE compiled program per
(map, algorithm): an arm whose sweep is the grid. The report gives the best c per map, algorithm
and score with its CI, the probability that it beats the reference c, and the difference of
means (unpaired and paired).

Examples:
  python -m experiments.ablate_c            # 1000 seeds x 8 values of c on 4x4 and 8x8
  python -m experiments.ablate_c --quick    # a smoke run
  python -m experiments.ablate_c --grid 0.5 1 1.4 2 --maps 4x4 --episodes-4x4 100000
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

import lakejax
from lakejax import agents
from lakejax import study

ALGORITHMS = ("optimized_mcts", "mcts_with_policy")
LABELS = {"optimized_mcts": "Optimized MCTS", "mcts_with_policy": "MCTS with Policy"}
METRICS = {"final_success": "final success (last 10% of episodes)",
           "greedy_success": "exact greedy-policy success"}


@dataclasses.dataclass(frozen=True)
class AblateCConfig(study.Launch):
  """The c ablation of both MCTS agents."""

  out: str = "results/ablate_c"
  grid: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 1.4, 2.0, 4.0, 8.0)
  """values of the UCT exploration constant c"""
  reference_c: float = 1.4
  """the value the best c is compared with (one of the grid)"""
  maps: tuple[str, ...] = ("4x4", "8x8")
  """maps for Optimized MCTS: 4x4 (FrozenLake-v1, 100 steps), 8x8 (FrozenLake8x8-v1, 200)"""
  seeds: int = 1000
  """seeds per value of c (Optimized MCTS)"""
  episodes_4x4: int = 10_000
  """episodes per seed on 4x4 (Optimized MCTS)"""
  episodes_8x8: int = 2_000
  """episodes per seed on 8x8 (Optimized MCTS)"""
  log_every: int = 100
  """episodes per window (Optimized MCTS)"""
  policy_maps: tuple[str, ...] = ("4x4",)
  """maps for MCTS with Policy (none: leave it out)"""
  policy_seeds: int = 8
  """seeds per value of c (MCTS with Policy)"""
  policy_episodes: int = 50
  """episodes per seed (MCTS with Policy)"""
  policy_simulations: int = 25
  """simulations per real move (MCTS with Policy)"""
  policy_log_every: int = 5
  """episodes per window (MCTS with Policy)"""
  smooth_windows: int = 10
  """windows in the trailing moving average of the learning curves"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("seeds", "episodes_4x4", "episodes_8x8", "log_every", "policy_seeds",
                             "policy_episodes", "policy_simulations", "policy_log_every",
                             "smooth_windows")
    self.check_grid("grid")
    if not np.any(np.isclose(self.grid, self.reference_c)):
      raise ValueError(f"reference_c ({self.reference_c}) must be one of the grid {list(self.grid)}")
    self.check_choices("maps", study.ENV_IDS)
    self.check_choices("policy_maps", study.ENV_IDS, allow_empty=True)


PRESETS = {"quick": dict(seeds=16, episodes_4x4=1_000, episodes_8x8=500, policy_seeds=2,
                         policy_episodes=10, policy_simulations=5)}


def make_study(config: AblateCConfig) -> study.Study:
  grid = [float(c) for c in config.grid]
  arms = []
  runs = [(m, "optimized_mcts") for m in config.maps] + [(m, "mcts_with_policy")
                                                         for m in config.policy_maps]
  for map_name, algo in runs:
    if algo == "optimized_mcts":
      agent = agents.optimized_mcts(c=config.reference_c)  # c: swept
      episodes = config.episodes_4x4 if map_name == "4x4" else config.episodes_8x8
      budget = study.Budget(config.seeds, episodes, config.log_every)
    else:
      agent = agents.mcts_with_policy(c=config.reference_c, num_simulations=config.policy_simulations)
      budget = study.Budget(config.policy_seeds, config.policy_episodes, config.policy_log_every)
    arms.append(study.Arm(
        f"{map_name}_{algo}", agent, lakejax.make(study.ENV_IDS[map_name]), budget,
        label=f"{LABELS[algo]} {map_name}", tags={"map": map_name, "algorithm": algo},
        sweep={"c": grid}, reference={"c": config.reference_c},
        key_path=(list(study.ENV_IDS).index(map_name), ALGORITHMS.index(algo))))
  return study.Study("ablate_c", tuple(arms), seed=config.seed, smooth_windows=config.smooth_windows,
                     title="Ablation: the UCT exploration constant c",
                     intro=f"Grid c = {', '.join(f'{c:g}' for c in grid)}; every value ran with "
                           "the same seed keys in one compiled program per map and algorithm. "
                           "The ranking depends on the episode budget: a larger c explores "
                           "longer, so its training success rises later while its greedy policy "
                           "may already be the best.")


def analyse(done: study.StudyResult, config: AblateCConfig) -> study.Extra:
  """`success_vs_c_<map>`: both scores against c, one line per algorithm, 95% bands."""
  del config  # everything is read off the arms

  def figures(out):
    from lakejax import plots  # pylint: disable=g-import-not-at-top

    for map_name, arms in done.group("map").items():
      panels = {title: {
          f"{a.arm.display} (n={a.arm.budget.num_seeds}, {a.arm.budget.num_episodes:,} ep.)": (
              a.block["sweep"]["c"], *([s.block[metric][k] for s in a.series]
                                       for k in ("estimate", "low", "high")))
          for a in arms} for metric, title in METRICS.items()}
      plots.score_vs_param(
          panels, os.path.join(out, f"success_vs_c_{map_name}"),
          xlabel="exploration constant c (symlog scale)", xscale="symlog",
          optimum=arms[0].optimum,
          title=f"FrozenLake {map_name}: success vs c (mean and 95% bootstrap CI over seeds)")

  best = [{"arm": a.arm.name, "metric": m, **b} for a in done.arms.values()
          for m, b in a.block["best"].items()]
  return study.Extra(summary={"best_c_table": best}, figures=figures)


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(AblateCConfig, make_study, analyse=analyse, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
