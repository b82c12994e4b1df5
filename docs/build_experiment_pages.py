"""Writes the experiment pages, their index table and the findings from what the studies wrote.

For each `RESULTS/<study>/REPORT.md` (default RESULTS: `results/`), writes
`docs/experiments/<study>.md`: the report as the study wrote it, the run's provenance (the command
with a repository-relative `--out`, the commit, the study's wall time, the machine it ran on and
the preset), the commands that run the study (the `Examples:` of `experiments/<study>.py`'s
docstring), and every PNG figure of the study, copied to `docs/experiments/<study>/`. Each page
opens with one machine-readable line,
`<!-- lakejax-page: study=paper preset=default commit=8b10069 wall_s=512.3 -->`, which the
tests and `docs/results.py` read. Pages of studies without a `REPORT.md` under RESULTS are left
as they are.

Then, from every page's line and every `RESULTS/<study>/summary.json`, it rewrites the table
between the `lakejax-index` markers of `docs/experiments/index.md`, `docs/findings.md` (each
study's question and its answer in one sentence with its 95% interval, and the budget table read
from the arms' `greedy_milestones`), and the README's "What the studies found" section between
the `lakejax-findings` markers. Every number is the run's own, never typed by hand.

Provenance comes from `summary.json`'s `provenance` (`command`, `commit`, `machine`), else from
`--command` and `--commit`; what neither gives is "not recorded". The wall time is the summary's
`wall_time_s` when the study records one, else the sum of its arms' run and compile times.

Examples:
  python docs/build_experiment_pages.py                       # every study under results/
  python docs/build_experiment_pages.py --results baseline paper ablate_c \\
      --command "python -m experiments.{study} --quick --out baseline/{study}" --commit fac593c
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import re
import shlex
import shutil
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NOT_RECORDED = "not recorded"
PAGE_TAG = "lakejax-page"
INDEX_MARKERS = ("<!-- lakejax-index:start -->", "<!-- lakejax-index:end -->")
README_MARKERS = ("<!-- lakejax-findings:start -->", "<!-- lakejax-findings:end -->")
MILESTONES = ("0.5", "0.9")
# Flags that say where and how a run writes, not what it computes: a run with only these is the
# study's default.
NEUTRAL_FLAGS = {"--out": 1, "--no-progress": 0, "--progress": 0, "--resume": 0, "--no-resume": 0}


# ------------------------------------------------------------------------------------------------
# Reading a run.


def script_examples(study: str) -> list[str]:
  """The command lines under `Examples:` in `experiments/<study>.py`'s docstring."""
  path = os.path.join(ROOT, "experiments", f"{study}.py")
  if not os.path.exists(path):
    return []
  with open(path, encoding="utf-8") as f:
    doc = ast.get_docstring(ast.parse(f.read())) or ""
  lines, inside = [], False
  for line in doc.splitlines():
    if line.strip() == "Examples:":
      inside = True
    elif inside and line.startswith("  ") and line.strip():
      lines.append(line.strip())
    elif inside and line.strip():
      break
  return lines


def read_summary(folder: str) -> dict:
  path = os.path.join(folder, "summary.json")
  if not os.path.exists(path):
    return {}
  with open(path, encoding="utf-8") as f:
    return json.load(f)


def relative_path(token: str, root: str = ROOT) -> str:
  """An absolute path under `root` as a repository-relative one; any other absolute path as
  `OUT` (a folder of the machine that ran it, which means nothing elsewhere)."""
  if not os.path.isabs(token):
    return token
  rel = os.path.relpath(token, root)
  return "OUT" if rel == ".." or rel.startswith(".." + os.sep) else rel


def portable_command(command: str, root: str = ROOT) -> str:
  """`command` with every absolute path argument (`--out /x/y`, `--out=/x/y`, a script path)
  made repository-relative (`relative_path`)."""
  try:
    tokens = shlex.split(command)
  except ValueError:
    return command
  out = []
  for token in tokens:
    flag, eq, value = token.partition("=")
    if eq and flag.startswith("--"):
      out.append(f"{flag}={relative_path(value, root)}")
    else:
      out.append(relative_path(token, root))
  return shlex.join(out)


def preset_of(summary: dict, command: str | None) -> str:
  """`quick` (the config says so, or the command has `--quick`), `default` (no flag but
  `NEUTRAL_FLAGS`), `custom` (other flags), or `not recorded` (no command, no config)."""
  config = summary.get("config") or {}
  if config.get("quick") or (command and "--quick" in shlex.split(command)):
    return "quick"
  if not command:
    return NOT_RECORDED
  tokens = shlex.split(command)
  start = 3 if tokens[1:2] == ["-m"] else 2  # after `python -m experiments.X` or `python X.py`
  rest, i = tokens[start:], 0
  while i < len(rest):
    flag = rest[i].split("=", 1)[0]
    if flag not in NEUTRAL_FLAGS:
      return "custom"
    i += 1 + (NEUTRAL_FLAGS[flag] if "=" not in rest[i] else 0)
  return "default"


def wall_seconds(summary: dict) -> float | None:
  """The study's recorded wall time, else the sum of its arms' run and compile seconds."""
  if isinstance(summary.get("wall_time_s"), (int, float)):
    return float(summary["wall_time_s"])
  arms = (summary.get("arms") or {}).values()
  times = [float(a.get("wall_time_s") or 0) + float(a.get("compile_time_s") or 0) for a in arms
           if isinstance(a, dict) and "wall_time_s" in a]
  return sum(times) if times else None


def format_seconds(s: float | None) -> str:
  if s is None:
    return NOT_RECORDED
  if s < 60:
    return f"{s:.0f} s"
  m, sec = divmod(int(round(s)), 60)
  return f"{m} min {sec} s" if m < 60 else f"{m // 60} h {m % 60} min"


def machine_text(machine) -> str:
  """`"2 cores, Intel(R) Xeon(R) ..., load 1.5 at the start"` from the run's record."""
  if not isinstance(machine, dict) or not machine.get("cores"):
    return NOT_RECORDED
  text = f"{machine['cores']} cores, {machine.get('cpu') or 'CPU model not recorded'}"
  if machine.get("load_1min") is not None:
    text += f", 1-minute load {machine['load_1min']:g} at the start"
  return text


def provenance(summary: dict, command: str | None, commit: str | None, study: str) -> dict:
  """What made the run: `command` (portable), `commit`, `machine`, `wall_s`, `preset`."""
  recorded = summary.get("provenance") or {}
  command = recorded.get("command") or (command.format(study=study) if command else None)
  command = portable_command(command) if command else None
  return {"command": command or NOT_RECORDED, "commit": recorded.get("commit") or commit or
          NOT_RECORDED, "machine": machine_text(recorded.get("machine")),
          "wall_s": wall_seconds(summary), "preset": preset_of(summary, command)}


def page_line(study: str, prov: dict) -> str:
  wall = "none" if prov["wall_s"] is None else f"{prov['wall_s']:.1f}"
  commit = prov["commit"].replace(" ", "-")
  return f"<!-- {PAGE_TAG}: study={study} preset={prov['preset'].replace(' ', '-')} " \
         f"commit={commit} wall_s={wall} -->"


def read_page_line(path: str) -> dict | None:
  """The fields of a page's `lakejax-page` line, or None where the page has none."""
  with open(path, encoding="utf-8") as f:
    match = re.search(rf"<!-- {PAGE_TAG}: (.*?) -->", f.read())
  if not match:
    return None
  fields = dict(item.split("=", 1) for item in match.group(1).split())
  fields["wall_s"] = None if fields.get("wall_s") in (None, "none") else float(fields["wall_s"])
  return fields


# ------------------------------------------------------------------------------------------------
# A page.


def build_page(study: str, results: str, out: str, command: str | None, commit: str | None) -> str:
  """Writes `out/<study>.md` and `out/<study>/*.png`; returns the page's path."""
  folder = os.path.join(results, study)
  summary = read_summary(folder)
  with open(os.path.join(folder, "REPORT.md"), encoding="utf-8") as f:
    report = f.read().strip("\n").splitlines()
  prov = provenance(summary, command, commit, study)

  figures_dir = os.path.join(out, study)
  shutil.rmtree(figures_dir, ignore_errors=True)  # no figure outlives the run that made it
  figures = sorted(name for name in os.listdir(folder) if name.endswith(".png"))
  if figures:
    os.makedirs(figures_dir)
    for name in figures:
      shutil.copyfile(os.path.join(folder, name), os.path.join(figures_dir, name))

  title = report[0] if report and report[0].startswith("# ") else f"# {study}"
  body = report[1:] if report and report[0].startswith("# ") else report
  page = [
      page_line(study, prov),
      f"<!-- Generated by docs/build_experiment_pages.py from {study}/REPORT.md: edit the study, "
      "not this page. -->",
      "",
      title,
      "",
  ]
  if prov["preset"] == "quick":
    page += ['!!! warning "A quick smoke run"',
             "    These numbers come from the study's `--quick` preset: a few seeds and episodes, "
             "to show what the study writes. They are not the study's results; run it without "
             "`--quick` for those.",
             ""]
  page += ["| made by | |", "|---|---|",
           f"| command | `{prov['command']}` |", f"| commit | `{prov['commit']}` |",
           f"| preset | {prov['preset']} |",
           f"| wall time | {format_seconds(prov['wall_s'])} (run and compile, every arm) |",
           f"| machine | {prov['machine']} |", "",
           "This page is generated from the `REPORT.md` and figures that run wrote "
           "(`docs/build_experiment_pages.py`).", ""]
  examples = script_examples(study)
  if examples:
    page += ["## Run it", "", "```bash", *examples, "```", ""]
  page += body if body and body[0].strip() else body[1:]
  if figures:
    page += ["", "## Figures", ""]
    for name in figures:
      stem = name[:-len(".png")]
      page += [f"![{stem}]({study}/{name})", "", f"`{stem}` (PNG and PDF in the run's folder)", ""]
  path = os.path.join(out, f"{study}.md")
  with open(path, "w", encoding="utf-8") as f:
    f.write("\n".join(page).rstrip("\n") + "\n")
  return path


def study_title(results: str, study: str) -> str:
  path = os.path.join(results, study, "REPORT.md")
  if os.path.exists(path):
    with open(path, encoding="utf-8") as f:
      first = f.readline().strip()
    if first.startswith("# "):
      return first[2:]
  return study


# ------------------------------------------------------------------------------------------------
# The findings: one sentence per study, built from its summary.json.


def _fmt(x: dict | None, digits: int = 2, sign: bool = False) -> str:
  if not isinstance(x, dict) or x.get("estimate") is None:
    return NOT_RECORDED
  s = "+" if sign else ""
  # Two significant digits where the fixed decimals would print only zeros (0.0014, not 0.00).
  scale = max(abs(v) for v in (x["estimate"], x.get("low") or 0, x.get("high") or 0))
  if 0 < scale < 10 ** -digits:
    digits = min(6, 1 - math.floor(math.log10(scale)))
  end = lambda v: "-" if v is None else f"{v:{s}.{digits}f}"
  return f"{x['estimate']:{s}.{digits}f} [{end(x.get('low'))}, {end(x.get('high'))}]"


def _label(arm: dict, name: str) -> str:
  return arm.get("label") or name


def _nothing_learned(summary: dict) -> str | None:
  flag = summary.get("nothing_learned")
  if not flag:
    return None
  if isinstance(flag, dict):
    return flag.get("message") or flag.get("reason") or "no arm learned within the budget"
  return flag if isinstance(flag, str) else "no arm learned within the budget"


def _side(diff: dict) -> str:
  low, high = diff.get("low"), diff.get("high")
  if low is not None and low > 0:
    return "ends above"
  if high is not None and high < 0:
    return "ends below"
  return "is not separated from"


def comparison_sentence(summary: dict) -> str | None:
  """The comparison of the arm with the highest final success with its closest rival."""
  arms = summary.get("arms") or {}
  rows = []
  for c in summary.get("comparisons") or []:
    diff = (c.get("final_success") or {}).get("difference")
    if not diff or c.get("x") not in arms or c.get("y") not in arms:
      continue
    x, y = arms[c["x"]], arms[c["y"]]
    if diff["estimate"] < 0:  # orient it to favour the better arm
      x, y, diff = y, x, {**diff, "estimate": -diff["estimate"], "low": _neg(diff.get("high")),
                          "high": _neg(diff.get("low"))}
    rows.append((x, y, diff))
  if not rows:
    return None
  best = max(_estimate(x) for x, _, _ in rows)
  x, y, diff = min((r for r in rows if _estimate(r[0]) == best), key=lambda r: r[2]["estimate"])
  tag = (x.get("tags") or {}).get("map") or (summary.get("config") or {}).get("map_name")
  where = f" on {tag}" if tag else ""
  seeds = sorted({x.get("num_seeds"), y.get("num_seeds")} - {None})
  return (f"{_label(x, 'x')} {_side(diff)} {_label(y, 'y')}{where}: {_fmt(diff, sign=True)} "
          f"final success, {' and '.join(str(s) for s in seeds)} seeds")


def _neg(v):
  return None if v is None else -v


def _estimate(arm: dict) -> float:
  return float((arm.get("final_success") or {}).get("estimate") or -math.inf)


def leader_sentence(summary: dict) -> str | None:
  arms = {n: a for n, a in (summary.get("arms") or {}).items() if "final_success" in a}
  if not arms:
    return None
  name, best = max(arms.items(), key=lambda kv: _estimate(kv[1]))
  return (f"{_label(best, name)} has the highest final success: {_fmt(best['final_success'])}, "
          f"{best.get('num_seeds')} seeds")


def ablate_c_sentence(summary: dict, short: bool = False) -> str | None:
  groups = summary.get("which_c")
  if not groups:
    return None
  c = lambda v: "sqrt(2)" if math.isclose(v, math.sqrt(2)) else f"{v:g}"
  if short:
    kept = lambda key: sum(bool(g[key] and g[key]["in_set"]) for g in groups.values())
    return ("best c: " + "; ".join(
        f"{g['label']}: "
        + ("none learned" if g.get("nothing_learned") else f"c = {c(g['best_c'])}")
        for g in groups.values()) +
            f"; c = 1.4 not decided worse than the best in {kept('paper_c')} of {len(groups)} "
            f"groups, sqrt(2) in {kept('sqrt2')}")
  parts = []
  for g in groups.values():
    if g.get("nothing_learned"):
      parts.append(f"{g['label']}: no value of c learned within the budget, nothing ranked")
      continue
    where = lambda p: ("best" if p["is_best"] else "in the set" if p["in_set"] else "worse") \
        if p else "not run"
    score = {"success_all_episodes": "success over all episodes"}.get(g.get("metric"),
                                                                       "final success")
    parts.append(f"{g['label']}: c = {c(g['best_c'])} ({score} {_fmt(g['best'])}; "
                 "not decided worse: "
                 f"{', '.join(c(v) for v in g['not_decided_worse'])}; 1.4 {where(g['paper_c'])}, "
                 f"sqrt(2) {where(g['sqrt2'])})")
  return "best c: " + "; ".join(parts)


def exploration_sentence(summary: dict, short: bool = False) -> str | None:
  """Per map, the explorer with the least cumulative regret at the largest budget."""
  del short
  maps = summary.get("exploration")
  if not isinstance(maps, dict):
    return None
  parts = []
  for map_name, block in maps.items():
    leaders = (block or {}).get("leaders") if isinstance(block, dict) else None
    if not leaders:
      continue
    last = leaders[-1]
    n = (last.get("leader_regret") or {}).get("n")
    # Arm labels carry their map ("PSRL 4x4"); the sentence names the map once.
    bare = lambda label: label.removesuffix(f" {map_name}")
    parts.append(f"on {map_name} {bare(last['leader'])} has the least cumulative regret after "
                 f"{last['episodes']:,} episodes, {bare(last['runner_up'])} "
                 f"{_fmt(last['difference'], sign=True)} more" + (f" ({n} seeds)" if n else ""))
  return "; ".join(parts) or None


def ablate_simulations_sentence(summary: dict, short: bool = False) -> str | None:
  """The best (simulations, c) by final success, and the cheapest setting within its interval."""
  best = (summary.get("best") or {}).get("final_success") or {}
  top, cheap = best.get("best"), best.get("cheapest_within_ci")
  if not top:
    return None
  n = (top.get("final_success") or {}).get("n")
  text = (f"MCTS with Policy's best setting is {top['simulations']} simulations per move with "
          f"c = {top['c']:g}: {_fmt(top.get('final_success'))} final success ({n} seeds)")
  if cheap and not short and cheap.get("simulations") != top.get("simulations"):
    text += (f"; the cheapest setting within that interval is {cheap['simulations']} simulations "
             f"with c = {cheap['c']:g}: {_fmt(cheap.get('final_success'))}")
  return text


def planners_sentence(summary: dict, short: bool = False) -> str | None:
  """Per map, the best planner at its largest simulation count and its margin over the
  runner-up (a difference of means with its 95% CI)."""
  maps = summary.get("planners")
  if not isinstance(maps, dict):
    return None
  parts = []
  for map_name, block in maps.items():
    rows = [r for r in (block or {}).get("best_at_each_count") or [] if "runner_up" in r]
    if not rows:
      continue
    top = max(rows, key=lambda r: r["simulations"])
    diff = (top.get("best_minus_runner_up") or {}).get("difference")
    n = (top.get("best_final_success") or {}).get("n")
    parts.append(f"on {map_name} at {top['simulations']} simulations per move {top['best']} has "
                 f"the highest final success, {_fmt(top.get('best_final_success'))}"
                 + ("" if short else f" ({n} seeds)")
                 + f", {_fmt(diff, sign=True)} over {top['runner_up']}")
  return "; ".join(parts) or None


def thts_sentence(summary: dict, short: bool = False) -> str | None:
  """The study's own one-sentence answer (`summary["answer"]`)."""
  del short
  answer = summary.get("answer")
  if not isinstance(answer, str) or not answer:
    return None
  answer = answer.removeprefix("Answer: ")
  return answer[:-1] if answer.endswith(".") else answer


SENTENCES = {"ablate_c": ablate_c_sentence, "exploration": exploration_sentence,
             "ablate_simulations": ablate_simulations_sentence, "planners": planners_sentence,
             "thts": thts_sentence}


def study_sentence(study: str, summary: dict, short: bool = False) -> str:
  """The study's answer in one sentence: nothing learned, its own builder, its comparisons, or
  its leader; `short` for the README."""
  nothing = _nothing_learned(summary)
  if nothing:
    return f"{nothing}; nothing is ranked"
  own = SENTENCES.get(study)
  for build in ((lambda s: own(s, short)) if own else None, comparison_sentence, leader_sentence):
    sentence = build(summary) if build else None
    if sentence:
      return sentence
  return "the summary holds no comparison to report"


def budget_rows(study: str, summary: dict) -> list[str]:
  """One table row per arm with a map: episodes to 50% and 90% of its final exact greedy
  success (`greedy_milestones`), or "not recorded"."""
  rows = []
  for name, arm in (summary.get("arms") or {}).items():
    if not isinstance(arm, dict) or "label" not in arm or "c" in (arm.get("tags") or {}):
      continue  # an arm per value of c (ablate_c) is a point of a sweep, not an agent's budget
    milestones = arm.get("greedy_milestones") or {}
    cells = []
    for m in MILESTONES:
      block = milestones.get(m)
      if not isinstance(block, dict) or block.get("estimate") is None:
        cells.append(NOT_RECORDED)
        continue
      high = "inf" if block.get("high") is None else f"{block['high']:,.0f}"
      low = "-" if block.get("low") is None else f"{block['low']:,.0f}"
      reached = block.get("fraction_reached")
      cells.append(f"{block['estimate']:,.0f} [{low}, {high}]" +
                   ("" if reached is None else f", {reached:.0%} of seeds"))
    tags = {"map": (summary.get("config") or {}).get("map_name", "-"), **(arm.get("tags") or {})}
    episodes = arm.get("num_episodes")
    episodes = f"{episodes:,}" if isinstance(episodes, int) else "-"
    rows.append(f"| [{study}](experiments/{study}.md) | {arm['label']} | {tags.get('map', '-')} "
                f"| {episodes} | {cells[0]} | {cells[1]} |")
  return rows


def findings(results: str, studies: list[str], pages: str) -> tuple[str, list[str]]:
  """`(docs/findings.md's text, the README section's lines)`."""
  lines = ["<!-- Generated by docs/build_experiment_pages.py from results/<study>/summary.json: "
           "rerun the studies, not this page. -->", "", "# What the studies found", "",
           "Each line is built by code from the study's `summary.json`; intervals are 95%. The "
           "page of each study gives its command, commit, wall time and machine.", ""]
  readme = []
  budget = []
  if not studies:
    lines.append("No results under `results/`: `make results` runs every study and writes this "
                 "page.")
  for study in studies:
    summary = read_summary(os.path.join(results, study))
    page = os.path.join(pages, f"{study}.md")
    fields = read_page_line(page) if os.path.exists(page) else None
    preset = (fields or {}).get("preset") or preset_of(summary, (summary.get("provenance") or {})
                                                       .get("command"))
    note = f" (a {preset} run: not the study's result)" if preset == "quick" else ""
    sentence = study_sentence(study, summary)
    title = study_title(results, study)
    lines.append(f"- **[{title}](experiments/{study}.md)**: {sentence}.{note}")
    lines.append(f"  <!-- {PAGE_TAG.replace('page', 'finding')}: study={study} preset="
                 f"{preset.replace(' ', '-')} -->")
    readme.append(f"- [{study}](docs/experiments/{study}.md): "
                  f"{study_sentence(study, summary, short=True)}.{note}")
    budget += budget_rows(study, summary)
  lines += ["", "## Budgets: episodes to half and 90% of the final exact greedy success", "",
            "Read from each arm's `greedy_milestones`: the median over seeds with its 95% interval "
            "(inf: too few seeds reach it) and the fraction of seeds that reach it.", "",
            "| study | agent | map | episodes run | to 50% | to 90% |", "|---|---|---|---|---|---|",
            *budget]
  return "\n".join(lines) + "\n", readme[:8]


def replace_between(text: str, markers: tuple[str, str], body: list[str]) -> str:
  start, end = markers
  block = "\n".join([start, *body, end])
  if start in text and end in text:
    return text[:text.index(start)] + block + text[text.index(end) + len(end):]
  return text.rstrip("\n") + "\n\n" + block + "\n"


def index_rows(results: str, pages: str) -> list[str]:
  rows = ["| study | what it asks | preset | wall time | machine |", "|---|---|---|---|---|"]
  for name in sorted(os.listdir(pages)):
    if not name.endswith(".md") or name == "index.md":
      continue
    fields = read_page_line(os.path.join(pages, name)) or {
        "study": name[:-len(".md")], "preset": NOT_RECORDED, "wall_s": None}
    study = fields["study"]
    with open(os.path.join(pages, name), encoding="utf-8") as f:
      text = f.read()
    title = next((line[2:] for line in text.splitlines() if line.startswith("# ")), study)
    machine = re.search(r"^\| machine \| (.*) \|$", text, re.M)
    rows.append(f"| [{study}]({name}) | {title} | {fields['preset']} | "
                f"{format_seconds(fields['wall_s'])} | "
                f"{machine.group(1) if machine else NOT_RECORDED} |")
  return rows


PAPER_MARKERS = ("<!-- lakejax-paper:start -->", "<!-- lakejax-paper:end -->")
SPEED_MARKERS = ("<!-- lakejax-speed:start -->", "<!-- lakejax-speed:end -->")
PAPER_ORDER = ("q_learning", "optimized_mcts", "mcts_with_policy")
PAPER_FIGURE = ("fig3_success_rate.png", os.path.join("docs", "figures", "paper_success_rate.png"))


def _claim(summary: dict, algorithm: str, metric: str) -> str:
  for c in summary.get("paper_claims") or []:
    if c.get("algorithm") == algorithm and c.get("metric") == metric:
      return f"{c['claimed']:.0%}" if metric == "final_success" else f"{c['claimed']:g}"
  return "-"


def paper_readme(results: str, root: str = ROOT) -> tuple[list[str], list[str]] | None:
  """`(the README's paper table and figure, its speed row)` from `results/paper/summary.json`,
  or None where there is no paper run; copies the run's success-rate figure into docs/figures/.
  """
  folder = os.path.join(results, "paper")
  summary = read_summary(folder)
  arms = summary.get("arms") or {}
  names = [n for n in PAPER_ORDER if n in arms]
  if not names:
    return None
  prov = provenance(summary, None, None, "paper")
  paper_s = summary.get("paper_seconds") or {}

  def wall(name: str, arm: dict) -> str:
    own = NOT_RECORDED if arm.get("wall_time_s") is None else f"{arm['wall_time_s']:.1f} s"
    return f"{own} (paper {paper_s[name]:,.1f} s)" if name in paper_s else own

  rows = {
      "seeds x episodes": lambda n, a: f"{a['num_seeds']} x {a['num_episodes']:,}",
      "paper: success rate": lambda n, a: _claim(summary, n, "final_success"),
      "paper: average reward": lambda n, a: _claim(summary, n, "average_reward"),
      "final success = final average reward": lambda n, a: _fmt(a.get("final_success"), 3),
      "exact success of the final greedy policy": lambda n, a: _fmt(a.get("greedy_success"), 3),
      "steps per episode (final)": lambda n, a: f"{a['steps_per_episode']['estimate']:.1f}",
      "wall time, all seeds (paper: one run of 100,000 episodes)": wall,
  }
  lines = [
      f"Made by `{prov['command']}` at commit `{prov['commit'][:12]}`, "
      f"{format_seconds(prov['wall_s'])} (machine: {prov['machine']}; preset: {prov['preset']}).",
      "",
      "| (final = last 10% of episodes; 95% CI over seeds) | "
      + " | ".join(_label(arms[n], n) for n in names) + " |",
      "|---|" + "---|" * len(names),
      *(f"| {row} | " + " | ".join(cell(n, arms[n]) for n in names) + " |"
        for row, cell in rows.items()),
  ]
  if summary.get("optimal_success") is not None:
    lines += ["", f"The exact optimum is {summary['optimal_success']:.6f}."]
  source = os.path.join(folder, PAPER_FIGURE[0])
  if os.path.exists(source):
    os.makedirs(os.path.dirname(os.path.join(root, PAPER_FIGURE[1])), exist_ok=True)
    shutil.copyfile(source, os.path.join(root, PAPER_FIGURE[1]))
    lines += ["", f"![success rate on a log axis of episodes, make paper]({PAPER_FIGURE[1]})"]
  speed = []
  q, plain = arms.get("q_learning"), (summary.get("plain_loops") or {}).get("q_learning") or {}
  if q and q.get("env_steps_per_s") and plain.get("seconds_per_step"):
    loop = 1.0 / plain["seconds_per_step"]
    speed = ["| what | lakejax | baseline | ratio | command |", "|---|---|---|---|---|",
             f"| Q-learning, {q['num_seeds']} seeds x {q['num_episodes']:,} episodes, all cores "
             f"| {q['wall_time_s']:.1f} s, {q['env_steps_per_s']:.3g} env-steps/s "
             f"| plain NumPy + gymnasium loop: {loop:.3g} env-steps/s "
             f"| {q['env_steps_per_s'] / loop:.0f}x | `make paper` |"]
  return lines, speed


def main(argv=None) -> list[str]:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("studies", nargs="*",
                      help="studies to build (default: every RESULTS/<study>/REPORT.md)")
  parser.add_argument("--results", default=os.path.join(ROOT, "results"),
                      help="the folder holding one output folder per study")
  parser.add_argument("--out", default=None, help="the pages' folder (default "
                      "docs/experiments; then the index, findings and README are rewritten too)")
  parser.add_argument("--findings", default=None, help="where to write the findings page "
                      "(default: docs/findings.md when --out is the default, else nowhere)")
  parser.add_argument("--readme", default=None, help="the README whose findings section to "
                      "rewrite (default: README.md when --out is the default, else none)")
  parser.add_argument("--command", help="the command that made the results, when summary.json "
                      "has no provenance; {study} is replaced by the study's name")
  parser.add_argument("--commit", help="the commit that made them, likewise")
  args = parser.parse_args(argv)
  default_out = args.out is None
  out = os.path.join(ROOT, "docs", "experiments") if default_out else args.out
  findings_path = args.findings or (os.path.join(ROOT, "docs", "findings.md") if default_out
                                    else None)
  readme_path = args.readme or (os.path.join(ROOT, "README.md") if default_out else None)
  studies = args.studies or sorted(
      name for name in (os.listdir(args.results) if os.path.isdir(args.results) else [])
      if os.path.exists(os.path.join(args.results, name, "REPORT.md")))
  missing = [s for s in studies if not os.path.exists(os.path.join(args.results, s, "REPORT.md"))]
  if missing:
    parser.error(f"no REPORT.md for {', '.join(missing)} under {args.results}")
  if not re.fullmatch(r"[0-9a-f]{7,40}|", args.commit or ""):
    parser.error(f"--commit must be a commit hash, got {args.commit!r}")
  os.makedirs(out, exist_ok=True)
  paths = [build_page(s, args.results, out, args.command, args.commit) for s in studies]
  for path in paths:
    print("wrote", os.path.relpath(path, ROOT))
  index = os.path.join(out, "index.md")
  if default_out and os.path.exists(index):
    with open(index, encoding="utf-8") as f:
      text = f.read()
    with open(index, "w", encoding="utf-8") as f:
      f.write(replace_between(text, INDEX_MARKERS, index_rows(args.results, out)))
  if readme_path and os.path.exists(readme_path):
    made = paper_readme(args.results, root=os.path.dirname(os.path.abspath(readme_path)))
    if made is not None:
      with open(readme_path, encoding="utf-8") as f:
        text = f.read()
      text = replace_between(text, PAPER_MARKERS, made[0])
      if made[1]:
        text = replace_between(text, SPEED_MARKERS, made[1])
      with open(readme_path, "w", encoding="utf-8") as f:
        f.write(text)
  if findings_path or readme_path:
    every = sorted(name for name in os.listdir(args.results)
                   if os.path.exists(os.path.join(args.results, name, "summary.json")))
    page, readme = findings(args.results, every, out)
    if findings_path:
      with open(findings_path, "w", encoding="utf-8") as f:
        f.write(page)
      print("wrote", os.path.relpath(findings_path, ROOT))
    if readme_path:
      text = ""
      if os.path.exists(readme_path):
        with open(readme_path, encoding="utf-8") as f:
          text = f.read()
      body = ["## What the studies found", "",
              *readme] if readme else ["## What the studies found", "",
                                    "No results under `results/`: `make results` runs every study "
                                    "and writes this section."]
      with open(readme_path, "w", encoding="utf-8") as f:
        f.write(replace_between(text, README_MARKERS, body))
  return paths


if __name__ == "__main__":
  main(sys.argv[1:])
