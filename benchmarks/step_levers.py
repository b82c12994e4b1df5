"""The levers of docs/speed.md, one at a time, on a bare step loop: CPU ns per seed-step.

    python -m benchmarks.step_levers                 # Q-learning and Optimized MCTS, 4x4 and 8x8
    python -m benchmarks.step_levers --maps 4x4 --agents q_learning --rounds 2

Each variant of the step is one `jit` of a `while_loop` of `--steps` steps of `vmap(update)`
over `--slots` slots (the runner's `NUM_SLOTS`), with keys `fold_in(step_key, t)` as in the
runner. All variants are compiled in one process pinned to one core and timed in `--rounds`
rounds; each prints the least process CPU time per seed-step over the rounds (CPU, not wall:
the ratios between variants of one process are what to read on a loaded host). The variants
rebuild the agents' steps from lakejax's own pieces (`base.real_step`, `uct`, `env`); "same" in
the stream column means the variant draws exactly the same random numbers as the agent.
"""

from __future__ import annotations

import argparse
import os
import time

import lakejax
from benchmarks.pin import pin_to_cores


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--maps", nargs="+", default=["4x4", "8x8"], choices=["4x4", "8x8"])
  parser.add_argument("--agents", nargs="+", default=["q_learning", "optimized_mcts"],
                      choices=["q_learning", "optimized_mcts"])
  parser.add_argument("--slots", type=int, default=128)
  parser.add_argument("--steps", type=int, default=10_000)
  parser.add_argument("--rounds", type=int, default=4)
  args = parser.parse_args(argv)
  lakejax.use_cpu_devices(1)
  cores = pin_to_cores(1)

  import jax
  import jax.numpy as jnp

  from lakejax import agents
  from lakejax import env as env_lib
  from lakejax import rng
  from lakejax import runner
  from lakejax.agents import base
  from lakejax.agents import uct
  from lakejax.agents.q_learning import default_epsilon_schedule

  def chain_choose(bits, mask):
    """`env.choose_index` as one select chain over the (few) actions: same index, same bits."""
    m = [mask[..., i] for i in range(mask.shape[-1])]
    count = sum(x.astype(jnp.int32) for x in m)
    u = env_lib.uniform_from_bits(bits)
    rank = jnp.minimum((u * count).astype(jnp.int32), count - 1)
    out, cum, found = jnp.full(rank.shape, -1, jnp.int32), jnp.int32(0), jnp.zeros(rank.shape, bool)
    for i, x in enumerate(m):
      hit = x & (cum == rank) & ~found
      out, found, cum = jnp.where(hit, i, out), found | hit, cum + x.astype(jnp.int32)
    return out

  def fmix32(x):
    x = (x ^ (x >> jnp.uint32(16))) * jnp.uint32(0x85EBCA6B)
    x = (x ^ (x >> jnp.uint32(13))) * jnp.uint32(0xC2B2AE35)
    return x ^ (x >> jnp.uint32(16))

  def words(key, n, mode):
    if mode == "one_block":  # the key's own 64 bits, four 16-bit fields
      k = rng.raw_key(key)
      hi = jnp.uint32(0xFFFF0000)
      return jnp.stack([k[0] & hi, k[0] << jnp.uint32(16), k[1] & hi,
                        k[1] << jnp.uint32(16)][:n])
    if mode == "hash":
      k = rng.raw_key(key)
      return jnp.stack([fmix32(k[0] + jnp.uint32(0x9E3779B9) * jnp.uint32(i + 1))
                        for i in range(n)])
    w = env_lib.random_words(key, n)
    return jax.lax.optimization_barrier(w) if mode == "barrier" else w

  def q_update(env, bits_mode, choose, table, episodes=1000, alpha=0.1, gamma=0.99):
    schedule = default_epsilon_schedule(episodes)

    def update(state, key):
      bits = words(key, 4, bits_mode)
      s = state.env_state.pos
      explore = env_lib.uniform_from_bits(bits[0]) < schedule(state.stats.episodes)
      random_action = (bits[1] >> jnp.uint32(30)).astype(jnp.int32)
      q_s = state.q[s]
      if choose == "chain":
        greedy_action = chain_choose(bits[1], q_s == q_s.max())
      else:
        greedy_action = base.argmax_random_tie(bits[1], q_s)
      action = jnp.where(explore, random_action, greedy_action)
      step = base.real_step(env, state.env_state, state.stats, action, bits[2:])
      target = step.reward + gamma * jnp.where(step.terminated, 0.0, state.q[step.obs].max())
      q_sa = state.q[s, action]
      new = q_sa + alpha * (target - q_sa)
      if table == "one_hot":
        num_states, num_actions = state.q.shape
        hit = (jnp.arange(num_states)[:, None] == s) & (jnp.arange(num_actions)[None, :] == action)
        q = jnp.where(hit, new, state.q)
      else:
        q = state.q.at[s, action].set(new)
      return state.replace(q=q, env_state=step.next_env_state, stats=step.stats)
    return update

  def omcts_update(env, bits_mode, choose, c=1.4):
    def update(state, key):
      bits = words(key, 3, bits_mode)
      s = state.env_state.pos
      n_s = state.n[s]
      q_mean_s = state.q[s] / jnp.maximum(n_s, 1).astype(jnp.float32)
      if choose == "chain":
        scores = jnp.where(n_s > 0, uct.uct_scores(q_mean_s, n_s, c), jnp.inf)
        action = chain_choose(bits[0], scores == scores.max())
      else:
        action = uct.select_action(bits[0], q_mean_s, n_s, c)
      step = base.real_step(env, state.env_state, state.stats, action, bits[1:])
      num_states, num_actions = state.q.shape
      visit = ((jnp.arange(num_states)[:, None] == s)
               & (jnp.arange(num_actions)[None, :] == action)).astype(jnp.int32)
      counts = state.episode_counts + visit
      done = step.stats.done
      ret = state.stats.episode_return + step.reward
      return state.replace(q=jnp.where(done, state.q + ret * counts.astype(jnp.float32), state.q),
                           n=jnp.where(done, state.n + counts, state.n),
                           episode_counts=jnp.where(done, 0, counts),
                           env_state=step.next_env_state, stats=step.stats)
    return update

  def build(update, agent, env):
    keys = jax.random.split(jax.random.PRNGKey(0), args.slots)
    states = runner.init_states(agent, env, keys).replace(env=None)
    step_keys = jax.vmap(rng.fold_in, in_axes=(0, None))(keys, 1)
    batched = jax.vmap(update)

    def run(states):
      def body(carry):
        i, st = carry
        return i + 1, batched(st, jax.vmap(rng.fold_in)(step_keys, st.stats.steps))
      return jax.lax.while_loop(lambda c: c[0] < args.steps, body, (0, states))[1]

    compiled = jax.jit(run).lower(states).compile()
    return lambda: compiled(states)

  q_arms = [("lakejax's step (fold_in + 2 blocks, scatter, cumsum choice)", "same",
             ("words", "cumsum", "scatter")),
            ("one Threefry block per step, 4 x 16-bit fields", "changes",
             ("one_block", "cumsum", "scatter")),
            ("cheap hash instead of Threefry for the words", "changes",
             ("hash", "cumsum", "scatter")),
            ("words materialised once (optimization_barrier)", "same",
             ("barrier", "cumsum", "scatter")),
            ("fused select chain for the action choice", "same", ("words", "chain", "scatter")),
            ("one-hot select table update, no scatter", "same", ("words", "cumsum", "one_hot")),
            ("chain and one-hot", "same", ("words", "chain", "one_hot"))]
  m_arms = [("lakejax's step (fold_in + 2 blocks, cumsum choice)", "same", ("words", "cumsum")),
            ("one Threefry block per step, 3 x 16-bit fields", "changes", ("one_block", "cumsum")),
            ("fused select chain for the action choice", "same", ("words", "chain"))]
  print(f"pinned to cores {cores}; {args.slots} slots x {args.steps} steps; least CPU time of "
        f"{args.rounds} rounds; loadavg {os.getloadavg()[0]:.1f}", flush=True)
  for map_name in args.maps:
    env = lakejax.make({"4x4": "FrozenLake-v1", "8x8": "FrozenLake8x8-v1"}[map_name])
    for agent_name in args.agents:
      if agent_name == "q_learning":
        agent = agents.q_learning(num_episodes=1000)
        arms = [(n, st, build(q_update(env, *v), agent, env)) for n, st, v in q_arms]
      else:
        agent = agents.optimized_mcts()
        arms = [(n, st, build(omcts_update(env, *v), agent, env)) for n, st, v in m_arms]
      best = [float("inf")] * len(arms)
      for _ in range(args.rounds):
        for i, (_, _, run) in enumerate(arms):
          t0 = time.process_time()
          jax.block_until_ready(run())
          best[i] = min(best[i], (time.process_time() - t0) / (args.slots * args.steps) * 1e9)
      for (name, stream, _), ns in zip(arms, best):
        print(f"{agent_name:15s} {map_name} {name:52s} stream {stream:7s} {ns:7.1f} ns/seed-step "
              f"({ns / best[0] - 1:+.0%})  loadavg {os.getloadavg()[0]:.1f}", flush=True)


if __name__ == "__main__":
  main()
