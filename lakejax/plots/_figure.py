"""What the figure modules share: saving on request, argument checks, subtitles, the optimum."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib import ticker
from matplotlib.figure import Figure

from lakejax.plots import style

OPTIMUM_STYLE = dict(color="black", linestyle="--", linewidth=0.9)


def finish(fig: Figure, path) -> Figure:
  """Saves `fig` under the stem `path` unless it is None; returns `fig`."""
  if path is not None:
    style.save_figure(fig, path)
  return fig


def episodes_formatter():
  def fmt(v, _):
    if abs(v) >= 1000:
      return f"{v / 1000:g}k"
    return f"{v:g}"

  return ticker.FuncFormatter(fmt)


def check_mapping(name: str, data) -> dict:
  if not isinstance(data, Mapping) or not data:
    raise ValueError(f"{name} must be a non-empty dict of name -> array, got {type(data).__name__}")
  return dict(data)


def seeds_text(counts: Sequence[int]) -> str:
  """"1000 seeds" when all algorithms have the same count, else a pointer to the labels."""
  counts = list(counts)
  if len(set(counts)) == 1:
    n = counts[0]
    return f"{n} seed" if n == 1 else f"{n} seeds"
  return "n seeds per label"


def ci_text(level: float, method: str) -> str:
  kind = "bootstrap" if method == "bootstrap" else "normal-approx."
  return f"{100 * level:g}% {kind} CI"


def optimum_line(ax, optimum, label, vertical=False):
  """The dashed line at `optimum` (nothing when it is None), labelled with its value."""
  if optimum is None:
    return
  optimum = float(optimum)
  if not np.isfinite(optimum):
    raise ValueError(f"optimum must be a finite number or None, got {optimum!r}")
  draw = ax.axvline if vertical else ax.axhline
  draw(optimum, label=f"{label} ({optimum:.3f})", **OPTIMUM_STYLE)
