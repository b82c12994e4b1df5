"""Policy maps: a lake with each agent's greedy action per tile as arrows over a heatmap."""

from __future__ import annotations

from typing import Mapping

import matplotlib
import numpy as np
from matplotlib import colors as mcolors
from matplotlib.figure import Figure

from lakejax import maps
from lakejax.plots import _figure
from lakejax.plots import style

ARROWS = {0: (-1.0, 0.0), 1: (0.0, 1.0), 2: (1.0, 0.0), 3: (0.0, -1.0)}  # action -> (dcol, drow)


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
  """The map with each agent's greedy policy as arrows over a value heatmap.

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
    figsize: default `(1.9 * panels + 0.8, 2.4)` inches, at most `style.WIDE_FIGSIZE` wide.

  Returns:
    The Figure: one Axes per agent (then the colorbar's), each with one quiver of one arrow per
    non-terminal tile.
  """
  t = _check_tiles(tiles)
  nrow, ncol = t.shape
  num_states = nrow * ncol
  policies = _figure.check_mapping("policies", policies)
  if values is not None:
    values = _figure.check_mapping("values", values)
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
    figsize = (min(style.WIDE_FIGSIZE[0], 1.9 * num_panels + 0.8), 2.4)

  with style.new_figure(figsize) as fig:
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
    return _figure.finish(fig, path)
