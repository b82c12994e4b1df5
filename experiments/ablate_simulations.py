"""Ablation of planning effort: MCTS with Policy over simulations per move and c.

`num_simulations` fixes array shapes, so each simulation count is its own arm (one compile), and
the values of c run inside it as a sweep (one `vmap`, common random numbers). Every arm reuses the
same seed keys, so settings differ only in what they plan, not in their luck. Wall time is
measured per simulation count (all values of c together) and attributed to each c by its share of
the model steps (an attribution, labelled as such).

Examples:
  python -m experiments.ablate_simulations           # 5 simulation counts x 3 c x 8 seeds
  python -m experiments.ablate_simulations --quick   # a smoke run
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

import lakejax
from lakejax import agents
from lakejax import study

PLOTTED = {"final_success": "final success (last 10% of episodes)",
           "success_all_episodes": "success over all episodes",
           "greedy_success": "exact greedy-policy success"}


@dataclasses.dataclass(frozen=True)
class AblateSimulationsConfig(study.Launch):
  """MCTS with Policy over simulations per move x the UCT constant c."""

  out: str = "results/ablate_simulations"
  map_name: str = "4x4"
  """4x4 (FrozenLake-v1, 100 steps) or 8x8 (FrozenLake8x8-v1, 200 steps)"""
  simulations: tuple[int, ...] = (10, 25, 50, 100, 200)
  """simulations per real move (each count compiles once)"""
  grid: tuple[float, ...] = (0.5, 1.4, 4.0)
  """values of c, swept inside each simulation count"""
  seeds: int = 8
  """seeds per setting"""
  episodes: int = 30
  """episodes per seed"""
  log_every: int = 1
  """episodes per window"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("seeds", "episodes", "log_every")
    if self.map_name not in study.ENV_IDS:
      raise ValueError(f"map_name must be one of {sorted(study.ENV_IDS)}, got {self.map_name!r}")
    self.check_counts("simulations")
    self.check_grid("grid")


PRESETS = {"quick": dict(simulations=(2, 5), seeds=2, episodes=10)}


def make_study(config: AblateSimulationsConfig) -> study.Study:
  env = lakejax.make(study.ENV_IDS[config.map_name])
  grid = [float(c) for c in config.grid]
  arms = tuple(study.Arm(f"simulations_{s}", agents.mcts_with_policy(c=grid[0], num_simulations=s),
                         env, study.Budget(config.seeds, config.episodes, config.log_every),
                         label=f"{s} simulations", tags={"simulations": s}, sweep={"c": grid},
                         key_path=())
               for s in sorted(config.simulations))
  return study.Study("ablate_simulations", arms, seed=config.seed,
                     title="Ablation: simulations per move for MCTS with Policy",
                     intro=f"FrozenLake {config.map_name}; every setting ran with the same seed "
                           "keys.",
                     figures=[f for f in study.FIGURES if f != "execution_time"])


def settings(done: study.StudyResult) -> list[dict]:
  """One row per (simulations, c), with the wall time attributed by share of model steps."""
  rows = []
  for a in done.arms.values():
    model = np.asarray(a.result.model_steps, np.int64).sum(1)  # [P]
    share = model / max(1, model.sum())
    for p, s in enumerate(a.series):
      block, seconds = s.block, a.timing.run_s * share[p]
      rows.append({"simulations": s.tags["simulations"], "c": s.tags["c"],
                   **{m: block[m] for m in PLOTTED},
                   "model_steps_per_real_step": block["model_steps_per_env_step"],
                   "attributed_wall_time_s": float(seconds),
                   "attributed_seconds_per_episode": float(
                       seconds / (block["num_seeds"] * block["num_episodes"]))})
  return rows


def best_settings(rows: list[dict]) -> dict:
  """Per metric, the best (simulations, c) and the cheapest setting whose mean lies within the
  best one's 95% CI (statistically indistinguishable, cheaper)."""
  out = {}
  for metric in PLOTTED:
    best = max(rows, key=lambda r: r[metric]["estimate"])
    near = [r for r in rows if r[metric]["estimate"] >= best[metric]["low"]]
    cheapest = min(near, key=lambda r: (r["attributed_seconds_per_episode"], r["simulations"]))
    pick = lambda r: {k: r[k] for k in ("simulations", "c", metric,
                                        "attributed_seconds_per_episode")}
    out[metric] = {"best": pick(best), "cheapest_within_ci": pick(cheapest)}
  return out


def analyse(done: study.StudyResult, config: AblateSimulationsConfig) -> study.Extra:
  del config  # the settings are read off the arms' tags
  rows = settings(done)
  best = best_settings(rows)
  grid = sorted({r["c"] for r in rows})
  sims = sorted({r["simulations"] for r in rows})
  optimum = next(iter(done.arms.values())).optimum
  lines = ["", "## Best settings", ""] + study.table(
      ["metric", "best (simulations, c)", "mean [95% CI]", "cheapest within its CI",
       "seconds per episode (attributed)"],
      [[metric, f"{x['simulations']}, {x['c']:g}", study.format_interval(x[metric]),
        f"{y['simulations']}, {y['c']:g}", f"{y['attributed_seconds_per_episode']:.4f}"]
       for metric, (x, y) in ((m, (b["best"], b["cheapest_within_ci"])) for m, b in best.items())])

  def figures(out):
    from lakejax import plots

    colors = plots.sequential_colors([f"c = {c:g}" for c in grid])

    def series(metric: str, x_key: str) -> dict:
      """c label -> (x, mean, low, high) of `metric` along `x_key`."""
      out = {}
      for c in grid:
        at_c = [r for r in rows if r["c"] == c]
        out[f"c = {c:g}"] = ([r[x_key] for r in at_c],
                             *([r[metric][k] for r in at_c] for k in ("estimate", "low", "high")))
      return out

    stem = os.path.join(out, "success_vs_simulations")
    plots.score_vs_param(
        {title: series(m, "simulations") for m, title in PLOTTED.items()}, stem,
        xlabel="simulations per move (log scale)", xscale="log", optimum=optimum, colors=colors,
        title="MCTS with Policy: success vs planning effort (mean and 95% bootstrap CI)")
    with plots.new_figure(plots.WIDE_FIGSIZE) as fig:
      ax_time, ax_cost = fig.subplots(1, 2)
      arms = list(done.arms.values())
      ax_time.plot(sims, [a.timing.run_s for a in arms], marker="o", markersize=3,
                   label=f"all {len(grid)} c x {arms[0].arm.budget.num_seeds} seeds")
      ax_time.set(xscale="log", yscale="log", xlabel="simulations per move (log scale)",
                  ylabel="wall time (s, log scale)", title="wall time per simulation count")
      ax_time.set_xticks(sims, [str(s) for s in sims])
      ax_time.legend(frameon=False)
      for label, (x, mean, low, high) in series("greedy_success",
                                                "attributed_seconds_per_episode").items():
        plots.band(ax_cost, x, mean, low, high, label=label, color=colors[label], marker="o")
      ax_cost.axhline(optimum, color="black", linestyle="--", linewidth=0.9,
                      label=f"exact optimum ({optimum:.3f})")
      ax_cost.set(xscale="log", ylim=(0, 1), ylabel="exact greedy-policy success",
                  xlabel="seconds per episode per seed (attributed, log scale)",
                  title="cost/benefit")
      ax_cost.legend(frameon=False)
      plots.save_figure(fig, os.path.join(out, "cost_vs_simulations"))

  return study.Extra(summary={"settings": rows, "best": best}, report="\n".join(lines) + "\n",
                     figures=figures)


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(AblateSimulationsConfig, make_study, analyse=analyse, presets=PRESETS,
                    argv=argv)


if __name__ == "__main__":
  main()
