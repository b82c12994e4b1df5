"""Spreads across seeds: each algorithm's per-seed scores as violins or histograms."""

from __future__ import annotations

from typing import Mapping

import numpy as np
from matplotlib.figure import Figure

from lakejax import stats
from lakejax.plots import _figure
from lakejax.plots import style


def final_success_distribution(final: Mapping[str, np.ndarray], path=None, *, optimum=None,
                               optimum_label: str = "exact optimum", kind: str = "violin",
                               ylabel: str = "final success rate",
                               title: str = "Final success across seeds",
                               subtitle: str | None = None, level: float = 0.95,
                               colors: Mapping[str, tuple] | None = None,
                               figsize=style.COLUMN_FIGSIZE) -> Figure:
  """Distribution over seeds of each algorithm's final score.

  Args:
    final: name -> `[seeds]`, e.g. `lakejax.stats.tail_mean(success, 0.1)`.
    path: output stem, or None.
    optimum: the dashed optimum line (horizontal for violins, vertical for histograms).
    kind: `"violin"` (a violin per algorithm, seeds as jittered dots, the mean as a white
      diamond with its 95% bootstrap CI as a bar) or `"hist"` (step histograms on shared bins).
    ylabel: the score's label (the x label for histograms).
    title, subtitle: presentation (default subtitle: the seed counts and what is drawn).
    level: the mean's interval level.
    colors, figsize: presentation.

  Returns:
    The Figure. Its Axes' `lines` hold only the optimum line (if any); the data are collections
    (violins, dots, means) or patches (histograms).
  """
  final = _figure.check_mapping("final", final)
  if kind not in ("violin", "hist"):
    raise ValueError(f"kind must be 'violin' or 'hist', got {kind!r}")
  data = {}
  for name, x in final.items():
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 or x.size == 0 or not np.isfinite(x).all():
      raise ValueError(f"final[{name!r}] must be a non-empty [seeds] array of finite numbers, got "
                       f"shape {x.shape}")
    data[name] = x
  colors = dict(colors or style.algorithm_colors(list(data)))
  counts = [x.size for x in data.values()]
  with style.new_figure(figsize) as fig:
    ax = fig.add_subplot()
    if kind == "violin":
      rng = np.random.default_rng(0)  # Jitter only; fixed so the figure is reproducible.
      for i, (name, x) in enumerate(data.items()):
        pos = i + 1
        color = colors.get(name, f"C{i}")
        if np.ptp(x) > 0 and x.size > 1:
          parts = ax.violinplot([x], positions=[pos], widths=0.8, showextrema=False)
          for body in parts["bodies"]:
            body.set_facecolor(color)
            body.set_alpha(0.35)
            body.set_edgecolor(color)
        ax.scatter(pos + rng.uniform(-0.12, 0.12, x.size), x, s=2, color=color, alpha=0.35,
                   linewidths=0, rasterized=True)
        ci = stats.mean_ci(x, level=level)
        ax.vlines(pos, float(ci.low), float(ci.high), color="black", linewidth=1.0)
        ax.scatter([pos], [float(ci.estimate)], marker="D", s=14, color="white",
                   edgecolors="black", linewidths=0.7, zorder=3)
      ax.set_xticks(np.arange(1, len(data) + 1), [f"{n}\n(n={x.size})" for n, x in data.items()])
      ax.set_ylabel(ylabel)
      _figure.optimum_line(ax, optimum, optimum_label)
      default_subtitle = (f"dots: {_figure.seeds_text(counts)}; "
                          f"diamond, bar: mean, {100 * level:g}% CI")
    else:
      everything = np.concatenate(list(data.values()))
      bins = np.histogram_bin_edges(everything, bins=min(30, max(5, int(np.sqrt(everything.size)))))
      if bins[0] == bins[-1]:
        bins = np.array([bins[0] - 0.5, bins[0] + 0.5])
      for i, (name, x) in enumerate(data.items()):
        ax.hist(x, bins=bins, histtype="step", color=colors.get(name, f"C{i}"), linewidth=1.1,
                label=f"{name} (n={x.size})")
      ax.set_xlabel(ylabel)
      ax.set_ylabel("seeds")
      _figure.optimum_line(ax, optimum, optimum_label, vertical=True)
      default_subtitle = _figure.seeds_text(counts)
    if optimum is not None or kind == "hist":
      ax.legend(frameon=False, loc="best")
    sub = default_subtitle if subtitle is None else subtitle
    ax.set_title(f"{title}\n{sub}" if sub else title, fontsize=8)
    return _figure.finish(fig, path)
