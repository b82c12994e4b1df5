"""Guards on the committed results pages, and the page builder on small synthetic runs.

The guards read the committed files only (no JAX, no run): run them alone with
`python -m pytest tests/test_docs_pages.py -q`. A page made by a `--quick` run fails
`test_no_committed_page_is_a_quick_run` until the study's default run regenerates it.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAGES = os.path.join(ROOT, "docs", "experiments")
sys.path.insert(0, os.path.join(ROOT, "docs"))
try:
  import build_experiment_pages as pages_lib
finally:
  sys.path.pop(0)

# Where a machine keeps its files: a path under one of these, in a committed text file, is a path
# of the machine that wrote it. (`/tmp/` stands for any scratch folder.)
MACHINE_PREFIXES = ("/work/", "/tmp/", "/home/", "/root/", "/Users/", "/private/", "/mnt/",
                    "/scratch/", "/var/folders/")
MACHINE_PATH = re.compile(r"(?<![\w.:/-])(?:" + "|".join(re.escape(p) for p in MACHINE_PREFIXES)
                          + r")\S*")
TEXT_SUFFIXES = (".md", ".py", ".yml", ".yaml", ".txt", ".json", ".toml", ".cfg", ".html", ".css",
                 ".js", ".csv")


def committed(*paths: str) -> list[str]:
  """Repository-relative paths of the committed files under `paths`."""
  out = subprocess.run(["git", "-C", ROOT, "ls-files", "-z", "--", *paths], capture_output=True,
                       check=True).stdout.decode()
  return [p for p in out.split("\0") if p]


def committed_pages() -> list[str]:
  return [p for p in committed("docs/experiments") if p.endswith(".md")
          and os.path.basename(p) != "index.md" and os.path.dirname(p) == "docs/experiments"]


def page_fields(path: str) -> dict | None:
  return pages_lib.read_page_line(os.path.join(ROOT, path))


def test_every_committed_page_records_its_provenance():
  """Command, commit, machine and wall time: each recorded on every generated page."""
  missing = {}
  for path in committed_pages():
    fields = page_fields(path)
    if fields is None:
      missing[path] = ["the lakejax-page line"]
      continue
    with open(os.path.join(ROOT, path), encoding="utf-8") as f:
      text = f.read()
    table = dict(re.findall(r"^\| (command|commit|machine|wall time) \| (.*) \|$", text, re.M))
    gaps = [k for k in ("command", "commit", "machine", "wall time")
            if not table.get(k) or pages_lib.NOT_RECORDED in table[k]]
    gaps += [] if fields.get("wall_s") is not None else ["wall_s"]
    gaps += [] if fields.get("preset") not in (None, "not-recorded") else ["preset"]
    if gaps:
      missing[path] = gaps
  assert not missing, f"pages without their provenance (regenerate them from a run): {missing}"


def test_no_committed_page_is_a_quick_run():
  """A page under docs/experiments/ comes from a study's default (or stated custom) run."""
  quick = []
  for path in committed_pages():
    fields = page_fields(path)
    if fields is None:  # a page of an older builder: its warning says so
      with open(os.path.join(ROOT, path), encoding="utf-8") as f:
        quick += [path] if "A quick smoke run" in f.read() else []
    elif fields.get("preset") == "quick":
      quick.append(path)
  findings = os.path.join(ROOT, "docs", "findings.md")
  if os.path.exists(findings):
    with open(findings, encoding="utf-8") as f:
      quick += [f"docs/findings.md ({s})" for s in
                re.findall(r"lakejax-finding: study=(\S+) preset=quick", f.read())]
  assert not quick, f"made by a --quick run (rerun the study at its default): {quick}"


def test_no_committed_doc_holds_a_machine_path():
  """No committed text under docs/ nor the README names a folder of the machine that wrote it."""
  found = {}
  for path in committed("docs", "README.md"):
    if not path.endswith(TEXT_SUFFIXES):
      continue
    with open(os.path.join(ROOT, path), encoding="utf-8", errors="replace") as f:
      hits = MACHINE_PATH.findall(f.read())
    if hits:
      found[path] = sorted(set(hits))[:5]
  assert not found, f"absolute paths of a machine in committed docs: {found}"


@pytest.mark.parametrize("text, hit", [
    ("made by `python -m experiments.paper --out /work/main/results/paper`", True),
    ("see /tmp/x", True), ("(/home/me/lakejax)", True), ("https://example.org/tmp/x", False),
    ("results/paper/summary.json", False), ("docs/tmp/x", False)])
def test_machine_path_pattern(text, hit):
  assert bool(MACHINE_PATH.search(text)) == hit


# ------------------------------------------------------------------------------------------------
# The builder on synthetic runs.


def arm(label, final, seeds=100, map_name="4x4", milestones=None, wall=10.0, compile_s=2.0):
  block = {"label": label, "tags": {"map": map_name}, "num_seeds": seeds, "num_episodes": 1000,
           "wall_time_s": wall, "compile_time_s": compile_s,
           "final_success": {"estimate": final, "low": final - 0.01, "high": final + 0.01}}
  if milestones is not None:
    block["greedy_milestones"] = milestones
  return block


def write_run(folder, summary, title="# A study"):
  folder.mkdir(parents=True)
  (folder / "REPORT.md").write_text(f"{title}\n\nbody\n")
  (folder / "summary.json").write_text(json.dumps(summary))


def build(tmp_path, *extra):
  out = tmp_path / "pages"
  pages = pages_lib.main(["--results", str(tmp_path / "results"), "--out", str(out),
                          "--findings", str(tmp_path / "findings.md"),
                          "--readme", str(tmp_path / "README.md"), *extra])
  return out, pages


def test_page_records_a_portable_command_the_machine_and_the_preset(tmp_path):
  results = tmp_path / "results"
  command = f"python -m experiments.paper --out {ROOT}/results/paper --no-progress"
  machine = {"cores": 2, "cpu": "Some CPU @ 2.0GHz", "load_1min": 1.5}
  write_run(results / "paper", {
      "config": {"quick": False}, "arms": {"a": arm("A", 0.7), "b": arm("B", 0.6)},
      "provenance": {"command": command, "commit": "abc1234", "machine": machine}})
  write_run(results / "other", {
      "config": {"quick": True}, "arms": {"a": arm("A", 0.5, wall=1.0, compile_s=0.5)},
      "provenance": {"command": "python -m experiments.other --quick --out /tmp/x/other",
                     "commit": "abc1234"}})
  out, _ = build(tmp_path)
  text = (out / "paper.md").read_text()
  assert "`python -m experiments.paper --out results/paper --no-progress`" in text
  assert ROOT not in text
  assert pages_lib.read_page_line(str(out / "paper.md")) == {
      "study": "paper", "preset": "default", "commit": "abc1234", "wall_s": 24.0}
  assert "2 cores, Some CPU @ 2.0GHz" in text and "24 s" in text
  other = (out / "other.md").read_text()
  assert "--out OUT" in other and "/tmp/" not in other and "A quick smoke run" in other
  assert "| machine | not recorded |" in other
  assert pages_lib.read_page_line(str(out / "other.md"))["preset"] == "quick"


@pytest.mark.parametrize("command, preset", [
    ("python -m experiments.paper", "default"),
    ("python -m experiments.paper --out results/paper --no-progress", "default"),
    ("python experiments/paper.py --out=results/paper", "default"),
    ("python -m experiments.paper --seeds 10", "custom"),
    ("python -m experiments.paper --quick", "quick"), (None, "not recorded")])
def test_preset_of(command, preset):
  assert pages_lib.preset_of({}, command) == preset


def test_findings_sentence_from_the_comparison_with_its_interval(tmp_path):
  results = tmp_path / "results"
  diff = {"estimate": -0.05, "low": -0.06, "high": -0.04}
  write_run(results / "paper", {
      "arms": {"q": arm("Q-learning", 0.65, 1000), "m": arm("Optimized MCTS", 0.70, 1000)},
      "comparisons": [{"x": "q", "y": "m", "final_success": {"difference": diff}}],
      "provenance": {"command": "python -m experiments.paper", "commit": "abc1234"}},
      title="# Which agent?")
  build(tmp_path)
  text = (tmp_path / "findings.md").read_text()
  assert ("[Which agent?](experiments/paper.md)**: Optimized MCTS ends above Q-learning on 4x4: "
          "+0.05 [+0.04, +0.06] final success, 1000 seeds.") in text
  readme = (tmp_path / "README.md").read_text()
  section = readme[readme.index(pages_lib.README_MARKERS[0]):]
  assert len(section.splitlines()) <= 12 and "Optimized MCTS ends above" in section


def test_findings_say_when_nothing_was_learned_and_rank_nothing(tmp_path):
  diff = {"estimate": 0.001, "low": -0.1, "high": 0.1}
  write_run(tmp_path / "results" / "s", {
      "nothing_learned": True,
      "arms": {"a": arm("A", 0.002), "b": arm("B", 0.001)},
      "comparisons": [{"x": "a", "y": "b", "final_success": {"difference": diff}}]})
  build(tmp_path)
  text = (tmp_path / "findings.md").read_text()
  line = next(ln for ln in text.splitlines() if "experiments/s.md" in ln)
  assert "no arm learned" in line and "nothing is ranked" in line
  assert "A " not in line.split("**:")[1] and "above" not in line


def test_budget_table_reads_milestones_or_says_not_recorded(tmp_path):
  milestones = {"0.5": {"estimate": 1200, "low": 1000, "high": 1500, "fraction_reached": 1.0},
                "0.9": {"estimate": 5000, "low": 4000, "high": None, "fraction_reached": 0.8}}
  write_run(tmp_path / "results" / "s", {
      "arms": {"a": arm("A", 0.5, milestones=milestones), "b": arm("B", 0.4)}})
  build(tmp_path)
  text = (tmp_path / "findings.md").read_text()
  assert "| A | 4x4 | 1,000 | 1,200 [1,000, 1,500], 100% of seeds | 5,000 [4,000, inf], 80% " \
         "of seeds |" in text
  assert "| B | 4x4 | 1,000 | not recorded | not recorded |" in text


def test_readme_section_is_replaced_between_its_markers(tmp_path):
  write_run(tmp_path / "results" / "s", {"arms": {"a": arm("A", 0.5)}})
  start, end = pages_lib.README_MARKERS
  (tmp_path / "README.md").write_text(f"# lakejax\n\n{start}\nold\n{end}\n\n## After\n")
  build(tmp_path)
  readme = (tmp_path / "README.md").read_text()
  assert "old" not in readme and readme.count(start) == 1 and readme.endswith("## After\n")
  assert "A has the highest final success: 0.50 [0.49, 0.51], 100 seeds" in readme


def test_ablate_c_sentence_names_the_best_c_and_the_set():
  group = {"label": "Optimized MCTS 4x4", "best_c": 1.0,
           "best": {"estimate": 0.7, "low": 0.68, "high": 0.72},
           "not_decided_worse": [1.0, 1.4, 2 ** 0.5],
           "paper_c": {"is_best": False, "in_set": True},
           "sqrt2": {"is_best": False, "in_set": True}}
  sentence = pages_lib.study_sentence("ablate_c", {"which_c": {"g": group}})
  assert "Optimized MCTS 4x4: c = 1 (final success 0.70 [0.68, 0.72]; not decided worse: 1, " \
         "1.4, sqrt(2); 1.4 in the set, sqrt(2) in the set)" in sentence
  group.update(label="MCTS with Policy 4x4, 25 sims", metric="success_all_episodes")
  sentence = pages_lib.study_sentence("ablate_c", {"which_c": {"g": group}})
  assert "MCTS with Policy 4x4, 25 sims: c = 1 (success over all episodes 0.70" in sentence


def test_provenance_records_the_machine_at_run_time():
  """summary.json's provenance: the cores, the CPU model and the load, read as the run starts."""
  from lakejax.study import summary

  machine = summary.provenance(["experiments/paper.py", "--quick"])["machine"]
  assert machine["cores"] == os.cpu_count()
  assert isinstance(machine["cpu"], str) and machine["cpu"]
  assert machine["load_1min"] is None or machine["load_1min"] >= 0
  assert pages_lib.machine_text(machine).startswith(f"{os.cpu_count()} cores, {machine['cpu']}")


def _results_runner():
  sys.path.insert(0, os.path.join(ROOT, "docs"))
  try:
    import results
  finally:
    sys.path.pop(0)
  return results


def test_make_results_plans_from_the_pages_wall_times(tmp_path):
  runner = _results_runner()
  (tmp_path / "paper.md").write_text(pages_lib.page_line("paper", {
      "preset": "default", "commit": "abc1234", "wall_s": 540.0}) + "\n")
  (tmp_path / "ablate_c.md").write_text(pages_lib.page_line("ablate_c", {
      "preset": "quick", "commit": "abc1234", "wall_s": 60.0}) + "\n")
  text = runner.plan(["paper", "ablate_c", "exploration"], str(tmp_path))
  assert "paper: 9 min 0 s" in text and "ablate_c: unknown" in text  # a quick run's time is not
  assert "expected total: 9 min 0 s plus ablate_c, exploration (unknown)" in text
  assert runner.command("paper")[1:] == ["-m", "experiments.paper", "--out", "results/paper"]


def test_make_results_stops_at_a_failed_study_with_one_line(monkeypatch, tmp_path, capsys):
  """A study that exits non-zero (its own error, a kill) stops the run: one line saying how to
  resume, its status as make's, the later studies not started, no pages rebuilt."""
  runner = _results_runner()
  started = tmp_path / "started"
  monkeypatch.setattr(runner, "command", lambda study: [
      sys.executable, "-c", f"open({str(started)!r}, 'a').write('{study} '); raise SystemExit(3)"])
  monkeypatch.setattr(runner.pages_lib, "main", lambda argv: pytest.fail("pages rebuilt"))
  assert runner.main(["paper", "ablate_c"]) == 3
  assert started.read_text() == "paper "
  err = capsys.readouterr().err.strip().splitlines()
  assert err == ["error: paper stopped (exit status 3); `make results` again resumes it from its "
                 "checkpoints"]


def test_make_results_runs_every_study_script():
  scripts = {name[:-3] for name in os.listdir(os.path.join(ROOT, "experiments"))
             if name.endswith(".py") and not name.startswith("_")}
  assert scripts <= set(_results_runner().STUDIES), scripts - set(_results_runner().STUDIES)


def test_ablate_c_sentence_ranks_no_c_where_nothing_was_learned():
  group = {"label": "Optimized MCTS 8x8", "best_c": 4.0, "nothing_learned": True,
           "best": {"estimate": 0.002, "low": 0.0, "high": 0.2}, "not_decided_worse": [4.0],
           "paper_c": None, "sqrt2": None}
  sentence = pages_lib.study_sentence("ablate_c", {"which_c": {"g": group}})
  assert "Optimized MCTS 8x8: no value of c learned within the budget, nothing ranked" in sentence
  assert "c = 4" not in sentence
  short = pages_lib.study_sentence("ablate_c", {"which_c": {"g": group}}, short=True)
  assert "Optimized MCTS 8x8: none learned" in short
  group.update(nothing_learned=False, paper_c={"is_best": True, "in_set": True})
  short = pages_lib.study_sentence("ablate_c", {"which_c": {"g": group}}, short=True)
  assert short.startswith("best c: Optimized MCTS 8x8: c = 4; c = 1.4 not decided worse than the "
                          "best in 1 of 1 groups"), short


def test_ablate_simulations_sentence_names_the_best_and_the_cheapest_setting():
  interval = lambda e, lo, hi: {"estimate": e, "low": lo, "high": hi, "n": 8}
  summary = {"best": {"final_success": {
      "best": {"simulations": 25, "c": 4.0, "final_success": interval(0.79, 0.62, 0.92)},
      "cheapest_within_ci": {"simulations": 10, "c": 1.4,
                             "final_success": interval(0.67, 0.46, 0.83)}}}}
  sentence = pages_lib.study_sentence("ablate_simulations", summary)
  assert sentence.startswith("MCTS with Policy's best setting is 25 simulations per move with "
                             "c = 4: 0.79 [0.62, 0.92] final success (8 seeds)")
  assert sentence.endswith("10 simulations with c = 1.4: 0.67 [0.46, 0.83]")
  assert "cheapest" not in pages_lib.study_sentence("ablate_simulations", summary, short=True)


def test_small_differences_keep_two_significant_digits():
  diff = {"estimate": 0.0007, "low": -0.0010, "high": 0.0026}
  assert pages_lib._fmt(diff, sign=True) == "+0.0007 [-0.0010, +0.0026]"
  assert pages_lib._fmt({"estimate": 0.05, "low": 0.03, "high": 0.07}) == "0.05 [0.03, 0.07]"


def test_planners_sentence_names_the_best_planner_at_the_largest_count_and_its_margin():
  interval = lambda e, lo, hi: {"estimate": e, "low": lo, "high": hi, "n": 64}
  row = lambda sims, best, runner_up, e: {
      "simulations": sims, "best": best, "best_final_success": interval(e, e - 0.05, e + 0.05),
      "runner_up": runner_up,
      "best_minus_runner_up": {"difference": interval(e - 0.1, e - 0.2, e)}}
  summary = {"planners": {"4x4": {"best_at_each_count": [
      row(8, "MCTS with Policy", "muzero (learned)", 0.6),
      row(128, "gumbel_muzero (learned)", "MCTS with Policy", 0.7)]}}}
  sentence = pages_lib.study_sentence("planners", summary)
  assert sentence == ("on 4x4 at 128 simulations per move gumbel_muzero (learned) has the highest "
                      "final success, 0.70 [0.65, 0.75] (64 seeds), +0.60 [+0.50, +0.70] over "
                      "MCTS with Policy")


def test_thts_sentence_is_the_studys_own_answer():
  summary = {"answer": "Answer: on 4x4 at 32 simulations per move lrtdp had the highest final "
                       "success."}
  assert pages_lib.study_sentence("thts", summary) == (
      "on 4x4 at 32 simulations per move lrtdp had the highest final success")


def test_exploration_sentence_names_the_map_once():
  leader = {"leader": "PSRL 8x8", "runner_up": "Q-learning 8x8", "episodes": 200,
            "difference": {"estimate": 156.05, "low": 155.07, "high": 156.92},
            "leader_regret": {"n": 32}}
  sentence = pages_lib.study_sentence(
      "exploration", {"exploration": {"8x8": {"leaders": [leader]}}})
  assert sentence == ("on 8x8 PSRL has the least cumulative regret after 200 episodes, "
                      "Q-learning +156.05 [+155.07, +156.92] more (32 seeds)"), sentence
