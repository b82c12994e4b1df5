"""Execution times: grouped bars of seconds per algorithm and series, on a log scale."""

from __future__ import annotations

import re
from typing import Mapping

import numpy as np
from matplotlib.figure import Figure

from lakejax.plots import _figure
from lakejax.plots import style


def _seconds_text(seconds: float) -> str:
  return f"{seconds:,.0f}" if seconds >= 100 else f"{seconds:.3g}"


def _canonical(name: str) -> str:
  return re.sub(r"[^a-z0-9]", "", name.lower())


def execution_times(times, path=None, *, paper: Mapping[str, float] | None = None,
                    paper_label: str = "paper (reported)",
                    aliases: Mapping[str, str] | None = None, title: str = "Execution time",
                    subtitle: str | None = None, ylabel: str = "wall time (s, log scale)",
                    figsize=style.COLUMN_FIGSIZE) -> Figure:
  """Grouped bars of seconds per algorithm, log scale, a published series first if given.

  Args:
    times: algorithm -> seconds (one series, labelled "lakejax"), or series label -> (algorithm
      -> seconds), e.g. `{"lakejax, 1000 seeds": {...}, "lakejax per seed": {...}}`.
    path: output stem, or None.
    paper: a published series, algorithm -> seconds, drawn first in grey under `paper_label`;
      its spelling of the algorithm names is the one shown. None: no such series.
    paper_label: its legend label.
    aliases: our algorithm name -> the published name, where the names differ by more than case,
      spaces and punctuation (`"q_learning"` already matches `"Q-Learning"`).
    title, subtitle, ylabel, figsize: presentation (`subtitle` None: the title alone).

  Returns:
    The Figure; its Axes holds one bar (patch) per (series, algorithm) pair present, each
    labelled with its value.
  """
  if not isinstance(times, Mapping) or not times:
    raise ValueError("times must be a non-empty dict")
  if all(isinstance(v, Mapping) for v in times.values()):
    series = {str(k): dict(v) for k, v in times.items()}
  elif not any(isinstance(v, Mapping) for v in times.values()):
    series = {"lakejax": dict(times)}
  else:
    raise ValueError("times must map algorithm -> seconds, or series -> (algorithm -> seconds)")
  aliases = {_canonical(k): v for k, v in (aliases or {}).items()}
  if paper is not None:
    if paper_label in series:
      raise ValueError(f"paper_label {paper_label!r} is also a label of times")
    series = {paper_label: dict(paper), **series}

  # Algorithms matched across series by canonical name; the published spelling wins for display.
  display, order = {}, []
  for label, values in series.items():
    for alg, seconds in values.items():
      key = _canonical(aliases.get(_canonical(alg), alg))
      s = float(seconds)
      if not np.isfinite(s) or s <= 0:
        raise ValueError(f"times[{label!r}][{alg!r}] must be a positive number of seconds, "
                         f"got {seconds!r}")
      if key not in display:
        display[key] = alg
        order.append(key)
      if paper is not None and label == paper_label:
        display[key] = alg
  table = {label: {_canonical(aliases.get(_canonical(a), a)): float(v) for a, v in vals.items()}
           for label, vals in series.items()}

  with style.new_figure(figsize) as fig:
    ax = fig.add_subplot()
    num_series = len(table)
    width = 0.8 / num_series
    positions = np.arange(len(order))
    colors = ["0.6"] + [f"C{i}" for i in range(num_series)] if paper is not None else \
        [f"C{i}" for i in range(num_series)]
    for j, (label, vals) in enumerate(table.items()):
      xs = [positions[i] + (j - (num_series - 1) / 2) * width for i, k in enumerate(order)
            if k in vals]
      ys = [vals[k] for k in order if k in vals]
      bars = ax.bar(xs, ys, width=width * 0.95, label=label, color=colors[j])
      ax.bar_label(bars, labels=[_seconds_text(y) for y in ys], fontsize=5.5, padding=1)
    ax.set_yscale("log")
    ax.set_xticks(positions, [display[k] for k in order])
    ax.set_ylabel(ylabel)
    low, high = ax.get_ylim()
    ax.set_ylim(low, high * 3.0)  # Room for the value labels.
    ax.set_title(title if subtitle is None else f"{title}\n{subtitle}", fontsize=8)
    fig.legend(frameon=False, loc="outside lower center", ncols=min(num_series, 2))
    return _figure.finish(fig, path)
