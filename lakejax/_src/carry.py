"""The carry between chunks: what a run's checkpoint file holds, saved after every chunk.

The file format itself (atomic `.npz` of plain arrays and JSON metadata) is `lakejax.checkpoint`.
Here: the agent states under `state/<i>`, the metrics so far under `metrics/<name>`, and the
metadata `identity`, `chunks_done`, `num_chunks`, `run_s`, `compile_s`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from lakejax import checkpoint
from lakejax.layout import RunLayout

# Every run records decision_gap (`runner.advance`'s decision gaps, on in every driven run).
METRIC_NAMES = ("success", "episode_return", "episode_length", "greedy_success", "decision_gap")
REGRET_METRIC_NAMES = ("regret", "realized_regret")  # only in runs with regret=True


def metric_names(regret: bool = False) -> tuple[str, ...]:
  """The metrics a run records (and its checkpoint carries)."""
  return METRIC_NAMES + (REGRET_METRIC_NAMES if regret else ())


class Progress(NamedTuple):
  """What a checkpoint file holds besides the agent states."""

  metrics: dict  # name -> [runs, windows or evals] float32, zeros where not yet run
  chunks_done: int
  run_s: float  # seconds spent running chunks, over every process that worked on the run
  # Seconds to lower and compile the run's chunk program, as measured by the process that last
  # ran chunks of it; None where the file does not record it.
  compile_s: float | None = None


def empty_progress(num_runs: int, layout: RunLayout, regret: bool = False) -> Progress:
  """No chunk done: every metric zeros, `[runs, windows]` (`[runs, evals]` for greedy)."""
  shape = {"greedy_success": (num_runs, layout.num_evals)}
  return Progress(
      metrics={name: np.zeros(shape.get(name, (num_runs, layout.num_windows)), np.float32)
               for name in metric_names(regret)},
      chunks_done=0, run_s=0.0)


def restore_checkpoint(path: str, identity: dict, states_like, layout: RunLayout,
                       regret: bool = False):
  """`(host states, Progress)` from the checkpoint at `path`; `ValueError` saying what to do
  when it belongs to another run or cannot be read."""
  try:
    arrays, meta = checkpoint.load_arrays(path)
  except ValueError as e:
    raise ValueError(f"{e}; delete {path} to start this run over") from None
  if meta.get("identity") != identity:
    theirs = meta.get("identity") if isinstance(meta.get("identity"), dict) else {}
    differ = sorted(k for k in set(identity) | set(theirs) if theirs.get(k) != identity.get(k))
    raise ValueError(
        f"checkpoint {path} was written for another run (differs in {differ}); use another "
        "output path, or delete the file to start this run over")
  try:
    states = checkpoint.arrays_to_tree(arrays, "state", states_like)
    progress = empty_progress(jax.tree.leaves(states_like)[0].shape[0], layout, regret)
    for name, empty in progress.metrics.items():
      value = arrays[f"metrics/{name}"]
      if value.shape != empty.shape or value.dtype != empty.dtype:
        raise ValueError(f"metrics/{name} has shape {value.shape}, expected {empty.shape}")
      progress.metrics[name] = value
    chunks_done, run_s = int(meta["chunks_done"]), float(meta["run_s"])
    compile_s = meta.get("compile_s")  # absent from files that do not record it
    compile_s = None if compile_s is None else float(compile_s)
  except (KeyError, TypeError, ValueError) as e:
    raise ValueError(f"checkpoint {path} is damaged ({e}); delete it to start this run over") from e
  return states, progress._replace(chunks_done=chunks_done, run_s=run_s, compile_s=compile_s)


def checkpoint_progress(path) -> tuple[int, int] | None:
  """`(chunks_done, num_chunks)` of the checkpoint at `path`, from its metadata alone; None
  where there is no file or it cannot be read (a run then says so when it resumes)."""
  try:
    meta = checkpoint.load_meta(path)
    return int(meta["chunks_done"]), int(meta["num_chunks"])
  except (FileNotFoundError, ValueError, KeyError, TypeError):
    return None


def save_checkpoint(path: str, identity: dict, host_states, progress: Progress,
                    num_chunks: int) -> None:
  """Writes the carry after a chunk, atomically (process 0 only: see `sharding.writes_files`)."""
  arrays = checkpoint.tree_to_arrays(host_states, "state")
  arrays.update({f"metrics/{k}": v for k, v in progress.metrics.items()})
  checkpoint.save_arrays(path, arrays, {
      "identity": identity, "chunks_done": progress.chunks_done, "num_chunks": num_chunks,
      "run_s": progress.run_s, "compile_s": progress.compile_s})
