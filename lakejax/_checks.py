"""Checks of scalar arguments: the agents' hyperparameters and the static ints beside them.

Private to lakejax. Every check runs in Python, before anything compiles, and raises a one-line
`ValueError` that starts with the argument's name and gives the allowed range. A traced value
(a hyperparameter swept under `vmap`) passes the value checks unchecked: its caller checks the
grid it came from. `lakejax.stats` keeps its own checks of arrays of scores in
`lakejax.stats._checks` and takes `check_int` from here.
"""

from __future__ import annotations

import jax
import numpy as np


def is_traced(x) -> bool:
  return isinstance(x, jax.core.Tracer)


def _is_real_scalar(x) -> bool:
  """A finite real number of rank 0 (Python, NumPy or concrete JAX): no bool, string or
  complex number, nothing that `np.asarray` cannot read."""
  if isinstance(x, (bool, np.bool_, str, bytes)):
    return False
  try:
    arr = np.asarray(x)
  except (TypeError, ValueError):
    return False
  return arr.ndim == 0 and arr.dtype.kind in "iuf" and bool(np.isfinite(arr))


def _interval(low, high, low_open, high_open) -> str:
  if high is None:
    return f"{'>' if low_open else '>='} {low}"
  return f"in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"


def check_real(name: str, x, low, high=None, low_open: bool = False,
               high_open: bool = False) -> None:
  """`x` is a finite real number in the interval from `low` to `high` (None: no upper end),
  each end closed unless `low_open` / `high_open`; tracers pass.

  The message reads "`name` must be a finite real number >= `low`" (or "> `low`", or
  "in [`low`, `high`]" with the brackets of the ends), then the value given.
  """
  if is_traced(x):
    return
  message = (f"{name} must be a finite real number {_interval(low, high, low_open, high_open)}, "
             f"got {x!r}")
  if not _is_real_scalar(x):
    raise ValueError(message)
  v = float(x)
  if v < low or (low_open and v == low):
    raise ValueError(message)
  if high is not None and (v > high or (high_open and v == high)):
    raise ValueError(message)


def check_int(name: str, x, minimum: int, allow_none: bool = False) -> int | None:
  """`x` is a Python or NumPy int (not a bool) >= `minimum` (or None with `allow_none`).
  Returns it as a Python int (None stays None). Static: a tracer is refused."""
  if allow_none and x is None:
    return None
  if not isinstance(x, (int, np.integer)) or isinstance(x, bool) or x < minimum:
    raise ValueError(f"{name} must be an int >= {minimum}{' or None' if allow_none else ''}, "
                     f"got {x!r}")
  return int(x)


def check_bool(name: str, x, static: bool = False) -> None:
  """`x` is a Python or NumPy bool; unless `static`, a rank-0 bool array or a tracer too."""
  if isinstance(x, (bool, np.bool_)):
    return
  if not static:
    if is_traced(x):
      return
    if isinstance(x, (np.ndarray, jax.Array)) and x.shape == () and x.dtype == bool:
      return
  raise ValueError(f"{name} must be a bool, got {x!r}")


def check_choice(name: str, x, choices: tuple[str, ...]) -> str:
  """`x` is one of the strings `choices`."""
  if not isinstance(x, str) or x not in choices:
    raise ValueError(f"{name} must be one of {list(choices)}, got {x!r}")
  return x
