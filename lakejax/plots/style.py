"""The look shared by every figure: sizes, text, colors, a blank styled Figure, saving.

Sizes fit a paper column (`COLUMN_FIGSIZE`, 3.4 x 2.6 in) or a two-column figure
(`WIDE_FIGSIZE`), with 8 pt text. Figures are drawn on a `matplotlib.figure.Figure` with its own
Agg canvas: no pyplot, no global backend change, nothing shown.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Sequence

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lakejax import checkpoint

COLUMN_FIGSIZE = (3.4, 2.6)  # inches: one column of a two-column paper
WIDE_FIGSIZE = (7.0, 2.6)  # inches: across both columns
DPI = 200  # PNG resolution; a column figure is 680 x 520 pixels.

RC_PARAMS = {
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
"""The matplotlib settings in force while a figure is drawn and saved."""


@contextlib.contextmanager
def new_figure(figsize=COLUMN_FIGSIZE):
  """A blank Figure in lakejax's style, for figures of your own: `with new_figure() as fig:`.

  The style holds inside the `with` block: draw and save there (`save_figure`).
  """
  with matplotlib.rc_context(RC_PARAMS):
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    yield fig


def save_figure(fig: Figure, path) -> tuple[Path, Path]:
  """Writes `fig` to `<path>.png` and `<path>.pdf`; returns the two paths.

  A `.png`/`.pdf` suffix on `path` is dropped and missing folders are created. Each file is
  written atomically (`lakejax.checkpoint.atomic_write_bytes`), so a reader never sees half a
  file, and without a creation date, so the same figure gives the same bytes.
  """
  stem = Path(path)
  if stem.suffix.lower() in (".png", ".pdf"):
    stem = stem.with_suffix("")
  written = []
  for fmt in ("png", "pdf"):
    final = stem.parent / f"{stem.name}.{fmt}"
    metadata = {"CreationDate": None} if fmt == "pdf" else {"Software": None}
    buffer = io.BytesIO()
    fig.savefig(buffer, format=fmt, dpi=DPI, metadata=metadata)
    checkpoint.atomic_write_bytes(final, buffer.getvalue())
    written.append(final)
  return written[0], written[1]


def band(ax, x, estimate, low, high, *, label: str | None = None, color=None,
         marker: str | None = None) -> None:
  """A mean line with a shaded interval band along `x` (all `[N]`)."""
  line, = ax.plot(np.asarray(x), np.asarray(estimate), marker=marker, markersize=3, color=color,
                  label=label)
  ax.fill_between(np.asarray(x), np.asarray(low), np.asarray(high), color=line.get_color(),
                  alpha=0.25, linewidth=0)


def algorithm_colors(names: Sequence[str]) -> dict[str, tuple]:
  """A fixed color per algorithm, by position: pass the names in the same order everywhere."""
  cycle = matplotlib.colormaps["tab10"].colors
  return {name: cycle[i % len(cycle)] for i, name in enumerate(names)}


def sequential_colors(names: Sequence[str]) -> dict[str, tuple]:
  """Colors along viridis, for ordered series such as the values of a swept parameter."""
  cmap = matplotlib.colormaps["viridis"]
  return {name: cmap(0.9 * i / max(1, len(names) - 1)) for i, name in enumerate(names)}
