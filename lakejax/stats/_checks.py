"""Shared validation and JSON helpers of `lakejax.stats` (private to the package).

Validation runs in Python on concrete inputs and raises `ValueError` naming the argument and
the allowed range (empty, NaN or infinite values, bad `level`, `axis`, `method`,
`num_resamples`). Under a JAX trace the value checks are skipped; shape checks still run.
`check_int` and `is_traced` come from `lakejax._checks`, the checks of scalar arguments that
the agents use.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from lakejax._checks import check_int
from lakejax._checks import is_traced

METHODS = ("bootstrap", "normal")


def json_value(x):
  """Array / scalar -> Python float, int, bool or nested lists; non-finite floats -> None."""
  if isinstance(x, (str, type(None))):
    return x
  if isinstance(x, tuple) and hasattr(x, "_asdict"):
    return {k: json_value(v) for k, v in x._asdict().items()}
  a = np.asarray(x)
  if a.dtype.kind == "f":
    obj = a.astype(np.float64).tolist()

    def clean(v):
      if isinstance(v, list):
        return [clean(u) for u in v]
      return v if math.isfinite(v) else None

    return clean(obj)
  return a.tolist()


def check_numpy(name: str, x, min_ndim: int = 0) -> np.ndarray:
  """Concrete inputs: numeric, non-empty, finite. Returns a NumPy array (floats as float64)."""
  try:
    a = np.asarray(x)
  except Exception as e:  # pragma: no cover - exotic inputs
    raise ValueError(f"{name} must be an array of numbers, got {type(x).__name__}") from e
  if a.dtype.kind not in "biuf":
    raise ValueError(f"{name} must be an array of numbers, got dtype {a.dtype}")
  if a.ndim < min_ndim:
    raise ValueError(f"{name} must have at least {min_ndim} dimension(s), got shape {a.shape}")
  if a.size == 0:
    raise ValueError(f"{name} must be non-empty, got shape {a.shape}")
  if a.dtype.kind == "f":
    num_nan = int(np.isnan(a).sum())
    if num_nan:
      raise ValueError(f"{name} contains {num_nan} NaN value(s); drop or impute them first")
    if not np.isfinite(a).all():
      raise ValueError(f"{name} contains infinite values")
  return a.astype(np.float64)


def check_array(name: str, x, min_ndim: int = 0) -> jax.Array:
  """As `check_numpy`, returned as a JAX array of the default float dtype (value checks skipped
  under a trace)."""
  if is_traced(x):
    if x.ndim < min_ndim:
      raise ValueError(f"{name} must have at least {min_ndim} dimension(s), got shape {x.shape}")
    return x.astype(jnp.result_type(float))
  return jnp.asarray(check_numpy(name, x, min_ndim), dtype=jnp.result_type(float))


def check_level(level) -> float:
  try:
    lv = float(level)
  except (TypeError, ValueError):
    raise ValueError(f"level must be a number in (0, 1), got {level!r}") from None
  if not 0.0 < lv < 1.0:
    raise ValueError(f"level must be a number in (0, 1), got {level!r}")
  return lv


def check_method(method) -> str:
  if method not in METHODS:
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")
  return method


def check_num_resamples(num_resamples) -> int:
  return check_int("num_resamples", num_resamples, 1)


def check_axis(axis, ndim: int) -> int:
  if not isinstance(axis, (int, np.integer)) or isinstance(axis, bool) or not -ndim <= axis < ndim:
    raise ValueError(f"axis must be an int in [{-ndim}, {ndim}), got {axis!r}")
  return int(axis) % ndim


def check_number(name: str, value) -> float:
  if (not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool)
      or not math.isfinite(value)):
    raise ValueError(f"{name} must be a finite number, got {value!r}")
  return float(value)


def to_columns(x: jax.Array, axis: int):
  """`x` with `axis` moved to the front and the rest flattened: `([n, m], rest_shape)`."""
  x = jnp.moveaxis(x, axis, 0)
  return x.reshape(x.shape[0], -1), x.shape[1:]


def check_scores(name: str, x, min_ndim: int = 1) -> np.ndarray:
  try:
    a = np.asarray(x)
  except Exception as e:  # pragma: no cover - exotic inputs
    raise ValueError(f"{name} must be an array of scores in [0, 1], got {type(x).__name__}") from e
  if a.dtype.kind not in "biuf":
    raise ValueError(f"{name} must be an array of scores in [0, 1], got dtype {a.dtype}")
  if a.ndim < min_ndim:
    raise ValueError(f"{name} must have at least {min_ndim} dimension(s) (seeds first), got "
                     f"shape {a.shape}")
  if a.size == 0 or a.shape[0] == 0:
    raise ValueError(f"{name} must be non-empty, got shape {a.shape}")
  a = a.astype(np.float64)
  if np.isnan(a).any():
    raise ValueError(f"{name} contains NaN; scores must be numbers in [0, 1]")
  if a.min() < 0.0 or a.max() > 1.0:
    raise ValueError(f"{name} must lie in [0, 1] (rescale bounded scores first), got values in "
                     f"[{a.min()}, {a.max()}]")
  return a


def check_positive(name: str, v, allow_none: bool = False):
  if v is None and allow_none:
    return None
  try:
    f = float(v)
  except (TypeError, ValueError):
    raise ValueError(f"{name} must be a number > 0, got {v!r}") from None
  if not (f > 0.0 and math.isfinite(f)):
    raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
  return f


def check_fraction(name: str, v) -> float:
  try:
    f = float(v)
  except (TypeError, ValueError):
    raise ValueError(f"{name} must be a number in (0, 1), got {v!r}") from None
  if not 0.0 < f < 1.0:
    raise ValueError(f"{name} must be a number in (0, 1), got {v!r}")
  return f
