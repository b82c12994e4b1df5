"""Generalisation over random maps: every algorithm on many random lakes, normalised by each
lake's exact optimum.

Maps are drawn with `lakejax.random_map` (gymnasium's distribution: each tile frozen with
probability p, redrawn until a path joins start and goal), vmapped over keys; all must be
valid. Each map is a vmapped datum of one compiled program per algorithm:

    lakejax.train_on_maps(agent, batched_envs, keys, E)   # one flat batch of map x seed runs

run over groups of maps in a Python loop with a progress bar; each group's results are written
atomically to `OUT/groups/<algo>/group_<g>.npz`, so an interrupted run resumes where it stopped
(groups already written are skipped; a group written for another config is refused).

Scores: final success (last 10% of episodes) and exact greedy-policy success, each divided by
that map's exact optimum (`lakejax.optimal_success`). Aggregates (rliable-style): the
interquartile mean (IQM) over all runs (maps x seeds) with a percentile-bootstrap CI, the mean
over runs with its CI, and the mean over maps with a CI that resamples maps (the uncertainty of
"performance on a random map"); a performance profile (fraction of runs with normalised score
>= tau) with 95% bands that resample maps.

Writes to `--out` (default `results/random_maps/`): `performance_profile`, `aggregates`,
`per_map` (PNG + PDF), `summary.json`, `curves.npz`, `REPORT.md`.

    python experiments/random_maps.py            # 100 random 8x8 maps x 10 seeds x 10,000 episodes
                                                 # (about 10 minutes on a shared 2-core CPU)
    python experiments/random_maps.py --quick    # a smoke run (4x4 maps), about 25 s
    python experiments/random_maps.py --seeds 100   # 100 seeds per map: about 10x longer
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import tqdm
from matplotlib.lines import Line2D

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import ablate_c  # noqa: E402
import common  # noqa: E402
import lakejax  # noqa: E402
from lakejax import agents  # noqa: E402
from lakejax import checkpoint  # noqa: E402
from lakejax import maps as maps_lib  # noqa: E402
from lakejax import plots  # noqa: E402
from lakejax import run  # noqa: E402
from lakejax import stats  # noqa: E402
from lakejax.agents.mcts_with_policy import mcts_with_policy  # noqa: E402
from lakejax.agents.optimized_mcts import optimized_mcts  # noqa: E402

ALGORITHMS = ("q_learning", "optimized_mcts", "mcts_with_policy")
METRICS = ("final_success", "greedy_success")
METRIC_LABELS = {"final_success": "final success / optimum",
                 "greedy_success": "exact greedy success / optimum"}


@dataclasses.dataclass(frozen=True)
class RandomMapsConfig:
  """Random-map generalisation; every field is a CLI flag (`--num-maps 20`, `--no-policy`, ...)."""

  out: str = dataclasses.field(default="results/random_maps", metadata={"help": "output folder"})
  num_maps: int = dataclasses.field(default=100, metadata={"help": "random maps"})
  size: int = dataclasses.field(default=8, metadata={"help": "side of the square maps"})
  p: float = dataclasses.field(default=0.8, metadata={"help": "probability a tile is frozen"})
  max_episode_steps: int = dataclasses.field(default=0, metadata={
      "help": "time limit; 0: 200 for maps of side >= 8 (FrozenLake8x8-v1), else 100"})
  seeds: int = dataclasses.field(default=10, metadata={"help": "seeds per map"})
  episodes: int = dataclasses.field(default=10_000, metadata={"help": "episodes per seed"})
  log_every: int = dataclasses.field(default=100, metadata={"help": "episodes per window"})
  algorithms: tuple[str, ...] = dataclasses.field(default=("q_learning", "optimized_mcts"),
                                                  metadata={"help": "q_learning, optimized_mcts"})
  c: float = dataclasses.field(default=1.4, metadata={"help": "UCT constant of both MCTS agents"})
  alpha: float = dataclasses.field(default=0.1, metadata={"help": "Q-learning step size"})
  gamma: float = dataclasses.field(default=0.99, metadata={"help": "Q-learning discount"})
  policy: bool = dataclasses.field(default=True, metadata={
      "help": "also run MCTS with Policy in a small configuration (the first policy_maps maps)"})
  policy_maps: int = dataclasses.field(default=10, metadata={
      "help": "maps for MCTS with Policy (the first ones)"})
  policy_seeds: int = dataclasses.field(default=2, metadata={"help": "seeds per map, MCTS with Policy"})
  policy_episodes: int = dataclasses.field(default=10, metadata={
      "help": "episodes per seed, MCTS with Policy"})
  policy_simulations: int = dataclasses.field(default=10, metadata={
      "help": "simulations per move, MCTS with Policy"})
  policy_log_every: int = dataclasses.field(default=5, metadata={
      "help": "episodes per window, MCTS with Policy"})
  maps_per_group: int = dataclasses.field(default=10, metadata={
      "help": "maps per compiled call (one results file each; the unit of resume)"})
  profile_points: int = dataclasses.field(default=101, metadata={
      "help": "values of tau in [0, 1] for the performance profile"})
  seed: int = dataclasses.field(default=0, metadata={"help": "root PRNG seed"})
  resume: bool = dataclasses.field(default=True, metadata={
      "help": "skip groups already written to OUT/groups (refused if the config differs)"})
  progress: bool = dataclasses.field(default=True, metadata={"help": "progress bars"})
  quick: bool = dataclasses.field(default=False, metadata={
      "help": "smoke run: few maps, seeds and episodes (well under a minute)"})


# The smoke run uses 4x4 maps (100 steps), where a few hundred episodes already learn something.
QUICK = dict(num_maps=6, size=4, seeds=4, episodes=500, maps_per_group=3, policy_maps=2,
             policy_seeds=1, policy_episodes=5, policy_simulations=4)


def resolve(config: RandomMapsConfig) -> RandomMapsConfig:
  """Applies `--quick` (to fields left at their defaults) and validates every field before
  anything compiles; `ValueError` names the field."""
  if config.quick:
    defaults = RandomMapsConfig.__dataclass_fields__
    config = dataclasses.replace(config, **{k: v for k, v in QUICK.items()
                                            if getattr(config, k) == defaults[k].default})
  for name in ("num_maps", "seeds", "episodes", "log_every", "policy_maps", "policy_seeds",
               "policy_episodes", "policy_simulations", "policy_log_every", "maps_per_group"):
    common.check_positive_int(name, getattr(config, name))
  if isinstance(config.size, bool) or not isinstance(config.size, int) or config.size < 2:
    raise ValueError(f"size must be an int >= 2, got {config.size!r}")
  if not 0.0 < config.p <= 1.0:
    raise ValueError(f"p must be a number in (0, 1], got {config.p!r}")
  if isinstance(config.max_episode_steps, bool) or config.max_episode_steps < 0:
    raise ValueError(f"max_episode_steps must be an int >= 0 (0: default), got "
                     f"{config.max_episode_steps!r}")
  if config.profile_points < 2:
    raise ValueError(f"profile_points must be an int >= 2, got {config.profile_points!r}")
  unknown = sorted(set(config.algorithms) - set(ALGORITHMS[:2]))
  if unknown or not config.algorithms:
    raise ValueError(f"algorithms must be a non-empty subset of {list(ALGORITHMS[:2])} (MCTS with "
                     f"Policy is --policy), got {list(config.algorithms)}")
  if not np.isfinite(config.c) or config.c < 0:
    raise ValueError(f"c must be a finite number >= 0, got {config.c!r}")
  if not 0.0 < config.alpha <= 1.0:
    raise ValueError(f"alpha must be a number in (0, 1], got {config.alpha!r}")
  if not 0.0 <= config.gamma <= 1.0:
    raise ValueError(f"gamma must be a number in [0, 1], got {config.gamma!r}")
  if config.episodes % config.log_every:
    raise ValueError(f"episodes ({config.episodes}) must be a multiple of log_every "
                     f"({config.log_every})")
  if config.policy and config.policy_episodes % config.policy_log_every:
    raise ValueError(f"policy_episodes ({config.policy_episodes}) must be a multiple of "
                     f"policy_log_every ({config.policy_log_every})")
  if config.max_episode_steps == 0:
    config = dataclasses.replace(config, max_episode_steps=200 if config.size >= 8 else 100)
  return dataclasses.replace(config, policy_maps=min(config.policy_maps, config.num_maps))


def algorithms_of(config: RandomMapsConfig) -> list[str]:
  names = [a for a in ALGORITHMS[:2] if a in config.algorithms]
  return names + (["mcts_with_policy"] if config.policy else [])


def sizes_for(config: RandomMapsConfig, algo: str) -> tuple[int, int, int, int]:
  """`(maps, seeds, episodes, log_every)` of one algorithm."""
  if algo == "mcts_with_policy":
    return (config.policy_maps, config.policy_seeds, config.policy_episodes,
            config.policy_log_every)
  return config.num_maps, config.seeds, config.episodes, config.log_every


def make_agent(algo: str, config: RandomMapsConfig, num_episodes: int):
  if algo == "q_learning":
    return agents.q_learning(alpha=config.alpha, gamma=config.gamma, num_episodes=num_episodes)
  if algo == "optimized_mcts":
    return optimized_mcts(c=config.c)
  return mcts_with_policy(c=config.c, num_simulations=config.policy_simulations)


# ------------------------------------------------------------------------------------------------
# Maps


def make_maps(key, num_maps: int, size: int, p: float, max_episode_steps: int):
  """`num_maps` random valid maps as one batched `FrozenLake` (leaves `[M, ...]`), their tiles
  `[M, size, size]` and exact optima `[M]`. `ValueError` if any draw is invalid."""
  tiles, valid = jax.vmap(lambda k: lakejax.random_map(k, size, p))(jax.random.split(key, num_maps))
  valid = np.asarray(valid)
  if not valid.all():
    raise ValueError(f"{int((~valid).sum())} of {num_maps} random maps found no path from start "
                     f"to goal within the attempts allowed; raise p (now {p})")
  base = lakejax.make("FrozenLake-v1", desc=maps_lib.tiles_to_desc(np.asarray(tiles[0])),
                      max_episode_steps=max_episode_steps)
  envs = jax.vmap(lambda t: base.replace(tiles=t))(tiles)
  optimum = np.asarray(jax.vmap(lambda e: lakejax.optimal_success(e).success)(envs), np.float64)
  return envs, np.asarray(tiles), optimum


def map_keys(key, map_indices, num_seeds: int) -> jax.Array:
  """`[maps, seeds, 2]` seed keys; map m's keys depend only on (key, m)."""
  return jax.vmap(lambda m: jax.random.split(jax.random.fold_in(key, m), num_seeds))(
      jnp.asarray(map_indices))


def _take(tree, idx):
  return jax.tree.map(lambda x: x[idx], tree)


# ------------------------------------------------------------------------------------------------
# Training over groups of maps (resumable)


def _identity_hash(identity: dict) -> str:
  return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def train_groups(algo: str, config: RandomMapsConfig, envs, key, progress: bool = True) -> dict:
  """Trains `algo` on its maps, `maps_per_group` maps per compiled call. Returns NumPy arrays
  `success [M, seeds, windows]`, `greedy_success [M, seeds, checkpoints]`, `env_steps
  [M, seeds]`, and `wall_time_s`, `compile_time_s`, `groups_run`, `groups_loaded`."""
  num_maps, num_seeds, num_episodes, log_every = sizes_for(config, algo)
  agent = make_agent(algo, config, num_episodes)
  group = min(config.maps_per_group, num_maps)
  starts = list(range(0, num_maps, group))
  folder = os.path.join(config.out, "groups", algo)
  identity = {"algo": algo, "config": json.loads(json.dumps({
      k: v for k, v in dataclasses.asdict(config).items()
      if k not in ("out", "progress", "resume", "quick", "profile_points")}))}

  def train_fn(batched_envs, keys):
    return run.train_on_maps(agent, batched_envs, keys, num_episodes, log_every=log_every)

  compiled, compile_s = None, 0.0
  parts, wall = [], 0.0
  ran = loaded = 0
  bar = tqdm.tqdm(total=len(starts), unit="group", disable=not progress, dynamic_ncols=True,
                  desc=f"{common.DISPLAY_NAMES[algo]}: {num_maps} maps x {num_seeds} seeds x "
                       f"{num_episodes:,} episodes")
  try:
    for g, start in enumerate(starts):
      path = os.path.join(folder, f"group_{g:03d}.npz")
      idx = np.arange(start, start + group)
      real = idx < num_maps
      idx = np.minimum(idx, num_maps - 1)  # the last group is padded with its last map
      group_identity = {**identity, "group": g, "maps": idx[real].tolist(),
                        "map_tiles": _identity_hash({"t": np.asarray(envs.tiles)[idx[real]].tolist()})}
      if config.resume and os.path.exists(path):
        arrays, meta = checkpoint.load_arrays(path)
        if meta.get("identity") != group_identity:
          raise ValueError(f"{path} was written for another configuration; use another --out "
                           "or --no-resume")
        parts.append(arrays)
        wall += float(meta.get("wall_time_s", 0.0))
        loaded += 1
        bar.update(1)
        continue
      batch = _take(envs, idx)
      keys = map_keys(key, idx, num_seeds)
      if compiled is None:
        t0 = time.perf_counter()
        compiled = jax.jit(train_fn).lower(batch, keys).compile()
        compile_s = time.perf_counter() - t0
      t0 = time.perf_counter()
      result = jax.block_until_ready(compiled(batch, keys))
      seconds = time.perf_counter() - t0
      wall += seconds
      arrays = {"success": np.asarray(result.success)[real],
                "greedy_success": np.asarray(result.greedy_success)[real],
                "episode_length": np.asarray(result.episode_length)[real],
                "env_steps": np.asarray(result.env_steps)[real]}
      checkpoint.save_arrays(path, arrays, {"identity": group_identity, "wall_time_s": seconds})
      parts.append(arrays)
      ran += 1
      bar.update(1)
  finally:
    bar.close()
  out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
  out.update(wall_time_s=wall, compile_time_s=compile_s, groups_run=ran, groups_loaded=loaded,
             num_episodes=num_episodes, log_every=log_every)
  return out


# ------------------------------------------------------------------------------------------------
# Analysis


def scores_of(trained: dict) -> dict[str, np.ndarray]:
  """Raw `[M, seeds]` scores: final success (last 10% of windows), last exact greedy success."""
  return {"final_success": stats.tail_mean(trained["success"], 0.1),
          "greedy_success": np.asarray(trained["greedy_success"], np.float64)[:, :, -1]}


def normalise(scores: np.ndarray, optimum: np.ndarray) -> np.ndarray:
  """`[M, seeds] / [M]` per map."""
  optimum = np.asarray(optimum, np.float64)
  if np.any(optimum <= 0):
    raise ValueError("every map must have a positive optimum to normalise by")
  return np.asarray(scores, np.float64) / optimum[:, None]


def performance_profile(normalised: np.ndarray, taus: np.ndarray) -> dict:
  """Fraction of runs with score >= tau, for each tau, with a 95% band resampling maps.

  Args:
    normalised: `[M, seeds]` normalised scores.
    taus: `[T]` thresholds.

  Returns:
    `tau`, `estimate`, `ci_low`, `ci_high` as lists `[T]`. Every map has the same number of
    seeds, so the mean over maps of each map's fraction is the fraction over all runs.
  """
  per_map = (np.asarray(normalised)[:, :, None] >= np.asarray(taus)[None, None, :]).mean(1)
  ci = stats.mean_ci(per_map)  # [T], maps resampled
  return {"tau": [float(t) for t in taus], "estimate": np.asarray(ci.estimate).tolist(),
          "ci_low": np.asarray(ci.low).tolist(), "ci_high": np.asarray(ci.high).tolist()}


def aggregate(normalised: np.ndarray) -> dict:
  """IQM and mean over all runs (runs resampled), mean over maps (maps resampled)."""
  runs = np.asarray(normalised, np.float64).reshape(-1)
  iqm = stats.iqm_ci(runs)
  return {
      "iqm": {"mean": float(iqm.estimate), "ci_low": float(iqm.low), "ci_high": float(iqm.high),
              "n": int(runs.size), "method": "bootstrap over runs"},
      "mean": {**common.interval_dict(runs), "method": "bootstrap over runs"},
      "mean_over_maps": {**common.interval_dict(np.asarray(normalised).mean(1)),
                         "method": "bootstrap over maps"},
      "median": float(np.median(runs)),
      "fraction_at_least_0.9": float(np.mean(runs >= 0.9)),
  }


def comparisons(normalised: dict[str, dict[str, np.ndarray]], num_maps: int) -> list[dict]:
  """P(X > Y) over runs for each pair of algorithms that ran on all `num_maps` maps."""
  names = [a for a in normalised if normalised[a]["greedy_success"].shape[0] == num_maps]
  out = []
  for i, x in enumerate(names):
    for y in names[i + 1:]:
      for metric in METRICS:
        poi = stats.probability_of_improvement(normalised[x][metric].reshape(-1),
                                               normalised[y][metric].reshape(-1))
        out.append({"x": x, "y": y, "metric": metric, "poi": float(poi.estimate),
                    "ci_low": float(poi.low), "ci_high": float(poi.high)})
  return out


# ------------------------------------------------------------------------------------------------
# Report


def build_report(summary: dict) -> str:
  cfg = summary["config"]
  opt = np.asarray(summary["maps"]["optimal_success"])
  lines = [
      "# Generalisation over random maps",
      "",
      f"{cfg['num_maps']} random {cfg['size']}x{cfg['size']} maps (tiles frozen with p = "
      f"{cfg['p']}, all valid), time limit {cfg['max_episode_steps']} steps, slippery. Exact "
      f"optimum per map: median {np.median(opt):.3f}, range [{opt.min():.3f}, {opt.max():.3f}]. "
      "Each run's final success (last 10% of episodes) and exact greedy-policy success are "
      "divided by its map's optimum. IQM = interquartile mean over all runs (maps x seeds) with "
      "a percentile-bootstrap 95% CI over runs; 'mean over maps' resamples maps, the uncertainty "
      "of performance on a new random map.",
      "",
      "| algorithm | maps x seeds x episodes | metric | IQM [95% CI] | mean [95% CI] | mean over "
      "maps [95% CI] | runs >= 0.9 | wall time (s) |",
      "|---|---|---|---|---|---|---|---|",
  ]
  for algo, block in summary["algorithms"].items():
    for metric in METRICS:
      a = block["aggregate"][metric]
      lines.append(
          f"| {common.DISPLAY_NAMES[algo]} | {block['num_maps']} x {block['num_seeds']} x "
          f"{block['num_episodes']:,} | {metric} | {ablate_c._ci(a['iqm'])} | "
          f"{ablate_c._ci(a['mean'])} | {ablate_c._ci(a['mean_over_maps'])} | "
          f"{a['fraction_at_least_0.9']:.3f} | {block['wall_time_s']:.1f} |")
  if summary["comparisons"]:
    lines += ["", "## Probability of improvement (normalised scores, over runs)", ""]
    for c in summary["comparisons"]:
      lines.append(f"- P({common.DISPLAY_NAMES[c['x']]} > {common.DISPLAY_NAMES[c['y']]}), "
                   f"{c['metric']}: {c['poi']:.3f} [{c['ci_low']:.3f}, {c['ci_high']:.3f}]")
  if "mcts_with_policy" in summary["algorithms"]:
    lines += ["", "MCTS with Policy ran in a small configuration only (its first maps, few seeds "
              "and episodes): compare it with the others on those terms."]
  lines += ["", "Figures: `performance_profile` (fraction of runs with normalised score >= tau, "
            "95% bands resampling maps), `aggregates` (IQM and means with CIs), `per_map` (each "
            "map's mean normalised greedy score against its optimum).", ""]
  return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# Figures


def make_figures(config: RandomMapsConfig, summary: dict, normalised: dict) -> list[str]:
  colors = plots.algorithm_colors(ALGORITHMS)
  label = lambda a, b: (f"{common.DISPLAY_NAMES[a]} ({b['num_maps']} maps x {b['num_seeds']} "
                        "seeds)")
  stems = []
  with plots._style():
    fig = plots._new_figure(plots.WIDE_FIGSIZE)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, metric in zip(axes, METRICS):
      for algo, block in summary["algorithms"].items():
        prof = block["profile"][metric]
        ax.plot(prof["tau"], prof["estimate"], color=colors[algo], label=label(algo, block))
        ax.fill_between(prof["tau"], prof["ci_low"], prof["ci_high"], color=colors[algo],
                        alpha=0.25, linewidth=0)
      ax.set_xlabel(f"tau ({METRIC_LABELS[metric]})")
      ax.set_title(f"runs with {METRIC_LABELS[metric]} >= tau")
      ax.set_xlim(0, 1)
      ax.set_ylim(0, 1.02)
    axes[0].set_ylabel("fraction of runs")
    axes[1].legend(frameon=False, loc="best")
    fig.suptitle(f"Performance profile over {config.num_maps} random {config.size}x{config.size} "
                 f"maps (p = {config.p}); bands: 95% bootstrap CI over maps", fontsize=8)
    stem = os.path.join(config.out, "performance_profile")
    plots.save_figure(fig, stem)
    stems.append(stem)

    fig = plots._new_figure(plots.WIDE_FIGSIZE)
    axes = fig.subplots(1, 3, sharey=True)
    names = list(summary["algorithms"])
    for ax, (key, title) in zip(axes, (("iqm", "IQM over runs"), ("mean", "mean over runs"),
                                       ("mean_over_maps", "mean over maps"))):
      for j, metric in enumerate(METRICS):
        for i, algo in enumerate(names):
          a = summary["algorithms"][algo]["aggregate"][metric][key]
          y = i + (0.15 if j == 0 else -0.15)
          ax.errorbar([a["mean"]], [y], xerr=[[a["mean"] - a["ci_low"]], [a["ci_high"] - a["mean"]]],
                      fmt="o" if j == 0 else "s", color=colors[algo], markersize=3, capsize=2,
                      mfc=colors[algo] if j == 0 else "white")
      ax.set_title(title)
      ax.set_xlim(0, 1.05)
      ax.set_xlabel("normalised score")
    axes[0].set_yticks(range(len(names)), [common.DISPLAY_NAMES[a] for a in names])
    proxies = [Line2D([], [], marker="o", color="0.3", linestyle="none", markersize=3),
               Line2D([], [], marker="s", color="0.3", mfc="white", linestyle="none", markersize=3)]
    axes[-1].legend(proxies, [METRIC_LABELS[m] for m in METRICS], frameon=False, loc="best",
                    fontsize=6)
    fig.suptitle("Aggregate normalised scores with 95% bootstrap CIs (circles: final success, "
                 "squares: exact greedy)", fontsize=8)
    stem = os.path.join(config.out, "aggregates")
    plots.save_figure(fig, stem)
    stems.append(stem)

    fig = plots._new_figure(plots.COLUMN_FIGSIZE)
    ax = fig.add_subplot()
    optimum = np.asarray(summary["maps"]["optimal_success"])
    for algo, block in summary["algorithms"].items():
      per_map = normalised[algo]["greedy_success"].mean(1)
      ax.scatter(optimum[:per_map.shape[0]], per_map, s=6, color=colors[algo], alpha=0.7,
                 linewidths=0, label=common.DISPLAY_NAMES[algo])
    ax.set_xlabel("map's exact optimum (success probability)")
    ax.set_ylabel("mean exact greedy success / optimum")
    ax.set_title(f"Per map (mean over seeds), {config.num_maps} maps")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.legend(frameon=False, loc="best")
    stem = os.path.join(config.out, "per_map")
    plots.save_figure(fig, stem)
    stems.append(stem)
  return stems


# ------------------------------------------------------------------------------------------------


def main(argv=None) -> dict:
  config = resolve(common.parse_config(RandomMapsConfig, argv, __doc__))
  os.makedirs(config.out, exist_ok=True)
  key = jax.random.PRNGKey(config.seed)
  envs, tiles, optimum = make_maps(jax.random.fold_in(key, 0), config.num_maps, config.size,
                                   config.p, config.max_episode_steps)
  names = algorithms_of(config)
  print(f"lakejax random maps -> {config.out}: {config.num_maps} random {config.size}x"
        f"{config.size} maps (p = {config.p}, all valid; optimum median {np.median(optimum):.3f}); "
        + "; ".join(f"{common.DISPLAY_NAMES[a]} {sizes_for(config, a)[0]} maps x "
                    f"{sizes_for(config, a)[1]} seeds x {sizes_for(config, a)[2]:,} episodes"
                    for a in names), flush=True)
  taus = np.linspace(0.0, 1.0, config.profile_points)
  summary = {
      "config": dataclasses.asdict(config), "versions": common.versions(),
      "maps": {"desc": [maps_lib.tiles_to_desc(t) for t in tiles],
               "optimal_success": optimum.tolist(),
               "env": {k: v for k, v in run.env_config(_take(envs, 0)).items() if k != "desc"}},
      "algorithms": {},
  }
  trained_all, normalised = {}, {}
  for algo in names:
    trained = train_groups(algo, config, _take(envs, slice(0, sizes_for(config, algo)[0])),
                           jax.random.fold_in(key, 1), progress=config.progress)
    trained_all[algo] = trained
    m = trained["success"].shape[0]
    norm = {k: normalise(v, optimum[:m]) for k, v in scores_of(trained).items()}
    normalised[algo] = norm
    env_steps = int(np.asarray(trained["env_steps"], np.int64).sum())
    block = {
        "num_maps": int(m), "num_seeds": int(trained["success"].shape[1]),
        "num_episodes": int(trained["num_episodes"]),
        "aggregate": {k: aggregate(v) for k, v in norm.items()},
        "profile": {k: performance_profile(v, taus) for k, v in norm.items()},
        "per_map_mean": {k: v.mean(1).tolist() for k, v in norm.items()},
        "wall_time_s": float(trained["wall_time_s"]),
        "compile_time_s": float(trained["compile_time_s"]),
        "groups_run": int(trained["groups_run"]), "groups_loaded": int(trained["groups_loaded"]),
        "env_steps": env_steps,
    }
    summary["algorithms"][algo] = block
    a = block["aggregate"]["greedy_success"]["iqm"]
    print(f"  {common.DISPLAY_NAMES[algo]}: IQM greedy / optimum {ablate_c._ci(a)}; "
          f"{block['wall_time_s']:.1f} s run + {block['compile_time_s']:.1f} s compile "
          f"({block['groups_run']} groups run, {block['groups_loaded']} loaded)", flush=True)
  summary["comparisons"] = comparisons(normalised, config.num_maps)

  arrays = {"optimal_success": optimum, "tiles": tiles}
  for algo, trained in trained_all.items():
    for field in ("success", "greedy_success", "episode_length", "env_steps"):
      arrays[f"{algo}/{field}"] = trained[field]  # [maps, seeds, ...]
  checkpoint.save_arrays(os.path.join(config.out, "curves.npz"), arrays)
  make_figures(config, summary, normalised)
  common.write_summary_and_report(config.out, summary, build_report(summary))
  return summary


if __name__ == "__main__":
  main()
