"""Planners at equal simulations per move: MCTS with Policy vs mctx's searches (issue 12).

On each map and at each simulation count, MCTS with Policy (persistent UCT tables, rollouts)
against `agents.mctx_planner` with each mctx search (`stochastic_muzero` over the exact slip
outcomes, `muzero` and `gumbel_muzero` with one sampled outcome per edge), each with uniform
rollout leaves and with learned tabular leaves. Every arm of a map uses the same seed keys
(common random numbers). The report gives success per episode, success against real plus
simulated env steps (the compute curves), exact greedy success, wall time and model steps per
real step; the comparisons are MCTS with Policy against each mctx arm at the same map and
simulation count.

Examples:
  python experiments/planners.py           # 4x4 and 8x8, 8 / 32 / 128 simulations
  python experiments/planners.py --quick   # a smoke run
"""

from __future__ import annotations

import dataclasses
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _cpu  # noqa: E402,F401  (before JAX: one CPU device per core)

import lakejax  # noqa: E402
from lakejax import agents  # noqa: E402
from lakejax import study  # noqa: E402

ENV_IDS = {"4x4": "FrozenLake-v1", "8x8": "FrozenLake8x8-v1"}
SEARCHES = ("stochastic_muzero", "muzero", "gumbel_muzero")
LEAVES = ("rollout", "learned")


@dataclasses.dataclass(frozen=True)
class PlannersConfig(study.Launch):
  """MCTS with Policy vs mctx's planners at equal simulations per move."""

  out: str = "results/planners"
  maps: tuple[str, ...] = ("4x4", "8x8")
  """maps: 4x4 (FrozenLake-v1, 100 steps) and/or 8x8 (FrozenLake8x8-v1, 200 steps)"""
  simulations: tuple[int, ...] = (8, 32, 128)
  """simulations per real move (each count compiles once per arm)"""
  searches: tuple[str, ...] = SEARCHES
  """mctx searches"""
  leaves: tuple[str, ...] = LEAVES
  """mctx leaf values (rollout, learned)"""
  seeds: int = 16
  """seeds per arm"""
  episodes: int = 20
  """episodes per seed"""
  log_every: int = 1
  """episodes per window"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("seeds", "episodes", "log_every")
    if not self.maps or not set(self.maps) <= set(ENV_IDS) or len(set(self.maps)) != len(self.maps):
      raise ValueError(f"maps must be distinct names of {sorted(ENV_IDS)}, got {list(self.maps)}")
    if not self.simulations or any(not isinstance(s, int) or isinstance(s, bool) or s < 1
                                   for s in self.simulations) \
        or len(set(self.simulations)) != len(self.simulations):
      raise ValueError(f"simulations must be distinct ints >= 1, got {list(self.simulations)}")
    if not set(self.searches) <= set(SEARCHES) or len(set(self.searches)) != len(self.searches):
      raise ValueError(f"searches must be distinct names of {list(SEARCHES)}, got {list(self.searches)}")
    if not set(self.leaves) <= set(LEAVES) or len(set(self.leaves)) != len(self.leaves):
      raise ValueError(f"leaves must be distinct names of {list(LEAVES)}, got {list(self.leaves)}")
    if self.episodes % self.log_every:
      raise ValueError(f"log_every must divide episodes ({self.episodes}), got {self.log_every}")


QUICK = dict(maps=("4x4",), simulations=(4,), seeds=2, episodes=2)


def make_study(config: PlannersConfig) -> study.Study:
  arms, comparisons = [], []
  budget = study.Budget(config.seeds, config.episodes, config.log_every)
  for m, map_name in enumerate(config.maps):
    env = lakejax.make(ENV_IDS[map_name])
    for sims in sorted(config.simulations):
      base_name = f"{map_name}_mcts_with_policy_{sims}"
      arms.append(study.Arm(base_name, agents.mcts_with_policy(num_simulations=sims), env, budget,
                            label=f"{map_name} MCTS with Policy, {sims} sims", key_path=(m,)))
      for search in config.searches:
        for leaf in config.leaves:
          name = f"{map_name}_{search}_{leaf}_{sims}"
          arms.append(study.Arm(
              name, agents.mctx_planner(search, leaf, num_simulations=sims), env, budget,
              label=f"{map_name} {search} ({leaf}), {sims} sims", key_path=(m,)))
          comparisons.append((base_name, name))
  return study.Study(
      "planners", tuple(arms), comparisons=tuple(comparisons), seed=config.seed,
      title="Planners at equal simulations per move: MCTS with Policy vs mctx",
      intro=(f"Maps {', '.join(config.maps)}; {config.seeds} seeds x {config.episodes} episodes "
             "per arm; every arm of a map with the same seed keys. mctx builds a fresh tree per "
             "move; MCTS with Policy keeps its tables across moves and episodes."))


def main(argv=None) -> study.StudyResult:
  config = study.cli(PlannersConfig, argv, presets={"quick": QUICK}, description=__doc__)
  return study.run_study(make_study(config), config.out, config=study.launch_config(config),
                         resume=config.resume, progress=config.progress)


if __name__ == "__main__":
  study.main(main)
