"""`lakejax.use_cpu_devices`: the CPU device count, set by one call before JAX starts.

Each case runs in a fresh process: the count can be set only before JAX creates its backends,
which the test session itself has long done.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _python(code: str, xla_flags: str = "") -> str:
  env = dict(os.environ, XLA_FLAGS=xla_flags, JAX_PLATFORMS="cpu")
  env["PYTHONPATH"] = os.pathsep.join(filter(None, [ROOT, env.get("PYTHONPATH")]))
  proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=ROOT,
                        capture_output=True, text=True, timeout=180)
  assert proc.returncode == 0, proc.stderr[-3000:]
  return proc.stdout.split()


def test_count_default_repeat_and_refusal_once_started():
  out = _python("""
      import os
      import jax
      import lakejax
      assert lakejax.use_cpu_devices() == (os.cpu_count() or 1)  # default: one per core
      print(lakejax.use_cpu_devices(3), len(jax.devices()), lakejax.use_cpu_devices(3))
      try:
        lakejax.use_cpu_devices(2)
      except RuntimeError as e:
        print("refused" if "3 CPU device(s)" in str(e) else e)
      """)
  assert out == ["3", "3", "3", "refused"]


def test_the_users_xla_flags_count_wins():
  out = _python("""
      import jax
      import lakejax
      print(lakejax.use_cpu_devices(3), len(jax.devices()))
      """, xla_flags="--xla_force_host_platform_device_count=2")
  assert out == ["2", "2"]


@pytest.mark.slow  # imports every script in a fresh subprocess
def test_importing_the_scripts_sets_no_device_count():
  out = _python("""
      import os
      import jax
      from experiments import ablate_c, ablate_simulations, epsilon_schedules, exploration
      from experiments import paper, planners, random_maps
      from benchmarks import compiled_baseline, env_throughput, train_throughput
      print(repr(os.environ["XLA_FLAGS"]), jax.config.jax_num_cpu_devices, len(jax.devices()))
      """)
  assert out == ["''", "-1", "1"]
