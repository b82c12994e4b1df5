"""Hyperparameter sweeps: many values of an agent's `params` leaves as one batch of runs.

A sweep `{name: [P] values}` turns `seeds` runs into `P * seeds` runs, sweep-major (value `p`'s
seeds are runs `p * seeds ... (p + 1) * seeds - 1`), every value with the same seed keys (common
random numbers), all in one compiled program. Only leaves that the agent reads can be swept: an
agent marks a hyperparameter it ignores in its configuration (e.g. Q-learning's constant
`epsilon` when a schedule is set) by leaving that field None, and a sweep over it is refused.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from lakejax import env as env_lib
from lakejax.agents.base import Agent


def check_sweep(agent: Agent, env: env_lib.FrozenLake, sweep) -> tuple[dict, int]:
  """Validates `sweep` against the agent's params. Returns `(dict of float32 [P], P)`."""
  if sweep is not None and not isinstance(sweep, dict):
    raise ValueError(f"sweep must be a dict {{param_name: [values]}} or None, got {sweep!r}")
  if not sweep:
    return {}, 1
  params = jax.eval_shape(lambda: agent.init(jax.random.PRNGKey(0), env)).params
  fields = dict(params.items()) if hasattr(params, "items") else {}
  read = sorted(k for k, v in fields.items() if v is not None)
  lengths = set()
  out = {}
  for name, values in sweep.items():
    if name in fields and fields[name] is None:
      raise ValueError(
          f"sweep parameter {name!r} is not read by this {agent.name} (e.g. a schedule replaces "
          f"it), so sweeping it would change nothing; sweepable here: {read}")
    if name not in fields:
      raise ValueError(f"sweep parameter {name!r} is not a field of {agent.name}'s params {read}")
    try:
      arr = np.asarray(values, np.float64)
    except (TypeError, ValueError):
      arr = np.zeros((0,))
    if arr.ndim != 1 or arr.size < 1 or not np.all(np.isfinite(arr)):
      raise ValueError(f"sweep[{name!r}] must be a non-empty 1-D list of finite numbers, "
                       f"got {values!r}")
    lengths.add(arr.size)
    out[name] = arr.astype(np.float32)
  if len(lengths) != 1:
    raise ValueError(f"sweep values must all have the same length, got lengths {sorted(lengths)}")
  return out, lengths.pop()


def sweep_overrides(sweep: dict, num_seed_keys: int, num_devices: int) -> dict:
  """`{name: [P * seeds (+ padding)]}` per-run parameter values, sweep-major like the keys."""
  out = {}
  for name, values in sweep.items():
    flat = np.repeat(values, num_seed_keys)
    pad = (-flat.shape[0]) % num_devices
    out[name] = jnp.asarray(np.concatenate([flat, np.repeat(flat[-1:], pad)]))
  return out


def with_params(states, overrides: dict):
  """Batched agent states with their `params` leaves replaced by `overrides`' values."""
  if not overrides:
    return states
  params = states.params.replace(**{k: v.astype(getattr(states.params, k).dtype)
                                    for k, v in overrides.items()})
  return states.replace(params=params)
