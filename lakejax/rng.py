"""Counter-based random words: Threefry-2x32, unrolled, bit-identical to `jax.random`.

JAX lowers Threefry on CPU as a rolled 5-iteration loop (to keep compiles small). Inside a step
loop that runs millions of times, each such inner loop costs far more than its arithmetic, so a
handful of random words per step made random number generation most of the cost of a step.
`threefry2x32` here is the same function written out straight (20 rounds in one fused kernel);
`fold_in(key, d)` equals `jax.random.fold_in(key, d)` bit for bit (tested), so lakejax's streams
are ordinary JAX streams, only cheaper to compute.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
PARITY = np.uint32(0x1BD11BDA)


def _rotl(x: jax.Array, r: int) -> jax.Array:
  return (x << jnp.uint32(r)) | (x >> jnp.uint32(32 - r))


def threefry2x32(key0, key1, x0, x1) -> tuple[jax.Array, jax.Array]:
  """The Threefry-2x32 block function (20 rounds) on uint32 arrays; broadcasts."""
  ks = (key0, key1, key0 ^ key1 ^ PARITY)
  x0 = x0 + ks[0]
  x1 = x1 + ks[1]
  for group in range(5):
    for r in ROTATIONS[group % 2]:
      x0 = x0 + x1
      x1 = _rotl(x1, r) ^ x0
    x0 = x0 + ks[(group + 1) % 3]
    x1 = x1 + ks[(group + 2) % 3] + np.uint32(group + 1)
  return x0, x1


def raw_key(key: jax.Array) -> jax.Array:
  """`[..., 2] uint32` data of a raw or typed Threefry key."""
  if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
    return jax.random.key_data(key)
  return key


def fold_in(key: jax.Array, data) -> jax.Array:
  """`jax.random.fold_in` for raw `[2] uint32` keys (or typed ones; returns raw data)."""
  k = raw_key(key)
  d = jnp.asarray(data).astype(jnp.uint32)
  y0, y1 = threefry2x32(k[..., 0], k[..., 1], jnp.zeros_like(d), d)
  return jnp.stack([y0, y1], axis=-1)


def random_words(key: jax.Array, num_words: int) -> jax.Array:
  """`[num_words] uint32` random words from one (unbatched) key, in Threefry counter mode.

  Word pair `j` is `Threefry2x32_key(0, j)`, i.e. the data of `jax.random.fold_in(key, j)`.
  The words are used as random numbers only, never as keys.
  """
  k = raw_key(key)
  counters = jnp.arange((num_words + 1) // 2, dtype=jnp.uint32)
  y0, y1 = threefry2x32(k[0], k[1], jnp.zeros_like(counters), counters)
  return jnp.stack([y0, y1], axis=-1).reshape(-1)[:num_words]
