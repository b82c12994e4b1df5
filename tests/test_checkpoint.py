"""Tests of lakejax.checkpoint and of resuming `run_experiment`.

* A worker process (`tests/_run_worker.py`) is killed with SIGKILL at random points, on 2 and on
  1 CPU devices, and resumed each time: the checkpoint is loadable at every moment (this process
  reads it while the worker writes), and the final results are bitwise those of an
  uninterrupted `train`.
* A checkpoint written for another config is refused with a `ValueError` naming what differs.
* Loading never unpickles: crafted files whose pickles would create a marker file are refused
  and the marker never appears.
"""

import os
import pickle
import random
import signal
import tempfile
import time
from unittest import mock

import jax
import numpy as np
import optax
import pytest
from absl.testing import absltest
from absl.testing import parameterized

import _run_worker
import lakejax
from lakejax import checkpoint
from lakejax._src import programs
from lakejax.agents import q_learning
from lakejax.agents.optimized_mcts import optimized_mcts

ENV = lakejax.make()
# Under pytest-xdist the file's tests share one worker: `ConfigMismatchTest`'s run is made once.
pytestmark = pytest.mark.xdist_group("test_checkpoint")
POOL = jax.random.split(jax.random.PRNGKey(0), 64)  # the worker's keys: POOL[:seeds]


class _Marker:
  """Unpickling this creates the file `path` (what a malicious pickle could do)."""

  def __init__(self, path):
    self.path = path

  def __reduce__(self):
    return (open, (self.path, "w"))


def _write_object_npz(path, marker, meta_too=False):
  payload = {"state/0": np.array([_Marker(marker)], dtype=object)}
  if meta_too:
    payload = {"state/0": np.zeros(2), "__meta_json__": np.array([_Marker(marker)], dtype=object)}
  np.savez(path, **payload)  # np.savez pickles object arrays


class SaveLoadTest(absltest.TestCase):

  def test_round_trip_keeps_values_dtypes_and_meta(self):
    arrays = {"a": np.arange(6, dtype=np.int32).reshape(2, 3), "b": np.array(True),
              "c": np.array([1.5, np.nan, -np.inf], np.float32), "d": np.uint32([7, 2**32 - 1]),
              "e": np.float64(1 / 3)}
    meta = {"chunks_done": 3, "identity": {"agent": "q_learning", "alpha": [0.1]}}
    with tempfile.TemporaryDirectory() as tmp:
      path = os.path.join(tmp, "sub", "c.npz")  # the folder is created
      checkpoint.save_arrays(path, arrays, meta)
      checkpoint.save_arrays(path, arrays, meta)  # overwriting is atomic too
      loaded, loaded_meta = checkpoint.load_arrays(path)
      # Nothing but the file itself is left in the folder (no temporary files).
      self.assertEqual(os.listdir(os.path.dirname(path)), ["c.npz"])
    self.assertEqual(loaded_meta, meta)
    self.assertEqual(sorted(loaded), sorted(arrays))
    for name, value in arrays.items():
      np.testing.assert_array_equal(loaded[name], value, strict=True)

  def test_tree_round_trip_and_mismatches(self):
    tree = {"q": np.ones((2, 3), np.float32), "n": np.zeros((2,), np.int32)}
    arrays = checkpoint.tree_to_arrays(tree, "state")
    jax.tree.map(np.testing.assert_array_equal, checkpoint.arrays_to_tree(arrays, "state", tree),
                 tree)
    wrong_shape = dict(tree, q=np.ones((3, 3), np.float32))
    wrong_dtype = dict(tree, n=np.zeros((2,), np.float32))
    with self.assertRaisesRegex(ValueError, "shape"):
      checkpoint.arrays_to_tree(arrays, "state", wrong_shape)
    with self.assertRaisesRegex(ValueError, "dtype"):
      checkpoint.arrays_to_tree(arrays, "state", wrong_dtype)
    with self.assertRaisesRegex(ValueError, "missing"):
      checkpoint.arrays_to_tree(arrays, "state", dict(tree, z=np.zeros(1)))
    with self.assertRaisesRegex(ValueError, "unexpected"):
      checkpoint.arrays_to_tree(arrays, "state", {"n": tree["n"]})  # leaves sort as n, q

  def test_object_arrays_are_not_saved(self):
    with tempfile.TemporaryDirectory() as tmp:
      path = os.path.join(tmp, "c.npz")
      with self.assertRaisesRegex(ValueError, "'bad'.*object"):
        checkpoint.save_arrays(path, {"ok": np.zeros(2), "bad": np.array([{}], dtype=object)})
      self.assertEqual(os.listdir(tmp), [])

  def test_crafted_pickles_are_refused_not_unpickled(self):
    with tempfile.TemporaryDirectory() as tmp:
      marker = os.path.join(tmp, "unpickled")
      crafted = {}
      for name in ("array", "meta"):
        crafted[name] = os.path.join(tmp, f"{name}.npz")
        _write_object_npz(crafted[name], marker, meta_too=name == "meta")
      crafted["raw_pickle"] = os.path.join(tmp, "raw.npz")
      with open(crafted["raw_pickle"], "wb") as f:
        pickle.dump(_Marker(marker), f)
      for name, path in crafted.items():
        with self.assertRaisesRegex(ValueError, "cannot load", msg=name):
          checkpoint.load_arrays(path)
        self.assertFalse(os.path.exists(marker), name)
      # And resuming from such a file is refused the same way, before anything runs.
      with self.assertRaisesRegex(ValueError, "cannot load"):
        lakejax.run_experiment(q_learning(num_episodes=200), ENV, POOL[:2], 200,
                               checkpoint_path=crafted["array"], resume=True, progress=False)
      self.assertFalse(os.path.exists(marker))
      # The payloads are live: loading with pickles allowed does create the marker.
      with np.load(crafted["array"], allow_pickle=True) as data:
        data["state/0"]
      self.assertTrue(os.path.exists(marker))

  def test_unreadable_files_are_a_clear_value_error(self):
    with tempfile.TemporaryDirectory() as tmp:
      good = os.path.join(tmp, "good.npz")
      checkpoint.save_arrays(good, {"a": np.arange(1000)}, {"k": 1})
      with open(good, "rb") as f:
        data = f.read()
      cases = {"truncated": data[:len(data) // 2], "empty": b"", "text": b"not a checkpoint"}
      for name, content in cases.items():
        path = os.path.join(tmp, f"{name}.npz")
        with open(path, "wb") as f:
          f.write(content)
        with self.assertRaisesRegex(ValueError, "cannot load", msg=name):
          checkpoint.load_arrays(path)
      single = os.path.join(tmp, "single.npz")
      with open(single, "wb") as f:
        np.save(f, np.ones(3))
      with self.assertRaisesRegex(ValueError, "not an .npz"):
        checkpoint.load_arrays(single)
      with self.assertRaises(FileNotFoundError):
        checkpoint.load_arrays(os.path.join(tmp, "missing.npz"))


# A small run whose checkpoint the config-mismatch tests try to resume from.
SMALL = dict(num_episodes=400, log_every=100, chunk_episodes=200)


def _small_run(path, agent=None, env=ENV, keys=POOL[:2], resume=False, **overrides):
  kwargs = dict(SMALL, **overrides)
  agent = q_learning(alpha=0.1, num_episodes=kwargs["num_episodes"]) if agent is None else agent
  num_episodes = kwargs.pop("num_episodes")
  return lakejax.run_experiment(agent, env, keys, num_episodes, checkpoint_path=path,
                                resume=resume, progress=False, **kwargs)


class ConfigMismatchTest(parameterized.TestCase):

  @classmethod
  def setUpClass(cls):
    super().setUpClass()
    cls._tmp = tempfile.TemporaryDirectory()
    cls.path = os.path.join(cls._tmp.name, "small.npz")
    cls.result, cls.timing = _small_run(cls.path)

  @classmethod
  def tearDownClass(cls):
    cls._tmp.cleanup()
    super().tearDownClass()

  def test_same_config_resumes_without_running(self):
    with mock.patch.object(programs, "compiled_advance", side_effect=AssertionError("ran")):
      result, timing = _small_run(self.path, resume=True)
    # Every chunk was done: nothing compiled or ran, and the compile time reported is the one
    # the run that did the work recorded.
    self.assertGreater(self.timing.compile_s, 0.0)
    self.assertEqual(timing.compile_s, self.timing.compile_s)
    # The run time reported is the run's whole cost, spent by the process that ran it.
    self.assertGreater(self.timing.run_s, 0.0)
    self.assertEqual(timing.run_s, self.timing.run_s)
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b, strict=True), result,
                 self.result)
    _, meta = checkpoint.load_arrays(self.path)
    self.assertEqual(meta["chunks_done"], meta["num_chunks"])

  def test_a_checkpoint_without_a_compile_time_resumes_with_none(self):
    # As the code before its record wrote them: the compile time is not recorded, never 0.
    copy = os.path.join(self._tmp.name, "old.npz")
    arrays, meta = checkpoint.load_arrays(self.path)
    del meta["compile_s"]
    checkpoint.save_arrays(copy, arrays, meta)
    result, timing = _small_run(copy, resume=True)
    self.assertIsNone(timing.compile_s)
    self.assertEqual(timing.run_s, self.timing.run_s)
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a, b, strict=True), result,
                 self.result)
    self.assertEqual(checkpoint.load_meta(copy), meta)

  @parameterized.named_parameters(
      ("alpha", dict(agent=q_learning(alpha=0.2, num_episodes=400)), "initial_state"),
      ("gamma", dict(agent=q_learning(gamma=0.9, num_episodes=400)), "initial_state"),
      # Only the closed-over epsilon schedule differs.
      ("epsilon_schedule", dict(agent=q_learning(
          alpha=0.1, epsilon=optax.linear_schedule(1.0, 0.01, 300))), "program"),
      ("other_keys", dict(keys=POOL[2:4]), "keys"),
      ("more_seeds", dict(keys=POOL[:3]), "num_seeds"),
      ("more_episodes", dict(num_episodes=600), "layout"),
      ("log_every", dict(log_every=200, chunk_episodes=400), "layout"),
      ("map", dict(env=lakejax.make(desc=["SFFF", "FHFH", "FFFF", "HFFG"])), "env"),
      ("not_slippery", dict(env=lakejax.make(is_slippery=False)), "env"),
      ("time_limit", dict(env=lakejax.make(max_episode_steps=50)), "env"),
      ("config", dict(config={"note": "other"}), "config"),
      ("agent", dict(agent=optimized_mcts()), "agent"),
  )
  def test_other_config_is_refused(self, overrides, field):
    with self.assertRaisesRegex(ValueError, f"another run.*{field}"):
      _small_run(self.path, resume=True, **overrides)

  def test_static_agent_flag_is_refused(self):
    with tempfile.TemporaryDirectory() as tmp:
      path = os.path.join(tmp, "mcts.npz")
      _small_run(path, agent=optimized_mcts(first_visit=False))
      with self.assertRaisesRegex(ValueError, "another run.*program"):
        _small_run(path, agent=optimized_mcts(first_visit=True), resume=True)

  def test_resume_needs_a_path(self):
    with self.assertRaisesRegex(ValueError, "checkpoint_path"):
      lakejax.run_experiment(q_learning(), ENV, POOL[:2], 200, resume=True, progress=False)


# The interrupted run: 8 seeds x 8000 episodes in 40 chunks, about 2 s of stepping on one core.
KILL_RUN = dict(seeds=8, episodes=8000, log_every=100, chunk_episodes=200, alpha=0.1)
NUM_CHUNKS = KILL_RUN["episodes"] // KILL_RUN["chunk_episodes"]


@pytest.mark.slow  # three worker processes, 8 seeds x 8000 episodes
class KillAndResumeTest(absltest.TestCase):

  def _run_until_killed(self, proc, path, rng, min_new_chunks, max_delay_s, loads):
    """Polls (and loads) the checkpoint; SIGKILLs `proc` up to `max_delay_s` (uniform) after it
    has written `min_new_chunks` more chunks. Returns chunks_done at the kill (None if it
    finished first)."""
    start_chunks = self._chunks_done(path, loads)
    kill_at = None
    while proc.poll() is None:
      done = self._chunks_done(path, loads)
      if kill_at is None and done is not None and done >= (start_chunks or 0) + min_new_chunks:
        kill_at = time.monotonic() + rng.uniform(0.0, max_delay_s)
      if kill_at is not None and time.monotonic() >= kill_at:
        proc.send_signal(signal.SIGKILL)
        proc.communicate()
        self.assertEqual(proc.returncode, -signal.SIGKILL)
        return self._chunks_done(path, loads)
      time.sleep(0.005)
    self.assertIn("done", _run_worker.finish(proc))
    self._chunks_done(path, loads)
    return None

  def _chunks_done(self, path, loads):
    if not os.path.exists(path):
      return None
    arrays, meta = checkpoint.load_arrays(path)  # must never fail: writes are atomic
    self.assertEqual(meta["num_chunks"], NUM_CHUNKS)
    self.assertIn("metrics/success", arrays)
    loads.append(meta["chunks_done"])
    return meta["chunks_done"]

  def test_sigkill_at_random_points_then_resume_is_bitwise_identical(self):
    rng = random.Random()
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
      path = os.path.join(tmp, "run.npz")
      out = os.path.join(tmp, "result.npz")
      # 1: two devices (8 seeds split 4 + 4), killed soon after its first checkpoint.
      proc = _run_worker.start(out, num_devices=2, devices=2, checkpoint=path, resume=True,
                               **KILL_RUN)
      # The kill points are random chunk counts (plus up to 20 ms, to land anywhere inside a
      # chunk or a write), so they stay inside the run however fast it steps.
      first = self._run_until_killed(proc, path, rng, min_new_chunks=rng.randint(1, 12),
                                     max_delay_s=0.02, loads=loads)
      self.assertIsNotNone(first, "the first worker finished before it could be killed")
      self.assertLess(first, NUM_CHUNKS)
      # 2: resumed on one device, killed at a random point after it made progress.
      proc = _run_worker.start(out, num_devices=1, devices=1, checkpoint=path, resume=True,
                               **KILL_RUN)
      second = self._run_until_killed(proc, path, rng, min_new_chunks=rng.randint(1, 12),
                                      max_delay_s=0.02, loads=loads)
      self.assertIsNotNone(second, "the second worker finished before it could be killed")
      self.assertLess(second, NUM_CHUNKS)
      self.assertFalse(os.path.exists(out))  # no result file from a killed run
      # 3: resumed on two devices, to the end (still loading the checkpoint as it goes).
      proc = _run_worker.start(out, num_devices=2, devices=2, checkpoint=path, resume=True,
                               **KILL_RUN)
      self.assertIsNone(self._run_until_killed(proc, path, rng, min_new_chunks=NUM_CHUNKS + 1,
                                               max_delay_s=0.0, loads=loads))
      resumed, _ = checkpoint.load_arrays(out)
      _, meta = checkpoint.load_arrays(path)
      leftovers = [n for n in os.listdir(tmp) if not n.startswith(".tmp-")]
    self.assertEqual(meta["chunks_done"], NUM_CHUNKS)
    self.assertEqual(sorted(leftovers), ["result.npz", "run.npz"])
    # Progress never went backwards, and the loads saw several distinct checkpoints.
    self.assertEqual(loads, sorted(loads), (first, second))
    self.assertGreater(len(set(loads)), 3)
    self.assertEqual(loads[-1], NUM_CHUNKS)

    agent = q_learning(alpha=KILL_RUN["alpha"], num_episodes=KILL_RUN["episodes"])
    reference = jax.device_get(lakejax.train(agent, ENV, POOL[:KILL_RUN["seeds"]],
                                             KILL_RUN["episodes"],
                                             log_every=KILL_RUN["log_every"]))
    for name in ("success", "episode_return", "episode_length", "greedy_success", "env_steps"):
      np.testing.assert_array_equal(resumed[name], np.asarray(getattr(reference, name)),
                                    strict=True, err_msg=name)
    for i, leaf in enumerate(jax.tree.leaves(reference.agent_state)):
      np.testing.assert_array_equal(resumed[f"agent_state/{i}"], np.asarray(leaf), strict=True)


if __name__ == "__main__":
  absltest.main()
