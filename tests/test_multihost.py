"""Several hosts, exercised on one machine: two processes joined by `jax.distributed` over
localhost (CPU collectives) run the worker study. Their `curves.npz` (written by process 0 alone)
equals a one-process run bit for bit, and after one of them is killed mid-run the job, relaunched,
resumes from process 0's checkpoints to the same curves."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import _study_worker
from test_study import _assert_same_curves
from test_study import _worker_env
from test_study import finished  # noqa: F401  (the one-process reference run, a fixture)

WORKER = os.path.abspath(_study_worker.__file__)


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def _launch(out, cache, port):
  return [subprocess.Popen(
      [sys.executable, WORKER, "--out", str(out), "--no-progress", "--coordinator-address",
       f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i)],
      env=_worker_env(cache), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
      for i in range(2)]


def _wait(procs, timeout=300):
  outputs = [p.communicate(timeout=timeout) for p in procs]
  for p, (_, err) in zip(procs, outputs):
    assert p.returncode == 0, err[-3000:]
  return outputs


@pytest.mark.slow
def test_two_processes_equal_one_and_resume_after_a_kill(finished, tmp_path):  # noqa: F811
  _, _, reference = finished
  cache = tmp_path / "cache"
  out = tmp_path / "two"
  t0 = time.perf_counter()
  outputs = _wait(_launch(out, cache, _free_port()))
  duration = time.perf_counter() - t0
  assert all("done" in stdout for stdout, _ in outputs)
  _assert_same_curves(str(out), reference)

  # Kill process 1 part way; process 0 then fails (or is stopped) as on a lost host.
  out = tmp_path / "killed"
  procs = _launch(out, cache, _free_port())
  checkpoints = out / "checkpoints"
  deadline = time.time() + duration
  while time.time() < deadline and not list(checkpoints.glob("*.npz")):
    time.sleep(0.05)
  procs[1].send_signal(signal.SIGKILL)
  try:
    procs[0].wait(timeout=60)
  except subprocess.TimeoutExpired:
    procs[0].send_signal(signal.SIGKILL)
  for p in procs:
    p.communicate()
  _wait(_launch(out, cache, _free_port()))
  _assert_same_curves(str(out), reference)
