"""Figures from plain arrays: learning curves, spreads across seeds, sweeps, timings, policy maps.

Every function takes plain arrays (NumPy or JAX), draws on a new `matplotlib.figure.Figure` (no
pyplot, no global backend change, nothing shown) and returns it, so callers and tests can inspect
its Axes. When `path` is given it also writes `<path>.png` and `<path>.pdf` (`save_figure`:
folders created, each file written atomically). One module per kind of figure:

- `style`: sizes, text, colors, `new_figure` for figures of your own, `save_figure`, `band`;
- `curves`: mean curves with 95% bands over seeds (`learning_curves` and its presets);
- `spreads`: per-seed scores as violins or histograms (`final_success_distribution`);
- `sweeps`: scores against a swept parameter (`score_vs_param`);
- `timings`: seconds per algorithm as grouped bars (`execution_times`);
- `policies`: greedy actions as arrows over a value heatmap (`policy_maps`).

Every public name is also importable from `lakejax.plots` itself (`plots.score_vs_param`).
"""

from lakejax.plots.curves import greedy_success_curves
from lakejax.plots.curves import learning_curves
from lakejax.plots.curves import reward_curves
from lakejax.plots.curves import steps_curves
from lakejax.plots.curves import success_curves
from lakejax.plots.policies import ARROWS
from lakejax.plots.policies import policy_maps
from lakejax.plots.spreads import final_success_distribution
from lakejax.plots.style import COLUMN_FIGSIZE
from lakejax.plots.style import DPI
from lakejax.plots.style import RC_PARAMS
from lakejax.plots.style import WIDE_FIGSIZE
from lakejax.plots.style import algorithm_colors
from lakejax.plots.style import band
from lakejax.plots.style import new_figure
from lakejax.plots.style import save_figure
from lakejax.plots.style import sequential_colors
from lakejax.plots.sweeps import score_vs_param
from lakejax.plots.timings import execution_times

__all__ = (
    "ARROWS",
    "COLUMN_FIGSIZE",
    "DPI",
    "RC_PARAMS",
    "WIDE_FIGSIZE",
    "algorithm_colors",
    "band",
    "execution_times",
    "final_success_distribution",
    "greedy_success_curves",
    "learning_curves",
    "new_figure",
    "policy_maps",
    "reward_curves",
    "save_figure",
    "score_vs_param",
    "sequential_colors",
    "steps_curves",
    "success_curves",
)
