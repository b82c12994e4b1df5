"""The standard figures of a study, drawn from its results with public `lakejax.plots` functions.

The unswept arms share one figure of each kind; a swept arm gets its own learning, regret and
greedy curves, one curve per value (`learning_curves_<arm>`, ...). `Study.figures` says which
to keep.
"""

from __future__ import annotations

import os

import jax
import numpy as np

from lakejax import layout as layout_lib
from lakejax import solve
from lakejax import stats
from lakejax.runner import TrainResult
from lakejax.study.summary import cumulative_regret_curve
from lakejax.study.summary import final_scores

__all__ = ("band", "compute_x", "curve_figures", "curve_xscale", "standard_figures")


def compute_x(result: TrainResult, log_every: int) -> np.ndarray:
  """`[seeds, windows]` real plus simulated env steps spent by the end of each window.

  Real steps per window are exact (`episode_length` window means x `log_every`); a planner's
  simulated steps are spread over its windows in proportion to its real steps, which is exact
  at the end of the run and assumes a constant ratio in between (planning effort per real step
  changes little over a run at a fixed number of simulations)."""
  real = np.cumsum(np.asarray(result.episode_length, np.float64) * log_every, axis=1)
  if result.model_steps is None:
    return real
  ratio = (np.asarray(result.model_steps, np.float64)
           / np.maximum(np.asarray(result.env_steps, np.float64), 1.0))
  return real * (1.0 + ratio[:, None])


def curve_xscale(num_episodes) -> str:
  """The x scale of curves over runs of these lengths: log when they differ tenfold or more."""
  return "log" if max(num_episodes) >= 10 * min(num_episodes) else "linear"


def band(items, key: str, x_tag: str, x=None):
  """`(x [P], estimate [P], low [P], high [P])` of the interval `block[key]` of arms or series,
  along the tag `x_tag` (sorted): one line with its 95% band for `plots.score_vs_param`.
  `x(item)`, if given, places each point instead (e.g. its `block["wall_us_per_env_step"]`),
  the points still in the order of `x_tag`."""
  items = sorted(items, key=lambda i: i.tags[x_tag])
  x = x or (lambda i: i.tags[x_tag])
  return (np.array([x(i) for i in items], np.float64),) + tuple(
      np.array([i.block[key][f] for i in items], np.float64) for f in ("estimate", "low", "high"))


def standard_figures(done) -> None:
  """Writes the figures that `done.study.figures` keeps into `done.out` (PNG and PDF)."""
  from lakejax import plots  # matplotlib on demand

  stems = done.study.figure_stems()
  plain = [a for a in done.arms.values() if not a.arm.sweep]
  if plain:
    curve_figures(done, plain, stems)
  one_map = plain and all(a.arm.num_maps is None and np.array_equal(
      np.asarray(a.arm.env.tiles), np.asarray(plain[0].arm.env.tiles)) for a in plain)
  if one_map and "policy_maps" in stems:
    _policy_maps(plain, os.path.join(done.out, stems["policy_maps"]), plots)
  for a in done.arms.values():
    if a.arm.sweep:
      own = {key: f"{stem}_{a.arm.name}" for key, stem in
             (("learning_curves", "learning_curves"), ("regret_curves", "cumulative_regret"),
              ("greedy_curves", "greedy_curves")) if key in stems}
      colors = plots.sequential_colors([s.label for s in a.series])
      curve_figures(done, [a], own, colors=colors, title=a.arm.display)
  if "execution_time" in stems:
    plots.execution_times(
        {"lakejax, all seeds": {a.arm.display: a.block["wall_time_s"] for a in done.arms.values()}},
        os.path.join(done.out, stems["execution_time"]), paper=None,
        subtitle="each arm's wall time, compile excluded")


def _policy_maps(arms, path: str, plots):
  """Each arm's most common final greedy policy across seeds on the shared map, with the exact
  success from every state and how many seeds agree."""
  env = arms[0].arm.env
  policies, values, notes = {}, {}, {}
  for a in arms:
    greedy = np.asarray(jax.jit(jax.vmap(a.arm.agent.greedy_policy))(  # one program, not op by op
        jax.tree.map(jax.numpy.asarray, a.result.agent_state)))
    modal, agreement = stats.modal_policy(greedy)
    evaluation = solve.evaluate_policy(env, jax.numpy.asarray(modal))
    policies[a.arm.display] = modal
    values[a.arm.display] = np.asarray(evaluation.success_by_state)
    notes[a.arm.display] = (f"success {float(evaluation.success):.3f}, "
                            f"{100 * float(np.mean(agreement)):.0f}% agree")
  plots.policy_maps(np.asarray(env.tiles), policies, values, path,
                    value_label="exact success from state", annotations=notes, vmin=0.0,
                    vmax=1.0, title="Most common greedy policy across seeds")


def curve_figures(done, arms, stems: dict, colors=None, title: str | None = None,
                  out: str | None = None) -> None:
  """The standard curve figures of some arms (every series of each), one curve per series.

  Args:
    done: the `StudyResult`.
    arms: the `ArmResult`s to draw, e.g. one map's (`done.select(map="4x4")`).
    stems: figure -> file stem (PNG and PDF) for those to draw, of `learning_curves`,
      `average_reward`, `steps_per_episode`, `compute_curves` (planners only),
      `regret_curves` (cumulative exact regret; arms with regret), `greedy_curves`,
      `final_success_distribution`.
    colors: label -> color (default `plots.algorithm_colors` of the series labels).
    title: a prefix for each figure's title.
    out: the folder they go to (default `done.out`).
  """
  from lakejax import plots  # matplotlib on demand

  series = {}  # label -> (result [seeds, ...], layout)
  for a in arms:
    b = a.arm.budget
    layout = layout_lib.make_layout(b.num_episodes, b.log_every, b.eval_every)
    for s in a.series:
      series[s.label] = (s.result, layout)
  optima = [a.optimum for a in arms if np.ndim(a.optimum) == 0]
  optimum = optima[0] if len(optima) == len(arms) and np.allclose(optima, optima[0]) else None
  xscale = curve_xscale([lay.num_episodes for _, lay in series.values()])
  colors = colors or plots.algorithm_colors(list(series))
  smooth = min([done.study.smooth_windows] + [max(1, lay.num_windows // 5)
                                               for _, lay in series.values()])
  field = lambda f: {k: np.asarray(getattr(r, f)) for k, (r, _) in series.items()}
  windows = {k: lay.window_episodes() for k, (_, lay) in series.items()}
  prefix = f"{title}: " if title else ""
  path = lambda key: os.path.join(done.out if out is None else out, stems[key])
  common = dict(x=windows, colors=colors, xscale=xscale, smooth_window=smooth)
  if "learning_curves" in stems:
    plots.success_curves(
        field("success"), None, path("learning_curves"), optimum=optimum,
        title=f"{prefix}success rate while learning" if prefix else "Success rate while learning",
        **common)
  if "average_reward" in stems:
    plots.reward_curves(field("episode_return"), None, path("average_reward"), optimum=optimum,
                        **common)
  if "steps_per_episode" in stems:
    plots.steps_curves(field("episode_length"), None, path("steps_per_episode"), **common)
  planners = [k for k, (r, _) in series.items() if r.model_steps is not None]
  if planners and "compute_curves" in stems:
    # Each seed has its own x (steps spent); the band is drawn along the mean x over seeds.
    steps = {k: compute_x(r, lay.log_every).mean(0) for k, (r, lay) in series.items()}
    plots.success_curves(
        field("success"), None, path("compute_curves"), x=steps, optimum=optimum, colors=colors,
        xscale="log", smooth_window=smooth, xlabel="env steps, real + simulated (log scale)",
        title=f"{prefix}success rate per env step (real + simulated)")
  with_regret = {k: cumulative_regret_curve(r, lay.log_every)
                 for k, (r, lay) in series.items() if r.regret is not None}
  if with_regret and "regret_curves" in stems:
    plots.learning_curves(
        with_regret, None, x={k: windows[k] for k in with_regret}, xscale=xscale,
        colors=colors, path=path("regret_curves"),
        ylabel="cumulative exact regret (success probability)",
        title=f"{prefix}cumulative exact regret" if prefix else
        "cumulative exact regret, sum of V*(s0) - V^pi_k(s0)")  # a prefixed title: no room
  if "greedy_curves" in stems:
    plots.greedy_success_curves(
        field("greedy_success"), {k: lay.eval_episodes() for k, (_, lay) in series.items()},
        path("greedy_curves"), optimum=optimum, colors=colors, xscale=xscale,
        title=f"{prefix}greedy policy, exact success" if prefix else "Greedy policy, exact success")
  if "final_success_distribution" in stems:
    plots.final_success_distribution(
        {k: final_scores(r, "final_success") for k, (r, _) in series.items()},
        path("final_success_distribution"), optimum=optimum, colors=colors)
