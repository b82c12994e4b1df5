"""Planner throughput: mctx's searches and the THTS presets vs MCTS with Policy, one device.

    python -m benchmarks.planner_throughput                    # 1000 seeds, 32 simulations per move
    python -m benchmarks.planner_throughput --simulations 8 --episodes 2
    python -m benchmarks.planner_throughput --profile-only     # only the time-per-search table
    python -m benchmarks.planner_throughput --floor-only       # only the 8x8 time per move

Part 1, side by side at the same simulations per move: each agent runs `--seeds` seeds x
`--episodes` episodes of 4x4 through `lakejax.run_experiment` (compile time excluded and printed
apart), and the table gives model calls per second, real moves per second and model calls per
real move. Every agent counts in one currency (`agents.thts`): a model call is one read of the
model's row at (s, a), one per sampled step of MCTS with Policy (tree and rollout) and of mctx's
sampled searches, one per afterstate expansion of the stochastic search.

Part 2, where the time goes: one `update` (one search, then one real step) from `--seeds`
states (`jit(vmap(update))`, the states mid-episode), timed per call for each search at several
simulation counts, with exact leaves (tree work only) and with rollout leaves. mctx allocates
`[B, num_simulations + 1, A]` tree arrays per search and walks the tree from the root in every
simulation, so its cost per simulation grows with the simulation count.

Part 3, the floor of the THTS study's large grid: the wall time of one real move (`update`, one
search and one real step) of DP-UCT and MCTS with Policy on 8x8, `jit(vmap(update))` over
`--floor-seeds` seeds from fresh tables, timed over `--floor-moves` moves after the first (which
compiles), at each of `--floor-simulations`.
"""

from __future__ import annotations

import argparse
import time

import lakejax
from benchmarks.pin import pin_to_cores


def parse_args(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--seeds", type=int, default=1000)
  parser.add_argument("--episodes", type=int, default=1, help="episodes per seed")
  parser.add_argument("--simulations", type=int, default=32, help="simulations per real move")
  parser.add_argument("--leaf-value", default="rollout", choices=["rollout", "optimal", "learned"])
  parser.add_argument("--profile-simulations", type=int, nargs="+", default=[8, 32, 128])
  parser.add_argument("--profile-repeats", type=int, default=3)
  parser.add_argument("--profile-only", action="store_true")
  parser.add_argument("--no-profile", action="store_true")
  parser.add_argument("--floor-simulations", type=int, nargs="+", default=[128, 512])
  parser.add_argument("--floor-seeds", type=int, default=8)
  parser.add_argument("--floor-moves", type=int, default=10)
  parser.add_argument("--floor-only", action="store_true")
  parser.add_argument("--no-floor", action="store_true")
  parser.add_argument("--no-pin", action="store_true",
                      help="do not pin the process to one core (see benchmarks.pin)")
  args = parser.parse_args(argv)
  for name in ("seeds", "episodes", "simulations", "profile_repeats", "floor_seeds",
               "floor_moves"):
    if getattr(args, name) < 1:
      parser.error(f"--{name.replace('_', '-')} must be >= 1")
  for name in ("profile_simulations", "floor_simulations"):
    if min(getattr(args, name)) < 1:
      parser.error(f"--{name.replace('_', '-')} must be >= 1")
  if sum((args.profile_only, args.floor_only)) > 1:
    parser.error("--profile-only and --floor-only exclude each other")
  return args


def throughput_rows(args, env):
  import jax
  import numpy as np

  import lakejax
  from lakejax import agents

  keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
  arms = [("mcts_with_policy", agents.mcts_with_policy(num_simulations=args.simulations))]
  arms += [(f"mctx {search}", agents.mctx_planner(search, args.leaf_value,
                                                   num_simulations=args.simulations))
           for search in ("stochastic_muzero", "muzero", "gumbel_muzero")]
  # The THTS family on the same workload; its `model_steps` are model calls (one read of the
  # model at (s, a)), one per sampled step as MCTS with Policy counts them.
  arms += [(f"thts {name}", preset(num_simulations=args.simulations))
           for name, preset in agents.thts.PRESETS.items()]
  rows = []
  for name, agent in arms:
    result, timing = lakejax.run_experiment(agent, env, keys, args.episodes,
                                            log_every=args.episodes,
                                            chunk_episodes=args.episodes, progress=False)
    moves = float(np.asarray(result.env_steps, np.float64).sum())
    model = float(np.asarray(result.agent_state.model_steps, np.float64).sum())
    row = {"agent": name, "compile_s": timing.compile_s, "run_s": timing.run_s,
           "model_steps_per_s": model / timing.run_s, "moves_per_s": moves / timing.run_s,
           "model_steps_per_move": model / moves,
           "success": float(np.mean(result.success))}
    rows.append(row)
    print(f"{name:24s} {row['model_steps_per_s']:10.3g} sim-steps/s {row['moves_per_s']:9.3g} "
          f"moves/s {row['model_steps_per_move']:7.1f} sim-steps/move  success "
          f"{row['success']:.3f}  (compile {timing.compile_s:.1f} s, run {timing.run_s:.1f} s)",
          flush=True)
  return rows


def profile_rows(args, env):
  import jax
  import jax.numpy as jnp
  import numpy as np

  import lakejax
  from lakejax import env as env_lib

  # Start states spread over the live tiles and elapsed times, as mid-episode.
  terminal = np.asarray(env_lib.terminal_mask(env))
  live = np.flatnonzero(~terminal)
  rng = np.random.default_rng(0)
  pos = jnp.asarray(rng.choice(live, args.seeds), jnp.int32)
  elapsed = jnp.asarray(rng.integers(0, env.max_episode_steps // 2, args.seeds), jnp.int32)
  keys = jax.random.split(jax.random.PRNGKey(1), args.seeds)
  rows = []
  for leaf in ("optimal", "rollout"):
    for search in ("stochastic_muzero", "muzero", "gumbel_muzero"):
      for sims in args.profile_simulations:
        agent = lakejax.agents.mctx_planner(search, leaf, num_simulations=sims)
        state = agent.init(jax.random.PRNGKey(0), env)

        # One `update`: the search, then one real step (negligible beside it).
        def one(p, t, k, state=state, agent=agent):
          st = state.replace(env_state=env_lib.EnvState(pos=p, time=t))
          return agent.update(st, k).model_steps - st.model_steps

        fn = jax.jit(jax.vmap(one))
        jax.block_until_ready(fn(pos, elapsed, keys))  # compile and warm up
        best = float("inf")
        for _ in range(args.profile_repeats):
          t0 = time.perf_counter()
          steps = jax.block_until_ready(fn(pos, elapsed, keys))
          best = min(best, time.perf_counter() - t0)
        per_sim_ns = best / (args.seeds * sims) * 1e9
        model = float(np.asarray(steps, np.float64).sum())
        row = {"search": search, "leaf_value": leaf, "simulations": sims, "search_s": best,
               "ns_per_simulation_per_seed": per_sim_ns,
               "model_steps_per_search": model / args.seeds}
        rows.append(row)
        print(f"  {leaf:8s} {search:18s} {sims:4d} sims: {best * 1e3:8.1f} ms per search of "
              f"{args.seeds} seeds, {per_sim_ns:7.0f} ns per simulation per seed, "
              f"{row['model_steps_per_search']:7.1f} model steps per search", flush=True)
  return rows


def floor_rows(args):
  import jax

  import lakejax
  from lakejax import agents

  env = lakejax.make("FrozenLake8x8-v1")
  keys = jax.random.split(jax.random.PRNGKey(2), args.floor_seeds)
  rows = []
  for sims in args.floor_simulations:
    for name, agent in (("mcts_with_policy", agents.mcts_with_policy(num_simulations=sims)),
                        ("thts dp_uct", agents.thts.dp_uct(num_simulations=sims))):
      state = jax.vmap(agent.init, in_axes=(0, None))(keys, env)
      update = jax.jit(jax.vmap(agent.update))
      move_keys = lambda i: jax.vmap(lambda k: jax.random.fold_in(k, i))(keys)
      t0 = time.perf_counter()
      state = jax.block_until_ready(update(state, move_keys(0)))  # compiles
      first = time.perf_counter() - t0
      t0 = time.perf_counter()
      for i in range(1, args.floor_moves + 1):
        state = jax.block_until_ready(update(state, move_keys(i)))
      per_move = (time.perf_counter() - t0) / args.floor_moves
      rows.append({"agent": name, "simulations": sims, "seeds": args.floor_seeds,
                   "s_per_move": per_move, "first_call_s": first})
      print(f"  {name:18s} {sims:4d} sims: {per_move:.3f} s per move of {args.floor_seeds} seeds "
            f"(first call, with its compile: {first:.1f} s)", flush=True)
  return rows


def main(argv=None):
  args = parse_args(argv)
  lakejax.use_cpu_devices(1)
  cores = None if args.no_pin else pin_to_cores(1)
  import jax

  env = lakejax.make("FrozenLake-v1")
  print(f"devices: {jax.devices()}; pinned to cores {cores}" if cores else
        f"devices: {jax.devices()}; not pinned")
  out = {}
  if not (args.profile_only or args.floor_only):
    print(f"{args.seeds} seeds x {args.episodes} episodes, {args.simulations} simulations per "
          f"move, mctx leaf_value={args.leaf_value!r}:")
    out["throughput"] = throughput_rows(args, env)
  if not (args.no_profile or args.floor_only):
    print(f"time per search ({args.seeds} seeds at once, best of {args.profile_repeats}):")
    out["profile"] = profile_rows(args, env)
  if not (args.no_floor or args.profile_only):
    print(f"8x8, time per real move ({args.floor_seeds} seeds at once, mean of "
          f"{args.floor_moves} moves after the first):")
    out["floor"] = floor_rows(args)
  return out


if __name__ == "__main__":
  main()
