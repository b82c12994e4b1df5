"""The documentation is tested: the site builds strictly, and every Python block runs.

Python blocks: every fenced ```python block of README.md, CONTRIBUTING.md and docs/**/*.md runs,
each in a fresh namespace and a temporary working directory. A `print` call whose line carries a
`# prints EXPECTED` comment is checked against what it printed, token by token (an optional
note in parentheses at the end of the comment, starting with a letter, is not compared):

* a number, `0.74419`: equal within half a unit of its last digit;
* `0.729 ± 0.015` (or `+-`): within the given tolerance;
* `[0, 0.7442]`: within the closed interval;
* anything else (`int`, `(4096,)`, `True`): equal as text.

A print whose output has a digit but whose line has no `# prints` comment fails the test, so no
number shown in the docs goes unchecked. A block that must not run is preceded by the line
`<!-- docs-test: skip REASON -->`; a block that quotes a file is preceded by
`<!-- docs-test: excerpt PATH -->`, and each of its lines (other than `...`) must appear in PATH
in the same order.
"""

from __future__ import annotations

import ast
import glob
import importlib.util
import io
import json
import os
import re
import subprocess
import sys
import tokenize
import types

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC_FILES = sorted(
    [os.path.join(ROOT, "README.md"), os.path.join(ROOT, "CONTRIBUTING.md")]
    + glob.glob(os.path.join(ROOT, "docs", "**", "*.md"), recursive=True))
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
MARKER = re.compile(r"<!--\s*docs-test:\s*(skip|excerpt)\s+(.*?)\s*-->\s*\n\s*$")
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def _blocks():
  """`(file, line, kind, argument, code)` for every python block; kind is run, skip or excerpt."""
  found = []
  for path in DOC_FILES:
    if not os.path.exists(path):
      continue
    text = open(path, encoding="utf-8").read()
    for match in FENCE.finditer(text):
      line = text.count("\n", 0, match.start()) + 1
      marker = MARKER.search(text, 0, match.start())
      kind, argument = (marker.group(1), marker.group(2)) if marker else ("run", "")
      found.append((os.path.relpath(path, ROOT), line, kind, argument, match.group(1)))
  return found


BLOCKS = _blocks()


def expected_per_line(code: str) -> dict[int, str]:
  """`{line: expected}` of the `# prints ...` comments."""
  expected = {}
  for token in tokenize.generate_tokens(io.StringIO(code).readline):
    if token.type == tokenize.COMMENT:
      match = re.match(r"#\s*prints\s+(.*)$", token.string)
      if match:
        expected[token.start[0]] = re.sub(r"\s+\([A-Za-z][^()]*\)\s*$", "", match.group(1)).strip()
  return expected


def _print_spans(code: str) -> list[tuple[int, int]]:
  """The first and last lines of every `print(...)` call."""
  return [(node.lineno, node.end_lineno) for node in ast.walk(ast.parse(code))
          if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
          and node.func.id == "print"]


def _expected_tokens(text: str) -> list[str]:
  """`[a, b]` and `x ± t` kept as one token each."""
  text = re.sub(r"\s*(±|\+-)\s*", "±", text)
  return re.findall(r"\[[^\]]*\]|\S+", text)


def _matches(expected: str, actual: str) -> bool:
  interval = re.fullmatch(rf"\[\s*({NUMBER})\s*,\s*({NUMBER})\s*\]", expected)
  if interval:
    low, high = map(float, interval.groups())
    return bool(re.fullmatch(NUMBER, actual)) and low <= float(actual) <= high
  plus_minus = re.fullmatch(rf"({NUMBER})±({NUMBER})", expected)
  if plus_minus:
    value, tolerance = map(float, plus_minus.groups())
    return bool(re.fullmatch(NUMBER, actual)) and abs(float(actual) - value) <= tolerance
  if re.fullmatch(NUMBER, expected) and re.fullmatch(NUMBER, actual):
    mantissa = re.split(r"[eE]", expected)[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    exponent = int(re.split(r"[eE]", expected)[1]) if re.search(r"[eE]", expected) else 0
    return abs(float(actual) - float(expected)) <= 0.5 * 10.0 ** (exponent - decimals) * (1 + 1e-9)
  return expected == actual


def run_block(code: str, filename: str) -> dict[int, str]:
  """Runs `code`; returns `{print call's first line: what it printed}`."""
  spans = _print_spans(code)
  printed: dict[int, str] = {}

  def recording_print(*args, sep=" ", end="\n", file=None, flush=False):
    del flush
    if file is not None:
      print(*args, sep=sep, end=end, file=file)
      return
    frame = sys._getframe(1)
    while frame is not None and frame.f_code.co_filename != filename:
      frame = frame.f_back
    line = frame.f_lineno if frame is not None else 0
    start = next((a for a, b in spans if a <= line <= b), line)
    printed[start] = printed.get(start, "") + sep.join(map(str, args)) + end

  # A real module, so that dataclasses defined in the block can find theirs.
  module = types.ModuleType(f"_docs_block_{abs(hash(filename))}")
  module.print = recording_print
  sys.modules[module.__name__] = module
  try:
    exec(compile(code, filename, "exec"), module.__dict__)
  finally:
    del sys.modules[module.__name__]
  return printed


def check_printed(code: str, printed: dict[int, str]) -> list[str]:
  """The failures: a `# prints` line whose output differs, or an unchecked printed number."""
  expected = expected_per_line(code)
  spans = _print_spans(code)
  failures = []
  for start, end in spans:
    comment = next((expected[line] for line in range(start, end + 1) if line in expected), None)
    output = printed.get(start)
    if comment is None:
      if output is not None and re.search(r"\d", output):
        failures.append(f"line {start} printed {output.strip()!r} with no '# prints' comment")
      continue
    if output is None:
      failures.append(f"line {start} says it prints {comment!r} but printed nothing")
      continue
    want, got = _expected_tokens(comment), output.split()
    if len(want) != len(got) or not all(map(_matches, want, got)):
      failures.append(f"line {start} printed {output.strip()!r}, expected {comment!r}")
  return failures


@pytest.mark.parametrize("path, line, kind, argument, code", BLOCKS,
                         ids=[f"{b[0]}:{b[1]}" for b in BLOCKS])
def test_python_block(path, line, kind, argument, code, tmp_path, monkeypatch):
  if kind == "skip":
    pytest.skip(f"{path}:{line} is marked not to run: {argument}")
  if kind == "excerpt":
    source = [ln.rstrip() for ln in open(os.path.join(ROOT, argument), encoding="utf-8")]
    position = 0
    for quoted in (ln.rstrip() for ln in code.splitlines()):
      if not quoted.strip() or quoted.strip() == "...":
        continue
      assert quoted in source[position:], (
          f"{path}:{line}: {quoted!r} is not in {argument} (in order)")
      position = source.index(quoted, position) + 1
    return
  monkeypatch.chdir(tmp_path)
  printed = run_block(code, f"{path}:{line}")
  failures = check_printed(code, printed)
  assert not failures, f"{path}:{line}: " + "; ".join(failures)


def test_every_doc_has_its_checks():
  """The README's example and the gymnasium example run, their printed values checked."""
  readme = [b for b in BLOCKS if b[0] == "README.md" and b[2] == "run"]
  assert readme, "README.md has no python example"
  assert "optimal_success" in readme[0][4] and "greedy_success" in readme[0][4]
  gymnasium = [b for b in BLOCKS if b[2] == "run" and 'gym.make("lakejax/FrozenLake-v1"' in b[4]]
  assert len(gymnasium) == 1, "the gymnasium example is missing or repeated"
  for _, _, _, _, code in readme[:1] + gymnasium:
    assert len(expected_per_line(code)) >= 2, "the example's printed values are unchecked"


def test_print_checks_themselves():
  code = ("print(0.744189)  # prints 0.74419\n"
          "print('int', 1 / 3)  # prints int 0.33333 (one third)\n")
  assert check_printed(code, run_block(code, "<t>")) == []
  assert check_printed("print(0.7443)  # prints 0.74419\n", run_block("print(0.7443)\n", "<t>"))
  code = "for x in (1, 2):\n  print(x)  # prints 1 2\nprint(0.5)  # prints [0, 0.7442]\n"
  assert check_printed(code, run_block(code, "<t>")) == []
  assert check_printed("print(3)\n", run_block("print(3)\n", "<t>"))  # unchecked number
  assert _matches("0.729±0.015", "0.7287") and not _matches("0.729±0.015", "0.70")
  assert _matches("2.5e9", "2.46e9") and not _matches("2.5e9", "2.6e9")


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None,
                    reason="mkdocs is not installed (pip install -e '.[docs]')")
def test_site_builds_strictly(tmp_path):
  """`mkdocs build --strict`: a broken link, anchor, nav entry or API reference fails."""
  result = subprocess.run(
      [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
      cwd=ROOT, capture_output=True, text=True, timeout=300,
      env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
  assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize("name", ["README.md", "CONTRIBUTING.md"])
def test_links_outside_the_site_resolve(name):
  """README.md and CONTRIBUTING.md are read on the repository's page, not in the site: their
  relative links and images must name files that exist."""
  text = open(os.path.join(ROOT, name), encoding="utf-8").read()
  text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
  targets = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text)
             if not re.match(r"[a-z]+:|#", t)]
  missing = [t for t in targets if not os.path.exists(os.path.join(ROOT, t))]
  assert not missing, f"{name} links to missing files: {missing}"


def test_experiment_pages_are_generated_from_the_report(tmp_path):
  """docs/build_experiment_pages.py: the report's text, its command and commit, its figures."""
  sys.path.insert(0, os.path.join(ROOT, "docs"))
  try:
    import build_experiment_pages
  finally:
    sys.path.pop(0)
  study = tmp_path / "results" / "paper"
  study.mkdir(parents=True)
  (study / "REPORT.md").write_text("# A title\n\n| arm | success |\n|---|---|\n| q | 0.123 |\n")
  (study / "fig.png").write_bytes(b"\x89PNG")
  provenance = {"command": "python -m experiments.paper --quick", "commit": "abc1234"}
  (study / "summary.json").write_text(json.dumps({"provenance": provenance}))
  out = tmp_path / "pages"
  (out / "paper").mkdir(parents=True)
  (out / "paper" / "stale.png").write_bytes(b"")  # a figure of an older run
  [page] = build_experiment_pages.main(["--results", str(tmp_path / "results"), "--out", str(out),
                                         "--commit", "fffffff"])
  text = open(page, encoding="utf-8").read()
  assert text.count("# A title") == 1 and "| q | 0.123 |" in text
  assert "`python -m experiments.paper --quick`" in text and "`abc1234`" in text  # provenance wins
  assert "A quick smoke run" in text and "![fig](paper/fig.png)" in text
  assert sorted(os.listdir(out / "paper")) == ["fig.png"]
  assert "python -m experiments.paper --quick    # a smoke run" in text  # the script's examples
