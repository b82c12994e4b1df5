"""Generalisation over random maps: Q-learning, Optimized MCTS (and MCTS with Policy).

Random lakes from gymnasium's distribution (`lakejax.random_map`, all valid), each arm one batch
of (map, seed) runs. Every run's final and exact greedy success is divided by its own map's exact
optimum, then aggregated rliable-style: the IQM over runs, the mean over runs, the mean over maps
(resampling maps: the uncertainty on a new random map) and the optimality gap, plus performance
profiles.

Examples:
  python -m experiments.random_maps              # 100 random 8x8 maps x 10 seeds x 10,000 episodes
  python -m experiments.random_maps --quick      # 6 random 4x4 maps, a smoke run
  python -m experiments.random_maps --size 4     # lakes these agents solve
"""

from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np

import lakejax
from lakejax import agents
from lakejax import maps as maps_lib
from lakejax import stats
from lakejax import study

METRICS = {"final_success": "final success / optimum",
           "greedy_success": "exact greedy success / optimum"}


@dataclasses.dataclass(frozen=True)
class RandomMapsConfig(study.Launch):
  """Random-map generalisation of the paper's agents."""

  out: str = "results/random_maps"
  num_maps: int = 100
  """random maps"""
  size: int = 8
  """side of the square maps"""
  p: float = 0.8
  """probability that a tile is frozen"""
  max_episode_steps: int = 0
  """time limit; 0: 200 for maps of side >= 8 (as FrozenLake8x8-v1), else 100"""
  seeds: int = 10
  """seeds per map"""
  episodes: int = 10_000
  """episodes per seed"""
  log_every: int = 100
  """episodes per window"""
  algorithms: tuple[str, ...] = ("q_learning", "optimized_mcts")
  """q_learning and/or optimized_mcts"""
  c: float = 1.4
  """UCT constant of both MCTS agents"""
  alpha: float = 0.1
  """Q-learning step size"""
  gamma: float = 0.99
  """Q-learning discount"""
  policy_maps: int = 10
  """maps for MCTS with Policy, a small configuration on the first maps (0: leave it out)"""
  policy_seeds: int = 2
  """seeds per map, MCTS with Policy"""
  policy_episodes: int = 10
  """episodes per seed, MCTS with Policy"""
  policy_simulations: int = 10
  """simulations per move, MCTS with Policy"""
  policy_log_every: int = 5
  """episodes per window, MCTS with Policy"""
  profile_points: int = 101
  """values of tau in [0, 1] for the performance profiles"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("num_maps", "seeds", "episodes", "log_every", "policy_seeds",
                             "policy_episodes", "policy_simulations", "policy_log_every")
    if not 2 <= self.size <= 32 or not 0 < self.p <= 1:
      raise ValueError(f"size must be in [2, 32] and p in (0, 1], got {self.size}, {self.p}")
    if not self.max_episode_steps >= 0 or not 0 <= self.policy_maps <= self.num_maps:
      raise ValueError("max_episode_steps must be >= 0 and policy_maps in [0, num_maps]")
    if not set(self.algorithms) <= {"q_learning", "optimized_mcts"} or self.profile_points < 2:
      raise ValueError(f"algorithms must be a subset of q_learning, optimized_mcts and "
                       f"profile_points >= 2, got {list(self.algorithms)}, {self.profile_points}")


PRESETS = {"quick": dict(num_maps=6, size=4, seeds=4, episodes=500, policy_maps=2,
                         policy_seeds=1, policy_episodes=5, policy_simulations=4)}


def make_maps(config: RandomMapsConfig):
  """The batch of random maps (`tiles [maps, size, size]`), all valid, or `ValueError`."""
  key = jax.random.fold_in(jax.random.PRNGKey(config.seed), 0)
  tiles, valid = jax.vmap(lambda k: lakejax.random_map(k, config.size, config.p))(
      jax.random.split(key, config.num_maps))
  if not np.asarray(valid).all():
    raise ValueError(f"{int((~np.asarray(valid)).sum())} of {config.num_maps} random maps found "
                     "no path from start to goal within the attempts allowed; "
                     f"raise p ({config.p})")
  steps = config.max_episode_steps or (200 if config.size >= 8 else 100)
  base = lakejax.make("FrozenLake-v1", desc=maps_lib.tiles_to_desc(np.asarray(tiles[0])),
                      max_episode_steps=steps)
  return jax.vmap(lambda t: base.replace(tiles=t))(tiles)


def make_study(config: RandomMapsConfig) -> study.Study:
  envs = make_maps(config)
  budget = study.Budget(config.seeds, config.episodes, config.log_every)
  arms = {"q_learning": study.Arm("q_learning", agents.q_learning(config.alpha, config.gamma), envs,
                                  budget, "Q-learning", tags={"algorithm": "q_learning"},
                                  key_path=(1,)),
          "optimized_mcts": study.Arm("optimized_mcts", agents.optimized_mcts(config.c), envs,
                                      budget, "Optimized MCTS",
                                      tags={"algorithm": "optimized_mcts"}, key_path=(1,))}
  arms = [arms[a] for a in ("q_learning", "optimized_mcts") if a in config.algorithms]
  if config.policy_maps:
    arms.append(study.Arm(
        "mcts_with_policy", agents.mcts_with_policy(config.c, config.policy_simulations),
        jax.tree.map(lambda x: x[:config.policy_maps], envs),
        study.Budget(config.policy_seeds, config.policy_episodes, config.policy_log_every),
        "MCTS with Policy", tags={"algorithm": "mcts_with_policy"}, key_path=(1,)))
  return study.Study(
      "random_maps", tuple(arms), seed=config.seed, comparisons=(), title="Generalisation over "
      "random maps", intro=f"{config.num_maps} random {config.size}x{config.size} maps (tiles "
      f"frozen with p = {config.p}, all valid), slippery. MCTS with Policy ran in a small "
      "configuration only (its first maps, few seeds and episodes).")


def analyse(done: study.StudyResult, config: RandomMapsConfig) -> study.Extra:
  taus = np.linspace(0.0, 1.0, config.profile_points)
  blocks, normalised = {}, {}
  for name, a in done.arms.items():
    normalised[name] = {m: stats.normalized_scores(study.final_scores(a.result, m), a.optimum)
                        for m in METRICS}  # [maps, seeds]
    blocks[name] = {m: {"aggregate": stats.aggregate_scores(v).to_dict(),
                        "profile": stats.performance_profile(v, taus).to_dict(),
                        "per_map_mean": v.mean(1).tolist()} for m, v in normalised[name].items()}
  full = [n for n, a in done.arms.items() if a.arm.num_maps == config.num_maps]
  # rliable's probability of improvement: per map P(X > Y) (ties half), averaged over maps.
  pairs = [{"x": x, "y": y, "metric": m, **stats.aggregate_probability_of_improvement(
      normalised[x][m], normalised[y][m]).to_dict()}
           for i, x in enumerate(full) for y in full[i + 1:] for m in METRICS]
  ci = study.format_interval
  lines = ["", "## Normalised scores (each run / its map's exact optimum)", ""] + study.table(
      ["arm", "metric", "IQM [95% CI]", "mean [95% CI]", "mean over maps [95% CI]",
       "optimality gap [95% CI]"],
      [[done.arms[name].arm.display, m, ci(g["iqm"]), ci(g["mean"]), ci(g["mean_over_maps"]),
        ci(g["optimality_gap"])] for name, by_metric in blocks.items()
       for m, g in ((m, b["aggregate"]) for m, b in by_metric.items())])
  lines += [""] + [f"- P({done.arms[p['x']].arm.display} > {done.arms[p['y']].arm.display}), "
                   f"{p['metric']}: {ci(p)}" for p in pairs]

  def figures(out):
    from lakejax import plots

    colors = plots.algorithm_colors(list(done.arms))
    label = lambda n: f"{done.arms[n].arm.display} ({done.arms[n].arm.num_maps} maps)"
    panels = {f"runs with {title} > tau": {
        label(n): (taus, b[m]["profile"]["estimate"], b[m]["profile"]["low"],
                   b[m]["profile"]["high"])
        for n, b in blocks.items()} for m, title in METRICS.items()}
    stem = os.path.join(out, "performance_profile")
    plots.score_vs_param(
        panels, stem, xlabel="tau (normalised score)", ylabel="fraction of runs",
        colors={label(n): colors[n] for n in blocks}, ylim=(0, 1.02),
        title="Performance profiles; bands: 95% bootstrap CI over maps")
    with plots.new_figure() as fig:
      ax = fig.add_subplot()
      for n, a in done.arms.items():
        ax.scatter(a.optimum, blocks[n]["greedy_success"]["per_map_mean"], s=6, alpha=0.7,
                   color=colors[n], linewidths=0, label=a.arm.display)
      ax.set(xlabel="map's exact optimum", ylabel="mean exact greedy success / optimum",
             xlim=(0, 1.02), ylim=(-0.02, 1.05), title="Per map (mean over seeds)")
      ax.legend(frameon=False)
      plots.save_figure(fig, os.path.join(out, "per_map"))

  return study.Extra(summary={"normalised": blocks, "comparisons_normalised": pairs,
                              "maps": [maps_lib.tiles_to_desc(np.asarray(t)) for t in
                                       done.study.arms[0].env.tiles]},
                     report="\n".join(lines) + "\n", figures=figures)


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(RandomMapsConfig, make_study, analyse=analyse, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
