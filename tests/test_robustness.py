"""Bad input, edge cases and memory bounds of the public entry points.

* Fuzzing (hypothesis): `make`, the agent factories, `train` and `run_experiment` answer every
  invalid input with a `ValueError` whose message names the offending field, raised before any
  XLA compilation (a `jax.monitoring` listener records every backend compile; a positive control
  shows that it does see compiles), and accept the valid ones.
* Valid edge cases (alpha = 1, gamma = 0, epsilon = 0 or 1, c = 0, deterministic or one-step
  lakes, negative rewards) give finite results.
* Memory: the driver's estimate for 1000 seeds x 100,000 episodes is under 2 GB, covers what XLA
  actually allocates for the compiled `train`, and grows with `num_episodes / log_every` only;
  a run that would not fit is refused before compiling, with the estimate and what would fit.
"""

import contextlib
import math
import re

import hypothesis
import hypothesis.extra.numpy as hnp
import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from absl.testing import absltest

import lakejax
from lakejax import layout as layout_lib
from lakejax import maps
from lakejax import memory
from lakejax.agents import q_learning
from lakejax.agents.mcts_with_policy import mcts_with_policy
from lakejax.agents.optimized_mcts import optimized_mcts

ENV = lakejax.make()
KEYS = np.asarray(jax.random.split(jax.random.PRNGKey(0), 1000))  # host: slicing compiles nothing
AGENT = q_learning(num_episodes=1000)
FUZZ = hypothesis.settings(max_examples=60, deadline=None, derandomize=True,
                           suppress_health_check=[hypothesis.HealthCheck.too_slow])
# The fuzzers below that merge two (each strategy of both in one `one_of`): both example budgets.
FUZZ_MERGED = hypothesis.settings(FUZZ, max_examples=110)
DESC_FUZZ = hypothesis.settings(max_examples=50, deadline=None)
TWO_GB = 2e9

# ------------------------------------------------------------------------------------------------
# Every XLA backend compile in this process, by function name.

_COMPILES = []


def _on_event(event, duration, **kwargs):
  del duration
  if event == "/jax/core/compile/backend_compile_duration":
    _COMPILES.append(kwargs.get("fun_name", "?"))


jax.monitoring.register_event_duration_secs_listener(_on_event)


@contextlib.contextmanager
def _compiles():
  """Yields the list of backend compiles made inside the block."""
  start = len(_COMPILES)
  made = []
  try:
    yield made
  finally:
    made.extend(_COMPILES[start:])


def _rejection_message(field, fn, *args, **kwargs) -> str:
  """`fn(*args, **kwargs)` raises a ValueError naming `field`, and compiles nothing; returns the
  message."""
  with _compiles() as made:
    with pytest.raises(ValueError) as info:
      fn(*args, **kwargs)
  message = str(info.value)
  assert field in message, f"{message!r}: args={args!r:.200} kwargs={kwargs!r:.200}"
  assert made == [], f"compiled {made} before rejecting {field}"
  return message


def _assert_rejected(test, field, fn, *args, **kwargs):
  del test  # (unittest-style call sites)
  return _rejection_message(field, fn, *args, **kwargs)


class CompileDetectorTest(absltest.TestCase):

  def test_detector_sees_compiles(self):
    with _compiles() as made:
      jax.jit(lambda x: x * 3.0 + 1.0)(np.float32(2.0))
    self.assertLen(made, 1)


# ------------------------------------------------------------------------------------------------
# make.


def _desc_is_valid(rows):
  return (len(rows) > 0 and all(rows) and len({len(r) for r in rows}) == 1
          and all(ch in "SFHG" for r in rows for ch in r)
          and any("S" in r for r in rows) and any("G" in r for r in rows))


def _tiles_are_valid(tiles):
  return (tiles.ndim == 2 and tiles.size > 0 and np.isin(tiles, [0, 1, 2, 3]).all()
          and (tiles == 0).any() and (tiles == 3).any())


def _is_number(x):
  return isinstance(x, (int, float)) and not isinstance(x, bool)


NOT_A_NUMBER = st.one_of(st.text(max_size=3), st.booleans(), st.none(), st.complex_numbers(),
                         st.lists(st.floats(0, 1), max_size=2), st.just(object()),
                         st.dictionaries(st.text(max_size=1), st.integers(), max_size=1))
NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-3, 3))


class MakeFuzzTest(absltest.TestCase):

  @FUZZ
  @hypothesis.given(st.lists(st.text(alphabet="SFHGx", max_size=5), max_size=5))
  def test_desc_strings(self, rows):
    if _desc_is_valid(rows):
      self.assertEqual(lakejax.to_desc(lakejax.make(desc=rows)), rows)
    else:
      _assert_rejected(self, "desc", lakejax.make, desc=rows)

  @FUZZ
  @hypothesis.given(hnp.arrays(st.sampled_from([np.int8, np.int32, np.int64, np.uint8]),
                               hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4),
                               elements=st.integers(0, 5)),
                    st.booleans())
  def test_desc_tile_codes(self, tiles, negative):
    if negative and tiles.size and tiles.dtype != np.uint8:
      tiles = tiles.copy()
      tiles.flat[0] = -1
    if _tiles_are_valid(tiles):
      np.testing.assert_array_equal(lakejax.make(desc=tiles).tiles, tiles)
    else:
      _assert_rejected(self, "desc", lakejax.make, desc=tiles)

  @FUZZ
  @hypothesis.given(st.one_of(
      hnp.arrays(st.sampled_from([np.float32, np.float64, np.bool_]),
                 hnp.array_shapes(min_dims=1, max_dims=2, min_side=0, max_side=3)),
      st.text(max_size=4), st.integers(), st.none().map(lambda _: []),
      st.lists(st.integers(0, 3), min_size=1, max_size=3)))
  def test_desc_of_other_types(self, desc):
    _assert_rejected(self, "desc", lakejax.make, desc=desc)

  @FUZZ_MERGED
  @hypothesis.given(st.one_of(
      NUMBER, NOT_A_NUMBER,
      st.floats(allow_nan=False).filter(lambda x: not 0.0 <= x <= 1.0), st.just(math.nan),
      st.sampled_from(["high", None, [0.5, 0.5]])))
  def test_success_rate(self, rate):
    # Anything that is not a number is refused, or is the rate float() makes of it ("0.5", True).
    try:
      coerced = float(rate)
    except (TypeError, ValueError):
      coerced = None
    if coerced is None or not 0.0 <= coerced <= 1.0:
      _assert_rejected(self, "success_rate", lakejax.make, success_rate=rate)
    elif _is_number(rate):
      self.assertAlmostEqual(float(lakejax.make(success_rate=rate).success_rate), rate, places=6)
    else:
      try:
        with _compiles() as made:
          env = lakejax.make(success_rate=rate)
      except ValueError as e:
        self.assertIn("success_rate", str(e))
        self.assertEqual(made, [], f"compiled {made} before rejecting success_rate={rate!r}")
      else:
        self.assertAlmostEqual(float(env.success_rate), coerced, places=6)

  @FUZZ_MERGED
  @hypothesis.given(st.one_of(
      st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=5),
      st.lists(st.floats(-10, 10), max_size=6).filter(lambda x: len(x) != 3),
      st.lists(st.floats(), min_size=3, max_size=3).filter(
          lambda x: not all(math.isfinite(v) for v in x)),
      st.sampled_from(["abc", None, [[1.0, 0.0, 0.0]], [1.0, "x", 0.0]])))
  def test_reward_schedule(self, schedule):
    if (isinstance(schedule, list) and len(schedule) == 3
        and all(_is_number(v) and math.isfinite(v) for v in schedule)):
      np.testing.assert_allclose(lakejax.make(reward_schedule=schedule).reward_schedule, schedule)
    else:
      _assert_rejected(self, "reward_schedule", lakejax.make, reward_schedule=schedule)

  @FUZZ_MERGED
  @hypothesis.given(st.one_of(st.integers(-5, 2**33), st.floats(), st.booleans(),
                              st.text(max_size=3), st.integers(max_value=0),
                              st.sampled_from([1.5, "10", True])))
  def test_max_episode_steps(self, steps):
    if isinstance(steps, int) and not isinstance(steps, bool) and 1 <= steps < 2**31:
      self.assertEqual(lakejax.make(max_episode_steps=steps).max_episode_steps, steps)
    else:
      _assert_rejected(self, "max_episode_steps", lakejax.make, max_episode_steps=steps)

  @FUZZ
  @hypothesis.given(st.one_of(st.integers(), st.floats(), st.text(max_size=3), st.none()))
  def test_is_slippery(self, value):
    _assert_rejected(self, "is_slippery", lakejax.make, is_slippery=value)

  @FUZZ_MERGED
  @hypothesis.given(st.one_of(st.text(max_size=4), st.integers(), st.lists(st.just("4x4")),
                              st.text(max_size=8).filter(lambda s: s not in maps.MAPS)))
  def test_map_and_env_id(self, name):
    if name not in ("4x4", "8x8"):
      message = _assert_rejected(self, "map_name", lakejax.make, map_name=name)
      if isinstance(name, str):  # the message names the maps there are
        self.assertTrue("4x4" in message and "8x8" in message, message)
    if name not in ("FrozenLake-v1", "FrozenLake8x8-v1"):
      _assert_rejected(self, "env_id", lakejax.make, name)


# desc, built from valid ones by one change each.

_LETTERS = st.sampled_from("SFHG")


@st.composite
def valid_descs(draw, min_rows=1, max_rows=5, min_cols=2, max_cols=5):
  nrow = draw(st.integers(min_rows, max_rows))
  ncol = draw(st.integers(min_cols, max_cols))
  rows = [list(draw(st.text(_LETTERS, min_size=ncol, max_size=ncol))) for _ in range(nrow)]
  rows[0][0], rows[-1][-1] = "S", "G"
  return ["".join(r) for r in rows]


@DESC_FUZZ
@hypothesis.given(desc=valid_descs(min_rows=2), row=st.integers(0, 10), extra=st.integers(1, 3))
def test_non_rectangular_desc(desc, row, extra):
  row %= len(desc)
  bad = list(desc)
  bad[row] = bad[row] + "F" * extra if row % 2 == 0 else bad[row][:-1]
  _rejection_message("desc", lakejax.make, desc=bad)


@pytest.mark.parametrize("desc", [[], [""], ["", ""], ()])
def test_empty_desc(desc):
  _rejection_message("desc", lakejax.make, desc=desc)


@DESC_FUZZ
@hypothesis.given(desc=valid_descs(), pos=st.integers(0, 100),
                  letter=st.characters(exclude_characters="SFHG", codec="utf-8"))
def test_unknown_letters(desc, pos, letter):
  flat = list("".join(desc))
  pos %= len(flat)
  flat[pos] = letter
  width = len(desc[0])
  bad = ["".join(flat[i:i + width]) for i in range(0, len(flat), width)]
  message = _rejection_message("desc", lakejax.make, desc=bad)
  assert repr(letter) in message


@DESC_FUZZ
@hypothesis.given(desc=valid_descs())
def test_no_start(desc):
  bad = [row.replace("S", "F") for row in desc]
  message = _rejection_message("desc", lakejax.make, desc=bad)
  assert "'S'" in message


@DESC_FUZZ
@hypothesis.given(desc=valid_descs())
def test_no_goal(desc):
  bad = [row.replace("G", "H") for row in desc]
  message = _rejection_message("desc", lakejax.make, desc=bad)
  assert "'G'" in message


# ------------------------------------------------------------------------------------------------
# Agent factories.


class AgentFuzzTest(absltest.TestCase):

  @FUZZ
  @hypothesis.given(st.sampled_from(["alpha", "gamma", "epsilon"]),
                    st.one_of(NUMBER, NOT_A_NUMBER))
  def test_q_learning_hyperparameters(self, field, value):
    if field == "epsilon" and value is None:
      return  # None is the default schedule
    low_open = field == "alpha"
    valid = _is_number(value) and (0.0 < value <= 1.0 if low_open else 0.0 <= value <= 1.0)
    if valid:
      q_learning(**{field: value})
    else:
      _assert_rejected(self, field, q_learning, **{field: value})

  @FUZZ
  @hypothesis.given(st.one_of(st.integers(-5, 5), st.floats(), NOT_A_NUMBER))
  def test_q_learning_num_episodes(self, value):
    if value is None or isinstance(value, int) and not isinstance(value, bool) and value >= 1:
      q_learning(num_episodes=value)
    else:
      _assert_rejected(self, "num_episodes", q_learning, num_episodes=value)

  @FUZZ
  @hypothesis.given(st.one_of(NUMBER, st.lists(st.floats(0, 2), max_size=2)))
  def test_mcts_c(self, c):
    for factory in (optimized_mcts, mcts_with_policy):
      if _is_number(c) and np.isfinite(c) and c >= 0:
        factory(c=c)
      else:
        _assert_rejected(self, "c", factory, c=c)

  @FUZZ
  @hypothesis.given(st.one_of(st.integers(-3, 10**4), st.floats(), st.booleans(), st.none()))
  def test_num_simulations(self, value):
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
      mcts_with_policy(num_simulations=value)
    else:
      _assert_rejected(self, "num_simulations", mcts_with_policy, num_simulations=value)

  def test_flags_must_be_bools(self):
    for value in (None, 1, "yes", 0.0):
      _assert_rejected(self, "first_visit", optimized_mcts, first_visit=value)
      _assert_rejected(self, "persistent", mcts_with_policy, persistent=value)


# ------------------------------------------------------------------------------------------------
# train and run_experiment.


def _train(**overrides):
  kwargs = dict(agent=AGENT, env=ENV, keys=KEYS[:4], num_episodes=1000)
  kwargs.update(overrides)
  return lakejax.train(kwargs.pop("agent"), kwargs.pop("env"), kwargs.pop("keys"),
                       kwargs.pop("num_episodes"), **kwargs)


def _run(**overrides):
  kwargs = dict(agent=AGENT, env=ENV, keys=KEYS[:4], num_episodes=1000, progress=False)
  kwargs.update(overrides)
  return lakejax.run_experiment(kwargs.pop("agent"), kwargs.pop("env"), kwargs.pop("keys"),
                                kwargs.pop("num_episodes"), **kwargs)


def _keys_are_valid(keys):
  return (isinstance(keys, np.ndarray) and keys.dtype == np.uint32 and keys.ndim == 2
          and keys.shape[0] >= 1 and keys.shape[1] == 2)


BAD_COUNT = st.one_of(st.integers(-10**6, 0), st.floats(), st.booleans(), st.text(max_size=2),
                      st.none())


class TrainFuzzTest(absltest.TestCase):

  @FUZZ
  @hypothesis.given(st.one_of(BAD_COUNT, st.integers(1, 10**6).filter(lambda n: n % 100)))
  def test_num_episodes(self, value):
    _assert_rejected(self, "num_episodes", _train, num_episodes=value)
    _assert_rejected(self, "num_episodes", _run, num_episodes=value)

  @FUZZ
  @hypothesis.given(st.one_of(BAD_COUNT, st.integers(1, 5000).filter(lambda n: 1000 % n)))
  def test_log_every(self, value):
    _assert_rejected(self, "log_every", _train, log_every=value)

  @FUZZ
  @hypothesis.given(st.one_of(
      st.floats(), st.text(max_size=2), st.booleans(),
      st.integers(-10, 3000).filter(lambda e: not (e >= 100 and e % 100 == 0 and 1000 % e == 0))))
  def test_eval_every(self, value):
    _assert_rejected(self, "eval_every", _train, log_every=100, eval_every=value)

  @FUZZ
  @hypothesis.given(st.one_of(
      hnp.arrays(st.sampled_from([np.uint32, np.int32, np.uint64, np.float32, np.uint8]),
                 hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=3)),
      st.none(), st.text(max_size=3), st.floats(),
      st.lists(st.lists(st.integers(0, 9), max_size=3), max_size=3)))
  def test_keys(self, keys):
    hypothesis.assume(not _keys_are_valid(keys))
    _assert_rejected(self, "keys", _train, keys=keys)

  def test_zero_seeds_and_single_keys(self):
    for keys in (np.zeros((0, 2), np.uint32), jax.random.PRNGKey(0), jax.random.key(0),
                 jax.random.split(jax.random.key(0), (2, 3))):
      _assert_rejected(self, "keys", _train, keys=keys)
      _assert_rejected(self, "keys", _run, keys=keys)

  def test_agent_and_env_types(self):
    stacked = jax.tree.map(lambda *x: jnp.stack(x), ENV, ENV)
    for agent in (None, "q_learning", q_learning, ENV):
      _assert_rejected(self, "agent", _train, agent=agent)
      _assert_rejected(self, "agent", _run, agent=agent)
    for env in (None, "FrozenLake-v1", ["SFFG"], AGENT, stacked):
      _assert_rejected(self, "env", _train, env=env)
      _assert_rejected(self, "env", _run, env=env)

  @FUZZ
  @hypothesis.given(st.one_of(BAD_COUNT, st.integers(1, 3000).filter(
      lambda n: not (n % 100 == 0 and 1000 % n == 0))))
  def test_chunk_episodes(self, value):
    hypothesis.assume(value is not None)
    _assert_rejected(self, "chunk_episodes", _run, log_every=100, eval_every=100,
                     chunk_episodes=value)

  def test_run_experiment_options(self):
    cases = {
        "max_memory_bytes": [0, -1, 1.5, "1GB", True],
        "checkpoint_path": [3, "", ["a.npz"]],
        "config": ["x", {"a": object()}, {1: 2}, [1]],
        "devices": ["cpu", [], [1, 2], jax.devices()[0]],
        "sweep": [[1], "alpha", {"zz": [0.5]}, {"alpha": "a"}, {"alpha": []},
                  {"alpha": [np.nan]}, {"alpha": [[0.1]]}, {"alpha": [0.1], "gamma": [0.9, 0.5]}],
    }
    for field, values in cases.items():
      for value in values:
        _assert_rejected(self, field, _run, **{field: value})


# ------------------------------------------------------------------------------------------------
# Valid edge cases: finite results.


def _assert_all_finite(test, result):
  for path, leaf in jax.tree_util.tree_leaves_with_path(result):
    leaf = np.asarray(leaf)
    if np.issubdtype(leaf.dtype, np.floating):
      test.assertTrue(np.all(np.isfinite(leaf)), jax.tree_util.keystr(path))


class EdgeCaseTest(absltest.TestCase):

  @pytest.mark.slow  # one program over the six cases
  def test_q_learning_extremes_are_finite(self):
    # (alpha, gamma, epsilon, success_rate, is_slippery, reward for (goal, hole, frozen))
    cases = [
        (1.0, 0.0, 0.0, 1 / 3, True, (1.0, 0.0, 0.0)),
        (1.0, 1.0, 1.0, 1 / 3, True, (1.0, 0.0, 0.0)),
        (1.0, 0.99, 0.0, 1.0, True, (1.0, -1.0, -0.01)),
        (1e-6, 1.0, 0.0, 0.0, True, (1.0, 0.0, 0.0)),
        (0.5, 0.0, 1.0, 0.5, False, (10.0, -10.0, 0.0)),
        (1.0, 1.0, 0.0, 1 / 3, True, (-1.0, -1.0, -1.0)),
    ]
    columns = [jnp.asarray(np.array(c)) for c in zip(*cases)]

    def run_one(alpha, gamma, epsilon, success_rate, is_slippery, rewards):
      env = ENV.replace(success_rate=success_rate.astype(ENV.success_rate.dtype),
                        is_slippery=is_slippery,
                        reward_schedule=rewards.astype(ENV.reward_schedule.dtype))
      agent = q_learning(alpha=alpha, gamma=gamma, epsilon=epsilon)
      return lakejax.train(agent, env, KEYS[:4], 400, log_every=100)

    with _compiles() as made:
      out = jax.device_get(jax.jit(jax.vmap(run_one))(*columns))
    self.assertNotEqual(made, [])  # the detector saw this compile
    _assert_all_finite(self, out)
    self.assertTrue(np.all(out.agent_state.stats.episodes == 400))
    # Greedy success is a probability and never above the optimum of its lake.
    for j, case in enumerate(cases):
      env = lakejax.make(success_rate=case[3], is_slippery=case[4], reward_schedule=case[5])
      optimum = float(lakejax.optimal_success(env).success)
      self.assertLessEqual(float(out.greedy_success[j].max()), optimum + 1e-5, case)
      self.assertGreaterEqual(float(out.greedy_success[j].min()), 0.0, case)

  def test_one_step_episodes(self):
    env = lakejax.make(max_episode_steps=1)
    out = jax.device_get(lakejax.train(q_learning(alpha=1.0, gamma=1.0, epsilon=1.0), env,
                                       KEYS[:4], 200, log_every=100))
    _assert_all_finite(self, out)
    np.testing.assert_array_equal(out.episode_length, 1.0)
    np.testing.assert_array_equal(out.env_steps, 200)

  @pytest.mark.slow  # one MCTS program over three c
  def test_mcts_extremes_are_finite(self):
    def run_one(c):
      return lakejax.train(optimized_mcts(c=c), ENV, KEYS[:4], 400, log_every=100)

    out = jax.device_get(jax.jit(jax.vmap(run_one))(jnp.array([0.0, 1e-6, 1e6], jnp.float32)))
    _assert_all_finite(self, out)
    optimum = float(lakejax.optimal_success(ENV).success)
    self.assertLessEqual(float(out.greedy_success.max()), optimum + 1e-5)


# ------------------------------------------------------------------------------------------------
# Memory.


def _compiled_bytes(agent, env, num_seeds, num_episodes, log_every=100):
  """What XLA allocates for `train` (arguments + outputs + temporaries), compiled, not run."""
  fn = jax.jit(lambda k: lakejax.train(agent, env, k, num_episodes, log_every=log_every))
  compiled = fn.lower(jax.ShapeDtypeStruct((num_seeds, 2), jnp.uint32)).compile()
  stats = compiled.memory_analysis()
  # XLA:CPU (and GPU) report it; a None would leave the memory claims unchecked, so it fails.
  assert stats is not None, "this backend gives no memory analysis"
  return stats.argument_size_in_bytes + stats.output_size_in_bytes + stats.temp_size_in_bytes


class MemoryTest(absltest.TestCase):

  def _agents(self):
    return [q_learning(num_episodes=100_000), optimized_mcts()]

  def test_estimate_for_1000_seeds_100k_episodes_is_under_2gb(self):
    schedule = layout_lib.make_layout(100_000, 100)
    for agent in self._agents():
      need = memory.estimate_memory(agent, ENV, 1000, schedule)
      self.assertLess(need["total"], TWO_GB, agent.name)
      # The metrics alone: 1000 seeds x (4 x 1000 windows + 100 checkpoints) float32 (success,
      # return, length and decision gap per window).
      self.assertEqual(need["metrics"], 1000 * (4 * 1000 + 100) * 4)
      # One [T, S, A] float32 Q* table for the decision gaps of a shared env.
      self.assertEqual(need["q_table"], ENV.max_episode_steps * ENV.num_states * 4 * 4)

  def test_compiled_memory_is_bounded_and_grows_with_windows_only(self):
    agent = q_learning()  # its epsilon decay follows each run
    small = _compiled_bytes(agent, ENV, 1000, 1_000)
    large = _compiled_bytes(agent, ENV, 1000, 100_000)
    self.assertLess(large, TWO_GB)
    # 100x the episodes (and env steps) adds only the longer learning curves.
    metrics = lambda n: memory.estimate_memory(
        agent, ENV, 1000, layout_lib.make_layout(n, 100))["metrics"]
    self.assertLess(large - small, 2 * (metrics(100_000) - metrics(1_000)))
    # The estimate covers what XLA allocates (within 10%).
    need = memory.estimate_memory(agent, ENV, 1000, layout_lib.make_layout(100_000, 100))["total"]
    self.assertLessEqual(large, 1.1 * need)

  def test_estimate_covers_compiled_memory_on_8x8(self):
    env = lakejax.make("FrozenLake8x8-v1")
    agent = q_learning(num_episodes=1000)
    compiled = _compiled_bytes(agent, env, 64, 1000)
    need = memory.estimate_memory(agent, env, 64, layout_lib.make_layout(1000, 100))["total"]
    self.assertLessEqual(compiled, 1.1 * need)

  def test_run_that_does_not_fit_is_refused_before_compiling(self):
    agent = q_learning(num_episodes=100_000)
    schedule = layout_lib.make_layout(100_000, 100)
    need = memory.estimate_memory(agent, ENV, 1000, schedule)
    estimate = lambda seeds, episodes, eval_every=None: memory.estimate_memory(
        agent, ENV, seeds, layout_lib.make_layout(episodes, 100, eval_every))["total"]
    # A tiny limit: nothing fits.
    _assert_rejected(self, "needs about", _run, agent=agent, keys=KEYS, num_episodes=100_000,
                     log_every=100, max_memory_bytes=1000)
    # A limit half-way into the metrics: fewer seeds, or fewer episodes, would fit.
    limit = need["total"] - need["metrics"] // 2
    with _compiles() as made:
      with self.assertRaises(ValueError) as cm:
        _run(agent=agent, keys=KEYS, num_episodes=100_000, log_every=100,
             max_memory_bytes=limit)
    self.assertEqual(made, [])
    message = str(cm.exception)
    self.assertIn("MiB", message)
    max_seeds = int(re.search(r"at most (\d+) seeds", message).group(1))
    max_episodes = int(re.search(r"or (\d+) episodes at 1000 seeds", message).group(1))
    self.assertBetween(max_seeds, 1, 999)
    self.assertLessEqual(estimate(max_seeds, 100_000), limit)
    self.assertGreater(estimate(max_seeds + 1, 100_000), limit)
    # Episodes at the same eval_every (named in the message): exactly the most that fit.
    eval_every = schedule.eval_every
    self.assertIn(f"eval_every={eval_every}", message)
    self.assertEqual(max_episodes % eval_every, 0)
    self.assertBetween(max_episodes, eval_every, 100_000 - eval_every)
    self.assertLessEqual(estimate(1000, max_episodes, eval_every), limit)
    self.assertGreater(estimate(1000, max_episodes + eval_every, eval_every), limit)

if __name__ == "__main__":
  absltest.main()
