"""Sweeps: scores with 95% bands against a swept parameter (c, simulations per move, ...)."""

from __future__ import annotations

from typing import Mapping

import numpy as np
from matplotlib import ticker
from matplotlib.figure import Figure

from lakejax.plots import _figure
from lakejax.plots import style


def score_vs_param(panels: Mapping[str, Mapping[str, tuple]], path=None, *, xlabel: str,
                   ylabel: str = "success probability", title: str | None = None,
                   optimum=None, optimum_label: str = "exact optimum", xscale: str = "linear",
                   linthresh: float = 0.25, ylim=(0.0, 1.0),
                   colors: Mapping[str, tuple] | None = None, figsize=None,
                   ticks_at_values: bool = True, max_columns: int = 3) -> Figure:
  """Scores with 95% bands against a parameter, one panel per score, one line per series.

  Args:
    panels: panel title -> (series label -> `(x [P], estimate [P], low [P], high [P])`), e.g.
      `{"final success": {"Optimized MCTS": (grid, mean, low, high)}}`.
    path: output stem, or None.
    xlabel, ylabel, title: labels; `title` goes above all panels.
    optimum: the dashed optimum line in every panel (None: none).
    xscale: "linear", "log", or "symlog" (linear below `linthresh`, so that 0 fits: c = 0); the
      x axis is ticked at the union of the series' x values.
    ylim, colors, figsize: presentation (default width: one column per panel, up to two; one
      row of that height per `max_columns` panels).
    ticks_at_values: tick the x axis at the series' x values (a grid such as simulation
      counts); False: matplotlib's own ticks (measured x such as seconds, which differ per
      point).
    max_columns: panels per row; more panels wrap onto further rows, so titles stay legible.

  Returns:
    The Figure, one Axes per panel; each Axes' `lines` are the series, then the optimum line.
  """
  panels = _figure.check_mapping("panels", panels)
  if xscale not in ("linear", "log", "symlog"):
    raise ValueError(f"xscale must be 'linear', 'log' or 'symlog', got {xscale!r}")
  names = list(dict.fromkeys(name for series in panels.values() for name in series))
  colors = dict(colors or style.algorithm_colors(names))
  if not isinstance(max_columns, int) or max_columns < 1:
    raise ValueError(f"max_columns must be an int >= 1, got {max_columns!r}")
  columns = min(len(panels), max_columns)
  rows = -(-len(panels) // columns)
  width, height = style.WIDE_FIGSIZE if len(panels) > 1 else style.COLUMN_FIGSIZE
  figsize = figsize or (width, height * rows)
  with style.new_figure(figsize) as fig:
    grid = fig.subplots(rows, columns, sharey=True, squeeze=False).ravel()
    for ax in grid[len(panels):]:
      ax.remove()  # the last row's empty places
    axes = grid[:len(panels)]
    for i, (ax, (panel, series)) in enumerate(zip(axes, panels.items())):
      ticks = set()
      series = _figure.check_mapping(f"panels[{panel!r}]", series)
      for name, (x, estimate, low, high) in series.items():
        x = np.asarray(x, np.float64)
        if not (x.shape == np.shape(estimate) == np.shape(low) == np.shape(high)) or x.ndim != 1:
          raise ValueError(f"panels[{panel!r}][{name!r}] must be four [P] arrays of one length")
        style.band(ax, x, estimate, low, high, label=name, color=colors.get(name), marker="o")
        ticks.update(x.tolist())
      _figure.optimum_line(ax, optimum, optimum_label)
      ticks = sorted(ticks)
      if xscale == "symlog":
        ax.set_xscale("symlog", linthresh=linthresh, linscale=0.5)
        ax.set_xlim(min(0.0, ticks[0]), ticks[-1] * 1.15 if ticks[-1] > 0 else 1.0)
      else:
        ax.set_xscale(xscale)
      if ticks_at_values:
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.xaxis.set_minor_locator(ticker.NullLocator())
      if i + columns >= len(panels):  # the lowest panel of its column
        ax.set_xlabel(xlabel)
      if i % columns == 0:
        ax.set_ylabel(ylabel)
      ax.set_title(panel, fontsize=8)
      if ylim is not None:
        ax.set_ylim(*ylim)
    axes[-1].legend(frameon=False, loc="best")
    if title:
      fig.suptitle(title, fontsize=8)
    return _figure.finish(fig, path)
