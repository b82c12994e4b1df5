"""The README's example runs as written and prints what it says."""

import contextlib
import io
import os
import re

README = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "README.md")


def test_readme_example_runs():
  text = open(README, encoding="utf-8").read()
  blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
  assert blocks, "README has no python example"
  out = io.StringIO()
  with contextlib.redirect_stdout(out):
    exec(compile(blocks[0], "README.md", "exec"), {})  # pylint: disable=exec-used
  printed = out.getvalue().split()
  assert abs(float(printed[0]) - 0.744190) < 1e-5  # the exact optimum it quotes
  assert 0.0 <= float(printed[1]) <= 0.744190 + 1e-5  # learned greedy success, never above it
