"""Env-steps per second of vmapped random-action FrozenLake stepping with auto-reset.

One `jit` holds the whole rollout: `lax.scan` over `num_steps`, `vmap` over `num_envs`. Each
env draws the random bits of many steps with one counter-based call (Threefry in counter mode,
`lakejax.rng.random_words`, 3 words per step: action, slip, reset) per chunk of `chunk` steps,
instead of splitting a key per step, and steps with `step_from_bits` / `reset_from_bits`.

Usage:
  python -m benchmarks.env_throughput [--num-envs 4096] [--num-steps 1000] [--repeats 5]
                                      [--chunk 100]
  python -m benchmarks.env_throughput --devices 2   # both cores

On CPU, JAX lowers Threefry as a rolled loop, which made random bits most of the cost of a
step; `lakejax.rng` computes the same Threefry unrolled (bit-identical, tested).

Prints the compile time (excluded from the rate) and env-steps/s (best and median of the
repeats). The side-by-side comparison with gymnax's own FrozenLake (and lakejax through its
gymnax adapter) is `benchmarks.gymnax_throughput`.
"""

from __future__ import annotations

import argparse

import jax

import lakejax
from benchmarks.rollout import make_rollout
from benchmarks.rollout import split_over_devices
from benchmarks.rollout import time_rollout


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--num-envs", type=int, default=4096)
  parser.add_argument("--num-steps", type=int, default=1000)
  parser.add_argument("--repeats", type=int, default=5)
  parser.add_argument("--chunk", type=int, default=100,
                      help="steps whose random bits are drawn at once (divides --num-steps)")
  parser.add_argument("--env-id", default="FrozenLake-v1")
  parser.add_argument("--devices", type=int, default=1,
                      help="CPU devices to split the envs over (at most one per core)")
  args = parser.parse_args()
  if min(args.num_envs, args.num_steps, args.repeats, args.chunk) < 1:
    parser.error("--num-envs, --num-steps, --repeats and --chunk must be >= 1")
  if args.num_steps % args.chunk:
    parser.error(f"--chunk ({args.chunk}) must divide --num-steps ({args.num_steps})")

  if args.devices < 1 or args.num_envs % args.devices:
    parser.error("--devices must be >= 1 and divide --num-envs")
  have = lakejax.use_cpu_devices(args.devices)
  if args.devices > have:
    parser.error(f"--devices {args.devices}, but XLA_FLAGS sets {have} CPU device(s)")
  print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({len(jax.devices())} device(s))")
  env = lakejax.make(args.env_id)
  rollout = make_rollout(env, args.num_envs // args.devices, args.num_steps, args.chunk)
  if args.devices > 1:
    rollout = split_over_devices(rollout, jax.devices()[:args.devices])
  rate = time_rollout(f"lakejax {args.env_id} on {args.devices} device(s)", rollout,
                      args.num_envs, args.num_steps, args.repeats)
  del rate
  print("gymnax side by side: python -m benchmarks.gymnax_throughput")


if __name__ == "__main__":
  main()
