"""Learning curves: the mean over seeds with a pointwise 95% band, against episodes or any x.

Curves are the mean over seeds with a band from `lakejax.stats.mean_ci` (percentile bootstrap
unless `method="normal"`, which the subtitle then says); smoothing (`lakejax.stats.smooth`, a
trailing mean over windows) is applied to each seed before the band is taken. A dashed black
line marks the exact optimum where one is given.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from matplotlib.figure import Figure

from lakejax import stats
from lakejax.plots import _figure
from lakejax.plots import style


def learning_curves(curves: Mapping[str, np.ndarray], episodes_per_window: int | None = None, *,
                    ylabel: str, title: str, x=None, path=None, optimum=None,
                    optimum_label: str = "exact optimum", smooth_window: int = 1,
                    level: float = 0.95, method: str = "bootstrap", xlabel: str = "episodes",
                    ylim=None, colors: Mapping[str, tuple] | None = None, xscale: str = "linear",
                    figsize=style.COLUMN_FIGSIZE, num_resamples: int = stats.DEFAULT_NUM_RESAMPLES
                    ) -> Figure:
  """Mean curve and 95% band over seeds per algorithm, against episodes (or any x).

  Args:
    curves: name -> `[seeds, windows]` (seed counts and lengths may differ between names).
    episodes_per_window: the x position of window `w` is `(w + 1) * episodes_per_window`, the
      episodes completed at its end.
    ylabel: y-axis label with its unit.
    title: first title line; the second says "mean and 95% CI over N seeds".
    x: instead of `episodes_per_window`, `[windows]` x positions (one array for all, or name ->
      array), e.g. the episodes of the greedy-policy evaluations, or env steps.
    path: output stem for PNG and PDF, or None to only return the figure.
    optimum: value of the dashed optimum line (None: no line).
    optimum_label: its legend label (the value is appended).
    smooth_window: trailing mean over this many windows, per seed, before the band (1: none).
    level, method, num_resamples: the band, as in `lakejax.stats.mean_ci`.
    xlabel, ylim, colors, figsize: presentation.
    xscale: "linear" or "log" (curves of very different lengths, such as 100 and 100,000
      episodes, are only both visible on a log axis).

  Returns:
    The Figure: one Axes whose `lines` are the algorithms' mean curves, in order, then the
    optimum line if any.
  """
  curves = _figure.check_mapping("curves", curves)
  if (episodes_per_window is None) == (x is None):
    raise ValueError("give exactly one of episodes_per_window and x")
  if xscale not in ("linear", "log"):
    raise ValueError(f"xscale must be 'linear' or 'log', got {xscale!r}")
  x_given = x
  if episodes_per_window is not None and (
      not isinstance(episodes_per_window, (int, np.integer)) or episodes_per_window < 1):
    raise ValueError(f"episodes_per_window must be an int >= 1, got {episodes_per_window!r}")
  colors = dict(colors or style.algorithm_colors(list(curves)))
  with style.new_figure(figsize) as fig:
    ax = fig.add_subplot()
    counts = []
    for i, (name, data) in enumerate(curves.items()):
      data = np.asarray(data)
      if data.ndim != 2:
        raise ValueError(f"curves[{name!r}] must be [seeds, windows], got shape {data.shape}")
      num_seeds, num_windows = data.shape
      if episodes_per_window is not None:
        x = (np.arange(num_windows) + 1) * int(episodes_per_window)
      else:
        x = np.asarray(x_given[name] if isinstance(x_given, Mapping) else x_given)
        if x.shape != (num_windows,):
          raise ValueError(f"x for {name!r} must have shape ({num_windows},), got {x.shape}")
      if smooth_window > 1:
        data = stats.smooth(data, smooth_window)
      ci = stats.mean_ci(data, axis=0, level=level, method=method, num_resamples=num_resamples)
      color = colors.get(name, f"C{i}")
      ax.plot(x, np.asarray(ci.estimate), color=color, label=f"{name} (n={num_seeds})")
      ax.fill_between(x, np.asarray(ci.low), np.asarray(ci.high), color=color, alpha=0.25,
                      linewidth=0)
      counts.append(num_seeds)
    _figure.optimum_line(ax, optimum, optimum_label)
    subtitle = f"mean \u00b1 {_figure.ci_text(level, method)}, {_figure.seeds_text(counts)}"
    if smooth_window > 1:
      if episodes_per_window is not None:
        span = smooth_window * int(episodes_per_window)
        subtitle += f"\nsmoothed: trailing mean of {span:,} episodes"
      else:
        subtitle += f"\nsmoothed: trailing mean of {smooth_window} points"
    ax.set_title(f"{title}\n{subtitle}", fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xscale(xscale)
    ax.xaxis.set_major_formatter(_figure.episodes_formatter())
    if ylim is not None:
      ax.set_ylim(*ylim)
    ax.legend(frameon=False, loc="best")
    return _figure.finish(fig, path)


def reward_curves(returns: Mapping[str, np.ndarray], episodes_per_window: int, path=None, *,
                  optimum=None, smooth_window: int = 10, **kwargs) -> Figure:
  """Average reward per episode (window means of `episode_return`), smoothed."""
  return learning_curves(returns, episodes_per_window, path=path, optimum=optimum,
                         smooth_window=smooth_window,
                         ylabel=kwargs.pop("ylabel", "average reward per episode"),
                         title=kwargs.pop("title", "Average reward"), **kwargs)


def steps_curves(lengths: Mapping[str, np.ndarray], episodes_per_window: int, path=None, *,
                 optimum=None, smooth_window: int = 10, **kwargs) -> Figure:
  """Steps per episode (window means of `episode_length`), smoothed. `optimum` may be the exact
  expected length of the optimal policy."""
  return learning_curves(lengths, episodes_per_window, path=path, optimum=optimum,
                         smooth_window=smooth_window,
                         optimum_label=kwargs.pop("optimum_label", "optimal policy"),
                         ylabel=kwargs.pop("ylabel", "steps per episode"),
                         title=kwargs.pop("title", "Steps per episode"),
                         **kwargs)


def success_curves(success: Mapping[str, np.ndarray], episodes_per_window: int, path=None, *,
                   optimum=None, smooth_window: int = 1, **kwargs) -> Figure:
  """Success rate per episode (window means of `success`, in [0, 1])."""
  return learning_curves(success, episodes_per_window, path=path, optimum=optimum,
                         smooth_window=smooth_window, ylim=kwargs.pop("ylim", (0.0, 1.0)),
                         ylabel=kwargs.pop("ylabel", "success rate (fraction of episodes)"),
                         title=kwargs.pop("title", "Success rate while learning"), **kwargs)


def greedy_success_curves(greedy_success: Mapping[str, np.ndarray], eval_episodes, path=None, *,
                          optimum=None, **kwargs) -> Figure:
  """Exact success probability of each seed's greedy policy at each evaluation.

  Args:
    greedy_success: name -> `[seeds, evals]`.
    eval_episodes: `[evals]` episodes completed at each evaluation, or name -> such an array.
  """
  return learning_curves(greedy_success, x=eval_episodes, path=path, optimum=optimum,
                         ylim=kwargs.pop("ylim", (0.0, 1.0)),
                         ylabel=kwargs.pop("ylabel", "success probability (exact)"),
                         title=kwargs.pop("title", "Greedy policy, exact success"), **kwargs)
