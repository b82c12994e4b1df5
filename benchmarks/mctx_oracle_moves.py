"""How often `agents.mctx_planner` with exact leaves moves suboptimally, by search and count.

    python -m benchmarks.mctx_oracle_moves                        # 4x4, the table below
    python -m benchmarks.mctx_oracle_moves --map 8x8 --every 20

One `update` (one search, then the real step) from every live state of the map at the elapsed
times 0, `--every`, 2 `--every`, ... below the time limit, one seed key per (state, time) pair;
the move is read back from the greedy policy (the move last chosen at that state). A move is
suboptimal where its `Q*[t, s, a]` falls short of `max_a Q*[t, s, a]` by more than 1e-6. Rows:
the stochastic search (exact chance nodes) with the root rule at each of `--simulations`, then
muzero and gumbel_muzero (one sampled outcome per root edge) at the smallest count.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import lakejax
from lakejax import env as env_lib
from lakejax import study


def parse_args(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--map", default="4x4", choices=list(study.ENV_IDS))
  parser.add_argument("--every", type=int, default=10, help="elapsed times sampled: 0, every, ...")
  parser.add_argument("--simulations", type=int, nargs="+", default=[4, 8, 16, 64])
  parser.add_argument("--seed", type=int, default=0)
  return parser.parse_args(argv)


def suboptimal_moves(agent, env, pos, time, keys) -> int:
  """Moves of one `update` from each `(pos[i], time[i])` whose Q* gap exceeds 1e-6."""
  states = jax.vmap(agent.init, in_axes=(0, None))(keys, env)
  states = states.replace(env_state=env_lib.EnvState(pos=pos, time=time))
  after = jax.jit(jax.vmap(agent.update))(states, keys)
  policy = np.asarray(jax.vmap(agent.greedy_policy)(after))
  actions = policy[np.arange(pos.size), np.asarray(pos)]
  q = np.asarray(lakejax.optimal_success(env).q_values)[np.asarray(time), np.asarray(pos)]
  return int((q.max(-1) - q[np.arange(pos.size), actions] > 1e-6).sum())


def main(argv=None):
  lakejax.use_cpu_devices()
  args = parse_args(argv)
  env = lakejax.make(study.ENV_IDS[args.map])
  terminal = np.asarray(env_lib.terminal_mask(env))
  times = range(0, env.max_episode_steps, args.every)
  pairs = [(s, t) for s in range(env.num_states) if not terminal[s] for t in times]
  pos = jnp.asarray([s for s, _ in pairs], jnp.int32)
  time = jnp.asarray([t for _, t in pairs], jnp.int32)
  keys = jax.random.split(jax.random.key(args.seed), len(pairs))
  rows = [("stochastic_muzero", n) for n in sorted(args.simulations)]
  rows += [(search, min(args.simulations)) for search in ("muzero", "gumbel_muzero")]
  print(f"{args.map}: {len(pairs)} (state, time) pairs, exact leaves")
  print("| search | simulations | suboptimal moves |")
  print("|---|---|---|")
  for search, sims in rows:
    agent = lakejax.agents.mctx_planner(search, "optimal", num_simulations=sims)
    print(f"| {search} | {sims} | {suboptimal_moves(agent, env, pos, time, keys)} |", flush=True)


if __name__ == "__main__":
  main()
