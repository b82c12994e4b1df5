"""`REPORT.md`: the arms' table, the comparisons, the best swept values, and the tables every
study script builds its own sections with (`table`, `pivot`; intervals formatted by
`stats.format_interval` and `stats.format_difference`, re-exported as `study.format_*`)."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from lakejax import stats

__all__ = ("build_report", "format_reached", "pivot", "table")

# One formatter for an interval and one for a difference, in every report: `lakejax.stats`'s.
format_interval = stats.format_interval
format_difference = stats.format_difference


def format_reached(t: dict) -> str:
  """An episodes-to-threshold dict (`threshold_episodes`, `plateau_episodes`) as text: the median
  episodes with its CI and the share of seeds that reach the threshold."""
  reached = f"({t['fraction_reached']:.0%} reached)"
  if t["median"]["estimate"] is None:
    return f"not reached by the median seed {reached}"
  return f"{format_interval(t['median'], 0, thousands=True)} {reached}"


def table(header: Sequence[str], rows: Sequence[Sequence]) -> list[str]:
  """A markdown table as lines: the header, its rule, one line per row (cells as `str`)."""
  return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
          + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def pivot(first: str, rows: dict, column: str, cell, header=None) -> list[str]:
  """A markdown table with one row per `rows` key (a list of arms or series each) and one
  column per value of the tag `column` (sorted): each cell `cell(item)`, "" where no item has
  that value; `header(value)` names a column (default `"<value> <column>"`)."""
  values = sorted({item.tags[column] for items in rows.values() for item in items})
  header = header or (lambda v: f"{v} {column}")
  at = lambda items, v: next((i for i in items if i.tags[column] == v), None)
  return table([first] + [header(v) for v in values],
               [[label] + ["" if at(items, v) is None else cell(at(items, v)) for v in values]
                for label, items in rows.items()])


def _stopping_sections(done) -> list[str]:
  """How each `Until` arm stopped, and each `Decide` pair's answer."""
  stopped = [a for a in done.arms.values() if "stopping" in a.block]
  if not stopped:
    return []
  rows = []
  for a in stopped:
    st = a.block["stopping"]
    rule = st["rule"]
    target = "its decisions" if rule["halfwidth"] is None else f"+-{rule['halfwidth']:g}"
    rows.append([a.arm.display, f"{rule['metric']} {target}",
                 f"{st['num_seeds']} of {rule['max_seeds']} ({st['batches']} x {rule['batch']})",
                 st["reason"], format_interval(st["confidence_sequence"]),
                 format_interval(st["fixed_n_interval"]), f"{st['halfwidth_reached']:.3f}",
                 f"{st['seeds_not_run']} ({st['time_saved_s_estimate']:.1f} s)"])
  lines = ["", "## Seeds sized by precision", "",
           "Each arm ran in batches of seeds until its target was met, its comparisons were "
           "decided, or its `max_seeds`. The confidence sequence (95%, betting or empirical "
           "Bernstein, `lakejax.stats.sequential`) is valid at the stopping time; the bootstrap interval "
           "beside it would be valid only at a number of seeds fixed in advance and is shown for "
           "reference. Time saved: the seeds not run against `max_seeds`, at this run's "
           "seconds per seed (an estimate).", ""]
  lines += table(["arm", "target", "seeds", "stopped", "sequence at the stop (valid)",
                  "bootstrap (fixed-n)", "half-width reached", "seeds not run (time saved)"], rows)
  decisions = done.summary.get("decisions", [])
  if decisions:
    labels = {a.arm.name: a.arm.display for a in done.arms.values()}
    lines += ["", "## Decisions", ""] + table(
        ["x vs y", "metric", "stopped", "seeds each", "difference x - y, sequence (valid)",
         "bootstrap (fixed-n)"],
        [[f"{labels[d['x']]} vs {labels[d['y']]}", d["metric"], d["reason"], d["num_seeds"],
          format_difference(d["difference_sequence"]), format_difference(d["bootstrap_difference"])]
         for d in decisions])
  return lines


def build_report(done) -> str:
  """The standard part of `REPORT.md`: the arms' table, comparisons and caveats."""
  study = done.study
  lines = [f"# {study.title or study.name}", ""]
  if study.intro:
    lines += [study.intro.strip(), ""]
  lines += [
      "Intervals are 95% percentile-bootstrap CIs over seeds (exact Clopper-Pearson over the "
      "pooled episodes where every seed's success rate is 0 or 1). 'Final' is the last 10% of "
      "each run's episodes (exploration included); 'exact greedy' is the exact success "
      "probability of the greedy policy after the last episode (finite-horizon DP, no sampling "
      "noise).", "", "## Arms", ""]
  rows, notes = [], []
  for a in done.arms.values():
    optimum = a.block["optimal_success"]
    opt_text = f"{optimum:.4f}" if np.ndim(optimum) == 0 else (
        f"{np.min(optimum):.3f} to {np.max(optimum):.3f} ({len(optimum)} maps)")
    for s in a.series:
      block = s.block
      model = f"{block['model_steps']:,}" if "model_steps" in block else "-"
      rows.append([s.label, f"{block['num_seeds']} x {block['num_episodes']:,}",
                   format_interval(block["final_success"]), format_interval(block["greedy_success"]),
                   opt_text, format_interval(block["steps_per_episode"], 1),
                   f"{a.block['wall_time_s']:.1f}", f"{block['env_steps']:,}", model])
      if block.get("above_optimum"):
        notes.append(f"- {s.label}: {block['above_optimum']}.")
  lines += table(["arm", "seeds x episodes", "final success", "exact greedy success",
                  "exact optimum", "steps per episode (final)", "wall time (s)", "env steps",
                  "simulated steps"], rows)
  lines += _stopping_sections(done)
  sweeps = [a for a in done.arms.values() if a.arm.sweep]
  if any(len(a.series) > 1 for a in sweeps):
    lines += ["", "A swept arm's wall time covers all its values (one compiled program)."]
  if notes:
    lines += ["", "Sampled means above the exact optimum:", ""] + notes
  comparisons = done.summary["comparisons"]
  if comparisons:
    labels = {a.arm.name: a.arm.display for a in done.arms.values()}
    lines += ["", "## Comparisons", ""] + table(
        ["x vs y", "metric", "difference of means x - y", "P(x > y)"],
        [[f"{labels[row['x']]} vs {labels[row['y']]}", metric,
          format_difference(row[metric]["difference"]), format_interval(row[metric]["poi"])]
         for row in comparisons for metric in ("final_success", "greedy_success")])
    lines += ["", "A difference whose CI contains 0, or a P(x > y) whose CI contains 0.5, is no "
              "evidence of a difference. P(x > y) is how often a random run of x beats a random "
              "run of y; with bimodal per-seed scores it can sit at 0.5 while the means differ."]
  for a in sweeps:
    if "best" not in a.block:
      continue
    lines += ["", f"## {a.arm.display}: best value against "
              f"{a.block['best']['final_success']['reference']}", ""]
    lines += table(["metric", "best", "best: mean [95% CI]", "reference: mean [95% CI]",
                    "P(best > reference)", "difference of means", "paired difference"],
                   [[metric, best["best"], format_interval(best["best_score"]),
                     format_interval(best["reference_score"]), format_interval(best["poi"]),
                     format_difference(best["difference"]),
                     format_difference(best["paired_difference"])]
                    for metric, best in a.block["best"].items()])
    lines += ["", "The best value is picked on the same data it is compared on, so its advantage "
              "is biased upwards (winner's curse); every value ran with the same seed keys, so "
              "the paired difference uses the common random numbers."]
  return "\n".join(lines) + "\n"
