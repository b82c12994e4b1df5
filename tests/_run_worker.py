"""A subprocess for the runner tests: one `lakejax.run_experiment`, results saved to an `.npz`.

Used by `tests/test_run.py` (determinism across processes, 1 vs 2 devices) and
`tests/test_checkpoint.py` (SIGKILL at a random point, then resume). Not a test itself.
`--cpu-devices N` gives it `N` CPU devices (`lakejax.use_cpu_devices`): the count must be set
before JAX starts its backends, hence a separate process.

  python tests/_run_worker.py --out r.npz [--checkpoint c.npz --resume] [--cpu-devices 2] ...

Prints `devices=<n>` once jax is up and `done` at the end.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import jax
import numpy as np

import lakejax
from lakejax import checkpoint
from lakejax.agents import q_learning

WORKER = os.path.abspath(__file__)


def worker_env(compile_cache: bool = True) -> dict[str, str]:
  """The environment of a worker process: CPU only, and no device count of the session's own
  `XLA_FLAGS` (which would win over the worker's `use_cpu_devices` call).

  It inherits the test session's persistent compilation cache (tests/conftest.py) unless
  `compile_cache=False`: then it compiles every program itself.
  """
  env = dict(os.environ)
  if not compile_cache:
    env["JAX_COMPILATION_CACHE_DIR"] = ""
  flags = [f for f in env.get("XLA_FLAGS", "").split()
           if not f.startswith("--xla_force_host_platform_device_count")]
  env["XLA_FLAGS"] = " ".join(flags)
  env["JAX_PLATFORMS"] = "cpu"
  return env


def command(out: str, **flags) -> list[str]:
  """argv of a worker run: `command("r.npz", seeds=5, chunk_episodes=200, resume=True)`."""
  argv = [sys.executable, WORKER, "--out", out]
  for name, value in flags.items():
    flag = "--" + name.replace("_", "-")
    if value is True:
      argv.append(flag)
    elif value is not None and value is not False:
      argv += [flag, str(value)]
  return argv


def start(out: str, num_devices: int = 1, compile_cache: bool = True, **flags) -> subprocess.Popen:
  """Starts a worker with `num_devices` CPU devices (stdout and stderr piped, text)."""
  return subprocess.Popen(command(out, cpu_devices=num_devices, **flags),
                          env=worker_env(compile_cache),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen, timeout: float = 180) -> str:
  """Waits for a started worker; returns its stdout. Raises with its stderr if it failed."""
  try:
    stdout, stderr = proc.communicate(timeout=timeout)
  except subprocess.TimeoutExpired:
    proc.kill()
    proc.communicate()
    raise
  if proc.returncode != 0:
    raise RuntimeError(f"worker failed ({proc.returncode}):\n{stderr[-4000:]}")
  return stdout


def run(out: str, num_devices: int = 1, timeout: float = 180, **flags) -> str:
  """Runs a worker to completion; returns its stdout. Raises with its stderr if it fails."""
  return finish(start(out, num_devices, **flags), timeout)


def make_agent(name: str, alpha: float, num_episodes: int):
  if name == "q_learning":
    return q_learning(alpha=alpha, num_episodes=num_episodes)
  if name == "optimized_mcts":
    from lakejax.agents.optimized_mcts import optimized_mcts
    return optimized_mcts()
  raise SystemExit(f"unknown agent {name!r}")


def result_arrays(result) -> dict[str, np.ndarray]:
  """Every array of a `TrainResult` (metrics, env steps, final agent-state leaves) by name."""
  arrays = {name: np.asarray(getattr(result, name)) for name in
            ("success", "episode_return", "episode_length", "greedy_success", "env_steps")}
  arrays.update(checkpoint.tree_to_arrays(result.agent_state, "agent_state"))
  return arrays


def main(argv=None) -> int:
  parser = argparse.ArgumentParser()
  parser.add_argument("--out", required=True)
  parser.add_argument("--agent", default="q_learning")
  parser.add_argument("--alpha", type=float, default=0.1)
  parser.add_argument("--seeds", type=int, default=5)
  parser.add_argument("--seed", type=int, default=0, help="root PRNG seed")
  parser.add_argument("--pool", type=int, default=64,
                      help="keys are jax.random.split(PRNGKey(seed), pool)[:seeds]")
  parser.add_argument("--episodes", type=int, default=400)
  parser.add_argument("--log-every", type=int, default=100)
  parser.add_argument("--chunk-episodes", type=int, default=None)
  parser.add_argument("--cpu-devices", type=int, default=1, help="CPU devices JAX creates")
  parser.add_argument("--devices", type=int, default=None, help="use the first N devices")
  parser.add_argument("--checkpoint", default=None)
  parser.add_argument("--resume", action="store_true")
  args = parser.parse_args(argv)
  lakejax.use_cpu_devices(args.cpu_devices)

  print(f"devices={jax.device_count()}", flush=True)
  devices = None if args.devices is None else jax.devices()[:args.devices]
  if devices is not None and len(devices) != args.devices:
    raise SystemExit(f"asked for {args.devices} devices, have {jax.device_count()}")
  env = lakejax.make()
  keys = jax.random.split(jax.random.PRNGKey(args.seed), args.pool)[:args.seeds]
  agent = make_agent(args.agent, args.alpha, args.episodes)
  result, timing = lakejax.run_experiment(
      agent, env, keys, args.episodes, log_every=args.log_every,
      chunk_episodes=args.chunk_episodes, checkpoint_path=args.checkpoint, resume=args.resume,
      progress=False, devices=devices)
  checkpoint.save_arrays(args.out, result_arrays(result), {"devices": jax.device_count()})
  print(f"compile_s={timing.compile_s:.3f} run_s={timing.run_s:.3f}", flush=True)
  print("done", flush=True)
  return 0


if __name__ == "__main__":
  sys.exit(main())
