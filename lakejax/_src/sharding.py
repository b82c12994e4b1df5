"""Devices and hosts: the seed axis split over a mesh, and arrays brought back to the host.

Seeds never talk to each other, so a run splits its seed axis over devices and, with several
processes (`jax.distributed.initialize`), over hosts; process 0 alone writes files.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def seed_mesh(devices=None) -> jax.sharding.Mesh:
  """A one-axis mesh `("seeds",)` over `devices` (default: all of `jax.devices()`)."""
  devices = list(jax.devices() if devices is None else devices)
  return jax.sharding.Mesh(np.array(devices), ("seeds",))


def pad_keys(keys: jax.Array, multiple: int) -> jax.Array:
  """`[runs, 2]` keys padded to a multiple of `multiple` rows by repeating the last key."""
  pad = (-keys.shape[0]) % multiple
  if pad:
    # Padding seeds are run and dropped; each seed's stream is its own, so they change nothing.
    keys = jnp.concatenate([keys, jnp.broadcast_to(keys[-1:], (pad, 2))], axis=0)
  return keys


def _identity(*leaves):
  return leaves


def to_host(tree):
  """NumPy copies of (possibly sharded) arrays. With several processes each holds only its own
  devices' shards, so they are gathered first; every process then holds the whole result."""
  if jax.process_count() > 1:
    leaves, treedef = jax.tree.flatten(tree)
    spread = [i for i, x in enumerate(leaves) if isinstance(x, jax.Array)
              and not x.is_fully_addressable and isinstance(x.sharding, jax.sharding.NamedSharding)]
    if spread:
      # One program gathers every sharded leaf: `multihost_utils.process_allgather` launches a
      # collective (and compiles a program) per leaf, hundreds for an agent's state.
      whole = jax.jit(_identity, out_shardings=tuple(
          leaves[i].sharding.update(spec=jax.sharding.PartitionSpec()) for i in spread))(
              *[leaves[i] for i in spread])
      for i, x in zip(spread, whole):
        leaves[i] = x.addressable_data(0)
    if any(isinstance(x, jax.Array) and not x.is_fully_addressable for x in leaves):
      from jax.experimental import multihost_utils

      leaves = multihost_utils.process_allgather(leaves, tiled=True)
    return jax.tree.unflatten(treedef, [np.asarray(x) for x in leaves])
  return jax.device_get(tree)


def writes_files() -> bool:
  """Whether this process writes result files: process 0 alone, so hosts never race."""
  return jax.process_index() == 0
