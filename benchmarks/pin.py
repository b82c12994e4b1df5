"""One core per device, for the benchmarks: imported and called before JAX starts.

With one CPU device on a two-core machine, XLA's thread pool spreads the many small kernels of
each step over both cores, and the step loops run about 30% slower than on one core
(docs/speed.md). "One device" is therefore measured on one core, and `--devices N` on N cores.
"""

from __future__ import annotations

import os


def pin_to_cores(num_cores: int) -> list[int] | None:
  """Restricts this process to its first `num_cores` allowed cores; returns them (None where
  the platform cannot pin, or has no more cores than asked)."""
  if not hasattr(os, "sched_setaffinity"):
    return None
  allowed = sorted(os.sched_getaffinity(0))
  if len(allowed) <= num_cores:
    return None
  cores = allowed[:num_cores]
  os.sched_setaffinity(0, cores)
  return cores
