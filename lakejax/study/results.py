"""What a study returns: each arm's result and summary, its series, and selection by tags."""

from __future__ import annotations

import dataclasses
from typing import Any, Iterable

import jax
import numpy as np

from lakejax.runner import Timing
from lakejax.runner import TrainResult
from lakejax.study.spec import Arm
from lakejax.study.spec import Study

__all__ = ("ArmResult", "Extra", "Series", "StudyResult")


@dataclasses.dataclass(frozen=True)
class Series:
  """One curve's worth of runs: an unswept arm, or one value of a swept arm.

  Attributes:
    label: display name (`"Optimized MCTS, c = 1.4"` for a sweep value).
    tags: the arm's tags, plus `{param: value}` for a sweep value.
    result: its `TrainResult` with `[seeds, ...]` arrays (maps and seeds flattened into runs for
      a batch of maps).
    block: its summary block (`summary.series_block`).
  """

  label: str
  tags: dict
  result: TrainResult
  block: dict


@dataclasses.dataclass(frozen=True)
class ArmResult:
  """An arm's outcome. `result` arrays lead with `[P]` for a sweep and `[maps]` for maps.

  Attributes:
    arm: the `Arm`.
    result: its `TrainResult` as `run_experiment` returned it.
    timing: its `Timing` (wall time over every process that worked on it).
    optimum: the exact float64 optimum of its env (a float, or `[maps]` for a batch of maps).
    block: its `summary.json` block.
    series: one `Series` per sweep value (one for an unswept arm or a batch of maps).
  """

  arm: Arm
  result: TrainResult
  timing: Timing
  optimum: Any
  block: dict
  series: tuple[Series, ...]

  @property
  def tags(self) -> dict:
    return dict(self.arm.tags)


@dataclasses.dataclass(frozen=True)
class Extra:
  """A study's own analysis: merged into `summary.json`, appended to `REPORT.md`, and figures
  drawn by `figures(out)` after the standard ones (it saves them; its return value is unused)."""

  summary: dict = dataclasses.field(default_factory=dict)
  report: str = ""
  figures: Any = None  # Callable[[str], None] | None


def _matches(tags: dict, where: dict) -> bool:
  return all(k in tags and tags[k] == v for k, v in where.items())


@dataclasses.dataclass(frozen=True)
class StudyResult:
  """What `run_study` hands to the study's `analyse` hook and returns.

  Attributes:
    study: the `Study`.
    out: the output folder.
    config: the script's config as recorded in `summary.json`.
    arms: arm name -> `ArmResult`, in the study's order.
    summary: what `summary.json` holds (before the study's own `Extra`).
  """

  study: Study
  out: str
  config: dict
  arms: dict
  summary: dict

  def select(self, **where) -> list[ArmResult]:
    """The arms whose tags include every `tag=value` given, in the study's order."""
    return [a for a in self.arms.values() if _matches(a.arm.tags, where)]

  def series(self, **where) -> list[Series]:
    """Every series (sweep values apart) whose tags include every `tag=value` given."""
    return [s for a in self.arms.values() for s in a.series if _matches(s.tags, where)]

  def group(self, tag: str, items: Iterable | None = None) -> dict[Any, list]:
    """`{value: [items with tags[tag] == value]}` in first-seen order; `items` are arms (the
    default) or series, e.g. `done.group("map", done.series(algorithm="psrl"))`."""
    out = {}
    for item in self.arms.values() if items is None else items:
      tags = item.tags
      if tag in tags:
        out.setdefault(tags[tag], []).append(item)
    return out


def flatten_maps(result: TrainResult) -> TrainResult:
  """A batch of maps' `[maps, seeds, ...]` arrays as `[maps * seeds, ...]` runs."""
  return jax.tree.map(lambda x: np.reshape(x, (-1,) + np.shape(x)[2:]), result)
