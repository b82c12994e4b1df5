"""Several hosts, exercised on one machine: two processes joined by `jax.distributed` over
localhost (CPU collectives) run the worker study. Their `curves.npz` (written by process 0 alone)
equals a one-process run bit for bit, and after one of them is killed mid-run the job, relaunched,
resumes from process 0's checkpoints to the same curves."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

import _study_worker
from test_study import assert_same_curves
from test_study import study_worker_env

WORKER = os.path.abspath(_study_worker.__file__)
pytestmark = pytest.mark.xdist_group("study")  # with test_study: one `finished` reference run
# A plain arm and a swept one, each saving several chunks: what two processes share (sharded
# seeds, gathered results, process 0's checkpoints) is the same for every agent, and the worker's
# MCTS with Policy arm would double the pair's compiles.
ARMS = ("q", "omcts")


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def _launch(out, cache, port):
  return [subprocess.Popen(
      [sys.executable, WORKER, "--out", str(out), "--no-progress", "--coordinator-address",
       f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i), "--arms", *ARMS],
      env=study_worker_env(cache), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
      for i in range(2)]


def _wait(procs, timeout=300):
  outputs = [p.communicate(timeout=timeout) for p in procs]
  for p, (_, err) in zip(procs, outputs):
    assert p.returncode == 0, err[-3000:]
  return outputs


@pytest.mark.slow
# Its own waits add up to 10 minutes (a checkpoint within 300 s, then the relaunched pair within
# 300 s), on top of the in-process reference study: above the suite's 300 s default.
@pytest.mark.timeout(900)
def test_two_processes_resume_after_a_kill_and_equal_one(finished, tmp_path, compile_cache):
  """Process 1 is killed once the first arm has saved a chunk; process 0 then fails (or is
  stopped) as on a lost host. The pair relaunched finishes from process 0's checkpoints, and the
  curves, computed partly before and partly after the kill by two processes, are the one-process
  run's bit for bit."""
  _, _, reference = finished
  out = tmp_path / "two"
  procs = _launch(out, compile_cache, _free_port())
  checkpoints = out / "checkpoints"
  deadline = time.time() + 300
  while time.time() < deadline and not list(checkpoints.glob("*.npz")):
    time.sleep(0.05)
  assert list(checkpoints.glob("*.npz")), "no checkpoint written"
  procs[1].send_signal(signal.SIGKILL)
  try:
    # Process 0 blocks in a collective on its dead peer until JAX's own failure detection
    # fires, about a minute later; a scheduler would stop it sooner, and so does this test.
    procs[0].wait(timeout=5)
  except subprocess.TimeoutExpired:
    procs[0].send_signal(signal.SIGKILL)
  for p in procs:
    p.communicate()
  outputs = _wait(_launch(out, compile_cache, _free_port()))
  assert all("done" in stdout for stdout, _ in outputs)
  assert_same_curves(str(out), reference, ARMS)
  summary = json.loads((out / "summary.json").read_text())
  assert summary["versions"]["processes"] == 2
