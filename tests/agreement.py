"""Agreement of two sets of per-seed values: lakejax's agents against the plain loops."""

from __future__ import annotations

import math

import numpy as np


def _se(x):
  x = np.asarray(x, np.float64)
  return x.std(ddof=1) / math.sqrt(len(x))


def assert_agree(jax_values, ref_values, what):
  """Seed means agree within 3 combined standard errors."""
  diff = abs(np.mean(jax_values) - np.mean(ref_values))
  bound = 3.0 * math.hypot(_se(jax_values), _se(ref_values))
  print(f"{what}: jax {np.mean(jax_values):.4f} +- {_se(jax_values):.4f}, reference "
        f"{np.mean(ref_values):.4f} +- {_se(ref_values):.4f}")
  assert diff <= bound, (f"{what}: jax {np.mean(jax_values):.4f} vs reference "
                         f"{np.mean(ref_values):.4f}, |diff| {diff:.4f} > 3 s.e. {bound:.4f}")
