"""Imported first by the experiment scripts, before JAX: one XLA CPU device per core.

`lakejax.run_experiment` splits the seeds over `jax.devices()`; on a CPU-only host JAX shows a
single device unless told otherwise, which would leave all but one core idle. An `XLA_FLAGS`
that already sets the device count is left alone.
"""

import os

_FLAG = "--xla_force_host_platform_device_count"
_flags = os.environ.get("XLA_FLAGS", "")
if _FLAG not in _flags:
  os.environ["XLA_FLAGS"] = f"{_flags} {_FLAG}={os.cpu_count() or 1}".strip()
