"""Ablation of the UCT exploration constant c: Optimized MCTS (and MCTS with Policy).

Every value of c in `--grid` runs with the same seed keys (common random numbers) in ONE compiled
program per (map, algorithm): `run_experiment(..., sweep={"c": grid})` flattens the grid and the
seeds into one `vmap`. `summary.json` records how many times the agent's stepping function
(`partial_update` where it has one, else `update`) was traced for each run, which does not grow
with the grid.

Writes to `--out` (default `results/ablate_c/`): `success_vs_c_<map>.png/.pdf` (final success
and exact greedy success vs c, 95% bands, the DP optimum), `learning_curves_<map>_<algo>` and
`greedy_curves_<map>_<algo>` (one curve per c), `summary.json`, `curves.npz` and `REPORT.md`
(the best c with its CI, the probability that it beats the reference c = 1.4, the difference of
means with its CI).

    python experiments/ablate_c.py              # 1000 seeds x 8 values of c on 4x4 and 8x8
                                                # (about 9 minutes on a shared 2-core CPU)
    python experiments/ablate_c.py --quick      # a smoke run, about 20-50 s
    python experiments/ablate_c.py --grid 0.5 1 1.4 2 --maps 4x4 --episodes-4x4 100000
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _cpu  # noqa: E402,F401  (before JAX: one CPU device per core)

import jax  # noqa: E402
import matplotlib
import matplotlib.ticker
import numpy as np

import common  # noqa: E402
import lakejax  # noqa: E402
from lakejax import checkpoint  # noqa: E402
from lakejax import plots  # noqa: E402
from lakejax import run  # noqa: E402
from lakejax import stats  # noqa: E402
from lakejax.agents.mcts_with_policy import mcts_with_policy  # noqa: E402
from lakejax.agents.optimized_mcts import optimized_mcts  # noqa: E402

ALGORITHMS = ("optimized_mcts", "mcts_with_policy")
ENV_IDS = {"4x4": "FrozenLake-v1", "8x8": "FrozenLake8x8-v1"}  # 100 and 200 steps
METRICS = ("final_success", "greedy_success")
METRIC_LABELS = {"final_success": "final success (last 10% of episodes)",
                 "greedy_success": "exact greedy-policy success"}


@dataclasses.dataclass(frozen=True)
class AblateCConfig:
  """The c ablation; every field is a CLI flag (`--grid 0.5 1.4 4`, `--no-policy`, ...)."""

  out: str = dataclasses.field(default="results/ablate_c", metadata={"help": "output folder"})
  grid: tuple[float, ...] = dataclasses.field(
      default=(0.0, 0.25, 0.5, 1.0, 1.4, 2.0, 4.0, 8.0),
      metadata={"help": "values of the UCT exploration constant c"})
  reference_c: float = dataclasses.field(default=1.4, metadata={
      "help": "the value the best c is compared with (must be in the grid)"})
  maps: tuple[str, ...] = dataclasses.field(default=("4x4", "8x8"), metadata={
      "help": "maps for Optimized MCTS: 4x4 (FrozenLake-v1, 100 steps) and/or 8x8 "
              "(FrozenLake8x8-v1, 200 steps)"})
  seeds: int = dataclasses.field(default=1000, metadata={
      "help": "seeds per value of c for Optimized MCTS"})
  episodes_4x4: int = dataclasses.field(default=10_000, metadata={
      "help": "episodes per seed on 4x4 (Optimized MCTS)"})
  episodes_8x8: int = dataclasses.field(default=2_000, metadata={
      "help": "episodes per seed on 8x8 (Optimized MCTS)"})
  log_every: int = dataclasses.field(default=100, metadata={
      "help": "episodes per window (Optimized MCTS)"})
  policy: bool = dataclasses.field(default=True, metadata={
      "help": "also sweep c for MCTS with Policy (fewer seeds and episodes)"})
  policy_maps: tuple[str, ...] = dataclasses.field(default=("4x4",), metadata={
      "help": "maps for MCTS with Policy"})
  policy_seeds: int = dataclasses.field(default=8, metadata={
      "help": "seeds per value of c for MCTS with Policy"})
  policy_episodes: int = dataclasses.field(default=50, metadata={
      "help": "episodes per seed for MCTS with Policy"})
  policy_simulations: int = dataclasses.field(default=25, metadata={
      "help": "simulations per real move for MCTS with Policy"})
  policy_log_every: int = dataclasses.field(default=5, metadata={
      "help": "episodes per window (MCTS with Policy)"})
  smooth_windows: int = dataclasses.field(default=10, metadata={
      "help": "windows in the trailing moving average of the learning curves"})
  seed: int = dataclasses.field(default=0, metadata={"help": "root PRNG seed"})
  resume: bool = dataclasses.field(default=True, metadata={
      "help": "continue from checkpoints in OUT/checkpoints (refused if the config differs)"})
  progress: bool = dataclasses.field(default=True, metadata={"help": "progress bars"})
  quick: bool = dataclasses.field(default=False, metadata={
      "help": "smoke run: few seeds and episodes (well under a minute)"})


QUICK = dict(seeds=16, episodes_4x4=1_000, episodes_8x8=500, policy_seeds=2, policy_episodes=10,
             policy_simulations=5, policy_log_every=5)


def resolve(config: AblateCConfig) -> AblateCConfig:
  """Applies `--quick` (to fields left at their defaults) and validates every field before
  anything compiles; `ValueError` names the field."""
  if config.quick:
    defaults = AblateCConfig.__dataclass_fields__
    config = dataclasses.replace(config, **{k: v for k, v in QUICK.items()
                                            if getattr(config, k) == defaults[k].default})
  for name in ("seeds", "episodes_4x4", "episodes_8x8", "log_every", "policy_seeds",
               "policy_episodes", "policy_simulations", "policy_log_every", "smooth_windows"):
    common.check_positive_int(name, getattr(config, name))
  grid = np.asarray(config.grid, np.float64)
  if grid.ndim != 1 or grid.size < 1 or not np.all(np.isfinite(grid)) or np.any(grid < 0):
    raise ValueError(f"grid must be a non-empty list of finite numbers >= 0, got {config.grid!r}")
  if len(set(grid.tolist())) != grid.size:
    raise ValueError(f"grid must not repeat a value, got {config.grid!r}")
  if not np.any(np.isclose(grid, config.reference_c)):
    raise ValueError(f"reference_c ({config.reference_c!r}) must be one of the grid values "
                     f"{list(config.grid)}")
  for name in ("maps", "policy_maps"):
    values = getattr(config, name)
    unknown = sorted(set(values) - set(ENV_IDS))
    if unknown or (name == "maps" and not values):
      raise ValueError(f"{name} must be a non-empty subset of {sorted(ENV_IDS)}, got "
                       f"{list(values)}")
  if config.policy and not config.policy_maps:
    raise ValueError("policy_maps must name at least one map when policy is on (or use --no-policy)")
  for map_name in config.maps:
    episodes = episodes_for(config, "optimized_mcts", map_name)
    if episodes % config.log_every:
      raise ValueError(f"episodes_{map_name} ({episodes}) must be a multiple of log_every "
                       f"({config.log_every})")
  if config.policy and config.policy_episodes % config.policy_log_every:
    raise ValueError(f"policy_episodes ({config.policy_episodes}) must be a multiple of "
                     f"policy_log_every ({config.policy_log_every})")
  return config


def episodes_for(config: AblateCConfig, algo: str, map_name: str) -> int:
  if algo == "mcts_with_policy":
    return config.policy_episodes
  return config.episodes_4x4 if map_name == "4x4" else config.episodes_8x8


def runs(config: AblateCConfig) -> list[tuple[str, str]]:
  """The `(map, algorithm)` pairs to run, in order."""
  out = [(m, "optimized_mcts") for m in config.maps]
  if config.policy:
    out += [(m, "mcts_with_policy") for m in config.policy_maps]
  return out


def make_env(map_name: str):
  return lakejax.make(ENV_IDS[map_name])


def make_agent(algo: str, config: AblateCConfig):
  c = float(config.reference_c)  # overridden per run by the sweep
  if algo == "optimized_mcts":
    return optimized_mcts(c=c)
  return mcts_with_policy(c=c, num_simulations=config.policy_simulations)


def counting(agent):
  """`agent` whose stepping function (`partial_update` where the agent has one, as the runner
  steps with it, else `update`) counts its Python traces in the returned dict: a compiled
  program traces it a fixed number of times however many seeds or values of c it batches."""
  counter = {"update_traces": 0}

  def counted(fn):
    def traced(state, key):
      counter["update_traces"] += 1
      return fn(state, key)
    return traced

  if agent.partial_update is not None:
    return agent._replace(partial_update=counted(agent.partial_update)), counter
  return agent._replace(update=counted(agent.update)), counter


def run_sweep(agent, env, keys, grid, num_episodes: int, log_every: int, **kwargs):
  """ONE `run_experiment` call for every value of c: `(TrainResult [P, seeds, ...], Timing,
  update_traces)`.

  With a `checkpoint_path`, `Timing.run_s` is the run time summed over every process that
  worked on the run (read from the checkpoint), so a resumed or re-reported run keeps its
  measured wall time; `compile_s` is this process's.
  """
  agent, counter = counting(agent)
  result, timing = run.run_experiment(agent, env, keys, num_episodes, log_every=log_every,
                                      sweep={"c": [float(c) for c in grid]}, **kwargs)
  path = kwargs.get("checkpoint_path")
  if path is not None and os.path.exists(path):
    timing = run.Timing(compile_s=timing.compile_s, run_s=checkpoint_run_seconds(path, timing.run_s))
  return result, timing, counter["update_traces"]


def checkpoint_run_seconds(path: str, default: float) -> float:
  """The total run time a `run_experiment` checkpoint records in its metadata."""
  try:
    _, meta = checkpoint.load_arrays(path)
    return float(meta.get("run_s", default))
  except (OSError, ValueError):
    return default


# ------------------------------------------------------------------------------------------------
# Analysis (NumPy in, JSON-ready dicts out)


def interval_list(scores: np.ndarray) -> list[dict]:
  """`[P, seeds]` -> one `common.interval_dict` per row."""
  return [common.interval_dict(row) for row in np.asarray(scores)]


def _interval(ci) -> dict:
  return {"estimate": float(ci.estimate), "ci_low": float(ci.low), "ci_high": float(ci.high)}


def best_c(grid, scores, reference_c: float) -> dict:
  """The value of c with the highest mean score, compared with `reference_c`.

  Args:
    grid: `[P]` values of c.
    scores: `[P, seeds]` per-seed scores (row p ran with `grid[p]`; rows share seed keys).
    reference_c: a value of the grid.

  Returns:
    `best_c`, its mean and 95% CI (`best`), the reference's (`reference`), the probability of
    improvement P(best > reference) with its CI (`poi`, rliable's definition), the difference of
    means with an independent-groups bootstrap CI (`difference`) and, since every c ran with the
    same seed keys, the mean paired per-seed difference with its CI (`paired_difference`). Ties
    in the mean go to the first value in grid order.
  """
  grid = np.asarray(grid, np.float64)
  scores = np.asarray(scores, np.float64)
  if scores.ndim != 2 or scores.shape[0] != grid.shape[0]:
    raise ValueError(f"scores must be [P, seeds] with P = {grid.shape[0]}, got {scores.shape}")
  matches = np.flatnonzero(np.isclose(grid, reference_c))
  if matches.size == 0:
    raise ValueError(f"reference_c ({reference_c}) must be one of the grid values {grid.tolist()}")
  ref = int(matches[0])
  means = scores.mean(axis=1)
  best = int(np.argmax(means))
  x, y = scores[best], scores[ref]
  return {
      "best_c": float(grid[best]), "best_index": best,
      "best": common.interval_dict(x),
      "reference_c": float(grid[ref]), "reference": common.interval_dict(y),
      "best_is_reference": best == ref,
      "poi": _interval(stats.probability_of_improvement(x, y)),
      "difference": _interval(stats.difference_ci(x, y)),
      "paired_difference": _interval(stats.mean_ci(x - y)),
      "means": means.tolist(),
  }


def analyse(result, grid, reference_c: float, num_episodes: int, timing, update_traces: int):
  """The per-(map, algorithm) block of `summary.json` and its `[P, seeds]` scores."""
  success = np.asarray(result.success)  # [P, seeds, windows]
  scores = {
      "final_success": stats.tail_mean(success, 0.1),  # [P, seeds]
      "greedy_success": np.asarray(result.greedy_success)[:, :, -1],
  }
  steps = stats.tail_mean(np.asarray(result.episode_length), 0.1)
  env_steps = int(np.asarray(result.env_steps, np.int64).sum())
  block = {
      "c": [float(c) for c in grid],
      "num_seeds": int(success.shape[1]),
      "num_episodes": int(num_episodes),
      "final_success": interval_list(scores["final_success"]),
      "greedy_success": interval_list(scores["greedy_success"]),
      "steps_per_episode": interval_list(steps),
      "best": {m: best_c(grid, scores[m], reference_c) for m in METRICS},
      "wall_time_s": float(timing.run_s),
      "compile_time_s": float(timing.compile_s),
      "env_steps": env_steps,
      "env_steps_per_s": env_steps / max(float(timing.run_s), 1e-9),
      "update_traces": int(update_traces),
      "compiles": int(timing.compile_s > 0),  # 0 when a finished checkpoint was loaded
  }
  return block, scores


def best_c_rows(summary: dict) -> list[dict]:
  """The best-c table: one row per (map, algorithm, metric)."""
  rows = []
  for map_name, m in summary["maps"].items():
    for algo, block in m["algorithms"].items():
      for metric in METRICS:
        rows.append({"map": map_name, "algorithm": algo, "metric": metric,
                     **{k: v for k, v in block["best"][metric].items() if k != "means"}})
  return rows


# ------------------------------------------------------------------------------------------------
# Report


def _ci(d: dict, key: str = "mean", digits: int = 3) -> str:
  return f"{d[key]:.{digits}f} [{d['ci_low']:.{digits}f}, {d['ci_high']:.{digits}f}]"


def _signed(d: dict) -> str:
  return f"{d['estimate']:+.3f} [{d['ci_low']:+.3f}, {d['ci_high']:+.3f}]"


def build_report(summary: dict) -> str:
  cfg = summary["config"]
  ref = cfg["reference_c"]
  lines = [
      "# Ablation: the UCT exploration constant c",
      "",
      f"Grid c = {', '.join(f'{c:g}' for c in cfg['grid'])}. Every value of c ran with the same "
      "seed keys (common random numbers) in one compiled program per map and algorithm. "
      "Intervals are 95% percentile-bootstrap CIs over seeds; 'final' is the mean success over "
      "the last 10% of episodes (exploration included), 'greedy' the exact success of the "
      "greedy policy after the last episode (finite-horizon DP, no sampling noise).",
      "",
      "## Best c",
      "",
      f"| map | algorithm | metric | best c | best: mean [95% CI] | c = {ref:g}: mean [95% CI] "
      f"| P(best > c = {ref:g}) [95% CI] | difference of means [95% CI] | paired difference "
      "[95% CI] |",
      "|---|---|---|---|---|---|---|---|---|",
  ]
  for row in summary["best_c_table"]:
    lines.append(
        f"| {row['map']} | {common.DISPLAY_NAMES[row['algorithm']]} | {row['metric']} | "
        f"{row['best_c']:g} | {_ci(row['best'])} | {_ci(row['reference'])} | "
        f"{row['poi']['estimate']:.3f} [{row['poi']['ci_low']:.3f}, {row['poi']['ci_high']:.3f}] "
        f"| {_signed(row['difference'])} | {_signed(row['paired_difference'])} |")
  lines += [
      "",
      "How to read it: the best c is picked on the same data it is then compared on, so its "
      "advantage over the reference is biased upwards (winner's curse); a difference whose CI "
      "contains 0, or a probability of improvement whose CI contains 0.5, is no evidence that "
      f"the best c beats c = {ref:g}. The paired difference uses the common random numbers "
      "(seed i ran with the same key for every c); it is tighter than the unpaired interval only "
      "insofar as runs that share a key stay correlated. The probability of improvement and the "
      "difference of means answer different questions (how often a random seed of one beats a "
      "random seed of the other; how far apart the averages are): with spread-out, bimodal "
      "per-seed scores one can favour c while the other is at 0.5. When the best c is the "
      "reference itself, the comparison is trivially 0.5 / 0. The ranking depends on the episode "
      "budget: a larger c explores longer, so its training success rises later (see the "
      "learning curves) while its greedy policy may already be the best.",
      "",
  ]
  for map_name, m in summary["maps"].items():
    lines += [f"## {map_name} (time limit {m['env']['max_episode_steps']} steps, exact optimum "
              f"{m['optimal_success']:.4f})", ""]
    for algo, block in m["algorithms"].items():
      lines += [f"### {common.DISPLAY_NAMES[algo]}: {block['num_seeds']} seeds x "
                f"{block['num_episodes']:,} episodes per c"
                + (f", {cfg['policy_simulations']} simulations per move"
                   if algo == "mcts_with_policy" else ""), "",
                "| c | final success | exact greedy success | steps per episode (final) |",
                "|---|---|---|---|"]
      for i, c in enumerate(block["c"]):
        lines.append(f"| {c:g} | {_ci(block['final_success'][i])} | "
                     f"{_ci(block['greedy_success'][i])} | "
                     f"{_ci(block['steps_per_episode'][i], digits=1)} |")
      if block["compiles"]:
        how = (f"the stepping function traced {block['update_traces']} time(s) in all (the "
               "run's program fingerprint and the one compile), whatever the number of values of c")
      else:
        how = "loaded from a finished checkpoint this time, nothing recompiled"
      lines += ["", f"All {len(block['c'])} values in one compile: {block['wall_time_s']:.1f} s "
                f"run + {block['compile_time_s']:.1f} s compile, {block['env_steps']:,} env "
                f"steps; {how}.", ""]
  lines += ["Figures: `success_vs_c_<map>` (both scores vs c), `learning_curves_<map>_<algo>` and "
            "`greedy_curves_<map>_<algo>` (one curve per c).", ""]
  return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# Figures


def c_colors(grid) -> dict[str, tuple]:
  cmap = matplotlib.colormaps["viridis"]
  n = len(grid)
  return {c_label(c): cmap(0.9 * i / max(1, n - 1)) for i, c in enumerate(grid)}


def c_label(c) -> str:
  return f"c = {float(c):g}"


def band_vs_param(ax, x, blocks: list[dict], label: str, color, marker: str = "o") -> None:
  """A mean line with a 95% band from `interval_dict`s along `x`."""
  mean = np.array([b["mean"] for b in blocks])
  low = np.array([b["ci_low"] for b in blocks])
  high = np.array([b["ci_high"] for b in blocks])
  ax.plot(x, mean, marker=marker, markersize=3, color=color, label=label)
  ax.fill_between(x, low, high, color=color, alpha=0.25, linewidth=0)


def series_label(algo: str, block: dict) -> str:
  extra = f", {block['simulations']} sims" if "simulations" in block else ""
  return (f"{common.DISPLAY_NAMES[algo]} (n={block['num_seeds']}, "
          f"{block['num_episodes']:,} ep.{extra})")


def set_c_axis(ax, grid) -> None:
  """A symlog x axis (linear below 0.25, so c = 0 fits) from 0, ticked at the grid values."""
  grid = sorted(float(c) for c in grid)
  ax.set_xscale("symlog", linthresh=0.25, linscale=0.5)
  ax.set_xlim(min(0.0, grid[0]), grid[-1] * 1.15 if grid[-1] > 0 else 1.0)
  ax.set_xticks(grid, [f"{c:g}" for c in grid])
  ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
  ax.set_xlabel("exploration constant c (symlog scale)")


def success_vs_c_figure(map_name: str, m: dict, path):
  """Two panels: final success and exact greedy success vs c, 95% bands, the DP optimum."""
  with plots._style():
    fig = plots._new_figure(plots.WIDE_FIGSIZE)
    axes = fig.subplots(1, 2, sharey=True)
    colors = plots.algorithm_colors(ALGORITHMS)
    grid = sorted({c for block in m["algorithms"].values() for c in block["c"]})
    for ax, metric in zip(axes, METRICS):
      for algo, block in m["algorithms"].items():
        band_vs_param(ax, block["c"], block[metric], series_label(algo, block), colors[algo])
      opt = m["optimal_success"]
      ax.axhline(opt, color="black", linestyle="--", linewidth=0.9,
                 label=f"exact optimum ({opt:.3f})")
      set_c_axis(ax, grid)
      ax.set_title(METRIC_LABELS[metric])
      ax.set_ylim(0.0, 1.0)
    axes[0].set_ylabel("success probability")
    axes[1].legend(frameon=False, loc="best")
    fig.suptitle(f"FrozenLake {map_name}: success vs c (mean and 95% bootstrap CI over seeds)",
                 fontsize=8)
    plots.save_figure(fig, path)
  return fig


def legend_below(fig) -> None:
  """Moves the legend of a one-curve-per-c figure below the axes, in columns (the seed count
  is in the title)."""
  ax = fig.axes[0]
  handles, labels = ax.get_legend_handles_labels()
  labels = [re.sub(r" \(n=\d+\)$", "", label) for label in labels]
  fig.set_size_inches(plots.COLUMN_FIGSIZE[0], plots.COLUMN_FIGSIZE[1] + 0.6)
  ax.legend(handles, labels, frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.24),
            ncol=3, fontsize=6, handlelength=1.2, columnspacing=0.8)


def make_figures(config: AblateCConfig, summary: dict, results: dict) -> list[str]:
  stems = []
  for map_name, m in summary["maps"].items():
    stem = os.path.join(config.out, f"success_vs_c_{map_name}")
    success_vs_c_figure(map_name, m, stem)
    stems.append(stem)
    for algo, block in m["algorithms"].items():
      result = results[(map_name, algo)]
      grid = block["c"]
      colors = c_colors(grid)
      log_every = config.policy_log_every if algo == "mcts_with_policy" else config.log_every
      windows = np.asarray(result.success).shape[-1]
      smooth = max(1, min(config.smooth_windows, windows // 5))
      name = common.DISPLAY_NAMES[algo]
      stem = os.path.join(config.out, f"learning_curves_{map_name}_{algo}")
      fig = plots.success_curves(
          {c_label(c): np.asarray(result.success)[i] for i, c in enumerate(grid)}, log_every,
          optimum=m["optimal_success"], smooth_window=smooth, colors=colors,
          title=f"{name}, {map_name}: success while learning")
      legend_below(fig)
      plots.save_figure(fig, stem)
      stems.append(stem)
      greedy = np.asarray(result.greedy_success)
      num_checkpoints = greedy.shape[-1]
      checkpoints = (block["num_episodes"] // num_checkpoints) * np.arange(1, num_checkpoints + 1)
      stem = os.path.join(config.out, f"greedy_curves_{map_name}_{algo}")
      fig = plots.greedy_success_curves(
          {c_label(c): greedy[i] for i, c in enumerate(grid)}, checkpoints,
          optimum=m["optimal_success"], colors=colors,
          title=f"{name}, {map_name}: greedy policy, exact success")
      legend_below(fig)
      plots.save_figure(fig, stem)
      stems.append(stem)
  return stems


# ------------------------------------------------------------------------------------------------


def save_curves(path: str, results: dict, grid) -> None:
  arrays = {}
  for (map_name, algo), result in results.items():
    prefix = f"{map_name}/{algo}"
    arrays[f"{prefix}/c"] = np.asarray(grid, np.float32)
    for field in ("success", "episode_return", "episode_length", "greedy_success", "env_steps"):
      arrays[f"{prefix}/{field}"] = np.asarray(getattr(result, field))  # [P, seeds, ...]
  checkpoint.save_arrays(path, arrays)


def main(argv=None) -> dict:
  config = resolve(common.parse_config(AblateCConfig, argv, __doc__))
  os.makedirs(config.out, exist_ok=True)
  grid = [float(c) for c in config.grid]
  key = jax.random.PRNGKey(config.seed)
  plan = runs(config)
  print(f"lakejax c ablation -> {config.out}: c in {grid}; " + "; ".join(
      f"{common.DISPLAY_NAMES[a]} {m}: {config.policy_seeds if a == 'mcts_with_policy' else config.seeds}"
      f" seeds x {episodes_for(config, a, m):,} episodes" for m, a in plan), flush=True)
  identity = json.loads(json.dumps({k: v for k, v in dataclasses.asdict(config).items()
                                    if k not in ("out", "progress", "resume", "quick")}))

  summary = {"config": dataclasses.asdict(config), "versions": common.versions(), "maps": {}}
  results = {}
  for map_name, algo in plan:
    env = make_env(map_name)
    if map_name not in summary["maps"]:
      summary["maps"][map_name] = {
          "env": run.env_config(env),
          "optimal_success": float(lakejax.optimal_success(env).success), "algorithms": {}}
    seeds = config.policy_seeds if algo == "mcts_with_policy" else config.seeds
    episodes = episodes_for(config, algo, map_name)
    log_every = config.policy_log_every if algo == "mcts_with_policy" else config.log_every
    keys = jax.random.split(
        jax.random.fold_in(jax.random.fold_in(key, list(ENV_IDS).index(map_name)),
                           ALGORITHMS.index(algo)), seeds)
    result, timing, traces = run_sweep(
        make_agent(algo, config), env, keys, grid, episodes, log_every,
        checkpoint_path=os.path.join(config.out, "checkpoints", f"{algo}_{map_name}.npz"),
        resume=config.resume, config=identity, progress=config.progress,
        description=f"{common.DISPLAY_NAMES[algo]} {map_name}, {len(grid)} c x {seeds} seeds")
    results[(map_name, algo)] = result
    block, _ = analyse(result, grid, config.reference_c, episodes, timing, traces)
    if algo == "mcts_with_policy":
      block["simulations"] = config.policy_simulations
    summary["maps"][map_name]["algorithms"][algo] = block
    b = block["best"]["final_success"]
    print(f"  {common.DISPLAY_NAMES[algo]} {map_name}: best c {b['best_c']:g} (final success "
          f"{_ci(b['best'])}), P(beats c = {config.reference_c:g}) = {b['poi']['estimate']:.3f}; "
          f"{timing.run_s:.1f} s run + {timing.compile_s:.1f} s compile", flush=True)
  summary["best_c_table"] = best_c_rows(summary)
  save_curves(os.path.join(config.out, "curves.npz"), results, grid)
  make_figures(config, summary, results)
  common.write_summary_and_report(config.out, summary, build_report(summary))
  return summary


if __name__ == "__main__":
  main()
