"""Atomic, pickle-free saving and loading of pytrees of arrays (checkpoints and results).

Files are `.npz` archives of plain arrays plus a JSON string for metadata. Writing goes to a
temporary file in the same folder that is then renamed over the target (`os.replace` is atomic
on POSIX), so an interrupted write never leaves a half-written file under the final name.
Loading uses `allow_pickle=False`, so a results folder from someone else is safe to open.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from typing import Any

import jax
import numpy as np

_META_KEY = "__meta_json__"


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
  """Writes `data` to `path` atomically (temporary file + fsync + rename)."""
  path = os.fspath(path)
  folder = os.path.dirname(os.path.abspath(path))
  os.makedirs(folder, exist_ok=True)
  fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=folder)
  try:
    with os.fdopen(fd, "wb") as f:
      f.write(data)
      f.flush()
      os.fsync(f.fileno())
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.unlink(tmp)
    raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
  atomic_write_bytes(path, text.encode("utf-8"))


def save_arrays(path: str | os.PathLike, arrays: dict[str, Any], meta: dict | None = None) -> None:
  """Saves named arrays and JSON-able `meta` to an `.npz`, atomically."""
  import io

  payload = {name: np.asarray(value) for name, value in arrays.items()}
  if _META_KEY in payload:
    raise ValueError(f"array name {_META_KEY!r} is reserved")
  for name, value in payload.items():
    if value.dtype.hasobject:
      # It would be pickled, and `load_arrays` (rightly) refuses to unpickle.
      raise ValueError(f"array {name!r} has dtype object: only plain numeric arrays can be saved")
  payload[_META_KEY] = np.asarray(json.dumps(meta or {}, sort_keys=True))
  buffer = io.BytesIO()
  np.savez(buffer, **payload)
  atomic_write_bytes(path, buffer.getvalue())


def _read(path: str, reader):
  """`reader()`'s `(arrays, meta)`, with every way a file can fail to be a lakejax `.npz` (but
  its absence) as one `ValueError` naming the path."""
  try:
    arrays, meta = reader()
  except FileNotFoundError:
    raise
  except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as e:
    raise ValueError(f"cannot load {path!r} as a lakejax .npz (no pickles allowed): {e}") from e
  if not isinstance(meta, dict):
    raise ValueError(f"cannot load {path!r}: its metadata is not a JSON object")
  return arrays, meta


def load_arrays(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
  """Loads what `save_arrays` wrote, never unpickling. Returns `(arrays, meta)`.

  Raises `ValueError` for a file that holds pickled objects or is not a readable `.npz` (e.g.
  truncated), and `FileNotFoundError` when there is no file.
  """
  path = os.fspath(path)

  def reader():
    data = np.load(path, allow_pickle=False)
    if not isinstance(data, np.lib.npyio.NpzFile):
      raise ValueError("it holds a single array, not an .npz archive")
    with data:
      arrays = {name: data[name] for name in data.files if name != _META_KEY}
      meta = json.loads(str(data[_META_KEY])) if _META_KEY in data.files else {}
    return arrays, meta

  return _read(path, reader)


def load_meta(path: str | os.PathLike) -> dict:
  """The metadata `save_arrays` wrote, without reading the arrays; errors as `load_arrays`."""
  path = os.fspath(path)

  def reader():
    with zipfile.ZipFile(path) as z:
      with z.open(_META_KEY + ".npy") as f:
        return None, json.loads(str(np.lib.format.read_array(f, allow_pickle=False)))

  return _read(path, reader)[1]


def tree_to_arrays(tree, prefix: str) -> dict[str, np.ndarray]:
  """Flattens a pytree of arrays into `{f"{prefix}/{i}": leaf}` (leaf order of `jax.tree`)."""
  leaves = jax.tree.leaves(tree)
  return {f"{prefix}/{i}": np.asarray(leaf) for i, leaf in enumerate(leaves)}


def arrays_to_tree(arrays: dict[str, np.ndarray], prefix: str, like):
  """Inverse of `tree_to_arrays`, with `like` (a pytree or its `jax.eval_shape`) giving the
  structure. Raises `ValueError` when leaves are missing or shapes/dtypes differ."""
  leaves, treedef = jax.tree.flatten(like)
  restored = []
  for i, ref in enumerate(leaves):
    name = f"{prefix}/{i}"
    if name not in arrays:
      raise ValueError(f"checkpoint is missing array {name!r}: it was written by another program")
    value = arrays[name]
    if tuple(value.shape) != tuple(ref.shape) or value.dtype != ref.dtype:
      raise ValueError(
          f"checkpoint array {name!r} has shape {value.shape} dtype {value.dtype}, expected "
          f"{tuple(ref.shape)} {ref.dtype}: it was written for another config")
    restored.append(value)
  extra = [n for n in arrays if n.startswith(prefix + "/") and int(n.split("/")[-1]) >= len(leaves)]
  if extra:
    raise ValueError(f"checkpoint has unexpected arrays {extra[:3]}: it was written for another "
                     "config")
  return jax.tree.unflatten(treedef, restored)
