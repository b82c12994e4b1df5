"""Paper figures: learning curves with 95% bands over seeds, timings, policy maps, spreads.

Every function takes plain arrays (NumPy or JAX), draws on a new `matplotlib.figure.Figure` (no
pyplot, no global backend change, nothing shown), and when `path` is given writes
`<path>.png` and `<path>.pdf` (a `.png`/`.pdf` suffix on `path` is dropped; folders are
created; each file is written to a temporary name and renamed, so a reader never sees half a
file). It returns the Figure, so callers and tests can inspect its Axes.

Sizes fit a paper column (`COLUMN_FIGSIZE`, 3.4 x 2.6 in) or a two-column figure
(`WIDE_FIGSIZE`), with 8 pt text. Curves are the mean over seeds with a pointwise 95% band from
`lakejax.stats.mean_ci` (percentile bootstrap unless `method="normal"`, which the subtitle then
says); smoothing (`lakejax.stats.smooth`, a trailing mean over windows) is applied to each seed
before the band is taken. A dashed black line marks the exact optimum where one is given.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib import colors as mcolors
from matplotlib import ticker

from lakejax import maps
from lakejax import stats

COLUMN_FIGSIZE = (3.4, 2.6)  # inches: one column of a two-column paper
WIDE_FIGSIZE = (7.0, 2.6)  # inches: across both columns
DPI = 200  # PNG resolution; a column figure is 680 x 520 pixels.

# Execution times reported by the paper (seconds for 100,000 episodes, one run, its machine).
PAPER_SECONDS: dict[str, float] = {
    "Optimized MCTS": 48.41,
    "MCTS with Policy": 1758.52,
    "Q-Learning": 42.74,
}
PAPER_LABEL = "paper (reported)"

ARROWS = {0: (-1.0, 0.0), 1: (0.0, 1.0), 2: (1.0, 0.0), 3: (0.0, -1.0)}  # action -> (dcol, drow)

_STYLE = {
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "legend.fontsize": 6.5,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "lines.linewidth": 1.2,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "pdf.fonttype": 42,  # TrueType text in PDFs, editable and searchable.
    "svg.fonttype": "none",
}
_OPTIMUM_STYLE = dict(color="black", linestyle="--", linewidth=0.9)


# ------------------------------------------------------------------------------------------------
# Helpers


def _new_figure(figsize) -> Figure:
  fig = Figure(figsize=figsize, layout="constrained")
  FigureCanvasAgg(fig)
  return fig


@contextlib.contextmanager
def new_figure(figsize=COLUMN_FIGSIZE):
  """A blank Figure in lakejax's style, for figures of your own: `with new_figure() as fig:`.
  Save it with `save_figure`."""
  with _style():
    yield _new_figure(figsize)


def band(ax, x, estimate, low, high, *, label: str | None = None, color=None,
         marker: str | None = None) -> None:
  """A mean line with a shaded interval band along `x` (all `[N]`)."""
  line, = ax.plot(np.asarray(x), np.asarray(estimate), marker=marker, markersize=3, color=color,
                  label=label)
  ax.fill_between(np.asarray(x), np.asarray(low), np.asarray(high), color=line.get_color(),
                  alpha=0.25, linewidth=0)


def save_figure(fig: Figure, path) -> tuple[Path, Path]:
  """Writes `fig` to `<path>.png` and `<path>.pdf` atomically; returns the two paths."""
  stem = Path(path)
  if stem.suffix.lower() in (".png", ".pdf"):
    stem = stem.with_suffix("")
  stem.parent.mkdir(parents=True, exist_ok=True)
  written = []
  for fmt in ("png", "pdf"):
    final = stem.parent / f"{stem.name}.{fmt}"
    tmp = stem.parent / f".{stem.name}.{os.getpid()}.tmp.{fmt}"
    # No creation date: the same figure gives the same bytes.
    metadata = {"CreationDate": None} if fmt == "pdf" else {"Software": None}
    try:
      fig.savefig(tmp, format=fmt, dpi=DPI, metadata=metadata)
      os.replace(tmp, final)
    finally:
      if tmp.exists():
        tmp.unlink()
    written.append(final)
  return written[0], written[1]


@contextlib.contextmanager
def _style():
  with matplotlib.rc_context(_STYLE):
    yield


def _finish(fig: Figure, path) -> Figure:
  if path is not None:
    save_figure(fig, path)
  return fig


def algorithm_colors(names: Sequence[str]) -> dict[str, tuple]:
  """A fixed color per algorithm, by position: pass the names in the same order everywhere."""
  cycle = matplotlib.colormaps["tab10"].colors
  return {name: cycle[i % len(cycle)] for i, name in enumerate(names)}


def sequential_colors(names: Sequence[str]) -> dict[str, tuple]:
  """Colors along viridis, for ordered series such as the values of a swept parameter."""
  cmap = matplotlib.colormaps["viridis"]
  return {name: cmap(0.9 * i / max(1, len(names) - 1)) for i, name in enumerate(names)}


def _episodes_formatter():
  def fmt(v, _):
    if abs(v) >= 1000:
      return f"{v / 1000:g}k"
    return f"{v:g}"

  return ticker.FuncFormatter(fmt)


def _check_mapping(name: str, data) -> dict:
  if not isinstance(data, Mapping) or not data:
    raise ValueError(f"{name} must be a non-empty dict of name -> array, got {type(data).__name__}")
  return dict(data)


def _seeds_text(counts: Sequence[int]) -> str:
  """"1000 seeds" when all algorithms have the same count, else a pointer to the labels."""
  counts = list(counts)
  if len(set(counts)) == 1:
    n = counts[0]
    return f"{n} seed" if n == 1 else f"{n} seeds"
  return "n seeds per label"


def _ci_text(level: float, method: str) -> str:
  kind = "bootstrap" if method == "bootstrap" else "normal-approx."
  return f"{100 * level:g}% {kind} CI"


def _optimum_line(ax, optimum, label, vertical=False):
  if optimum is None:
    return
  optimum = float(optimum)
  if not np.isfinite(optimum):
    raise ValueError(f"optimum must be a finite number or None, got {optimum!r}")
  draw = ax.axvline if vertical else ax.axhline
  draw(optimum, label=f"{label} ({optimum:.3f})", **_OPTIMUM_STYLE)


# ------------------------------------------------------------------------------------------------
# Learning curves (figures 1-4)


def learning_curves(curves: Mapping[str, np.ndarray], episodes_per_window: int | None = None, *,
                    ylabel: str, title: str, x=None, path=None, optimum=None,
                    optimum_label: str = "exact optimum", smooth_window: int = 1,
                    level: float = 0.95, method: str = "bootstrap", xlabel: str = "episodes",
                    ylim=None, colors: Mapping[str, tuple] | None = None, xscale: str = "linear",
                    figsize=COLUMN_FIGSIZE, num_resamples: int = stats.DEFAULT_NUM_RESAMPLES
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
  curves = _check_mapping("curves", curves)
  if (episodes_per_window is None) == (x is None):
    raise ValueError("give exactly one of episodes_per_window and x")
  if xscale not in ("linear", "log"):
    raise ValueError(f"xscale must be 'linear' or 'log', got {xscale!r}")
  x_given = x
  if episodes_per_window is not None and (
      not isinstance(episodes_per_window, (int, np.integer)) or episodes_per_window < 1):
    raise ValueError(f"episodes_per_window must be an int >= 1, got {episodes_per_window!r}")
  colors = dict(colors or algorithm_colors(list(curves)))
  with _style():
    fig = _new_figure(figsize)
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
    _optimum_line(ax, optimum, optimum_label)
    subtitle = f"mean \u00b1 {_ci_text(level, method)}, {_seeds_text(counts)}"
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
    ax.xaxis.set_major_formatter(_episodes_formatter())
    if ylim is not None:
      ax.set_ylim(*ylim)
    ax.legend(frameon=False, loc="best")
    return _finish(fig, path)


def reward_curves(returns: Mapping[str, np.ndarray], episodes_per_window: int, path=None, *,
                  optimum=None, smooth_window: int = 10, **kwargs) -> Figure:
  """Figure 1: average reward per episode (window means of `episode_return`), smoothed."""
  return learning_curves(returns, episodes_per_window, path=path, optimum=optimum,
                         smooth_window=smooth_window,
                         ylabel=kwargs.pop("ylabel", "average reward per episode"),
                         title=kwargs.pop("title", "Average reward"), **kwargs)


def steps_curves(lengths: Mapping[str, np.ndarray], episodes_per_window: int, path=None, *,
                 optimum=None, smooth_window: int = 10, **kwargs) -> Figure:
  """Figure 2: steps per episode (window means of `episode_length`; the paper's "convergence
  rate"), smoothed. `optimum` may be the exact expected length of the optimal policy."""
  return learning_curves(lengths, episodes_per_window, path=path, optimum=optimum,
                         smooth_window=smooth_window,
                         optimum_label=kwargs.pop("optimum_label", "optimal policy"),
                         ylabel=kwargs.pop("ylabel", "steps per episode"),
                         title=kwargs.pop("title", 'Steps per episode (paper: "convergence rate")'),
                         **kwargs)


def success_curves(success: Mapping[str, np.ndarray], episodes_per_window: int, path=None, *,
                   optimum=None, smooth_window: int = 1, **kwargs) -> Figure:
  """Figure 3: success rate per episode (window means of `success`, in [0, 1])."""
  return learning_curves(success, episodes_per_window, path=path, optimum=optimum,
                         smooth_window=smooth_window, ylim=kwargs.pop("ylim", (0.0, 1.0)),
                         ylabel=kwargs.pop("ylabel", "success rate (fraction of episodes)"),
                         title=kwargs.pop("title", "Success rate while learning"), **kwargs)


def greedy_success_curves(greedy_success: Mapping[str, np.ndarray], eval_episodes, path=None, *,
                          optimum=None, **kwargs) -> Figure:
  """Figure 4: exact success probability of each seed's greedy policy at each evaluation.

  Args:
    greedy_success: name -> `[seeds, evals]`.
    eval_episodes: `[evals]` episodes completed at each evaluation, or name -> such an array.
  """
  return learning_curves(greedy_success, x=eval_episodes, path=path, optimum=optimum,
                         ylim=kwargs.pop("ylim", (0.0, 1.0)),
                         ylabel=kwargs.pop("ylabel", "success probability (exact)"),
                         title=kwargs.pop("title", "Greedy policy, exact success"), **kwargs)


# ------------------------------------------------------------------------------------------------
# Execution time (figure 5)


def _seconds_text(seconds: float) -> str:
  return f"{seconds:,.0f}" if seconds >= 100 else f"{seconds:.3g}"


def _canonical(name: str) -> str:
  return re.sub(r"[^a-z0-9]", "", name.lower())


def execution_times(times, path=None, *, paper: Mapping[str, float] | None = PAPER_SECONDS,
                    aliases: Mapping[str, str] | None = None, title: str = "Execution time",
                    subtitle: str | None = "paper: one run of 100,000 episodes",
                    ylabel: str = "wall time (s, log scale)", figsize=COLUMN_FIGSIZE) -> Figure:
  """Figure 5: grouped bars of seconds per algorithm, log scale, the paper's numbers first.

  Args:
    times: algorithm -> seconds (one series, labelled "lakejax"), or series label -> (algorithm
      -> seconds), e.g. `{"lakejax, 1000 seeds": {...}, "lakejax per seed": {...}}`.
    path: output stem, or None.
    paper: the paper's series (`PAPER_SECONDS`); None leaves it out.
    aliases: our algorithm name -> the paper's name, where the names differ by more than case,
      spaces and punctuation (`"q_learning"` already matches `"Q-Learning"`).
    title, subtitle, ylabel, figsize: presentation.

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
    series = {PAPER_LABEL: dict(paper), **series}

  # Algorithms matched across series by canonical name; the paper's spelling wins for display.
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
      if label == PAPER_LABEL:
        display[key] = alg
  table = {label: {_canonical(aliases.get(_canonical(a), a)): float(v) for a, v in vals.items()}
           for label, vals in series.items()}

  with _style():
    fig = _new_figure(figsize)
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
    return _finish(fig, path)


# ------------------------------------------------------------------------------------------------
# Policy maps (figure 6)


def _check_tiles(tiles) -> np.ndarray:
  t = np.asarray(tiles)
  if t.ndim != 2 or t.size == 0 or t.dtype.kind not in "iu":
    raise ValueError(f"tiles must be a non-empty [nrow, ncol] int array, got shape {t.shape}, "
                     f"dtype {t.dtype}")
  if not np.isin(t, [maps.START, maps.FROZEN, maps.HOLE, maps.GOAL]).all():
    raise ValueError("tiles must hold codes S=0, F=1, H=2, G=3")
  return t


def policy_maps(tiles, policies: Mapping[str, np.ndarray],
                values: Mapping[str, np.ndarray] | None = None, path=None, *,
                value_label: str = "value", title: str | None = None,
                annotations: Mapping[str, str] | None = None, vmin=None, vmax=None,
                cmap: str = "viridis", figsize=None) -> Figure:
  """Figure 6: the map with each agent's greedy policy as arrows over a value heatmap.

  One panel per agent. Holes and goals are dark tiles marked `H` and `G` (no arrow: the episode
  is over there); the start is marked `S`. All panels share one color scale.

  Args:
    tiles: `[nrow, ncol]` tile codes (`lakejax.maps`: S=0, F=1, H=2, G=3).
    policies: name -> `[S]` actions (0 left, 1 down, 2 right, 3 up), `S = nrow * ncol`, row-major.
      For many seeds pass one seed's policy or `lakejax.stats.modal_policy`.
    values: name -> `[S]` values drawn as the heatmap (e.g. `max_a Q(s, a)`, or the exact success
      from each state, `evaluate_policy(env, policy).success_by_state`); None: no heatmap.
    path: output stem, or None.
    value_label: colorbar label.
    title: figure title (None: none).
    annotations: name -> extra text under the panel title (e.g. "exact success 0.740").
    vmin, vmax, cmap: color scale (default: the range over all panels).
    figsize: default `(1.9 * panels + 0.8, 2.4)` inches, at most `WIDE_FIGSIZE` wide.

  Returns:
    The Figure: one Axes per agent (then the colorbar's), each with one quiver of one arrow per
    non-terminal tile.
  """
  t = _check_tiles(tiles)
  nrow, ncol = t.shape
  num_states = nrow * ncol
  policies = _check_mapping("policies", policies)
  if values is not None:
    values = _check_mapping("values", values)
    if set(values) != set(policies):
      raise ValueError(f"values and policies must have the same names, got {sorted(values)} "
                       f"and {sorted(policies)}")
  pol, val = {}, {}
  for name, p in policies.items():
    p = np.asarray(p)
    if p.shape != (num_states,) or p.dtype.kind not in "iu" or p.min() < 0 or p.max() > 3:
      raise ValueError(f"policies[{name!r}] must be [{num_states}] ints in 0..3, got shape "
                       f"{p.shape}, dtype {p.dtype}")
    pol[name] = p.reshape(nrow, ncol)
    if values is not None:
      v = np.asarray(values[name], dtype=np.float64)
      if v.shape != (num_states,) or not np.isfinite(v).all():
        raise ValueError(f"values[{name!r}] must be [{num_states}] finite numbers, got shape "
                         f"{v.shape}")
      val[name] = v.reshape(nrow, ncol)
  terminal = (t == maps.HOLE) | (t == maps.GOAL)
  if values is not None:
    live_values = np.concatenate([v[~terminal] for v in val.values()]) if (~terminal).any() \
        else np.zeros(1)
    vmin = float(live_values.min()) if vmin is None else vmin
    vmax = float(live_values.max()) if vmax is None else vmax
    if vmax <= vmin:
      vmax = vmin + 1e-6
  num_panels = len(pol)
  if figsize is None:
    figsize = (min(WIDE_FIGSIZE[0], 1.9 * num_panels + 0.8), 2.4)

  with _style():
    fig = _new_figure(figsize)
    axes = fig.subplots(1, num_panels, squeeze=False)[0]
    colormap = matplotlib.colormaps[cmap].with_extremes(bad="0.15")
    image = None
    rows, cols = np.nonzero(~terminal)
    for ax, (name, p) in zip(axes, pol.items()):
      grid = val[name] if values is not None else np.full((nrow, ncol), np.nan)
      shown = np.ma.masked_where(terminal | ~np.isfinite(grid), grid)
      if values is not None:
        image = ax.imshow(shown, cmap=colormap, vmin=vmin, vmax=vmax, origin="upper")
      else:
        light = mcolors.ListedColormap(["#dbe9f6"]).with_extremes(bad="0.15")
        ax.imshow(np.ma.masked_where(terminal, np.zeros((nrow, ncol))), cmap=light,
                  origin="upper")
      actions = p[rows, cols]
      u = np.array([ARROWS[int(a)][0] for a in actions])
      v = np.array([ARROWS[int(a)][1] for a in actions])
      ax.quiver(cols, rows, u, v, angles="xy", scale_units="xy", scale=1 / 0.55, pivot="middle",
                color="white", edgecolor="black", linewidth=0.4, width=0.035, headwidth=3.5,
                headlength=3.5, headaxislength=3.0)
      for r in range(nrow):
        for c in range(ncol):
          code = int(t[r, c])
          if code in (maps.HOLE, maps.GOAL):
            ax.text(c, r, maps.LETTERS[code], ha="center", va="center", color="white",
                    fontsize=7, fontweight="bold")
          elif code == maps.START:
            ax.text(c - 0.42, r - 0.42, "S", ha="left", va="top", color="white", fontsize=5,
                    fontweight="bold")
      ax.set_xticks(np.arange(-0.5, ncol, 1.0), minor=True)
      ax.set_yticks(np.arange(-0.5, nrow, 1.0), minor=True)
      ax.grid(which="minor", color="white", linewidth=0.6)
      ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)
      for spine in ax.spines.values():
        spine.set_visible(False)
      label = name if not annotations or name not in annotations else f"{name}\n{annotations[name]}"
      ax.set_title(label, fontsize=7)
    if image is not None:
      fig.colorbar(image, ax=list(axes), shrink=0.85, label=value_label, pad=0.02)
    if title:
      fig.suptitle(title, fontsize=8)
    return _finish(fig, path)


# ------------------------------------------------------------------------------------------------
# Spread across seeds (figure 7)


def final_success_distribution(final: Mapping[str, np.ndarray], path=None, *, optimum=None,
                               optimum_label: str = "exact optimum", kind: str = "violin",
                               ylabel: str = "final success rate",
                               title: str = "Final success across seeds",
                               subtitle: str | None = None, level: float = 0.95,
                               colors: Mapping[str, tuple] | None = None,
                               figsize=COLUMN_FIGSIZE) -> Figure:
  """Figure 7: distribution over seeds of each algorithm's final score.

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
  final = _check_mapping("final", final)
  if kind not in ("violin", "hist"):
    raise ValueError(f"kind must be 'violin' or 'hist', got {kind!r}")
  data = {}
  for name, x in final.items():
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 or x.size == 0 or not np.isfinite(x).all():
      raise ValueError(f"final[{name!r}] must be a non-empty [seeds] array of finite numbers, got "
                       f"shape {x.shape}")
    data[name] = x
  colors = dict(colors or algorithm_colors(list(data)))
  counts = [x.size for x in data.values()]
  with _style():
    fig = _new_figure(figsize)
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
      _optimum_line(ax, optimum, optimum_label)
      default_subtitle = f"dots: {_seeds_text(counts)}; diamond, bar: mean, {100 * level:g}% CI"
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
      _optimum_line(ax, optimum, optimum_label, vertical=True)
      default_subtitle = _seeds_text(counts)
    if optimum is not None or kind == "hist":
      ax.legend(frameon=False, loc="best")
    sub = default_subtitle if subtitle is None else subtitle
    ax.set_title(f"{title}\n{sub}" if sub else title, fontsize=8)
    return _finish(fig, path)


# ------------------------------------------------------------------------------------------------
# Scores against a swept parameter (c, simulations per move, ...)


def score_vs_param(panels: Mapping[str, Mapping[str, tuple]], path=None, *, xlabel: str,
                   ylabel: str = "success probability", title: str | None = None,
                   optimum=None, optimum_label: str = "exact optimum", xscale: str = "linear",
                   linthresh: float = 0.25, ylim=(0.0, 1.0),
                   colors: Mapping[str, tuple] | None = None, figsize=None,
                   ticks_at_values: bool = True) -> Figure:
  """Scores with 95% bands against a parameter, one panel per score, one line per series.

  Args:
    panels: panel title -> (series label -> `(x [P], estimate [P], low [P], high [P])`), e.g.
      `{"final success": {"Optimized MCTS": (grid, mean, low, high)}}`.
    path: output stem, or None.
    xlabel, ylabel, title: labels; `title` goes above all panels.
    optimum: the dashed optimum line in every panel (None: none).
    xscale: "linear", "log", or "symlog" (linear below `linthresh`, so that 0 fits: c = 0); the
      x axis is ticked at the union of the series' x values.
    ylim, colors, figsize: presentation (default width: one column per panel, up to two).
    ticks_at_values: tick the x axis at the series' x values (a grid such as simulation
      counts); False: matplotlib's own ticks (measured x such as seconds, which differ per
      point).

  Returns:
    The Figure, one Axes per panel; each Axes' `lines` are the series, then the optimum line.
  """
  panels = _check_mapping("panels", panels)
  if xscale not in ("linear", "log", "symlog"):
    raise ValueError(f"xscale must be 'linear', 'log' or 'symlog', got {xscale!r}")
  names = list(dict.fromkeys(name for series in panels.values() for name in series))
  colors = dict(colors or algorithm_colors(names))
  figsize = figsize or (WIDE_FIGSIZE if len(panels) > 1 else COLUMN_FIGSIZE)
  with _style():
    fig = _new_figure(figsize)
    axes = np.atleast_1d(fig.subplots(1, len(panels), sharey=True))
    for ax, (panel, series) in zip(axes, panels.items()):
      ticks = set()
      for name, (x, estimate, low, high) in _check_mapping(f"panels[{panel!r}]", series).items():
        x = np.asarray(x, np.float64)
        if not (x.shape == np.shape(estimate) == np.shape(low) == np.shape(high)) or x.ndim != 1:
          raise ValueError(f"panels[{panel!r}][{name!r}] must be four [P] arrays of one length")
        band(ax, x, estimate, low, high, label=name, color=colors.get(name), marker="o")
        ticks.update(x.tolist())
      _optimum_line(ax, optimum, optimum_label)
      ticks = sorted(ticks)
      if xscale == "symlog":
        ax.set_xscale("symlog", linthresh=linthresh, linscale=0.5)
        ax.set_xlim(min(0.0, ticks[0]), ticks[-1] * 1.15 if ticks[-1] > 0 else 1.0)
      else:
        ax.set_xscale(xscale)
      if ticks_at_values:
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.xaxis.set_minor_locator(ticker.NullLocator())
      ax.set_xlabel(xlabel)
      ax.set_title(panel, fontsize=8)
      if ylim is not None:
        ax.set_ylim(*ylim)
    axes[0].set_ylabel(ylabel)
    axes[-1].legend(frameon=False, loc="best")
    if title:
      fig.suptitle(title, fontsize=8)
    return _finish(fig, path)
