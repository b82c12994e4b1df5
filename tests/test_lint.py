"""ruff finds nothing in the repository (the rules and the import order in pyproject.toml)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.skipif(importlib.util.find_spec("ruff") is None,
                    reason="ruff is not installed (the test extra has it: pip install -e .[test])")
def test_ruff_finds_nothing():
  proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format",
                         "concise", "."], cwd=ROOT, capture_output=True, text=True, timeout=120)
  assert proc.returncode == 0, f"ruff check . found:\n{proc.stdout[-6000:]}{proc.stderr[-2000:]}"
