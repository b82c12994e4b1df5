"""One XLA CPU device per core: the device count a script asks for before JAX starts.

`lakejax.run_experiment` splits the seeds over `jax.devices()`. On a CPU-only host JAX shows a
single CPU device unless told otherwise, which leaves all but one core idle. A script therefore
calls `use_cpu_devices()` first thing in its `main()`, before anything runs on JAX:

    def main(argv=None):
      lakejax.use_cpu_devices()
      ...

Importing a module never sets the count; only this explicit call does.
"""

from __future__ import annotations

import os
import re

import jax

_FLAG = "--xla_force_host_platform_device_count"


def _flag_count(flags: str) -> int | None:
  """The device count an `XLA_FLAGS` string sets (the last one wins, as in XLA), or None."""
  counts = re.findall(_FLAG + r"=(\d+)", flags)
  return int(counts[-1]) if counts else None


def _backends_initialized() -> bool:
  try:
    from jax._src import xla_bridge
    return bool(xla_bridge.backends_are_initialized())
  except (ImportError, AttributeError):  # a JAX without the query: assume not started
    return False


def use_cpu_devices(count: int | None = None) -> int:
  """Asks JAX for `count` CPU devices (default: one per core); returns the count it will use.

  Uses the `jax_num_cpu_devices` option where the installed JAX has it, else appends
  `--xla_force_host_platform_device_count` to `XLA_FLAGS`. A device count that the user already
  set in `XLA_FLAGS` wins over `count`: the call then changes nothing and returns that count.
  Calling it again with the same count is a no-op.

  Args:
    count: CPU devices wanted, >= 1; None for `os.cpu_count()`.

  Returns:
    The number of CPU devices JAX creates (or has created).

  Raises:
    ValueError: `count` < 1.
    RuntimeError: JAX's backends already exist with another number of CPU devices (the count
      must be set before the first JAX computation, `jax.devices()` included).
  """
  if count is None:
    count = os.cpu_count() or 1
  if count < 1:
    raise ValueError(f"count must be >= 1, got {count}")
  flags = os.environ.get("XLA_FLAGS", "")
  user_count = _flag_count(flags)
  wanted = count if user_count is None else user_count
  if _backends_initialized():
    have = len(jax.devices("cpu"))
    if have != wanted:
      raise RuntimeError(
          f"use_cpu_devices({count}): JAX has already started with {have} CPU device(s); call "
          "it at the top of main(), before anything runs on JAX")
    return have
  if user_count is not None:
    return user_count
  if hasattr(jax.config, "jax_num_cpu_devices"):
    jax.config.update("jax_num_cpu_devices", wanted)
  else:
    os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={wanted}".strip()
  return wanted
