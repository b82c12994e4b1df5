"""Training throughput of each agent against a plain Python + gymnasium loop of the same algorithm.

    python -m benchmarks.train_throughput                  # 1000 seeds, one device (one core)
    python -m benchmarks.train_throughput --devices 2      # the seed axis split over 2 CPU devices

For each agent: env-steps/s and episodes/s of `lakejax.run_experiment` at `--seeds` seeds on 4x4
(compile time excluded and printed apart), the same figures for the plain loop in
`tests/reference_*.py` run for about `--baseline-seconds`, and the ratio. For MCTS with Policy
the figure of merit is simulated (model) steps per second. The exploration agents (`ucb_q_learning`,
`psrl`, `ucbvi`; `--agents`) have no plain loop here: their rows give env-steps/s and, for the
two that plan at each episode start, the measured cost of that DP per episode (`begin_episode`
on `runner.NUM_BEGIN_SLOTS` slots at once, divided by their number). `--regret` runs with exact
regret recording on. With Q-learning among the agents, a last row measures what the decision
gaps cost (`runner.train_timed` with `decision_gaps` on and off, `--gap-repeats` alternating
runs of each, `--seeds` seeds x `--gap-episodes` episodes; the median run times and the overhead,
which should stay under 5%).
"""

from __future__ import annotations

import argparse
import time

import lakejax
from benchmarks.pin import pin_to_cores


def parse_args(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--seeds", type=int, default=1000)
  parser.add_argument("--episodes", type=int, default=5000, help="episodes per seed")
  parser.add_argument("--policy-seeds", type=int, default=1000)
  parser.add_argument("--policy-episodes", type=int, default=10)
  parser.add_argument("--simulations", type=int, default=100)
  parser.add_argument("--devices", type=int, default=1, help="CPU devices to shard seeds over")
  parser.add_argument("--baseline-seconds", type=float, default=3.0)
  parser.add_argument("--no-pin", action="store_true",
                      help="do not pin the process to --devices cores (see benchmarks.pin)")
  parser.add_argument("--agents", nargs="+",
                      default=["q_learning", "optimized_mcts", "mcts_with_policy"],
                      choices=["q_learning", "optimized_mcts", "mcts_with_policy",
                               "ucb_q_learning", "psrl", "ucbvi"])
  parser.add_argument("--explore-episodes", type=int, default=200,
                      help="episodes per seed for ucb_q_learning, psrl and ucbvi")
  parser.add_argument("--regret", action="store_true", help="record exact regret (slower)")
  parser.add_argument("--gap-episodes", type=int, default=2000,
                      help="episodes per seed of the decision-gap cost row")
  parser.add_argument("--gap-repeats", type=int, default=3,
                      help="alternating timed runs with the decision gaps on and off")
  args = parser.parse_args(argv)
  for name in ("seeds", "episodes", "policy_seeds", "policy_episodes", "simulations", "devices",
               "gap_episodes", "gap_repeats"):
    if getattr(args, name) < 1:
      parser.error(f"--{name.replace('_', '-')} must be >= 1")
  return args


def main(argv=None):
  args = parse_args(argv)
  lakejax.use_cpu_devices(args.devices)
  cores = None if args.no_pin else pin_to_cores(args.devices)
  import jax
  import numpy as np

  from lakejax import agents
  from lakejax import plain_loops as reference_loops
  reference_mcts_with_policy = reference_loops

  env = lakejax.make("FrozenLake-v1")
  print(f"devices: {jax.devices()}; pinned to cores {cores}" if cores else
        f"devices: {jax.devices()}; not pinned")
  rows = []
  for name in args.agents:
    if name in ("ucb_q_learning", "psrl", "ucbvi"):
      rows.append(exploration_row(name, args, env))
      continue
    if name == "mcts_with_policy":
      seeds, episodes = args.policy_seeds, args.policy_episodes
      agent = agents.mcts_with_policy(num_simulations=args.simulations)
      log_every = episodes
    else:
      seeds, episodes = args.seeds, args.episodes
      agent = (agents.q_learning(num_episodes=episodes) if name == "q_learning"
               else agents.optimized_mcts())
      log_every = 100
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    result, timing = lakejax.run_experiment(agent, env, keys, episodes, log_every=log_every,
                                            chunk_episodes=episodes, progress=False)
    steps = float(np.asarray(result.env_steps, np.int64).sum())
    jax_rate = steps / timing.run_s
    model_rate = None
    if name == "mcts_with_policy":
      model_steps = float(np.asarray(result.agent_state.model_steps, np.float64).sum())
      model_rate = model_steps / timing.run_s

    # The plain loop, one seed, doubled until it has run for the time budget.
    if name == "q_learning":
      plain = lambda n: reference_loops.q_learning_numpy(n, seed=0)
    elif name == "optimized_mcts":
      plain = lambda n: reference_loops.optimized_mcts_numpy(n, seed=0)
    else:
      plain = lambda n: reference_mcts_with_policy.run_reference(
          n, seed=0, num_simulations=args.simulations)
    n, elapsed, out = 1, 0.0, None
    while elapsed < args.baseline_seconds:
      t0 = time.perf_counter()
      out = plain(n)
      elapsed = time.perf_counter() - t0
      n *= 2
    n //= 2
    if name == "mcts_with_policy":
      plain_steps = float(out["length"].sum())
      plain_model = float(out["model_steps"])
    else:
      plain_steps = float(np.asarray(out.length, np.float64).sum())
      plain_model = None
    plain_rate = plain_steps / elapsed
    row = {"agent": name, "seeds": seeds, "episodes": episodes, "compile_s": timing.compile_s,
           "run_s": timing.run_s, "env_steps_per_s": jax_rate,
           "episodes_per_s": seeds * episodes / timing.run_s,
           "plain_env_steps_per_s": plain_rate, "plain_episodes_per_s": n / elapsed,
           "ratio": jax_rate / plain_rate}
    if model_rate is not None:
      row["model_steps_per_s"] = model_rate
      row["plain_model_steps_per_s"] = plain_model / elapsed
      row["ratio"] = model_rate / row["plain_model_steps_per_s"]
    rows.append(row)
    extra = ""
    if model_rate is not None:
      extra = (f", simulation steps/s {model_rate:.3g} "
               f"vs plain {row['plain_model_steps_per_s']:.3g}")
    print(f"{name:18s} {seeds} seeds x {episodes} episodes: {jax_rate:.3g} env-steps/s, "
          f"{row['episodes_per_s']:.3g} episodes/s (compile {timing.compile_s:.1f} s, run "
          f"{timing.run_s:.1f} s); plain loop {plain_rate:.3g} env-steps/s, "
          f"{row['plain_episodes_per_s']:.3g} episodes/s{extra}; ratio {row['ratio']:.0f}x",
          flush=True)
  if "q_learning" in args.agents:
    rows.append(gap_cost_row(args, env))
  return rows


def gap_cost_row(args, env):
  """Q-learning's run time with the decision gaps on against off, alternating runs."""
  import jax
  import numpy as np

  from lakejax import agents

  episodes = args.gap_episodes
  agent = agents.q_learning(num_episodes=episodes)
  keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
  times = {True: [], False: []}
  for _ in range(args.gap_repeats):
    for gaps in (True, False):
      _, timing = lakejax.train_timed(agent, env, keys, episodes, log_every=100,
                                      decision_gaps=gaps)
      times[gaps].append(timing.run_s)
  on, off = float(np.median(times[True])), float(np.median(times[False]))
  row = {"agent": "q_learning decision gaps", "seeds": args.seeds, "episodes": episodes,
         "run_s_gaps_on": on, "run_s_gaps_off": off, "overhead": on / off - 1.0,
         "repeats": args.gap_repeats}
  print(f"{'decision gaps':18s} q_learning {args.seeds} seeds x {episodes} episodes: median run "
        f"{on:.2f} s with gaps, {off:.2f} s without ({args.gap_repeats} alternating runs "
        f"each): overhead {100 * row['overhead']:+.1f}%", flush=True)
  return row


def exploration_row(name, args, env):
  import jax
  import numpy as np

  import lakejax
  from lakejax import agents
  from lakejax import runner

  agent = getattr(agents, name)()
  keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
  episodes = args.explore_episodes
  result, timing = lakejax.run_experiment(agent, env, keys, episodes, log_every=episodes,
                                          chunk_episodes=episodes, progress=False,
                                          regret=args.regret)
  steps = float(np.asarray(result.env_steps, np.int64).sum())
  row = {"agent": name, "seeds": args.seeds, "episodes": episodes, "regret": args.regret,
         "compile_s": timing.compile_s, "run_s": timing.run_s,
         "env_steps_per_s": steps / timing.run_s,
         "episodes_per_s": args.seeds * episodes / timing.run_s}
  extra = ""
  if agent.begin_episode is not None:
    k = runner.NUM_BEGIN_SLOTS
    states = runner.init_states(agent, env, keys[:k])
    begin = jax.jit(jax.vmap(agent.begin_episode))
    jax.block_until_ready(begin(states, keys[:k]))
    reps = 50
    t0 = time.perf_counter()
    for _ in range(reps):
      out = begin(states, keys[:k])
    jax.block_until_ready(out)
    row["dp_us_per_episode"] = (time.perf_counter() - t0) / reps / k * 1e6
    extra = f"; episode-start DP {row['dp_us_per_episode']:.0f} us per episode ({k} at once)"
  regret = " (regret on)" if args.regret else ""
  print(f"{name:18s} {args.seeds} seeds x {episodes} episodes{regret}: "
        f"{row['env_steps_per_s']:.3g} env-steps/s, {row['episodes_per_s']:.3g} episodes/s "
        f"(compile {timing.compile_s:.1f} s, run {timing.run_s:.1f} s){extra}", flush=True)
  return row


if __name__ == "__main__":
  main()
