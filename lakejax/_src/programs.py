"""The chunk program: `runner.advance` over a chunk's evaluation periods, its seed axis split over
the devices of a mesh, compiled once per process for every run of the same program."""

from __future__ import annotations

import hashlib
import time

import jax

from lakejax import env as env_lib
from lakejax import runner
from lakejax.agents.base import Agent
from lakejax.layout import RunLayout


def make_advance_fn(agent: Agent, env: env_lib.FrozenLake, layout: RunLayout, chunk_evals: int,
                    mesh, regret: bool = False, given_optimum: bool = False):
  """A jitted `(keys, states) -> (states, Metrics)` over `chunk_evals` evaluation periods, with
  the seed axis split over the devices of `mesh` (each device runs its own seeds). With
  `given_optimum`, `(keys, states, optimal_value [seeds] float32) -> ...`: each seed's `V*` for
  its regret is an input, split over the devices like the keys (see `runner.advance`)."""
  spec = jax.sharding.PartitionSpec("seeds")

  def local(keys, states, *optimal_value):
    return runner.advance(agent, keys, states, layout, chunk_evals, env, regret=regret,
                          optimal_value=optimal_value[0] if optimal_value else None)

  if mesh.size == 1:
    return jax.jit(local)
  # Seeds never talk to each other, so no varying-axis bookkeeping is needed.
  in_specs = (spec,) * (3 if given_optimum else 2)
  return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=in_specs, out_specs=(spec, spec),
                               check_vma=False))


# Compiled chunk programs by their lowered program text (exact: shapes, shardings, constants), so
# that runs of one program in one process (the seed batches of a `study.Until` arm) compile once;
# each with the seconds its lowering and compiling took, which every run of it reports.
_COMPILED: dict = {}
_MAX_COMPILED = 8


def compiled_advance(agent, shared_env, layout, chunk_evals, mesh, regret, inputs, states):
  """`(compiled chunk program, seconds its lowering and compiling took)`; `inputs`: `(padded
  keys,)`, or `(padded keys, [runs] V*)`. A program compiled earlier in this process is reused
  with the seconds it took then, so a run's compile time does not depend on what ran before."""
  t0 = time.perf_counter()
  keys, *optima = inputs
  lowered = make_advance_fn(agent, shared_env, layout, chunk_evals, mesh, regret,
                            given_optimum=bool(optima)).lower(keys, states, *optima)
  key = hashlib.sha256(lowered.as_text().encode()).hexdigest()
  if key not in _COMPILED:
    if len(_COMPILED) >= _MAX_COMPILED:
      _COMPILED.pop(next(iter(_COMPILED)))
    compiled = lowered.compile()
    _COMPILED[key] = (compiled, time.perf_counter() - t0)
  return _COMPILED[key]
