"""Env-steps/s: lakejax's gymnax adapter against gymnax's own FrozenLake, side by side.

Three rollouts of 4096 envs x 1000 random-action steps with auto-reset, each one `lax.scan`
inside one `jit` (compile excluded; `benchmarks.rollout.time_rollout` times them):

* gymnax's own FrozenLake (`gymnax.make("FrozenLake-misc")`, gymnax >= 1.0.1's id) in
  gymnax's usual loop: a key split per step, `vmap(env.step)`;
* `lakejax.gymnax_env(lakejax.make("FrozenLake-v1"))` in exactly the same loop;
* lakejax's best configuration, `benchmarks.rollout.make_rollout` (bits drawn per chunk).

Dynamics differ slightly: gymnax's FrozenLake starts on its single `S` tile, lakejax draws
the start uniformly over all `S` tiles (the same on the named maps); both slip sideways with
gymnasium's probabilities and action order.

Usage: python -m benchmarks.gymnax_throughput [--num-envs 4096] [--num-steps 1000]
                                              [--repeats 5] [--no-pin]
One CPU device, pinned to one core by default (`benchmarks.pin`).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

import lakejax
from benchmarks import rollout
from benchmarks.pin import pin_to_cores


def make_gymnax_loop(environment, params, num_envs: int, num_steps: int):
  """gymnax's usual vmapped random-action loop, for any gymnax 1.x environment."""

  def rollout(key):
    keys = jax.random.split(key, num_envs)
    _, state = jax.vmap(environment.reset, in_axes=(0, None))(keys, params)

    def step_one(key, state):
      key, action_key, step_key = jax.random.split(key, 3)
      action = jax.random.randint(action_key, (), 0, 4)
      _, state, reward, terminated, truncated, _ = environment.step(step_key, state, action,
                                                                    params)
      return key, state, reward, terminated | truncated

    def body(carry, _):
      keys, state, total_reward, episodes = carry
      keys, state, reward, done = jax.vmap(step_one)(keys, state)
      return (keys, state, total_reward + reward, episodes + done.astype(jnp.int32)), None

    init = (keys, state, jnp.zeros(num_envs, jnp.float32), jnp.zeros(num_envs, jnp.int32))
    (_, _, total_reward, episodes), _ = jax.lax.scan(body, init, None, length=num_steps)
    return total_reward.sum(), episodes.sum()

  return rollout


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--num-envs", type=int, default=4096)
  parser.add_argument("--num-steps", type=int, default=1000)
  parser.add_argument("--repeats", type=int, default=5)
  parser.add_argument("--no-pin", action="store_true", help="do not pin to one core")
  args = parser.parse_args()
  if min(args.num_envs, args.num_steps, args.repeats) < 1:
    parser.error("--num-envs, --num-steps and --repeats must be >= 1")
  lakejax.use_cpu_devices(1)
  if not args.no_pin:
    print(f"pinned to cores {pin_to_cores(1)}")
  import gymnax  # the gymnax extra: imported only when the benchmark runs

  print(f"jax {jax.__version__} on {jax.devices()[0].platform}")
  n, t, r = args.num_envs, args.num_steps, args.repeats
  genv, gparams = gymnax.make("FrozenLake-misc")
  gymnax_rate = rollout.time_rollout(
      "gymnax FrozenLake-misc", make_gymnax_loop(genv, gparams, n, t), n, t, r)
  lake = lakejax.make("FrozenLake-v1")
  adapter_rate = rollout.time_rollout(
      "lakejax.gymnax_env, same loop", make_gymnax_loop(*lakejax.gymnax_env(lake), n, t),
      n, t, r)
  best_rate = rollout.time_rollout(
      "lakejax best (rollout.make_rollout)",
      rollout.make_rollout(lake, n, t, 100 if t % 100 == 0 else t), n, t, r)
  print(f"adapter / gymnax: {adapter_rate / gymnax_rate:.2f}x; "
        f"lakejax best / gymnax: {best_rate / gymnax_rate:.2f}x")


if __name__ == "__main__":
  main()
