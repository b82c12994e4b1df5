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


def _block_containing(marker):
  text = open(README, encoding="utf-8").read()
  blocks = [b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if marker in b]
  assert len(blocks) == 1, f"README has {len(blocks)} python blocks containing {marker!r}"
  out = io.StringIO()
  with contextlib.redirect_stdout(out):
    exec(compile(blocks[0], "README.md", "exec"), {})  # pylint: disable=exec-used
  return out.getvalue().split()


def test_readme_gymnasium_example_runs():
  printed = _block_containing('gym.make("lakejax/FrozenLake-v1"')
  assert printed[0] == "int" and abs(float(printed[1]) - 1.0 / 3.0) < 1e-12
  assert abs(float(printed[2]) - 0.744190) < 1e-5
