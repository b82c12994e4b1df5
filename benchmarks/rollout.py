"""The rollouts the throughput benchmarks time: lakejax's best env-stepping loop and its timer.

Shared by `benchmarks.env_throughput` and `benchmarks.gymnax_throughput` (a helper module, like
`benchmarks.pin`).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from lakejax import env as env_lib
from lakejax import rng


def make_rollout(env: env_lib.FrozenLake, num_envs: int, num_steps: int, chunk: int = 100):
  """Returns `rollout(key) -> (total_reward, episodes)`, the whole run in one function.

  The bits are drawn `chunk` steps at a time (one counter-mode Threefry draw per env per chunk,
  keyed by `fold_in(env_key, chunk_index)`) so that they stay in cache; `num_steps % chunk == 0`.
  """
  if num_steps % chunk:
    raise ValueError(f"num_steps ({num_steps}) must be a multiple of chunk ({chunk})")

  def step_one(bits, state):
    action = (bits[0] >> jnp.uint32(30)).astype(jnp.int32)  # top two bits: uniform in 0..3
    _, next_state, reward, terminated, truncated = env_lib.step_from_bits(
        bits[1], state, action, env)
    _, reset_state = env_lib.reset_from_bits(bits[2], env)
    done = terminated | truncated
    next_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, next_state)
    return next_state, reward, done

  def rollout(key):
    reset_key, steps_key = jax.random.split(key)
    # INIT ENVS
    reset_bits = jax.random.bits(reset_key, (num_envs,), jnp.uint32)
    _, state = jax.vmap(env_lib.reset_from_bits, in_axes=(0, None))(reset_bits, env)
    env_keys = jax.random.split(steps_key, num_envs)

    def step_body(carry, bits_t):
      state, total_reward, episodes = carry
      state, reward, done = jax.vmap(step_one)(bits_t, state)
      return (state, total_reward + reward, episodes + done.astype(jnp.int32)), None

    def chunk_body(carry, chunk_index):
      # RANDOM BITS: one counter-based draw per env for a chunk of steps, [chunk, num_envs, 3].
      # (lakejax.rng: the same Threefry as jax.random, unrolled; JAX's CPU lowering is a loop.)
      bits = jax.vmap(lambda k: rng.random_words(rng.fold_in(k, chunk_index), chunk * 3)
                      .reshape(chunk, 3))(env_keys)
      carry, _ = jax.lax.scan(step_body, carry, jnp.swapaxes(bits, 0, 1))
      return carry, None

    # ROLLOUT
    init = (state, jnp.zeros(num_envs, jnp.float32), jnp.zeros(num_envs, jnp.int32))
    (_, total_reward, episodes), _ = jax.lax.scan(chunk_body, init,
                                                  jnp.arange(num_steps // chunk))
    return total_reward.sum(), episodes.sum()

  return rollout


def time_rollout(name: str, rollout, num_envs: int, num_steps: int, repeats: int):
  """Compiles `rollout`, runs it `repeats` times on fresh keys, prints and returns steps/s."""
  key = jax.random.PRNGKey(0)
  start = time.perf_counter()
  compiled = jax.jit(rollout).lower(key).compile()
  compile_s = time.perf_counter() - start
  jax.block_until_ready(compiled(key))  # warm-up run, not timed
  seconds = []
  for i in range(repeats):
    run_key = jax.random.fold_in(key, i + 1)
    start = time.perf_counter()
    total_reward, episodes = jax.block_until_ready(compiled(run_key))
    seconds.append(time.perf_counter() - start)
  steps = num_envs * num_steps
  rates = steps / np.array(seconds)
  print(f"{name}: {num_envs} envs x {num_steps} steps, compile {compile_s:.2f} s, "
        f"best {rates.max():.3e} env-steps/s, median {np.median(rates):.3e} env-steps/s "
        f"({repeats} repeats; last run: {int(episodes)} episodes, mean reward/step "
        f"{float(total_reward) / steps:.4f})")
  return float(rates.max())


def split_over_devices(rollout, devices):
  """The same rollout on each device (its own key, its share of the envs), totals summed."""
  mesh = jax.sharding.Mesh(np.array(devices), ("envs",))
  spec = jax.sharding.PartitionSpec("envs")

  def local(keys):
    total_reward, episodes = rollout(keys[0])
    return total_reward[None], episodes[None]

  sharded = jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=(spec, spec),
                          check_vma=False)

  def run(key):
    total_reward, episodes = sharded(jax.random.split(key, len(devices)))
    return total_reward.sum(), episodes.sum()

  return run
