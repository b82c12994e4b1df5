"""Reproduces "Optimized MCTS for Enhanced Decision Making in the FrozenLake Environment".

Runs Q-learning, Optimized MCTS and MCTS with Policy on slippery FrozenLake with the paper's
protocol over many seeds, and writes figures, `summary.json`, `curves.npz` and `REPORT.md`
(the paper's claims beside our measurements with 95% CIs and verdicts) to `--out`.

    python experiments/paper.py               # the full run (make paper), about 10 minutes
    python experiments/paper.py --quick       # a smoke run in under a minute
"""

from __future__ import annotations

import dataclasses
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _cpu  # noqa: E402,F401  (before JAX: one CPU device per core)

import jax  # noqa: E402
import numpy as np

import common  # noqa: E402
import lakejax  # noqa: E402
from lakejax import agents  # noqa: E402
from lakejax import plots  # noqa: E402
from lakejax import run  # noqa: E402
from lakejax import solve  # noqa: E402
from lakejax import stats  # noqa: E402

ALGORITHMS = ("q_learning", "optimized_mcts", "mcts_with_policy")


@dataclasses.dataclass(frozen=True)
class PaperConfig:
  """The paper's protocol; every field is a CLI flag (`--seeds 100`, `--no-progress`, ...)."""

  out: str = dataclasses.field(default="results/paper", metadata={"help": "output folder"})
  seeds: int = dataclasses.field(default=1000, metadata={
      "help": "seeds for Q-learning and Optimized MCTS"})
  episodes: int = dataclasses.field(default=100_000, metadata={"help": "episodes per seed"})
  policy_seeds: int = dataclasses.field(default=64, metadata={
      "help": "seeds for MCTS with Policy (it plans num_simulations rollouts per real step)"})
  policy_episodes: int = dataclasses.field(default=100, metadata={
      "help": "episodes per seed for MCTS with Policy"})
  map_name: str = dataclasses.field(default="4x4", metadata={"help": "4x4 or 8x8"})
  c: float = dataclasses.field(default=1.4, metadata={"help": "UCT exploration constant"})
  simulations: int = dataclasses.field(default=100, metadata={"help": "simulations per move"})
  alpha: float = dataclasses.field(default=0.1, metadata={"help": "Q-learning step size"})
  gamma: float = dataclasses.field(default=0.99, metadata={"help": "Q-learning discount"})
  log_every: int = dataclasses.field(default=100, metadata={"help": "episodes per window"})
  policy_log_every: int = dataclasses.field(default=10, metadata={
      "help": "episodes per window for MCTS with Policy"})
  smooth_windows: int = dataclasses.field(default=10, metadata={
      "help": "windows in the trailing moving average of the curves"})
  seed: int = dataclasses.field(default=0, metadata={"help": "root PRNG seed"})
  algorithms: tuple[str, ...] = dataclasses.field(default=ALGORITHMS, metadata={
      "help": "which algorithms to run"})
  baseline_seconds: float = dataclasses.field(default=3.0, metadata={
      "help": "seconds to time each plain NumPy + gymnasium loop for the timing table"})
  resume: bool = dataclasses.field(default=True, metadata={
      "help": "continue from checkpoints in OUT/checkpoints (refused if the config differs)"})
  progress: bool = dataclasses.field(default=True, metadata={"help": "progress bars"})
  quick: bool = dataclasses.field(default=False, metadata={
      "help": "smoke run: few seeds and episodes (under a minute)"})


QUICK = dict(seeds=16, episodes=1_000, policy_seeds=4, policy_episodes=20, simulations=10,
             baseline_seconds=0.2)


def resolve(config: PaperConfig) -> PaperConfig:
  """Applies `--quick` and validates every field before anything compiles."""
  if config.quick:
    config = dataclasses.replace(config, **{k: v for k, v in QUICK.items()
                                            if getattr(config, k) == PaperConfig.__dataclass_fields__[k].default})
  for name in ("seeds", "episodes", "policy_seeds", "policy_episodes", "simulations", "log_every",
               "policy_log_every",
               "smooth_windows"):
    common.check_positive_int(name, getattr(config, name))
  if config.map_name not in lakejax.MAPS:
    raise ValueError(f"map_name must be one of {sorted(lakejax.MAPS)}, got {config.map_name!r}")
  unknown = sorted(set(config.algorithms) - set(ALGORITHMS))
  if unknown or not config.algorithms:
    raise ValueError(f"algorithms must be a non-empty subset of {list(ALGORITHMS)}, got {unknown}")
  for name, episodes, every in (("episodes", config.episodes, "log_every"),
                                ("policy_episodes", config.policy_episodes, "policy_log_every")):
    if episodes % getattr(config, every):
      raise ValueError(f"{name} ({episodes}) must be a multiple of {every} "
                       f"({getattr(config, every)})")
  if not config.c >= 0 or not np.isfinite(config.c):
    raise ValueError(f"c must be a finite number >= 0, got {config.c!r}")
  if not config.baseline_seconds > 0:
    raise ValueError(f"baseline_seconds must be > 0, got {config.baseline_seconds!r}")
  return config


def log_every_of(name: str, config: PaperConfig) -> int:
  return config.policy_log_every if name == "mcts_with_policy" else config.log_every


def make_agent(name: str, config: PaperConfig, num_episodes: int) -> agents.Agent:
  if name == "q_learning":
    return agents.q_learning(alpha=config.alpha, gamma=config.gamma, num_episodes=num_episodes)
  if name == "optimized_mcts":
    return agents.optimized_mcts(c=config.c)
  return agents.mcts_with_policy(c=config.c, num_simulations=config.simulations)


def plain_loop(name: str, config: PaperConfig):
  """One seed of the same algorithm as a plain NumPy + gymnasium loop (from tests/)."""
  ref = common.reference_module()
  if name == "q_learning":
    return lambda n: ref.q_learning_numpy(n, seed=0, alpha=config.alpha, gamma=config.gamma,
                                          map_name=config.map_name).length.sum()
  if name == "optimized_mcts":
    return lambda n: ref.optimized_mcts_numpy(n, seed=0, c=config.c,
                                              map_name=config.map_name).length.sum()
  policy_ref = common.reference_module("reference_mcts_with_policy")
  env_kwargs = {"map_name": config.map_name}
  return lambda n: policy_ref.run_reference(n, seed=0, c=config.c,
                                            num_simulations=config.simulations,
                                            env_kwargs=env_kwargs)["length"].sum()


def run_algorithm(name: str, config: PaperConfig, env, key):
  seeds = config.policy_seeds if name == "mcts_with_policy" else config.seeds
  episodes = config.policy_episodes if name == "mcts_with_policy" else config.episodes
  agent = make_agent(name, config, episodes)
  keys = jax.random.split(jax.random.fold_in(key, ALGORITHMS.index(name)), seeds)
  identity = {k: v for k, v in dataclasses.asdict(config).items()
              if k not in ("out", "progress", "resume", "baseline_seconds", "algorithms")}
  return run.run_experiment(
      agent, env, keys, episodes, log_every=log_every_of(name, config),
      checkpoint_path=os.path.join(config.out, "checkpoints", f"{name}.npz"),
      resume=config.resume, config=identity, progress=config.progress,
      description=common.DISPLAY_NAMES[name])


# ------------------------------------------------------------------------------------------------
# The report: the paper's claims beside our numbers.

# (algorithm, metric key in summary, the paper's value, how it is phrased)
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


def verdict(metric: str, claimed: float, measured: dict | None, optimum: float,
            reward_is_success: bool) -> tuple[str, str]:
  """`(verdict, reason)` for one claim. Verdicts: reproduced, not reproduced, not comparable.

  A claim is reproduced when our 95% CI intersects the claim's own precision: +-5 points for a
  quoted rate, +-25% for "about N" (steps, episodes). Impossible claims are not reproduced
  whatever we measure: under the default reward schedule an episode's return equals its
  success, and no policy beats the exact optimum within the time limit.
  """
  if measured is None:
    return "not comparable", "not run in this configuration"
  if metric == "wall_time_s":
    return "not comparable", ("different hardware, language and seed count; see the timing table "
                              "for our wall time and a plain loop timed on this machine")
  if metric == "average_reward" and reward_is_success and claimed > optimum:
    return "not reproduced", (f"impossible: average reward equals success rate under reward "
                              f"schedule (1, 0, 0), and {claimed} exceeds the exact optimum "
                              f"{optimum:.4f}")
  if metric in ("final_success", "average_reward") and claimed > optimum:
    return "not reproduced", f"impossible: {claimed} exceeds the exact optimum {optimum:.4f}"
  if metric == "episodes_to_plateau":
    low, high = measured.get("ci_low"), measured.get("ci_high")
    tol = APPROX_TOLERANCE * claimed
  else:
    low, high = measured["ci_low"], measured["ci_high"]
    tol = RATE_TOLERANCE if metric in ("final_success", "average_reward") else APPROX_TOLERANCE * claimed
  if low is None or high is None:
    return "not comparable", "the interval is unbounded (too few seeds reach the plateau)"
  if high >= claimed - tol and low <= claimed + tol:
    return "reproduced", f"95% CI [{low:.4g}, {high:.4g}] meets {claimed:g} +- {tol:.3g}"
  return "not reproduced", f"95% CI [{low:.4g}, {high:.4g}] misses {claimed:g} +- {tol:.3g}"


def _fmt_measured(metric: str, m: dict | None) -> str:
  if m is None:
    return "-"
  if metric == "wall_time_s":
    return f"{m:.1f} s (all seeds)"
  if metric == "episodes_to_plateau":
    med = m["median"]
    lo, hi = m["ci_low"], m["ci_high"]
    fmt = lambda v: "inf" if v is None else f"{v:,.0f}"
    return f"{fmt(med)} [{fmt(lo)}, {fmt(hi)}]"
  return f"{m['mean']:.4f} [{m['ci_low']:.4f}, {m['ci_high']:.4f}]"


def build_report(summary: dict) -> str:
  algos = summary["algorithms"]
  optimum = summary["optimal_success"]
  schedule = tuple(summary["env"]["reward_schedule"])
  reward_is_success = schedule == (1.0, 0.0, 0.0)
  cfg = summary["config"]
  lines = [
      "# Reproduction report: Optimized MCTS on FrozenLake",
      "",
      f"Slippery FrozenLake {cfg['map_name']}, time limit {summary['env']['max_episode_steps']} "
      f"steps, reward schedule {schedule}. Exact optimum (finite-horizon DP): "
      f"**{optimum:.6f}**; best stationary policy: {summary['best_stationary_success']:.6f}.",
      "",
      "Seeds and episodes: " + ", ".join(
          f"{common.DISPLAY_NAMES[a]} {v['num_seeds']} seeds x {v['num_episodes']:,} episodes"
          for a, v in algos.items()) + ". Intervals are 95% percentile-bootstrap CIs over seeds; "
      "'final' means the last 10% of episodes.",
      "",
      "## What the numbers imply",
      "",
  ]
  if reward_is_success:
    lines += [
        "- Under the reward schedule (1, 0, 0) an episode's return *is* its success (1 at the goal, "
        "0 otherwise), so 'average reward' and 'success rate' are the same number. The paper's "
        "pairs (0.8 reward vs 70% success; 0.4 vs 35%; 0.8 vs 60%) cannot all be right.",
    ]
  lines += [
      f"- No policy can reach the goal within the time limit with probability above the exact "
      f"optimum {optimum:.4f}, so any success rate or average reward above it is impossible.",
      "- Training-time success includes exploration; the exact success of each agent's greedy "
      "policy (no sampling noise) is reported beside it.",
      "",
      "## Claims",
      "",
      "| algorithm | paper claims | our measurement (95% CI) | verdict | reason |",
      "|---|---|---|---|---|",
  ]
  for algo, metric, claimed, phrase in CLAIMS:
    block = algos.get(algo)
    measured = None if block is None else block.get(metric)
    v, reason = verdict(metric, claimed, measured, optimum, reward_is_success)
    lines.append(f"| {common.DISPLAY_NAMES[algo]} | {phrase} | {_fmt_measured(metric, measured)} "
                 f"| {v} | {reason} |")
  lines += ["", "## Ranking", ""]
  for pair in summary.get("comparisons", []):
    lines.append(
        f"- P({common.DISPLAY_NAMES[pair['x']]} > {common.DISPLAY_NAMES[pair['y']]}) in final "
        f"success = {pair['poi']:.3f} [{pair['poi_low']:.3f}, {pair['poi_high']:.3f}]; difference "
        f"of means {pair['diff']:+.4f} [{pair['diff_low']:+.4f}, {pair['diff_high']:+.4f}].")
  lines += ["", "## Execution time", "",
            "| algorithm | paper, 100,000 episodes (s) | lakejax, all seeds (s) | lakejax per seed (s) "
            "| seeds x episodes | plain NumPy + gymnasium loop, extrapolated to the same episodes (s) |",
            "|---|---|---|---|---|---|"]
  for algo, v in algos.items():
    plain = v.get("plain_loop")
    plain_s = ("-" if plain is None else f"{plain['extrapolated_seconds']:.1f} (timed "
               f"{plain['episodes_timed']} episodes, {plain['steps_timed']:,} steps)")
    lines.append(f"| {common.DISPLAY_NAMES[algo]} | {common.PAPER_SECONDS[algo]:,.2f} | "
                 f"{v['wall_time_s']:.1f} (+{v['compile_time_s']:.1f} compile) | "
                 f"{v['time_per_seed_s']:.4f} | {v['num_seeds']} x {v['num_episodes']:,} | {plain_s} |")
  lines += ["", "The plain-loop column is an extrapolation, not a measurement: one seed of the same "
            "algorithm as a plain NumPy + gymnasium loop is timed for a few seconds, and its time "
            "per env step is multiplied by the env steps one lakejax seed took for the whole run. "
            "The paper's seconds come from other hardware.", ""]
  return "\n".join(lines)


def comparisons(summary_finals: dict[str, np.ndarray]) -> list[dict]:
  out = []
  names = [n for n in ALGORITHMS if n in summary_finals]
  for i, x in enumerate(names):
    for y in names[i + 1:]:
      poi = stats.probability_of_improvement(summary_finals[x], summary_finals[y])
      diff = stats.difference_ci(summary_finals[x], summary_finals[y])
      out.append({"x": x, "y": y, "poi": float(poi.estimate), "poi_low": float(poi.low),
                  "poi_high": float(poi.high), "diff": float(diff.estimate),
                  "diff_low": float(diff.low), "diff_high": float(diff.high)})
  return out


def main(argv=None) -> tuple[dict, dict]:
  """Runs the reproduction. Returns `(summary, {figure stem: Figure})`."""
  config = resolve(common.parse_config(PaperConfig, argv, __doc__))
  os.makedirs(config.out, exist_ok=True)
  env = lakejax.make("FrozenLake-v1", map_name=config.map_name, is_slippery=True)
  with solve.enable_x64():  # the ceilings in float64, to 6 digits
    env64 = lakejax.make("FrozenLake-v1", map_name=config.map_name, is_slippery=True)
    optimum = float(lakejax.optimal_success(env64).success)
    stationary_policy = lakejax.value_iteration(env64, 0.9999, 5000).policy
    stationary = float(lakejax.evaluate_policy(env64, stationary_policy).success)
  key = jax.random.PRNGKey(config.seed)
  print(f"lakejax paper reproduction -> {config.out}: {config.seeds} seeds x {config.episodes:,} "
        f"episodes (Q-learning, Optimized MCTS), {config.policy_seeds} seeds x "
        f"{config.policy_episodes:,} episodes (MCTS with Policy, {config.simulations} simulations "
        f"per move); exact optimum {optimum:.6f}", flush=True)

  results, blocks, finals = {}, {}, {}
  for name in ALGORITHMS:
    if name not in config.algorithms:
      continue
    result, timing = run_algorithm(name, config, env, key)
    results[name] = result
    block = common.summarize(result, timing, log_every_of(name, config), config.smooth_windows)
    target = config.policy_episodes if name == "mcts_with_policy" else config.episodes
    block["plain_loop"] = common.time_plain_loop(
        plain_loop(name, config), config.baseline_seconds, target,
        target_steps=float(np.mean(np.asarray(result.env_steps, np.float64))))
    blocks[name] = block
    finals[name] = stats.tail_mean(result.success, 0.1)
    print(f"  {common.DISPLAY_NAMES[name]}: final success {block['final_success']['mean']:.4f} "
          f"[{block['final_success']['ci_low']:.4f}, {block['final_success']['ci_high']:.4f}], "
          f"greedy {block['greedy_success']['mean']:.4f}, {timing.run_s:.1f} s run "
          f"+ {timing.compile_s:.1f} s compile", flush=True)

  summary = {
      "optimal_success": optimum, "best_stationary_success": stationary,
      "env": run.env_config(env), "config": dataclasses.asdict(config),
      "versions": common.versions(), "algorithms": blocks, "comparisons": comparisons(finals),
      "paper_seconds": common.PAPER_SECONDS,
  }
  common.save_curves(os.path.join(config.out, "curves.npz"), results)
  figures = make_figures(config, env, results, summary)
  common.write_summary_and_report(config.out, summary, build_report(summary))
  return summary, figures


def greedy_policies(name: str, config: PaperConfig, result) -> np.ndarray:
  """`[seeds, S]` greedy policies of the final agent states."""
  episodes = config.policy_episodes if name == "mcts_with_policy" else config.episodes
  agent = make_agent(name, config, episodes)
  return np.asarray(jax.vmap(agent.greedy_policy)(jax.tree.map(jax.numpy.asarray,
                                                                result.agent_state)))


def make_figures(config: PaperConfig, env, results: dict, summary: dict) -> dict:
  """The paper's three figures and four more; PNG and PDF each. Returns `{stem: Figure}`."""
  out = config.out
  optimum = summary["optimal_success"]
  label = lambda n: common.DISPLAY_NAMES[n]
  by = lambda field: {label(n): np.asarray(getattr(r, field)) for n, r in results.items()}
  # x positions per algorithm: episodes completed at the end of each window.
  windows = {label(n): log_every_of(n, config) * np.arange(1, np.asarray(r.success).shape[1] + 1)
             for n, r in results.items()}
  figures = {}
  stem = lambda name: os.path.join(out, name)
  figures["fig1_average_reward"] = plots.reward_curves(
      by("episode_return"), None, stem("fig1_average_reward"), checkpoints=windows,
      optimum=optimum, smooth_window=config.smooth_windows)
  figures["fig2_steps_per_episode"] = plots.steps_curves(
      by("episode_length"), None, stem("fig2_steps_per_episode"), checkpoints=windows,
      smooth_window=config.smooth_windows)
  figures["fig3_success_rate"] = plots.success_curves(
      by("success"), None, stem("fig3_success_rate"), checkpoints=windows, optimum=optimum,
      smooth_window=config.smooth_windows)
  checkpoints = {}
  for n, r in results.items():
    episodes = config.policy_episodes if n == "mcts_with_policy" else config.episodes
    num_checkpoints = np.asarray(r.greedy_success).shape[1]
    checkpoints[label(n)] = (episodes // num_checkpoints) * np.arange(1, num_checkpoints + 1)
  figures["fig4_greedy_success"] = plots.greedy_success_curves(
      by("greedy_success"), checkpoints, stem("fig4_greedy_success"), optimum=optimum)
  blocks = summary["algorithms"]
  figures["fig5_execution_time"] = plots.execution_times(
      {"lakejax, all seeds": {label(n): b["wall_time_s"] for n, b in blocks.items()},
       "lakejax, per seed": {label(n): b["time_per_seed_s"] for n, b in blocks.items()},
       "plain loop (extrapolated)": {label(n): b["plain_loop"]["extrapolated_seconds"]
                                     for n, b in blocks.items()}},
      stem("fig5_execution_time"))
  policies, values, notes = {}, {}, {}
  for n, r in results.items():
    modal, agreement = stats.modal_policy(greedy_policies(n, config, r))
    evaluation = lakejax.evaluate_policy(env, jax.numpy.asarray(modal))
    policies[label(n)] = modal
    values[label(n)] = np.asarray(evaluation.success_by_state)
    notes[label(n)] = (f"success {float(evaluation.success):.3f}, "
                       f"{100 * float(np.mean(agreement)):.0f}% agree")
  figures["fig6_policy_maps"] = plots.policy_maps(
      np.asarray(env.tiles), policies, values, stem("fig6_policy_maps"),
      value_label="exact success from state", annotations=notes,
      title="Most common greedy policy across seeds", vmin=0.0, vmax=1.0)
  finals = {label(n): stats.tail_mean(r.success, 0.1) for n, r in results.items()}
  figures["fig7_final_success_distribution"] = plots.final_success_distribution(
      finals, stem("fig7_final_success_distribution"), optimum=optimum)
  return figures


if __name__ == "__main__":
  main()
