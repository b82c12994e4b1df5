"""Tests of lakejax.run: result layout, exact window accounting, seed independence, chunking,
vmap over hyperparameters, and bitwise determinism across processes and device counts.

Q-learning on the slippery 4x4 map, 1000 episodes in windows of 100. Seeds are drawn from one
pool `KEYS` so that "seed i" means the same key in every run.
"""

import contextlib
import io
import os
import tempfile

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from absl.testing import absltest

import _run_worker
import lakejax
from lakejax import checkpoint
from lakejax.agents import q_learning

NUM_EPISODES = 1000
LOG_EVERY = 100
NUM_WINDOWS = NUM_EPISODES // LOG_EVERY
ALPHA = 0.1
ENV = lakejax.make()
# One agent object for the whole file: `train` compiles once per (agent, shapes).
AGENT = q_learning(alpha=ALPHA, num_episodes=NUM_EPISODES)
KEYS = jax.random.split(jax.random.PRNGKey(0), 64)
FIELDS = ("success", "episode_return", "episode_length", "greedy_success", "env_steps")
# Under pytest-xdist the file's tests share one worker, so `train8` runs (and compiles) once.
pytestmark = pytest.mark.xdist_group("test_run")


@jax.jit
def _exact_greedy_success(env, q_learning_states):
  """Exact success of each seed's final greedy policy (`AGENT.greedy_policy` per seed), one
  compiled program for all seeds, instead of one eager `evaluate_policy` (a fresh scan
  compile) per seed."""
  return jax.vmap(lambda s: lakejax.evaluate_policy(env, AGENT.greedy_policy(s)).success)(
      q_learning_states)


def _seed(result, i):
  """Seed `i`'s slice of a `TrainResult` (metrics and final agent state) as NumPy arrays."""
  return jax.tree.map(lambda x: np.asarray(x)[i], result)


def _assert_bitwise_equal(a, b):
  leaves_a, tree_a = jax.tree.flatten(a)
  leaves_b, tree_b = jax.tree.flatten(b)
  assert tree_a == tree_b, (tree_a, tree_b)
  for x, y in zip(leaves_a, leaves_b):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y), strict=True)


_CACHE = {}


def train8():
  """`train` of the first 8 seeds (shared by several tests)."""
  if "train8" not in _CACHE:
    _CACHE["train8"] = jax.device_get(
        lakejax.train(AGENT, ENV, KEYS[:8], NUM_EPISODES, log_every=LOG_EVERY))
  return _CACHE["train8"]


class TrainLayoutTest(absltest.TestCase):

  def test_shapes(self):
    r = train8()
    chex.assert_shape([r.success, r.episode_return, r.episode_length], (8, NUM_WINDOWS))
    # Default eval_every: the finest layout with at most 100 checkpoints, here one per window.
    chex.assert_shape(r.greedy_success, (8, NUM_WINDOWS))
    chex.assert_shape(r.env_steps, (8,))
    chex.assert_shape(r.agent_state.q, (8, ENV.num_states, ENV.num_actions))
    # Every seed ran exactly NUM_EPISODES episodes.
    np.testing.assert_array_equal(r.agent_state.stats.episodes, NUM_EPISODES)

  def test_each_window_holds_exactly_log_every_episodes(self):
    r = train8()
    lengths = r.episode_length.astype(np.float64) * LOG_EVERY  # total steps per window
    np.testing.assert_allclose(lengths, np.rint(lengths), atol=1e-3)
    # Steps over all windows = all env steps of the seed: no episode lost or counted twice.
    np.testing.assert_array_equal(np.rint(lengths).astype(np.int64).sum(axis=1), r.env_steps)
    successes = r.success.astype(np.float64) * LOG_EVERY
    np.testing.assert_allclose(successes, np.rint(successes), atol=1e-4)
    # Mean episode length lies in [1, time limit]; success fraction in [0, 1].
    self.assertTrue(np.all((r.episode_length >= 1) & (r.episode_length <= ENV.max_episode_steps)))
    self.assertTrue(np.all((r.success >= 0) & (r.success <= 1)))
    # With reward 1 at the goal and 0 elsewhere, the return of an episode is its success.
    np.testing.assert_array_equal(r.episode_return, r.success)
    # Learning happened: late windows succeed more often than the random-walk start.
    self.assertGreater(r.success[:, -3:].mean(), r.success[:, 0].mean())

  def test_greedy_success_is_exact_value_of_final_greedy_policy(self):
    r = train8()
    exact = np.asarray(_exact_greedy_success(ENV, r.agent_state))
    self.assertEqual(exact.shape, (8,))
    for i in range(8):
      np.testing.assert_allclose(r.greedy_success[i, -1], exact[i], rtol=0, atol=1e-6)
    self.assertTrue(np.all(r.greedy_success >= 0.0))

  def test_eval_every_changes_only_the_evaluations(self):
    r = train8()
    coarse = jax.device_get(lakejax.train(AGENT, ENV, KEYS[:8], NUM_EPISODES,
                                          log_every=LOG_EVERY, eval_every=500))
    chex.assert_shape(coarse.greedy_success, (8, 2))
    _assert_bitwise_equal(coarse.greedy_success, r.greedy_success[:, [4, 9]])
    for name in ("success", "episode_return", "episode_length", "env_steps"):
      _assert_bitwise_equal(getattr(coarse, name), getattr(r, name))
    _assert_bitwise_equal(coarse.agent_state, r.agent_state)


class SeedIndependenceTest(absltest.TestCase):

  def test_seed_results_do_not_depend_on_the_batch(self):
    base = train8()
    alone = jax.device_get(lakejax.train(AGENT, ENV, KEYS[3:4], NUM_EPISODES,
                                         log_every=LOG_EVERY))
    many = jax.device_get(lakejax.train(AGENT, ENV, KEYS, NUM_EPISODES, log_every=LOG_EVERY))
    # Seed 3 at position 6 among 7 other (different) seeds.
    order = np.array([40, 17, 63, 8, 29, 55, 3, 12])
    shuffled = jax.device_get(lakejax.train(AGENT, ENV, KEYS[order], NUM_EPISODES,
                                            log_every=LOG_EVERY))
    reference = _seed(alone, 0)
    _assert_bitwise_equal(_seed(base, 3), reference)
    _assert_bitwise_equal(_seed(many, 3), reference)
    _assert_bitwise_equal(_seed(shuffled, 6), reference)
    # Every seed of the 8-seed batch is the same in the 64-seed batch and vice versa.
    _assert_bitwise_equal(jax.tree.map(lambda x: x[:8], many), base)
    for position, i in enumerate(order):
      _assert_bitwise_equal(_seed(shuffled, position), _seed(many, i))
    # And the seeds do differ from each other (so the equalities above say something).
    self.assertFalse(np.array_equal(base.success[0], base.success[1]))
    self.assertGreater(len(np.unique(many.env_steps)), 32)

  def test_chunking_and_progress(self):
    base = train8()
    for chunk_episodes in (100, 500):
      stderr = io.StringIO()
      with contextlib.redirect_stderr(stderr):
        result, timing = lakejax.run_experiment(
            AGENT, ENV, KEYS[:8], NUM_EPISODES, log_every=LOG_EVERY,
            chunk_episodes=chunk_episodes, progress=True)
      for name in FIELDS:
        _assert_bitwise_equal(getattr(result, name), getattr(base, name))
      _assert_bitwise_equal(result.agent_state, base.agent_state)
      self.assertGreater(timing.compile_s, 0.0)
      self.assertGreater(timing.run_s, 0.0)
      # The bar counts episodes to the end and shows elapsed<remaining time.
      self.assertIn(f"{NUM_EPISODES}/{NUM_EPISODES}", stderr.getvalue())
      self.assertRegex(stderr.getvalue(), r"\d\d:\d\d<\d\d:\d\d")

  def test_vmap_over_alpha_is_one_compile_and_matches_separate_runs(self):
    traces = []

    def run(alpha):
      traces.append(alpha)  # Python side effect: runs once per trace.
      agent = q_learning(alpha=alpha, num_episodes=NUM_EPISODES)
      return lakejax.train(agent, ENV, KEYS[:8], NUM_EPISODES, log_every=LOG_EVERY)

    sweep = jax.jit(jax.vmap(run))
    alphas = jnp.array([0.5, ALPHA, 1.0], jnp.float32)
    out = jax.device_get(sweep(alphas))
    out2 = jax.device_get(sweep(jnp.array([0.2, 0.3, 0.9], jnp.float32)))
    self.assertLen(traces, 1)
    chex.assert_shape(out.success, (3, 8, NUM_WINDOWS))
    # The slice with alpha = ALPHA is the plain run with a Python-float alpha.
    _assert_bitwise_equal(jax.tree.map(lambda x: x[1], out), train8())
    # Every slice is a separate (jitted, unbatched) run with that alpha.
    single = jax.jit(run)
    for j, alpha in enumerate([0.5, 1.0]):
      _assert_bitwise_equal(jax.tree.map(lambda x: x[2 * j], out),
                            jax.device_get(single(jnp.float32(alpha))))
    _assert_bitwise_equal(jax.tree.map(lambda x: x[2], out2),
                          jax.device_get(single(jnp.float32(0.9))))
    self.assertLen(traces, 2)  # one more trace for the unbatched `single`
    self.assertFalse(np.array_equal(out.agent_state.q[0], out.agent_state.q[2]))


@pytest.mark.slow  # three worker processes, each importing jax and compiling its run
class ProcessesAndDevicesTest(absltest.TestCase):
  """Subprocesses: same keys and config give identical result files; 1 vs 2 devices."""

  def test_processes_and_devices_agree_bitwise(self):
    flags = dict(seeds=5, episodes=NUM_EPISODES, log_every=LOG_EVERY, chunk_episodes=500,
                 alpha=ALPHA)
    with tempfile.TemporaryDirectory() as tmp:
      paths = {name: os.path.join(tmp, f"{name}.npz") for name in ("a", "b", "two")}
      # Three independent processes at once, each compiling its program itself (not reading
      # it from the session's compilation cache); 5 seeds over 2 devices is not divisible by 2.
      procs = {"a": _run_worker.start(paths["a"], num_devices=1, compile_cache=False, **flags),
               "b": _run_worker.start(paths["b"], num_devices=1, compile_cache=False, **flags),
               "two": _run_worker.start(paths["two"], num_devices=2, compile_cache=False,
                                        devices=2, **flags)}
      out_a, _, out_two = (_run_worker.finish(procs[n]) for n in ("a", "b", "two"))
      self.assertIn("devices=1", out_a)
      self.assertIn("devices=2", out_two)
      loaded = {name: checkpoint.load_arrays(path) for name, path in paths.items()}
    a, b, two = (loaded[n][0] for n in ("a", "b", "two"))
    self.assertEqual(loaded["two"][1], {"devices": 2})
    self.assertEqual(sorted(a), sorted(b))
    self.assertEqual(sorted(a), sorted(two))
    for name in a:
      np.testing.assert_array_equal(a[name], b[name], strict=True, err_msg=name)
      np.testing.assert_array_equal(a[name], two[name], strict=True, err_msg=name)
    # And the subprocesses agree with this process's `train` of the same 5 seeds.
    base = train8()
    for name in FIELDS:
      np.testing.assert_array_equal(a[name], np.asarray(getattr(base, name))[:5], strict=True,
                                    err_msg=name)
    for i, leaf in enumerate(jax.tree.leaves(base.agent_state)):
      np.testing.assert_array_equal(a[f"agent_state/{i}"], np.asarray(leaf)[:5], strict=True)

@pytest.mark.slow  # two programs over 3 maps of 8x8
def test_train_on_maps_equals_vmap_of_train_bitwise():
  """One flat batch of (map, seed) runs gives exactly what an outer vmap over maps gives."""
  base_env = lakejax.make("FrozenLake8x8-v1")

  @jax.jit  # the maps and keys in one compiled program, not op by op eagerly
  def maps_and_keys():
    map_keys = jax.random.split(jax.random.PRNGKey(0), 3)
    tiles, valid = jax.vmap(lambda k: lakejax.random_map(k, 8, 0.8))(map_keys)
    envs = jax.vmap(lambda t: base_env.replace(tiles=t))(tiles)
    keys = jax.vmap(lambda m: jax.random.split(jax.random.fold_in(jax.random.PRNGKey(1), m), 4))(
        jnp.arange(3))
    return envs, keys, valid

  envs, keys, valid = maps_and_keys()
  assert bool(np.asarray(valid).all())
  agent = lakejax.agents.q_learning(num_episodes=200)
  expected = jax.vmap(lambda e, k: lakejax.train(agent, e, k, 200))(envs, keys)
  got = lakejax.train_on_maps(agent, envs, keys, 200)
  for field in ("success", "episode_return", "episode_length", "greedy_success", "env_steps"):
    np.testing.assert_array_equal(np.asarray(getattr(got, field)),
                                  np.asarray(getattr(expected, field)), err_msg=field)
  assert got.success.shape == (3, 4, 2)
  # Each map's runs are scored on that map: the exact value of their greedy policy there (a run
  # scored on another map would differ, the maps' optima range widely).
  # (One compiled program for the 3 x 4 evaluations, each on its own map.)
  exact = jax.jit(jax.vmap(jax.vmap(
      lambda e, s: lakejax.evaluate_policy(e, agent.greedy_policy(s)).success,
      in_axes=(None, 0))))(envs, got.agent_state)
  assert exact.shape == (3, 4)
  got_greedy, exact = np.asarray(got.greedy_success), np.asarray(exact)  # host: no eager slices
  for m in range(3):
    for i in range(4):
      np.testing.assert_allclose(got_greedy[m, i, -1], exact[m, i], atol=1e-6)
  with pytest.raises(ValueError, match="keys"):
    lakejax.train_on_maps(agent, envs, keys[:2], 200)
  with pytest.raises(ValueError, match="envs"):
    lakejax.train_on_maps(agent, base_env, keys, 200)


if __name__ == "__main__":
  absltest.main()
