"""Tests of lakejax.plots: files are valid PNG + PDF, the Axes hold the expected artists."""

import os
import shutil
import tempfile

import matplotlib
import matplotlib.image
import numpy as np
from absl.testing import absltest
from absl.testing import parameterized
from matplotlib.collections import PolyCollection
from matplotlib.quiver import Quiver

import lakejax
from lakejax import maps
from lakejax import plots
from lakejax import stats

EPW = 100  # episodes per window
NUM_WINDOWS = 30
COLUMN_PIXELS = (round(plots.COLUMN_FIGSIZE[1] * plots.DPI),
                 round(plots.COLUMN_FIGSIZE[0] * plots.DPI))  # (rows, cols) of the PNG


def _curves():
  rng = np.random.default_rng(0)
  t = np.arange(NUM_WINDOWS)
  rising = 0.7 * (1 - np.exp(-t / 8))
  return {
      "Q-learning": np.clip(rising + rng.normal(0, 0.05, (8, NUM_WINDOWS)), 0, 1),
      "Optimized MCTS": np.clip(0.6 + rng.normal(0, 0.05, (8, NUM_WINDOWS)), 0, 1),
      "MCTS with Policy": np.clip(0.5 + rng.normal(0, 0.05, (3, NUM_WINDOWS)), 0, 1),
  }


class FilesMixin:

  def check_files(self, stem, pixels=None):
    """`stem.png` decodes with the expected size (rows, cols), `stem.pdf` is a PDF."""
    png, pdf = f"{stem}.png", f"{stem}.pdf"
    self.assertTrue(os.path.isfile(png) and os.path.isfile(pdf))
    image = matplotlib.image.imread(png)
    self.assertEqual(image.ndim, 3)
    if pixels is not None:
      self.assertEqual(image.shape[:2], pixels)
    self.assertGreater(image[..., :3].std(), 0.01)  # Not a blank canvas.
    with open(pdf, "rb") as f:
      self.assertEqual(f.read(5), b"%PDF-")
    # No temporary files left behind.
    folder = os.path.dirname(png)
    self.assertEqual([n for n in os.listdir(folder) if ".tmp" in n], [])

  def stem(self, name):
    folder = tempfile.mkdtemp(prefix="lakejax_plots_")
    self.addCleanup(shutil.rmtree, folder, ignore_errors=True)
    return os.path.join(folder, "sub", name)  # The missing sub-folder is created.


class LearningCurvesTest(FilesMixin, parameterized.TestCase):

  def test_lines_bands_labels_and_files(self):
    curves = _curves()
    stem = self.stem("success")
    fig = plots.learning_curves(curves, EPW, ylabel="success rate", title="Success", path=stem,
                                optimum=0.744)
    self.check_files(stem, COLUMN_PIXELS)
    (ax,) = fig.axes
    self.assertLen(ax.lines, len(curves) + 1)  # One mean per algorithm, then the optimum.
    labels = [line.get_label() for line in ax.lines]
    self.assertEqual(labels[:3], ["Q-learning (n=8)", "Optimized MCTS (n=8)",
                                  "MCTS with Policy (n=3)"])
    self.assertIn("0.744", labels[3])
    self.assertEqual(ax.lines[3].get_linestyle(), "--")
    np.testing.assert_allclose(ax.lines[3].get_ydata(), [0.744, 0.744])
    for line, data in zip(ax.lines, curves.values()):
      np.testing.assert_allclose(line.get_xdata(), (np.arange(NUM_WINDOWS) + 1) * EPW)
      np.testing.assert_allclose(line.get_ydata(), data.mean(axis=0), rtol=1e-5)
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    self.assertLen(bands, len(curves))
    self.assertEqual(ax.get_xlabel(), "episodes")
    self.assertEqual(ax.get_ylabel(), "success rate")
    self.assertIn("Success", ax.get_title())
    self.assertIn("95% bootstrap CI", ax.get_title())
    legend_texts = [t.get_text() for t in ax.get_legend().get_texts()]
    self.assertEqual(legend_texts, labels)

  def test_band_is_the_mean_ci(self):
    data = _curves()["Q-learning"]
    fig = plots.learning_curves({"a": data}, EPW, ylabel="y", title="t", method="normal")
    (ax,) = fig.axes
    self.assertLen(ax.lines, 1)  # No optimum given: no line.
    self.assertIn("normal-approx.", ax.get_title())
    self.assertIn("8 seeds", ax.get_title())
    ci = stats.mean_ci(data, method="normal")
    band = [c for c in ax.collections if isinstance(c, PolyCollection)][0]
    ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
    self.assertAlmostEqual(ys.max(), float(np.max(ci.high)), places=5)
    self.assertAlmostEqual(ys.min(), float(np.min(ci.low)), places=5)

  def test_smoothing_is_per_seed_before_the_mean(self):
    data = _curves()["Optimized MCTS"]
    fig = plots.learning_curves({"a": data}, EPW, ylabel="y", title="t", smooth_window=5)
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(),
                               stats.smooth(data, 5).mean(axis=0), rtol=1e-5)
    self.assertIn("500 episodes", fig.axes[0].get_title())

  @parameterized.named_parameters(
      ("reward", plots.reward_curves, "average reward per episode"),
      ("steps", plots.steps_curves, "steps per episode"),
      ("success", plots.success_curves, "success rate (fraction of episodes)"),
  )
  def test_named_figures(self, fn, ylabel):
    stem = self.stem("fig")
    fig = fn(_curves(), EPW, stem, optimum=0.7)
    self.check_files(stem, COLUMN_PIXELS)
    self.assertLen(fig.axes[0].lines, 4)
    self.assertEqual(fig.axes[0].get_ylabel(), ylabel)

  def test_greedy_success_at_evaluations(self):
    curves = {k: v[:, ::10] for k, v in _curves().items()}
    eval_episodes = {k: np.array([0, 1000, 2000]) for k in curves}
    stem = self.stem("greedy")
    fig = plots.greedy_success_curves(curves, eval_episodes, stem, optimum=0.744)
    self.check_files(stem, COLUMN_PIXELS)
    ax = fig.axes[0]
    self.assertLen(ax.lines, 4)
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), [0, 1000, 2000])
    self.assertEqual(ax.get_ylim(), (0.0, 1.0))
    # One array for all algorithms also works.
    fig = plots.greedy_success_curves(curves, np.array([0, 1000, 2000]))
    self.assertLen(fig.axes[0].lines, 3)

  def test_wide_variant_and_single_seed(self):
    stem = self.stem("wide")
    fig = plots.learning_curves({"one": np.ones((1, 5)) * 0.3}, 10, ylabel="y", title="t",
                                figsize=plots.WIDE_FIGSIZE, path=stem)
    self.check_files(stem, (round(plots.WIDE_FIGSIZE[1] * plots.DPI),
                            round(plots.WIDE_FIGSIZE[0] * plots.DPI)))
    self.assertIn("1 seed", fig.axes[0].get_title())

  def test_validation(self):
    with self.assertRaisesRegex(ValueError, "curves"):
      plots.learning_curves({}, EPW, ylabel="y", title="t")
    with self.assertRaisesRegex(ValueError, "seeds, windows"):
      plots.learning_curves({"a": np.ones(4)}, EPW, ylabel="y", title="t")
    with self.assertRaisesRegex(ValueError, "exactly one"):
      plots.learning_curves({"a": np.ones((2, 4))}, ylabel="y", title="t")
    with self.assertRaisesRegex(ValueError, "x for 'a'"):
      plots.learning_curves({"a": np.ones((2, 4))}, x=[1, 2], ylabel="y", title="t")
    with self.assertRaisesRegex(ValueError, "optimum"):
      plots.learning_curves({"a": np.ones((2, 4))}, 1, ylabel="y", title="t", optimum=np.nan)


class ExecutionTimesTest(FilesMixin, absltest.TestCase):

  def test_bars_beside_the_paper(self):
    stem = self.stem("times")
    ours = {"lakejax, 100 seeds": {"q_learning": 3.0, "optimized_mcts": 60.0, "mcts_policy": 90.0},
            "lakejax per seed": {"q_learning": 0.03, "optimized_mcts": 0.6}}
    published = {"Optimized MCTS": 48.41, "MCTS with Policy": 1758.52, "Q-Learning": 42.74}
    fig = plots.execution_times(ours, stem, paper=published, paper_label="published",
                                aliases={"mcts_policy": "MCTS with Policy"})
    self.check_files(stem, COLUMN_PIXELS)
    (ax,) = fig.axes
    self.assertEqual(ax.get_yscale(), "log")
    self.assertLen(ax.patches, 3 + 3 + 2)
    heights = sorted(p.get_height() for p in ax.patches)
    np.testing.assert_allclose(heights, sorted([48.41, 1758.52, 42.74, 3.0, 60.0, 90.0, 0.03, 0.6]))
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    self.assertEqual(ticks, ["Optimized MCTS", "MCTS with Policy", "Q-Learning"])
    texts = {t.get_text() for t in ax.texts}
    self.assertTrue({"48.4", "1,759", "42.7", "0.03"} <= texts)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    self.assertEqual(legend, ["published", "lakejax, 100 seeds", "lakejax per seed"])
    self.assertIn("log scale", ax.get_ylabel())

  def test_single_series_without_paper(self):
    fig = plots.execution_times({"a": 1.0, "b": 2.0})  # no published series by default
    self.assertLen(fig.axes[0].patches, 2)
    with self.assertRaisesRegex(ValueError, "positive"):
      plots.execution_times({"a": 0.0})
    with self.assertRaisesRegex(ValueError, "times"):
      plots.execution_times({})


class PolicyMapsTest(FilesMixin, absltest.TestCase):

  def test_arrows_over_values(self):
    env = lakejax.make()
    tiles = np.asarray(env.tiles)
    vi = lakejax.value_iteration(env)
    policy = np.asarray(vi.policy)
    other = np.full(16, 2, np.int32)
    values = {"value iteration": np.asarray(vi.values), "always right": np.zeros(16)}
    stem = self.stem("policy")
    fig = plots.policy_maps(tiles, {"value iteration": policy, "always right": other}, values,
                            stem, value_label="V(s)", annotations={"always right": "0.032"})
    self.check_files(stem)
    panels = fig.axes[:2]
    self.assertLen(fig.axes, 3)  # Two panels and the colorbar.
    self.assertEqual(fig.axes[2].get_ylabel(), "V(s)")
    live = ~np.isin(tiles.reshape(-1), [maps.HOLE, maps.GOAL])
    for ax, p in zip(panels, (policy, other)):
      (quiver,) = [c for c in ax.collections if isinstance(c, Quiver)]
      self.assertEqual(quiver.N, int(live.sum()))  # 11 on the 4x4 map.
      expected = np.array([plots.ARROWS[int(a)] for a in p[live]])
      np.testing.assert_allclose(np.stack([quiver.U, quiver.V], axis=1), expected)
      letters = sorted(t.get_text() for t in ax.texts)
      self.assertEqual(letters, sorted(["S", "G"] + ["H"] * 4))
    self.assertEqual(panels[0].get_title(), "value iteration")
    self.assertEqual(panels[1].get_title(), "always right\n0.032")

  def test_without_values_and_validation(self):
    tiles = maps.parse_desc(maps.MAPS["8x8"])
    fig = plots.policy_maps(tiles, {"a": np.zeros(64, np.int32)})
    self.assertLen(fig.axes, 1)
    with self.assertRaisesRegex(ValueError, "policies"):
      plots.policy_maps(tiles, {"a": np.zeros(16, np.int32)})
    with self.assertRaisesRegex(ValueError, "tiles"):
      plots.policy_maps(np.full((2, 2), 7), {"a": np.zeros(4, np.int32)})
    with self.assertRaisesRegex(ValueError, "same names"):
      plots.policy_maps(tiles, {"a": np.zeros(64, np.int32)}, {"b": np.zeros(64)})


class FinalSuccessDistributionTest(FilesMixin, parameterized.TestCase):

  @parameterized.parameters("violin", "hist")
  def test_distribution(self, kind):
    final = {k: stats.tail_mean(v) for k, v in _curves().items()}
    stem = self.stem(kind)
    fig = plots.final_success_distribution(final, stem, optimum=0.744, kind=kind)
    self.check_files(stem, COLUMN_PIXELS)
    (ax,) = fig.axes
    self.assertLen(ax.lines, 1)  # Only the optimum.
    self.assertEqual(ax.lines[0].get_linestyle(), "--")
    if kind == "violin":
      self.assertEqual([t.get_text() for t in ax.get_xticklabels()],
                       ["Q-learning\n(n=8)", "Optimized MCTS\n(n=8)", "MCTS with Policy\n(n=3)"])
      np.testing.assert_allclose(ax.lines[0].get_ydata(), [0.744, 0.744])
      self.assertEqual(ax.get_ylabel(), "final success rate")
    else:
      self.assertLen(ax.patches, 3)  # One step histogram per algorithm.
      np.testing.assert_allclose(ax.lines[0].get_xdata(), [0.744, 0.744])
      self.assertEqual(ax.get_xlabel(), "final success rate")
    self.assertIn("seeds", ax.get_title())

  def test_constant_scores_and_validation(self):
    fig = plots.final_success_distribution({"a": np.zeros(5), "b": np.array([0.2])})
    self.assertEmpty(fig.axes[0].lines)
    with self.assertRaisesRegex(ValueError, "kind"):
      plots.final_success_distribution({"a": np.zeros(5)}, kind="box")
    with self.assertRaisesRegex(ValueError, "final"):
      plots.final_success_distribution({"a": np.array([np.nan])})


class ScoreVsParamTest(FilesMixin, parameterized.TestCase):

  def _panels(self):
    grid = np.array([8.0, 32.0, 128.0])
    return {"final": {"a": (grid, np.array([0.2, 0.4, 0.6]), np.array([0.1, 0.3, 0.5]),
                            np.array([0.3, 0.5, 0.7])),
                      "b": (grid * 1.37, np.array([0.1, 0.1, 0.2]), np.zeros(3),
                            np.array([0.2, 0.2, 0.3]))}}

  def test_lines_bands_optimum_and_files(self):
    stem = self.stem("score")
    fig = plots.score_vs_param(self._panels(), stem, xlabel="simulations", xscale="log",
                               optimum=0.744)
    self.check_files(stem)
    ax = fig.axes[0]
    self.assertLen(ax.lines, 3)  # Two series, then the optimum.
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [0.2, 0.4, 0.6])
    np.testing.assert_allclose(ax.lines[2].get_ydata(), [0.744, 0.744])
    self.assertLen([c for c in ax.collections if isinstance(c, PolyCollection)], 2)
    self.assertEqual(ax.get_xscale(), "log")

  def test_ticks_at_the_values_or_matplotlibs_own(self):
    # A grid is ticked at its values; measured x (seconds, different per series) is not, where
    # the union of the values would overprint.
    at_values = plots.score_vs_param(self._panels(), xlabel="x", xscale="log").axes[0]
    ticks = sorted(set([8.0, 32.0, 128.0]) | set((np.array([8.0, 32.0, 128.0]) * 1.37).tolist()))
    np.testing.assert_allclose(at_values.get_xticks(), ticks)
    own = plots.score_vs_param(self._panels(), xlabel="x", xscale="log",
                               ticks_at_values=False).axes[0]
    self.assertFalse(np.isin(own.get_xticks(), ticks[1:]).all())

  def test_many_panels_wrap_onto_rows(self):
    panels = {f"panel {i}": self._panels()["final"] for i in range(5)}
    fig = plots.score_vs_param(panels, xlabel="x", xscale="log", max_columns=3)
    self.assertLen(fig.axes, 5)  # one Axes per panel: the second row's empty place removed
    rows = sorted({round(ax.get_position().y0, 3) for ax in fig.axes})
    self.assertLen(rows, 2)
    self.assertEqual([ax.get_title() for ax in fig.axes], list(panels))
    # x labels on the lowest panel of each column, y labels on the first column.
    self.assertEqual([bool(ax.get_xlabel()) for ax in fig.axes], [False, False, True, True, True])
    self.assertEqual([bool(ax.get_ylabel()) for ax in fig.axes], [True, False, False, True, False])
    with self.assertRaisesRegex(ValueError, "max_columns"):
      plots.score_vs_param(panels, xlabel="x", max_columns=0)

  def test_validation(self):
    bad = {"final": {"a": (np.arange(3.0), np.zeros(2), np.zeros(3), np.zeros(3))}}
    with self.assertRaisesRegex(ValueError, "one length"):
      plots.score_vs_param(bad, xlabel="x")
    with self.assertRaisesRegex(ValueError, "xscale"):
      plots.score_vs_param(self._panels(), xlabel="x", xscale="sqrt")


class GlobalStateTest(absltest.TestCase):

  def test_no_pyplot_figures_and_backend_untouched(self):
    backend = matplotlib.get_backend()
    rc = dict(matplotlib.rcParams)
    plots.success_curves(_curves(), EPW)
    self.assertEqual(matplotlib.get_backend(), backend)
    self.assertEqual(matplotlib.rcParams["font.size"], rc["font.size"])
    import matplotlib.pyplot as plt
    self.assertEqual(plt.get_fignums(), [])


if __name__ == "__main__":
  absltest.main()
