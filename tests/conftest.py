"""Shared test helpers: gymnasium's FrozenLake as dense NumPy float64 reference arrays, and the
test session's persistent JAX compilation cache.

The reference model is read from gymnasium's own `env.unwrapped.P`, never from lakejax, so tests
comparing against it are independent of lakejax's transition code. Use through the `gym_ref`
fixture (a namespace of the functions below), so test files need not import this module.

Compilation cache: every program the tests compile is written to
`.pytest_cache/jax-compilation-cache` in the checkout (set here, before any test module imports
jax, and in the environment, so the worker processes that tests start share it). A fresh clone
starts cold; within one run the cache still serves a program compiled again by another test, by
the other pytest-xdist worker or by a subprocess, and a rerun (`make check` in the edit loop)
reads back the suite's compiles. Small programs are cached too (`_CACHE_MIN_COMPILE_S = 0`): the
thousands of eager operations and short jitted helpers that take under half a second each were
43% of a warm `make check`'s CPU while only longer compiles were kept. A cache hit returns the
executable XLA wrote for the same program, so results are the same bit for bit. Set
`JAX_COMPILATION_CACHE_DIR` yourself to use another folder, or to "" (empty) to turn it off.
"""

from __future__ import annotations

import dataclasses
import os
import time
import types

_CACHE_MIN_COMPILE_S = "0"
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".pytest_cache",
                 "jax-compilation-cache"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", _CACHE_MIN_COMPILE_S)

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402  (after the environment above: jax reads it on import)
import numpy as np  # noqa: E402
import pytest  # noqa: E402

# Also if something imported jax before this file: the cache is set up at the first compile.
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"] or None)
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


@dataclasses.dataclass
class GymModel:
  """gymnasium's `P` as dense arrays.

  Attributes:
    probs: `[S, A, S']`, duplicate outcomes summed.
    rewards: `[S, A, S']`, the reward gymnasium lists for landing on s' (NaN where none listed).
    done: `[S, A, S']`, gymnasium's `terminated` flag for that outcome (False where none listed).
    listed: `[S, A, S']` bool, whether gymnasium lists an outcome (even of probability 0).
    start: `[S]`, `initial_state_distrib`.
    goal: `[S]` bool, `G` tiles.
    terminal: `[S]` bool, `G` and `H` tiles.
  """

  probs: np.ndarray
  rewards: np.ndarray
  done: np.ndarray
  listed: np.ndarray
  start: np.ndarray
  goal: np.ndarray
  terminal: np.ndarray


def model_of(env: gym.Env) -> GymModel:
  """Reads gymnasium's `env.unwrapped.P` into a `GymModel`."""
  u = env.unwrapped
  num_states, num_actions = u.observation_space.n, u.action_space.n
  probs = np.zeros((num_states, num_actions, num_states))
  rewards = np.full(probs.shape, np.nan)
  done = np.zeros(probs.shape, bool)
  listed = np.zeros(probs.shape, bool)
  for s in range(num_states):
    for a in range(num_actions):
      for p, s_next, r, t in u.P[s][a]:
        probs[s, a, s_next] += p
        if listed[s, a, s_next]:
          # Duplicates of one landing must agree, or summing them would lose information.
          assert rewards[s, a, s_next] == r and done[s, a, s_next] == t
        rewards[s, a, s_next] = r
        done[s, a, s_next] = t
        listed[s, a, s_next] = True
  flat = u.desc.ravel()
  return GymModel(probs=probs, rewards=rewards, done=done, listed=listed,
                  start=np.asarray(u.initial_state_distrib, np.float64),
                  goal=flat == b"G", terminal=(flat == b"G") | (flat == b"H"))


def optimal_success(model: GymModel, horizon: int):
  """Finite-horizon max P(goal within `horizon` steps), by backward induction.

  Returns `(success, policy)`, `policy: [T, S]` (ties to the lowest action).
  """
  goal_now = model.probs @ model.goal.astype(float)  # [S, A]
  live = (~model.terminal).astype(float)
  w = np.zeros(model.probs.shape[0])
  policies = []
  for _ in range(horizon):
    q = goal_now + model.probs @ (live * w)
    q[model.terminal] = 0.0
    policies.append(q.argmax(axis=1))
    w = q.max(axis=1)
  return float(model.start @ w), np.array(policies[::-1])


def evaluate(model: GymModel, policy: np.ndarray, horizon: int):
  """Forward propagation of the state distribution under a policy.

  Args:
    model: a `GymModel`.
    policy: `[S, A]` action probabilities (stationary) or `[T, S, A]` (time-dependent).
    horizon: the time limit T.

  Returns:
    `(success, expected_return, expected_length)` within `horizon` steps.
  """
  rewards = np.nan_to_num(model.rewards)
  dist = model.start.copy()
  success = ret = length = 0.0
  for t in range(horizon):
    pi = policy[t] if policy.ndim == 3 else policy
    alive = dist * ~model.terminal  # mass still inside an episode
    length += alive.sum()
    flow = alive[:, None, None] * pi[:, :, None] * model.probs  # [S, A, S']
    ret += (flow * rewards).sum()
    landed = flow.sum(axis=(0, 1))
    success += landed @ model.goal
    dist = landed + dist * model.terminal
  return float(success), float(ret), float(length)


@pytest.fixture
def gym_ref():
  """Namespace: `model_of(gym_env)`, `optimal_success(model, T)`, `evaluate(model, pi, T)`."""
  return types.SimpleNamespace(model_of=model_of, optimal_success=optimal_success,
                               evaluate=evaluate, make=gym.make)


# ------------------------------------------------------------------------------------------------
# The worker study (tests/_study_worker.py) of test_study, test_study_rerun and test_multihost.
# Here, not in one of them, so that the three files share one reference run: a fixture imported
# into a second test module is a second fixture there, and a session-scoped one runs again.


@pytest.fixture(scope="session")
def finished(tmp_path_factory):
  """An uninterrupted in-process run of the worker's study: `(out, summary, curves)`."""
  # Imported here, not at the top: lakejax.study and the agents, only for the sessions using it.
  import _study_worker
  from lakejax import study

  out = str(tmp_path_factory.mktemp("finished"))
  config = _study_worker.WorkerConfig(out=out, progress=False)
  done = study.run_study(_study_worker.make_study(config), out, progress=False)
  return out, done.summary, _study_worker.read_curves(out)


@pytest.fixture(scope="session")
def compile_cache(tmp_path_factory):
  """The persistent compilation cache of every worker process: the test session's own (set up
  above), so a worker reads back the programs that the in-process `finished` run compiled instead
  of compiling them again; or one folder for the session's workers when the session's cache is
  turned off."""
  return os.environ.get("JAX_COMPILATION_CACHE_DIR") or tmp_path_factory.mktemp("compile_cache")


# ------------------------------------------------------------------------------------------------
# CPU seconds per test: `LAKEJAX_TEST_CPU_LOG=path pytest ...` appends one line per test phase,
# "<nodeid>\t<phase>\t<wall s>\t<cpu s of this process>\t<cpu s of finished child processes>
# \t<s in XLA compiles of this process>\t<xdist worker>\t<end, Unix time>", a ranking that, unlike
# `--durations`, does not depend on how busy the machine is, how much of it went to compiling,
# and when each worker ran what (to see a worker idle while the other finishes a long tail).

_CPU_LOG = os.environ.get("LAKEJAX_TEST_CPU_LOG")


def _cpu_times():
  import resource
  children = resource.getrusage(resource.RUSAGE_CHILDREN)
  return time.perf_counter(), time.process_time(), children.ru_utime + children.ru_stime


if _CPU_LOG:

  @pytest.hookimpl(hookwrapper=True)
  def pytest_runtest_setup(item):
    yield from _log_cpu(item, "setup")

  @pytest.hookimpl(hookwrapper=True)
  def pytest_runtest_call(item):
    yield from _log_cpu(item, "call")

  @pytest.hookimpl(hookwrapper=True)
  def pytest_runtest_teardown(item):
    yield from _log_cpu(item, "teardown")

  _compile_s = [0.0]

  def _on_duration(event, seconds, **_):
    if event == "/jax/core/compile/backend_compile_duration":
      _compile_s[0] += seconds

  jax.monitoring.register_event_duration_secs_listener(_on_duration)

  def _log_cpu(item, phase):
    start, compiled = _cpu_times(), _compile_s[0]
    yield
    end = _cpu_times()
    with open(_CPU_LOG, "a") as f:
      f.write(f"{item.nodeid}\t{phase}\t" + "\t".join(f"{b - a:.3f}" for a, b in zip(start, end))
              + f"\t{_compile_s[0] - compiled:.3f}\t{os.environ.get('PYTEST_XDIST_WORKER', '-')}"
              + f"\t{time.time():.1f}\n")
