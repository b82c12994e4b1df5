"""`REPORT.md`: the arms' table, the comparisons, the best swept values, and the tables every
study script builds its own sections with (`table`, `pivot`; intervals formatted by
`format_interval` and `format_difference`, re-exported as `study.format_*`).

When no arm learned (`summary["nothing_learned"]`), the report says so under its title and
leaves out the comparisons and the best swept values: differences between arms that all sit
near 0 rank noise.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from lakejax import stats

__all__ = ("WIDE_RATIO", "build_report", "format_difference", "format_interval",
           "format_reached", "pivot", "significant_decimals", "table")

# A valid interval more than this many times the bootstrap's width gets a line saying why.
WIDE_RATIO = 3.0


def significant_decimals(x, digits: int = 3, significant: int = 2) -> int:
  """Decimals that show `significant` digits of an interval's estimate (of its largest end where
  the estimate is 0) when `digits` decimals would show fewer: 0.0014 keeps 4 (`0.0014`, not
  `0.001`). At most 8; `digits` for values of 0.01 and above, or all zero, or not finite."""
  get = x.to_dict() if hasattr(x, "to_dict") else x
  values = [get.get(k) for k in ("estimate", "low", "high")]
  finite = [abs(float(v)) for v in values if v is not None and math.isfinite(float(v))]
  est = get.get("estimate")
  scale = abs(float(est)) if est is not None and math.isfinite(float(est)) and est != 0 else (
      max(finite, default=0.0))
  if scale == 0 or scale >= 10.0 ** -(digits - significant + 1):
    return digits
  return min(8, max(digits, significant - 1 - math.floor(math.log10(scale))))


def format_interval(x, digits: int = 3, thousands: bool = False) -> str:
  """`stats.format_interval` with significant digits for small values: `"0.615 [0.600, 0.630]"`,
  and `"0.0014 [0.0000, 0.0030]"` rather than `"0.001 [0.000, 0.003]"` (`significant_decimals`).
  `digits=0` (episodes, counts) is left as it is."""
  if digits > 0:
    digits = significant_decimals(x, digits)
  return stats.format_interval(x, digits, thousands=thousands)


def format_difference(x, digits: int = 3) -> str:
  """`stats.format_difference` (every number signed) with `format_interval`'s digits."""
  return stats.format_difference(x, significant_decimals(x, digits) if digits > 0 else digits)


def _width(x: dict) -> float | None:
  low, high = x.get("low"), x.get("high")
  if low is None or high is None:
    return None
  return float(high) - float(low)


def wide_line(wide: list[tuple[str, dict, dict, int, float]]) -> str | None:
  """One line for the intervals (`(label, valid, bootstrap, n, level)`) whose valid interval is
  over `WIDE_RATIO` times the bootstrap's width, saying why; None when there are none."""
  named, smallest = [], None
  for label, valid, bootstrap, n, level in wide:
    w, b = _width(valid), _width(bootstrap)
    if w is None or b is None or w <= WIDE_RATIO * b:
      continue
    named.append(f"{label}: {w:.3g} wide against 0" if b == 0 else f"{label}: {w / b:.0f}x")
    if smallest is None or n < smallest[0]:
      smallest = (n, level)
  if not named:
    return None
  n, level = smallest
  return (f"Valid intervals much wider than the bootstrap's ({'; '.join(named)}): a confidence "
          "sequence over per-seed scores in [0, 1] cannot exclude small means from above (nor "
          f"means near 1 from below) with few seeds, roughly log(2/alpha)/n = "
          f"{math.log(2 / (1 - level)) / max(1, n):.3f} at n = {n}; see "
          "docs/studies_precision.md.")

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
  rows, wide = [], []
  for a in stopped:
    st = a.block["stopping"]
    rule = st["rule"]
    pairs = [d for d in done.study.decide if a.arm.name in (d.x, d.y)]
    target = [] if rule["halfwidth"] is None else [f"{rule['metric']} to +-{rule['halfwidth']:g}"]
    if pairs:
      target.append(f"its Decide pair{'s' if len(pairs) > 1 else ''}")
    wide.append((a.arm.display, st["confidence_sequence"], st["fixed_n_interval"],
                 st["num_seeds"], rule["level"]))
    rows.append([a.arm.display, " and ".join(target) or "-",
                 f"{st['num_seeds']} of {rule['max_seeds']} ({st['batches']} x {rule['batch']})",
                 st["reason"], format_interval(st["confidence_sequence"]),
                 format_interval(st["fixed_n_interval"]), f"{st['halfwidth_reached']:.3f}",
                 f"{st['seeds_not_run']} ({st['time_saved_s_estimate']:.1f} s)"])
  lines = ["", "## Seeds sized by precision", "",
           "Each arm ran in batches of seeds until its target was met, its comparisons were "
           "decided, or its `max_seeds`. The confidence sequence (95%, betting or empirical "
           "Bernstein over scores in [0, 1], or for a control-variate twin the asymptotic "
           "time-uniform CLT one, `lakejax.stats.sequential`) is valid at the stopping time; the "
           "bootstrap "
           "interval beside it would be valid only at a number of seeds fixed in advance and is "
           "shown for reference. Time saved: the seeds not run against `max_seeds`, at this run's "
           "seconds per seed (an estimate).", ""]
  lines += table(["arm", "target", "seeds", "stopped", "sequence at the stop (valid)",
                  "bootstrap (fixed-n)", "half-width reached", "seeds not run (time saved)"], rows)
  decisions = done.summary.get("decisions", [])
  labels = {a.arm.name: a.arm.display for a in done.arms.values()}
  levels = {a.arm.name: a.block["stopping"]["rule"]["level"] for a in stopped}
  for d in decisions:
    wide.append((f"{labels[d['x']]} vs {labels[d['y']]}", d["difference_sequence"],
                 d["bootstrap_difference"], d["num_seeds"], levels.get(d["x"], 0.95)))
  if decisions:
    lines += ["", "## Decisions", ""] + table(
        ["x vs y", "metric", "stopped", "seeds each", "difference x - y, sequence (valid)",
         "bootstrap (fixed-n)"],
        [[f"{labels[d['x']]} vs {labels[d['y']]}", d["metric"], d["reason"], d["num_seeds"],
          format_difference(d["difference_sequence"]), format_difference(d["bootstrap_difference"])]
         for d in decisions])
  for r in done.summary.get("races", []):
    lines += _race_lines(r)
  note = wide_line(wide)
  if note:
    lines += ["", note]
  return lines


def _race_lines(r: dict) -> list[str]:
  """A race's answer: its leader, the arms not decided worse, and one row per arm."""
  labels = {row["arm"]: row["label"] for row in r["rows"]}
  kept = ", ".join(labels[n] for n in r["not_decided_worse"])
  lines = ["", f"## Race on {r['metric']}: {labels[r['leader']]} leads", "",
           f"Not decided worse than the leader: {kept} ({len(r['not_decided_worse'])} of "
           f"{len(r['rows'])}; stopped: {r['reason']}). Each arm still in the race was compared "
           f"with the leader after every batch by a paired difference sequence at level "
           f"{r['pair_level']:.4f} (Bonferroni over the race's pairs), and left the race once it "
           f"was decided worse: {r['valid']}.", ""]
  rows = []
  for row in r["rows"]:
    diff = "-" if row["leader_minus_arm"] is None else format_difference(row["leader_minus_arm"])
    need = "-" if row["status"] != "not decided worse" else (
        "out of reach" if row["seeds_needed"] is None else f"{row['seeds_needed']:,}")
    rows.append([row["label"], row["num_seeds"], f"{row['score']:.3f}", row["status"],
                 "-" if row["decided_at"] is None else row["decided_at"], diff, need])
  return lines + table(["arm", "seeds", "mean score", "status", "decided at (seeds)",
                        "leader minus arm (sequence)", "seeds per arm to decide"], rows)


def _twin_cell(block: dict) -> str:
  """`final_success_cv` with its variance ratio, or "-" for a run without decision gaps."""
  twin = block.get("final_success_cv")
  if twin is None:
    return "-"
  ratio = twin["variance_ratio"]
  if ratio is None and twin["n"] < 2:
    return format_interval(twin)
  return f"{format_interval(twin)} ({'inf' if ratio is None else f'{ratio:.1f}x'})"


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
      "noise).", ""]
  flat = done.summary.get("nothing_learned")
  if flat:
    lines += [f"**{done.summary['nothing_learned_message'][0].upper()}"
              f"{done.summary['nothing_learned_message'][1:]}.** The arms are not ranked and "
              "their differences are not reported: every arm is near 0.", ""]
  lines += ["## Arms", ""]
  rows, notes = [], []
  for a in done.arms.values():
    optimum = a.block["optimal_success"]
    opt_text = f"{optimum:.4f}" if np.ndim(optimum) == 0 else (
        f"{np.min(optimum):.3f} to {np.max(optimum):.3f} ({len(optimum)} maps)")
    for s in a.series:
      block = s.block
      model = f"{block['model_steps']:,}" if "model_steps" in block else "-"
      rows.append([s.label, f"{block['num_seeds']} x {block['num_episodes']:,}",
                   format_interval(block["final_success"]), _twin_cell(block),
                   format_interval(block["greedy_success"]), opt_text,
                   format_interval(block["steps_per_episode"], 1),
                   f"{a.block['wall_time_s']:.1f}", f"{block['env_steps']:,}", model])
      if block.get("above_optimum"):
        notes.append(f"- {s.label}: {block['above_optimum']}.")
  lines += table(["arm", "seeds x episodes", "final success", "final success, twin (variance "
                  "ratio)", "exact greedy success",
                  "exact optimum", "steps per episode (final)", "wall time (s)", "env steps",
                  "simulated steps"], rows)
  lines += ["", "The twin scores the same episodes from each decision's exact loss "
            "(`lakejax.stats.twins`): the same mean as the raw score, without the slip noise; the "
            "variance ratio is the raw per-seed variance over the twin's (inf: the twin is exact)."]
  lines += _stopping_sections(done)
  sweeps = [a for a in done.arms.values() if a.arm.sweep]
  if any(len(a.series) > 1 for a in sweeps):
    lines += ["", "A swept arm's wall time covers all its values (one compiled program)."]
  if notes:
    lines += ["", "Sampled means above the exact optimum:", ""] + notes
  comparisons = [] if flat else done.summary["comparisons"]
  if comparisons:
    labels = {a.arm.name: a.arm.display for a in done.arms.values()}
    lines += ["", "## Comparisons", ""] + table(
        ["x vs y", "metric", "difference of means x - y", "P(x > y)"],
        [[f"{labels[row['x']]} vs {labels[row['y']]}", metric,
          format_difference(row[metric]["difference"]), format_interval(row[metric]["poi"])]
         for row in comparisons for metric in ("final_success", "final_success_cv",
                                               "greedy_success") if metric in row])
    lines += ["", "A difference whose CI contains 0, or a P(x > y) whose CI contains 0.5, is no "
              "evidence of a difference. P(x > y) is how often a random run of x beats a random "
              "run of y; with bimodal per-seed scores it can sit at 0.5 while the means differ."]
  for a in [] if flat else sweeps:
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
