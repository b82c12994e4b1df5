"""Ablation of planning effort: MCTS with Policy over simulations per move and c.

`num_simulations` fixes array shapes, so each simulation count is its own compile; the values
of c run inside it as one `run_experiment(..., sweep={"c": grid})` (one `vmap`, common random
numbers). Every simulation count also reuses the same seed keys, so settings differ only in what
they plan, not in their luck.

Reports, per (simulations, c): final success (last 10% of episodes), exact greedy-policy success,
success over all episodes, model steps per real step, and wall time: measured per simulation
count (all values of c together) and attributed to each c by its share of the model steps.

Writes to `--out` (default `results/ablate_simulations/`): `success_vs_simulations.png/.pdf`
(final, all-episode and exact greedy success vs simulations, log x, 95% bands, the DP optimum), `cost_vs_simulations.png/.pdf`
(wall time vs simulations, and success vs seconds per episode), `summary.json`, `curves.npz`,
`REPORT.md`.

    python experiments/ablate_simulations.py           # 5 simulation counts x 3 c x 8 seeds
                                                       # (about 4 minutes on a shared 2-core CPU)
    python experiments/ablate_simulations.py --quick   # a smoke run, about 15-20 s
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _cpu  # noqa: E402,F401  (before JAX: one CPU device per core)

import jax  # noqa: E402
import numpy as np

import ablate_c  # noqa: E402
import common  # noqa: E402
import lakejax  # noqa: E402
from lakejax import checkpoint  # noqa: E402
from lakejax import plots  # noqa: E402
from lakejax import run  # noqa: E402
from lakejax import stats  # noqa: E402
from lakejax.agents.mcts_with_policy import mcts_with_policy  # noqa: E402

METRICS = ("final_success", "greedy_success")
PLOTTED = {"final_success": "final success (last 10% of episodes)",
           "success_all_episodes": "success over all episodes",
           "greedy_success": "exact greedy-policy success"}


@dataclasses.dataclass(frozen=True)
class AblateSimulationsConfig:
  """MCTS with Policy over simulations per move x c; every field is a CLI flag."""

  out: str = dataclasses.field(default="results/ablate_simulations", metadata={
      "help": "output folder"})
  simulations: tuple[int, ...] = dataclasses.field(default=(10, 25, 50, 100, 200), metadata={
      "help": "simulations per real move (one compile each)"})
  grid: tuple[float, ...] = dataclasses.field(default=(0.5, 1.4, 4.0), metadata={
      "help": "values of the UCT exploration constant c (one sweep per simulation count)"})
  map_name: str = dataclasses.field(default="4x4", metadata={
      "help": "4x4 (FrozenLake-v1, 100 steps) or 8x8 (FrozenLake8x8-v1, 200 steps)"})
  seeds: int = dataclasses.field(default=8, metadata={"help": "seeds per setting"})
  episodes: int = dataclasses.field(default=30, metadata={"help": "episodes per seed"})
  log_every: int = dataclasses.field(default=1, metadata={"help": "episodes per window"})
  seed: int = dataclasses.field(default=0, metadata={"help": "root PRNG seed"})
  resume: bool = dataclasses.field(default=True, metadata={
      "help": "continue from checkpoints in OUT/checkpoints (refused if the config differs)"})
  progress: bool = dataclasses.field(default=True, metadata={"help": "progress bars"})
  quick: bool = dataclasses.field(default=False, metadata={
      "help": "smoke run: 2 simulation counts, few seeds and episodes (well under a minute)"})


QUICK = dict(simulations=(2, 5), seeds=2, episodes=10)


def resolve(config: AblateSimulationsConfig) -> AblateSimulationsConfig:
  """Applies `--quick` (to fields left at their defaults) and validates every field before
  anything compiles; `ValueError` names the field."""
  if config.quick:
    defaults = AblateSimulationsConfig.__dataclass_fields__
    config = dataclasses.replace(config, **{k: v for k, v in QUICK.items()
                                            if getattr(config, k) == defaults[k].default})
  for name in ("seeds", "episodes", "log_every"):
    common.check_positive_int(name, getattr(config, name))
  sims = config.simulations
  if not sims or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1
                     for s in sims):
    raise ValueError(f"simulations must be a non-empty list of ints >= 1, got {list(sims)}")
  if len(set(sims)) != len(sims):
    raise ValueError(f"simulations must not repeat a value, got {list(sims)}")
  grid = np.asarray(config.grid, np.float64)
  if grid.ndim != 1 or grid.size < 1 or not np.all(np.isfinite(grid)) or np.any(grid < 0):
    raise ValueError(f"grid must be a non-empty list of finite numbers >= 0, got {config.grid!r}")
  if len(set(grid.tolist())) != grid.size:
    raise ValueError(f"grid must not repeat a value, got {config.grid!r}")
  if config.map_name not in ablate_c.ENV_IDS:
    raise ValueError(f"map_name must be one of {sorted(ablate_c.ENV_IDS)}, got "
                     f"{config.map_name!r}")
  if config.episodes % config.log_every:
    raise ValueError(f"episodes ({config.episodes}) must be a multiple of log_every "
                     f"({config.log_every})")
  return dataclasses.replace(config, simulations=tuple(sorted(int(s) for s in sims)))


# ------------------------------------------------------------------------------------------------
# Analysis


def settings_of(num_simulations: int, grid, result, timing, num_episodes: int) -> list[dict]:
  """One summary row per value of c for one simulation count (`result` has a leading [P])."""
  success = np.asarray(result.success)  # [P, seeds, windows]
  final = stats.tail_mean(success, 0.1)
  greedy = np.asarray(result.greedy_success)[:, :, -1]
  steps = np.asarray(result.env_steps, np.int64)  # [P, seeds]
  model_steps = np.asarray(result.agent_state.model_steps, np.int64)  # [P, seeds]
  share = model_steps.sum(1) / max(1, model_steps.sum())
  rows = []
  for i, c in enumerate(grid):
    rows.append({
        "simulations": int(num_simulations), "c": float(c),
        "num_seeds": int(success.shape[1]),
        "final_success": common.interval_dict(final[i]),
        "greedy_success": common.interval_dict(greedy[i]),
        "success_all_episodes": common.interval_dict(success[i].mean(1)),
        "steps_per_episode": common.interval_dict(np.asarray(result.episode_length)[i].mean(1)),
        "env_steps": int(steps[i].sum()),
        "model_steps": int(model_steps[i].sum()),
        "model_steps_per_real_step": float(model_steps[i].sum() / max(1, steps[i].sum())),
        "attributed_wall_time_s": float(timing.run_s * share[i]),
        "attributed_seconds_per_episode": float(
            timing.run_s * share[i] / (success.shape[1] * num_episodes)),
    })
  return rows


def best_settings(settings: list[dict]) -> dict:
  """For each metric, the (simulations, c) with the highest mean and the cheapest setting whose
  mean is within its 95% CI (a statistically indistinguishable, cheaper choice)."""
  out = {}
  for metric in METRICS:
    best = max(settings, key=lambda r: r[metric]["mean"])
    near = [r for r in settings if r[metric]["mean"] >= best[metric]["ci_low"]]
    cheapest = min(near, key=lambda r: (r["attributed_seconds_per_episode"], r["simulations"]))
    pick = lambda r: {"simulations": r["simulations"], "c": r["c"], metric: r[metric],
                      "attributed_seconds_per_episode": r["attributed_seconds_per_episode"]}
    out[metric] = {"best": pick(best), "cheapest_within_ci": pick(cheapest)}
  return out


# ------------------------------------------------------------------------------------------------
# Report


def build_report(summary: dict) -> str:
  cfg = summary["config"]
  lines = [
      "# Ablation: simulations per move for MCTS with Policy",
      "",
      f"FrozenLake {cfg['map_name']}, time limit {summary['env']['max_episode_steps']} steps, exact "
      f"optimum {summary['optimal_success']:.4f}. {cfg['seeds']} seeds x {cfg['episodes']} "
      f"episodes per setting; simulations {', '.join(map(str, summary['simulations']))}; c in "
      f"{', '.join(f'{c:g}' for c in summary['c'])}. Intervals are 95% percentile-bootstrap CIs "
      "over seeds. 'final' is the success over the last 10% of episodes, 'all' over every "
      "episode (the planner acts from the first episode), 'greedy' the exact success of the "
      "most-visited-action policy of the tables after the last episode.",
      "",
      "## Wall time per simulation count (all values of c together, one compile each)",
      "",
      "| simulations | wall time (s) | compile (s) | real steps | model steps | s per episode per "
      "seed |",
      "|---|---|---|---|---|---|",
  ]
  for s in summary["simulations"]:
    t = summary["timing"][str(s)]
    lines.append(f"| {s} | {t['wall_time_s']:.1f} | {t['compile_time_s']:.1f} | "
                 f"{t['env_steps']:,} | {t['model_steps']:,} | {t['seconds_per_episode']:.4f} |")
  lines += [
      "",
      "## Success per setting",
      "",
      "| simulations | c | final success | exact greedy success | success, all episodes | model "
      "steps per real step | attributed s per episode |",
      "|---|---|---|---|---|---|---|",
  ]
  for r in summary["settings"]:
    lines.append(f"| {r['simulations']} | {r['c']:g} | {ablate_c._ci(r['final_success'])} | "
                 f"{ablate_c._ci(r['greedy_success'])} | "
                 f"{ablate_c._ci(r['success_all_episodes'])} | "
                 f"{r['model_steps_per_real_step']:,.0f} | "
                 f"{r['attributed_seconds_per_episode']:.4f} |")
  lines += ["", "## Cost and benefit", ""]
  for metric, b in summary["best"].items():
    best, cheap = b["best"], b["cheapest_within_ci"]
    lines.append(
        f"- {metric}: best mean at {best['simulations']} simulations, c = {best['c']:g} "
        f"({ablate_c._ci(best[metric])}, {best['attributed_seconds_per_episode']:.4f} s per "
        f"episode); the cheapest setting whose mean lies inside that CI is {cheap['simulations']} "
        f"simulations, c = {cheap['c']:g} ({ablate_c._ci(cheap[metric])}, "
        f"{cheap['attributed_seconds_per_episode']:.4f} s per episode).")
  lines += [
      "",
      "Wall time is measured for each simulation count as a whole (every c and seed in one "
      "batch); the per-c figures split it by each c's share of the model steps, an attribution, "
      "not a separate measurement. The best setting is picked on the same data (biased "
      "upwards).",
      "",
      "Figures: `success_vs_simulations` (final, all-episode and exact greedy "
      "success vs simulations, log x), `cost_vs_simulations` (wall time vs simulations; success vs seconds per episode).",
      "",
  ]
  return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# Figures


def _rows_for(settings, c):
  return [r for r in settings if r["c"] == c]


def make_figures(config: AblateSimulationsConfig, summary: dict) -> list[str]:
  settings = summary["settings"]
  grid = summary["c"]
  colors = ablate_c.c_colors(grid)
  optimum = summary["optimal_success"]
  sims = summary["simulations"]
  stems = []
  with plots._style():
    fig = plots._new_figure(plots.WIDE_FIGSIZE)
    axes = fig.subplots(1, 3, sharey=True)
    for ax, metric in zip(axes, PLOTTED):
      for c in grid:
        rows = _rows_for(settings, c)
        ablate_c.band_vs_param(ax, [r["simulations"] for r in rows], [r[metric] for r in rows],
                               ablate_c.c_label(c), colors[ablate_c.c_label(c)])
      ax.axhline(optimum, color="black", linestyle="--", linewidth=0.9,
                 label=f"exact optimum ({optimum:.3f})")
      _log_sims_axis(ax, sims)
      ax.set_title(PLOTTED[metric])
      ax.set_ylim(0.0, 1.0)
    axes[0].set_ylabel("success probability")
    axes[-1].legend(frameon=False, loc="best")
    fig.suptitle(f"MCTS with Policy, FrozenLake {config.map_name}: success vs planning effort "
                 f"(mean and 95% bootstrap CI, {config.seeds} seeds x {config.episodes} episodes)",
                 fontsize=8)
    stem = os.path.join(config.out, "success_vs_simulations")
    plots.save_figure(fig, stem)
    stems.append(stem)

    fig = plots._new_figure(plots.WIDE_FIGSIZE)
    ax_time, ax_cost = fig.subplots(1, 2)
    wall = [summary["timing"][str(s)]["wall_time_s"] for s in sims]
    per_episode = [summary["timing"][str(s)]["seconds_per_episode"] for s in sims]
    ax_time.plot(sims, wall, marker="o", markersize=3, color="C0",
                 label=f"all {len(grid)} c x {config.seeds} seeds")
    ax_time.plot(sims, per_episode, marker="s", markersize=3, color="C1",
                 label="per episode per seed")
    ax_time.set_yscale("log")
    _log_sims_axis(ax_time, sims)
    ax_time.set_ylabel("wall time (s, log scale)")
    ax_time.set_title(f"wall time ({config.episodes} episodes per seed)")
    ax_time.legend(frameon=False, loc="best")
    for c in grid:
      rows = _rows_for(settings, c)
      x = [r["attributed_seconds_per_episode"] for r in rows]
      ablate_c.band_vs_param(ax_cost, x, [r["greedy_success"] for r in rows],
                             ablate_c.c_label(c), colors[ablate_c.c_label(c)])
      for r, xi in zip(rows, x):
        ax_cost.annotate(str(r["simulations"]), (xi, r["greedy_success"]["mean"]),
                         fontsize=5, xytext=(2, 2), textcoords="offset points")
    ax_cost.axhline(optimum, color="black", linestyle="--", linewidth=0.9,
                    label=f"exact optimum ({optimum:.3f})")
    ax_cost.set_xscale("log")
    ax_cost.set_xlabel("seconds per episode per seed (attributed, log scale)")
    ax_cost.set_ylabel("exact greedy-policy success")
    ax_cost.set_title("cost/benefit (labels: simulations per move)")
    ax_cost.set_ylim(0.0, 1.0)
    ax_cost.legend(frameon=False, loc="best")
    stem = os.path.join(config.out, "cost_vs_simulations")
    plots.save_figure(fig, stem)
    stems.append(stem)
  return stems


def _log_sims_axis(ax, sims) -> None:
  ax.set_xscale("log")
  ax.set_xticks(list(sims), [str(s) for s in sims])
  ax.xaxis.set_minor_locator(ablate_c.matplotlib.ticker.NullLocator())
  ax.set_xlabel("simulations per move (log scale)")


# ------------------------------------------------------------------------------------------------


def main(argv=None) -> dict:
  config = resolve(common.parse_config(AblateSimulationsConfig, argv, __doc__))
  os.makedirs(config.out, exist_ok=True)
  grid = [float(c) for c in config.grid]
  env = ablate_c.make_env(config.map_name)
  optimum = float(lakejax.optimal_success(env).success)
  keys = jax.random.split(jax.random.PRNGKey(config.seed), config.seeds)  # shared by all settings
  identity = json.loads(json.dumps({k: v for k, v in dataclasses.asdict(config).items()
                                    if k not in ("out", "progress", "resume", "quick",
                                                 "simulations")}))
  print(f"lakejax simulations ablation -> {config.out}: MCTS with Policy on {config.map_name}, "
        f"simulations {list(config.simulations)} x c {grid} x {config.seeds} seeds x "
        f"{config.episodes} episodes; exact optimum {optimum:.4f}", flush=True)
  settings, timings, results = [], {}, {}
  for s in config.simulations:
    agent = mcts_with_policy(c=grid[0], num_simulations=s)
    result, timing, traces = ablate_c.run_sweep(
        agent, env, keys, grid, config.episodes, config.log_every,
        checkpoint_path=os.path.join(config.out, "checkpoints", f"simulations_{s}.npz"),
        resume=config.resume, config={**identity, "num_simulations": s},
        progress=config.progress, description=f"{s} simulations, {len(grid)} c x {config.seeds} seeds")
    results[s] = result
    rows = settings_of(s, grid, result, timing, config.episodes)
    settings += rows
    env_steps = int(np.asarray(result.env_steps, np.int64).sum())
    model_steps = int(np.asarray(result.agent_state.model_steps, np.int64).sum())
    timings[str(s)] = {
        "wall_time_s": float(timing.run_s), "compile_time_s": float(timing.compile_s),
        "env_steps": env_steps, "model_steps": model_steps,
        "seconds_per_episode": float(timing.run_s) / (len(grid) * config.seeds * config.episodes),
        "update_traces": int(traces)}
    print(f"  {s} simulations: " + ", ".join(
        f"c = {r['c']:g}: greedy {r['greedy_success']['mean']:.3f}" for r in rows)
          + f"; {timing.run_s:.1f} s run + {timing.compile_s:.1f} s compile", flush=True)

  summary = {
      "config": dataclasses.asdict(config), "versions": common.versions(),
      "env": run.env_config(env), "optimal_success": optimum,
      "simulations": list(config.simulations), "c": grid,
      "settings": settings, "timing": timings, "best": best_settings(settings),
  }
  arrays = {"c": np.asarray(grid, np.float32), "simulations": np.asarray(config.simulations)}
  for s, result in results.items():
    for field in ("success", "episode_return", "episode_length", "greedy_success", "env_steps"):
      arrays[f"simulations_{s}/{field}"] = np.asarray(getattr(result, field))  # [P, seeds, ...]
    arrays[f"simulations_{s}/model_steps"] = np.asarray(result.agent_state.model_steps)
  checkpoint.save_arrays(os.path.join(config.out, "curves.npz"), arrays)
  make_figures(config, summary)
  common.write_summary_and_report(config.out, summary, build_report(summary))
  return summary


if __name__ == "__main__":
  main()
