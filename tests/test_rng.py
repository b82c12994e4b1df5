"""lakejax.rng: the unrolled Threefry-2x32 is JAX's, bit for bit.

Every function is compared with JAX's own: `threefry2x32` with `jax.extend.random.threefry_2x32`
(the primitive `jax.random` is built on), `fold_in` with `jax.random.fold_in` (raw and typed keys,
batched keys), and `random_words` word pair j with the data of `jax.random.fold_in(key, j)`, as
its docstring says. Keys, counters and data come from hypothesis over all of uint32, with the edge
values 0, 1, 2**31 and 2**32 - 1 always tried; each check runs jitted and not. A copy with one
wrong rotation constant, or a wrong key-schedule parity, fails the same checks (tested below).
"""

from __future__ import annotations

import functools

import hypothesis
import hypothesis.strategies as st
import jax
import jax.extend.random
import jax.numpy as jnp
import numpy as np
import pytest

from lakejax import rng

UINT32_MAX = 2**32 - 1
EDGES = (0, 1, 2**31 - 1, 2**31, UINT32_MAX)
WORD = st.one_of(st.sampled_from(EDGES), st.integers(0, UINT32_MAX))
SETTINGS = hypothesis.settings(max_examples=60, deadline=None, derandomize=True)
VARIANTS = {"jit": jax.jit, "nojit": lambda f: f}


def _key(k0, k1):
  return jnp.array([k0, k1], jnp.uint32)


def _jax_threefry(k0, k1, x0, x1):
  """JAX's Threefry-2x32 on the pairs (x0[i], x1[i]): `threefry_2x32(key, [x0, x1])` halves."""
  out = jax.extend.random.threefry_2x32(_key(k0, k1), jnp.concatenate([x0, x1]))
  return out[:x0.shape[0]], out[x0.shape[0]:]


def _assert_threefry_matches(fn, k0, k1, x0, x1):
  x0, x1 = jnp.asarray(x0, jnp.uint32), jnp.asarray(x1, jnp.uint32)
  got = fn(jnp.uint32(k0), jnp.uint32(k1), x0, x1)
  want = _jax_threefry(k0, k1, x0, x1)
  for g, w in zip(got, want):
    assert g.dtype == jnp.uint32
    np.testing.assert_array_equal(g, w)


def _assert_fold_in_matches(fn, k0, k1, data):
  got = fn(_key(k0, k1), np.uint32(data))
  want = jax.random.fold_in(_key(k0, k1), np.uint32(data))
  assert got.dtype == jnp.uint32 and got.shape == (2,)
  np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("variant", VARIANTS)
@SETTINGS
@hypothesis.given(k0=WORD, k1=WORD, x=st.lists(st.tuples(WORD, WORD), min_size=3, max_size=3))
def test_threefry2x32_is_jax_threefry(variant, k0, k1, x):
  # Three pairs per example (one shape, one compile); the pairs are independent inputs.
  x0, x1 = zip(*x)
  _assert_threefry_matches(VARIANTS[variant](rng.threefry2x32), k0, k1, x0, x1)


@pytest.mark.parametrize("variant", VARIANTS)
@SETTINGS
@hypothesis.given(k0=WORD, k1=WORD, data=WORD)
def test_fold_in_is_jax_fold_in(variant, k0, k1, data):
  _assert_fold_in_matches(VARIANTS[variant](rng.fold_in), k0, k1, data)


@pytest.mark.parametrize("variant", VARIANTS)
@SETTINGS
@hypothesis.given(k0=WORD, k1=WORD, data=WORD)
def test_fold_in_of_a_typed_key_is_its_data(variant, k0, k1, data):
  typed = jax.random.wrap_key_data(_key(k0, k1), impl="threefry2x32")
  assert rng.raw_key(typed).dtype == jnp.uint32
  np.testing.assert_array_equal(rng.raw_key(typed), _key(k0, k1))
  got = VARIANTS[variant](rng.fold_in)(typed, np.uint32(data))
  np.testing.assert_array_equal(got, jax.random.key_data(jax.random.fold_in(typed, data)))


@pytest.mark.parametrize("variant", VARIANTS)
def test_fold_in_broadcasts_over_batched_keys_and_data(variant):
  # Each (key, datum) of a batch is folded on its own: equal to vmapping jax.random.fold_in.
  words = np.array(EDGES + (123456789, 987654321, 42), np.uint32)
  keys = np.stack([words, words[::-1]], axis=-1)  # [8, 2]
  data = np.roll(words, 3)  # [8]
  got = VARIANTS[variant](rng.fold_in)(keys, data)
  want = jax.vmap(jax.random.fold_in)(keys, data)
  assert got.shape == (8, 2)
  np.testing.assert_array_equal(got, want)
  # And one key against many data (as the runner folds a step index into a seed key).
  got = VARIANTS[variant](rng.fold_in)(keys[0], data)
  np.testing.assert_array_equal(got, jax.vmap(jax.random.fold_in, in_axes=(None, 0))(keys[0],
                                                                                   data))


@functools.lru_cache(maxsize=None)
def _words_fn(variant, num_words):
  return VARIANTS[variant](lambda key: rng.random_words(key, num_words))


@pytest.mark.parametrize("variant", VARIANTS)
@SETTINGS
@hypothesis.given(k0=WORD, k1=WORD, num_words=st.sampled_from([1, 2, 3, 4, 7]))
def test_random_words_are_fold_in_data(variant, k0, k1, num_words):
  # Word pair j is the data of jax.random.fold_in(key, j); an odd count drops the last word.
  got = _words_fn(variant, num_words)(_key(k0, k1))
  assert got.dtype == jnp.uint32 and got.shape == (num_words,)
  pairs = [jax.random.key_data(jax.random.fold_in(_key(k0, k1), j))
           for j in range((num_words + 1) // 2)]
  np.testing.assert_array_equal(got, np.concatenate(pairs)[:num_words])


def test_random_words_of_a_typed_key():
  typed = jax.random.key(7)
  np.testing.assert_array_equal(rng.random_words(typed, 4),
                                rng.random_words(jax.random.key_data(typed), 4))


# ------------------------------------------------------------------------------------------------
# The checks above have power: a Threefry with one constant wrong fails them.


def _mutants():
  """(name, rotations, parity) with one rotation constant or the parity changed."""
  out = []
  for group in range(2):
    for i in range(4):
      rotations = [list(r) for r in rng.ROTATIONS]
      rotations[group][i] += 1
      out.append((f"rotation[{group}][{i}]", tuple(map(tuple, rotations)), rng.PARITY))
  out.append(("parity", rng.ROTATIONS, np.uint32(rng.PARITY ^ 1)))
  return out


@pytest.mark.parametrize("name,rotations,parity", _mutants(), ids=[m[0] for m in _mutants()])
def test_a_wrong_constant_is_caught(monkeypatch, name, rotations, parity):
  monkeypatch.setattr(rng, "ROTATIONS", rotations)
  monkeypatch.setattr(rng, "PARITY", parity)
  # Fixed cases from the hypothesis strategies' edges: each mutant fails every check.
  with pytest.raises(AssertionError):
    _assert_threefry_matches(rng.threefry2x32, 0, 0, [0, UINT32_MAX], [0, 1])
  with pytest.raises(AssertionError):
    _assert_fold_in_matches(rng.fold_in, UINT32_MAX, 0, 0)
  with pytest.raises(AssertionError):
    # A fresh function, so that no trace with the real constants is reused.
    _assert_fold_in_matches(jax.jit(lambda k, d: rng.fold_in(k, d)), 1, 2**31, 5)
  monkeypatch.undo()
  _assert_fold_in_matches(rng.fold_in, UINT32_MAX, 0, 0)  # the real constants pass
