"""Env-steps per second of vmapped random-action FrozenLake stepping with auto-reset.

One `jit` holds the whole rollout: `lax.scan` over `num_steps`, `vmap` over `num_envs`. Each
env draws the random bits of many steps with one counter-based call (Threefry in counter mode,
`lakejax.rng.random_words`, 3 words per step: action, slip, reset) per chunk of `chunk` steps,
instead of splitting a key per step, and steps with `step_from_bits` / `reset_from_bits`.

Usage:
  python benchmarks/env_throughput.py [--num-envs 4096] [--num-steps 1000] [--repeats 5]
                                      [--chunk 100]
  XLA_FLAGS=--xla_force_host_platform_device_count=2 \
      python benchmarks/env_throughput.py --devices 2   # both cores

On CPU, JAX lowers Threefry as a rolled loop, which made random bits most of the cost of a
step; `lakejax.rng` computes the same Threefry unrolled (bit-identical, tested).

Prints the compile time (excluded from the rate) and env-steps/s (best and median of the
repeats). If `gymnax` happens to be installed, its vmapped FrozenLake (one key split per step,
its usual loop) is timed the same way for comparison; it is not a dependency.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import lakejax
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


def make_gymnax_rollout(num_envs: int, num_steps: int):
  """gymnax's FrozenLake, its usual vmapped loop with a key split per step (for comparison)."""
  import gymnax  # pylint: disable=g-import-not-at-top

  genv, params = gymnax.make("FrozenLake-v1")

  def rollout(key):
    keys = jax.random.split(key, num_envs)
    _, state = jax.vmap(genv.reset, in_axes=(0, None))(keys, params)

    def step_one(key, state):
      key, action_key, step_key = jax.random.split(key, 3)
      action = jax.random.randint(action_key, (), 0, 4)
      _, state, reward, done, _ = genv.step(step_key, state, action, params)
      return key, state, reward, done

    def body(carry, _):
      keys, state, total_reward, episodes = carry
      keys, state, reward, done = jax.vmap(step_one)(keys, state)
      return (keys, state, total_reward + reward, episodes + done.astype(jnp.int32)), None

    init = (keys, state, jnp.zeros(num_envs, jnp.float32), jnp.zeros(num_envs, jnp.int32))
    (_, _, total_reward, episodes), _ = jax.lax.scan(body, init, None, length=num_steps)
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


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--num-envs", type=int, default=4096)
  parser.add_argument("--num-steps", type=int, default=1000)
  parser.add_argument("--repeats", type=int, default=5)
  parser.add_argument("--chunk", type=int, default=100,
                      help="steps whose random bits are drawn at once (divides --num-steps)")
  parser.add_argument("--env-id", default="FrozenLake-v1")
  parser.add_argument("--devices", type=int, default=1,
                      help="CPU devices to split the envs over (one per core: 2 here)")
  args = parser.parse_args()
  if min(args.num_envs, args.num_steps, args.repeats, args.chunk) < 1:
    parser.error("--num-envs, --num-steps, --repeats and --chunk must be >= 1")
  if args.num_steps % args.chunk:
    parser.error(f"--chunk ({args.chunk}) must divide --num-steps ({args.num_steps})")

  if args.devices < 1 or args.num_envs % args.devices:
    parser.error("--devices must be >= 1 and divide --num-envs")
  if args.devices > len(jax.devices()):
    parser.error(f"--devices {args.devices}, but JAX sees {len(jax.devices())} device(s): set "
                 f"XLA_FLAGS=--xla_force_host_platform_device_count={args.devices} (see usage)")
  print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({len(jax.devices())} device(s))")
  env = lakejax.make(args.env_id)
  rollout = make_rollout(env, args.num_envs // args.devices, args.num_steps, args.chunk)
  if args.devices > 1:
    rollout = split_over_devices(rollout, jax.devices()[:args.devices])
  rate = time_rollout(f"lakejax {args.env_id} on {args.devices} device(s)", rollout,
                      args.num_envs, args.num_steps, args.repeats)
  try:
    import gymnax  # pylint: disable=g-import-not-at-top,unused-import
  except ImportError:
    print("gymnax not installed: no side-by-side comparison (the issue quotes about 5.7e6 "
          "env-steps/s for its vmapped FrozenLake on a 2-core CPU)")
    return
  gymnax_rate = time_rollout("gymnax FrozenLake-v1",
                             make_gymnax_rollout(args.num_envs, args.num_steps),
                             args.num_envs, args.num_steps, args.repeats)
  print(f"lakejax / gymnax: {rate / gymnax_rate:.1f}x")


if __name__ == "__main__":
  main()
