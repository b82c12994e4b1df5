"""Kill-and-rerun at a chosen point, in one process: Ctrl-C right after the n-th checkpoint."""

from __future__ import annotations

import contextlib

import pytest

from lakejax._src import carry


@contextlib.contextmanager
def interrupted_after_saves(monkeypatch, count: int):
  """Within the block, the `count`-th checkpoint a run saves is written and then the run gets a
  `KeyboardInterrupt` (as Ctrl-C between two chunks); the block must raise it. Yields the list
  of the paths saved so far; the real saver is back after the block."""
  saves: list[str] = []
  real_save = carry.save_checkpoint

  def save_then_interrupt(*args):
    real_save(*args)
    saves.append(args[0])
    if len(saves) == count:
      raise KeyboardInterrupt

  monkeypatch.setattr(carry, "save_checkpoint", save_then_interrupt)
  try:
    with pytest.raises(KeyboardInterrupt):
      yield saves
  finally:
    monkeypatch.setattr(carry, "save_checkpoint", real_save)
