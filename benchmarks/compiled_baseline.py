"""lakejax against a plain compiled loop over seeds (numba `prange`), side by side in one run.

    python -m benchmarks.compiled_baseline            # the side-by-side table (a few minutes)
    python -m benchmarks.compiled_baseline --quick    # smoke: small workload, seconds
    make bench                                        # the same table, after the other benchmarks

The skeptical reader's question: would the obvious compiled loop, one seed per iteration of a
`prange` over seeds, be faster than lakejax's vmapped `jit`? This file writes that loop for the
three paper agents with numba (the `bench` extra) and times both sides on the same workload:

* Q-learning and Optimized MCTS: `--seeds` seeds x `--episodes` episodes on 4x4 and 8x8,
  real env-steps/s.
* MCTS with Policy: `--policy-seeds` seeds x `--policy-episodes` episodes on 4x4 with
  `--simulations` simulations per move, simulated (model) steps/s.

Each arm runs in its own subprocess, pinned to its cores (`benchmarks.pin`): numba with 1 thread
on one core against lakejax with 1 CPU device on one core, then numba with 2 threads against lakejax
with 2 CPU devices (the seed axis split by `run_experiment`), both on both cores. Compile time
is excluded on both sides (numba compiles on a tiny warm-up call first; lakejax's
`run_experiment` reports compile and run time apart).

The loops make lakejax's choices, step for step (the plain Python references in
`lakejax.plain_loops` are the spec): the same FrozenLake dynamics (slip to either side with
probability `(1 - success_rate) / 2`, uniform start tile, holes and goals terminal, truncation at
the time limit), the same epsilon schedule, tie-breaking uniformly at random, the same UCT
formula, untried actions first, the same backups. They do not use the same random numbers (a
per-seed splitmix64 generator, the cheapest good one), so agreement is statistical: each arm's
final exact greedy success (`lakejax.solve.evaluate_policy` of the final tables) and its success
rate over the last tenth of the episodes, mean over seeds with a 95% CI, must agree within the
CIs; the table prints both and flags a disagreement.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

from benchmarks import compiled_loops
from benchmarks.compiled_loops import ENV_IDS
from benchmarks.pin import pin_to_cores

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # where `-m benchmarks` runs

# ------------------------------------------------------------------------------------------------
# The arms (each run in its own pinned subprocess).


def run_lakejax(args):
  import jax

  import lakejax
  from lakejax import agents

  env = lakejax.make(ENV_IDS[args.map])
  episodes = args.episodes
  if args.agent == "q_learning":
    agent = agents.q_learning(num_episodes=episodes)
  elif args.agent == "optimized_mcts":
    agent = agents.optimized_mcts()
  else:
    agent = agents.mcts_with_policy(num_simulations=args.simulations)
  log_every = episodes if args.agent == "mcts_with_policy" else max(1, episodes // 10)
  keys = jax.random.split(jax.random.PRNGKey(args.base_seed), args.seeds)
  result, timing = lakejax.run_experiment(agent, env, keys, episodes, log_every=log_every,
                                          eval_every=episodes, chunk_episodes=episodes,
                                          progress=False)
  steps = int(np.asarray(result.env_steps, np.int64).sum())
  model = steps
  if args.agent == "mcts_with_policy":
    model = int(np.asarray(result.agent_state.model_steps, np.int64).sum())
  return dict(run_s=timing.run_s, compile_s=timing.compile_s, steps=steps, model_steps=model,
              last_success=np.asarray(result.success[:, -1], np.float64).tolist(),
              greedy_success=np.asarray(result.greedy_success[:, -1], np.float64).tolist(),
              devices=len(jax.devices()))


def arm_main(args):
  if args.src:
    # Time the lakejax package exported in `args.src` (another commit) instead of this checkout's
    # (an editable install's finder would otherwise win over sys.path).
    sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
    sys.path.insert(0, os.path.abspath(args.src))
  cores = pin_to_cores(args.cores)
  if args.part == "lakejax":
    import lakejax  # this checkout's, or the one in args.src

    if not hasattr(lakejax, "use_cpu_devices"):
      raise SystemExit(f"--compare-src {args.src}: its lakejax has no use_cpu_devices")
    lakejax.use_cpu_devices(args.cores)
    out = run_lakejax(args)
  else:
    out = compiled_loops.run_numba(args)
  out.update(part=args.part, cores=args.cores, pinned=cores, agent=args.agent, map=args.map,
             seeds=args.seeds, episodes=args.episodes)
  print(json.dumps(out))


# ------------------------------------------------------------------------------------------------
# The orchestrator: every arm in a subprocess, one table.


def load():
  return os.getloadavg()[0]


def run_arm(part, cores, agent, map_name, seeds, episodes, simulations, base_seed, extra_env=None,
            src=None):
  cmd = [sys.executable, "-m", "benchmarks.compiled_baseline", "--part", part,
         "--cores", str(cores), "--agent", agent, "--map", map_name, "--seeds", str(seeds),
         "--episodes", str(episodes),
         "--simulations", str(simulations), "--base-seed", str(base_seed)]
  if src:
    cmd += ["--src", os.path.abspath(src)]
  env = dict(os.environ)
  env.update(extra_env or {})
  before = load()
  proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
  if proc.returncode:
    sys.stderr.write(proc.stderr)
    raise SystemExit(f"arm failed: {' '.join(cmd)}")
  out = json.loads(proc.stdout.strip().splitlines()[-1])
  out["load"] = (before, load())
  return out


def mean_ci(x):
  x = np.asarray(x, np.float64)
  return x.mean(), 1.96 * x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else 0.0


def agree(a, b):
  """Means of `a` and `b` within the 95% CI of their difference."""
  (ma, ca), (mb, cb) = mean_ci(a), mean_ci(b)
  return abs(ma - mb) <= np.hypot(ca, cb)


def workloads(args):
  rows = []
  for agent in args.agents:
    if agent == "mcts_with_policy":
      rows.append((agent, "4x4", args.policy_seeds, args.policy_episodes))
      continue
    for map_name in args.maps:
      rows.append((agent, map_name, args.seeds, args.episodes))
  return rows


def orchestrate(args):
  import platform

  print(f"# compiled_baseline: numba {getattr(compiled_loops.numba, '__version__', 'missing')}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"loadavg before {load():.2f}")
  results = []
  for agent, map_name, seeds, episodes in workloads(args):
    for cores in args.cores:
      row = {}
      for part in ("numba", "lakejax"):
        row[part] = run_arm(part, cores, agent, map_name, seeds, episodes, args.simulations,
                            args.base_seed)
      if args.compare_src:
        row["other"] = run_arm("lakejax", cores, agent, map_name, seeds, episodes,
                               args.simulations, args.base_seed, src=args.compare_src)
      results.append(row)
      print_row(row, flush=True)
      if args.compare_src:
        print_row({"numba": row["numba"], "lakejax": dict(row["other"], agent="  (compare-src)")},
                  flush=True)
  if args.json:
    with open(args.json, "w") as f:
      json.dump(results, f, indent=1)
  print_summary(results)
  return results


HEADER = (f"{'agent':17s} {'map':4s} {'cores':>5s} {'numba steps/s':>14s} "
          f"{'lakejax steps/s':>16s} {'ratio':>6s}  {'greedy success numba | lakejax':>32s}  "
          f"{'last-10% success':>22s}  load")


def print_row(row, flush=False):
  nb, lj = row["numba"], row["lakejax"]
  rate = lambda r: r["model_steps"] / r["run_s"]
  g = [mean_ci(r["greedy_success"]) for r in (nb, lj)]
  w = [mean_ci(r["last_success"]) for r in (nb, lj)]
  ok = agree(nb["greedy_success"], lj["greedy_success"]) and agree(nb["last_success"],
                                                                    lj["last_success"])
  if not getattr(print_row, "header", False):
    print(HEADER)
    print_row.header = True
  loads = max(nb["load"] + lj["load"])
  label = lj["agent"] if lj["agent"].startswith(" ") else nb["agent"]
  print(f"{label:17s} {nb['map']:4s} {nb['cores']:5d} {rate(nb):14.3e} {rate(lj):16.3e} "
        f"{rate(lj) / rate(nb):6.2f}  {g[0][0]:.3f}+-{g[0][1]:.3f} | {g[1][0]:.3f}+-{g[1][1]:.3f}"
        f"{'' if ok else ' DISAGREE'}  {w[0][0]:.3f} | {w[1][0]:.3f}  {loads:.1f}",
        flush=flush)


def print_summary(results):
  print("ratio = lakejax / numba on the same cores (>= 1: lakejax at least as fast); "
        "steps/s = real env-steps/s (simulated steps/s for mcts_with_policy); "
        "compile excluded on both sides; load = highest 1-min loadavg seen around the pair")


def parse_args(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--quick", action="store_true", help="smoke: a small workload")
  parser.add_argument("--seeds", type=int, default=1000)
  parser.add_argument("--episodes", type=int, default=2000)
  parser.add_argument("--policy-seeds", type=int, default=1000)
  parser.add_argument("--policy-episodes", type=int, default=1)
  parser.add_argument("--simulations", type=int, default=32)
  parser.add_argument("--maps", nargs="+", default=["4x4", "8x8"], choices=["4x4", "8x8"])
  parser.add_argument("--agents", nargs="+",
                      default=["q_learning", "optimized_mcts", "mcts_with_policy"],
                      choices=["q_learning", "optimized_mcts", "mcts_with_policy"])
  parser.add_argument("--cores", type=int, nargs="+", default=[1, 2])
  parser.add_argument("--base-seed", type=int, default=0)
  parser.add_argument("--json", help="also write every arm's measurements here")
  parser.add_argument("--compare-src", help="also time the lakejax package in this folder (e.g. "
                      "`git archive OTHER lakejax | tar -x -C DIR`), in the same run: a third "
                      "row per workload, so two commits' ratios come from one run")
  parser.add_argument("--src", help=argparse.SUPPRESS)
  # One arm (internal: the orchestrator runs each in a subprocess).
  parser.add_argument("--part", choices=["numba", "lakejax"], help=argparse.SUPPRESS)
  parser.add_argument("--agent", help=argparse.SUPPRESS)
  parser.add_argument("--map", help=argparse.SUPPRESS)
  args = parser.parse_args(argv)
  if args.quick:
    args.seeds, args.episodes = 200, 200
    args.policy_seeds, args.policy_episodes, args.simulations = 100, 1, 8
  if args.part and args.episodes % 10 and args.agent != "mcts_with_policy":
    parser.error("--episodes must be a multiple of 10")
  if args.part:
    args.cores = args.cores[0]
  return args


def main(argv=None):
  args = parse_args(argv)
  if args.part:
    return arm_main(args)
  return orchestrate(args)


if __name__ == "__main__":
  main()
