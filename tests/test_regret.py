"""Exact regret: time-dependent policy evaluation, the runner's regret recording, cumulative
regret curves."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers import agent_checks
from helpers.fixed_policy import fixed_policy_agent
from helpers.stats import assert_close_in_se
from helpers.stats import mean_se
from lakejax import agents
from lakejax import stats
from lakejax._src.identity import fingerprint

ENV = lakejax.make("FrozenLake-v1")


def numpy_time_dependent_success(model, pi, start):
  """Independent backward induction in float64 over gymnasium's model: `pi [T, S, A]`."""
  num_steps = pi.shape[0]
  live = ~model.terminal
  v = np.zeros(model.probs.shape[0])
  for t in reversed(range(num_steps)):
    landing = model.goal.astype(float) + live * v  # value of landing on each tile
    q = model.probs @ landing  # [S, A]
    v = np.where(live, (pi[t] * q).sum(axis=1), 0.0)
  return start @ v, v


@pytest.mark.parametrize("deterministic", [False, True])
@pytest.mark.parametrize("env_id, kwargs", [("FrozenLake-v1", {}),
                                            ("FrozenLake8x8-v1", {"max_episode_steps": 30})])
def test_evaluate_time_dependent_policy_against_numpy(gym_ref, deterministic, env_id, kwargs):
  env = lakejax.make(env_id, **kwargs)
  model = gym_ref.model_of(gym_ref.make(env_id))
  rng = np.random.default_rng(0)
  shape = (env.max_episode_steps, env.num_states, env.num_actions)
  if deterministic:
    actions = rng.integers(0, 4, shape[:2])
    policy, pi = jnp.asarray(actions, jnp.int32), np.eye(4)[actions]
  else:
    pi = rng.dirichlet(np.ones(4), shape[:2])
    policy = jnp.asarray(pi, jnp.float32)
  got = lakejax.evaluate_policy(env, policy)
  want, want_by_state = numpy_time_dependent_success(model, pi, model.start)
  np.testing.assert_allclose(float(got.success), want, atol=2e-5)
  np.testing.assert_allclose(np.asarray(got.success_by_state), want_by_state, atol=2e-5)


def test_time_dependent_constant_rows_equal_stationary():
  # A random stochastic policy, drawn on the host (an eager `jax.random.dirichlet` compiles its
  # gamma sampler op by op: ~2 CPU s).
  pi = jnp.asarray(np.random.default_rng(1).dirichlet(np.ones(4), ENV.num_states), jnp.float32)
  stationary = lakejax.evaluate_policy(ENV, pi)
  repeated = lakejax.evaluate_policy(ENV, jnp.broadcast_to(pi, (ENV.max_episode_steps,) + pi.shape))
  for a, b in zip(jax.tree.leaves(stationary), jax.tree.leaves(repeated)):
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_optimal_time_dependent_policy_scores_the_optimum():
  opt = lakejax.optimal_success(ENV)
  np.testing.assert_allclose(lakejax.evaluate_policy(ENV, opt.policy).success, opt.success,
                             atol=1e-6)


# ------------------------------------------------------------------------------------------------
# Frozen test agents: a fixed policy, exactly known.


OPTIMAL = fixed_policy_agent(
    jax.nn.one_hot(lakejax.optimal_success(ENV).policy, 4, dtype=jnp.float32), "optimal")
UNIFORM = fixed_policy_agent(jnp.full((ENV.max_episode_steps, ENV.num_states, 4), 0.25),
                             "uniform")


def test_optimal_policy_has_zero_exact_regret():
  keys = jax.random.split(jax.random.PRNGKey(0), 64)
  r = lakejax.train(OPTIMAL, ENV, keys, 200, log_every=50, regret=True)
  assert np.asarray(r.regret).shape == (64, 4)
  np.testing.assert_allclose(np.asarray(r.regret), 0.0, atol=1e-5)
  # Realised regret: V* - success, mean 0 within 4 standard errors.
  realized = np.asarray(r.realized_regret)
  # (The mean over all (seed, window) entries, each a mean of episodes.)
  mean, se = mean_se(realized)
  # (A floor on the standard error: the optimal policy's windows may all be 0, up to rounding.)
  assert_close_in_se(mean, 0.0, np.maximum(se, 1e-6), "realised regret")
  np.testing.assert_allclose(realized, lakejax.optimal_success(ENV).success - np.asarray(r.success),
                             atol=1e-6)


def test_uniform_policy_has_the_regret_dp_says():
  keys = jax.random.split(jax.random.PRNGKey(1), 64)
  r = lakejax.train(UNIFORM, ENV, keys, 400, log_every=100, regret=True)
  v_star = float(lakejax.optimal_success(ENV).success)
  v_uniform = float(lakejax.evaluate_policy(ENV, jnp.full((ENV.num_states, 4), 0.25)).success)
  np.testing.assert_allclose(np.asarray(r.regret), v_star - v_uniform, atol=1e-5)
  # Realised regret averages to the exact regret (a frozen policy) within 4 standard errors.
  realized = np.asarray(r.realized_regret)
  mean, se = mean_se(realized)
  assert_close_in_se(mean, v_star - v_uniform, se, "realised regret")


# One run layout for the bitwise and seed-invariance tests below: 5 seeds, 40 episodes in windows
# of 10, exact greedy evaluations every 20. MCTS with exact regret in this layout is one program,
# compiled and run once for both tests (`_run`); the chunked `run_experiment` of the
# seed-invariance test uses the same layout.
RUN_KEYS = jax.random.split(jax.random.PRNGKey(4), 5)
RUN = dict(num_episodes=40, log_every=10, eval_every=20)
MCTS = agents.optimized_mcts(c=1.4)  # one object: `train` traces its program once per process


@functools.cache
def _run(agent, regret: bool):
  """`train` of `agent` over `RUN_KEYS` in the layout `RUN`, with exact regret on or off."""
  return lakejax.train(agent, ENV, RUN_KEYS, **RUN, regret=regret)


@pytest.mark.slow  # two programs per agent (regret off, on)
@pytest.mark.parametrize("make_agent", [
    lambda: agents.q_learning(),
    # On the seed-invariance test's worker under pytest-xdist: they share `_run(MCTS, True)`.
    pytest.param(lambda: MCTS, marks=pytest.mark.xdist_group("test_regret_mcts")),
    lambda: agents.psrl()])
def test_regret_on_leaves_the_run_bitwise_unchanged(make_agent):
  agent = make_agent()
  off, on = _run(agent, False), _run(agent, True)
  assert off.regret is None and off.realized_regret is None
  assert fingerprint(off) == fingerprint(on.replace(regret=None, realized_regret=None))


def test_q_learning_regret_matches_its_episode_policy():
  """The first episode's exact regret is that of epsilon = 1 (uniform) from a zero table."""
  keys = jax.random.split(jax.random.PRNGKey(3), 8)
  r = lakejax.train(agents.q_learning(epsilon=1.0), ENV, keys, 10, log_every=1, regret=True)
  v_star = float(lakejax.optimal_success(ENV).success)
  v_uniform = float(lakejax.evaluate_policy(ENV, jnp.full((ENV.num_states, 4), 0.25)).success)
  np.testing.assert_allclose(np.asarray(r.regret), v_star - v_uniform, atol=1e-5)


@pytest.mark.slow  # three MCTS programs with exact regret (5 seeds, 1 seed, chunked)
@pytest.mark.xdist_group("test_regret_mcts")
def test_regret_seed_invariance_and_run_experiment_agree(tmp_path):
  keys = RUN_KEYS
  agent = MCTS
  # The whole 5-seed run (layout `RUN`, evaluations every 20 episodes), shared with the bitwise
  # test above: seed 2 alone, and the chunked `run_experiment`, are compared with it.
  together = whole = _run(MCTS, True)
  agent_checks.assert_seed_invariant(agent, regret=True, keys=keys, together=together, seed=2,
                                     **RUN)
  path = str(tmp_path / "run.npz")
  chunked, _ = lakejax.run_experiment(agent, ENV, keys, 40, log_every=10, eval_every=20,
                                      chunk_episodes=20, checkpoint_path=path, progress=False,
                                      regret=True)
  # The agents' trajectories are bitwise the same; the exact values may differ in the last bit
  # (the chunked program compiles the evaluation into a different fusion).
  np.testing.assert_array_equal(chunked.success, np.asarray(whole.success))
  np.testing.assert_allclose(chunked.regret, np.asarray(whole.regret), atol=1e-6)
  np.testing.assert_allclose(chunked.realized_regret, np.asarray(whole.realized_regret), atol=1e-6)
  resumed, _ = lakejax.run_experiment(agent, ENV, keys, 40, log_every=10, eval_every=20,
                                      chunk_episodes=20, checkpoint_path=path, resume=True,
                                      progress=False, regret=True)
  np.testing.assert_array_equal(resumed.regret, chunked.regret)
  with pytest.raises(ValueError, match="another run"):  # regret is part of the identity
    lakejax.run_experiment(agent, ENV, keys, 40, log_every=10, eval_every=20,
                           chunk_episodes=20, checkpoint_path=path, resume=True, progress=False)


@pytest.mark.slow  # a program over two maps with exact regret per episode
def test_train_on_maps_records_regret():
  envs = jax.tree.map(lambda *x: jnp.stack(x), ENV, lakejax.make(is_slippery=False))
  keys = jax.random.split(jax.random.PRNGKey(5), 6).reshape(2, 3, 2)
  r = lakejax.train_on_maps(UNIFORM, envs, keys, 20, log_every=10, regret=True)
  for m, env in enumerate([ENV, lakejax.make(is_slippery=False)]):
    want = lakejax.optimal_success(env).success - lakejax.evaluate_policy(
        env, jnp.full((16, 4), 0.25)).success
    np.testing.assert_allclose(np.asarray(r.regret)[m], float(want), atol=1e-5)


@pytest.mark.parametrize("regret", ["yes", 1, None])
def test_bad_regret_flag_raises(regret):
  with pytest.raises(ValueError, match="regret must be a bool"):
    lakejax.train(agents.q_learning(), ENV, jax.random.split(jax.random.PRNGKey(0), 2), 10,
                  log_every=10, regret=regret)


def test_regret_refused_without_episode_policy():
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  with pytest.raises(ValueError, match="episode_policy"):
    lakejax.train(agents.mcts_with_policy(), ENV, keys, 10, log_every=10, regret=True)
  with pytest.raises(ValueError, match="episode_policy"):
    lakejax.run_experiment(agents.mcts_with_policy(), ENV, keys, 10, log_every=10, regret=True,
                           progress=False)


@pytest.mark.slow  # three programs with exact regret (one env given V*, own DP, two maps)
def test_run_experiment_measures_regret_from_a_given_optimum():
  """`optimal_value`: V* as an input (a study's float64 optimum, rounded once to float32). The
  trajectories are those of the runner's own DP, the regret moves by at most that rounding, a
  seed's values do not depend on the batch, and a batch of maps gets one V* per map."""
  from lakejax import study

  keys = jax.random.split(jax.random.PRNGKey(6), 3)
  run = lambda k, **kw: lakejax.run_experiment(UNIFORM, ENV, k, 20, log_every=10, progress=False,
                                               regret=True, **kw)[0]
  v64 = study.exact_optimum(ENV)
  own, given = run(keys), run(keys, optimal_value=v64)
  np.testing.assert_array_equal(given.success, own.success)
  rounding = abs(float(np.float32(v64)) - float(lakejax.optimal_success(ENV).success))
  np.testing.assert_allclose(given.regret, own.regret, rtol=0, atol=rounding + 1e-7)
  np.testing.assert_allclose(given.regret, v64 - (float(lakejax.optimal_success(ENV).success)
                                                  - own.regret), atol=2e-7)
  np.testing.assert_array_equal(run(keys[1:2], optimal_value=v64).regret, given.regret[1:2])
  envs = jax.tree.map(lambda *x: jnp.stack(x), ENV, lakejax.make(is_slippery=False))
  map_keys = jax.random.split(jax.random.PRNGKey(5), 4).reshape(2, 2, 2)
  on_maps = lakejax.run_experiment(UNIFORM, envs, map_keys, 20, log_every=10, progress=False,
                                   regret=True, optimal_value=study.exact_optimum(envs))[0]
  for m, env in enumerate([ENV, lakejax.make(is_slippery=False)]):
    want = study.exact_optimum(env) - float(lakejax.evaluate_policy(
        env, jnp.full((16, 4), 0.25)).success)
    np.testing.assert_allclose(np.asarray(on_maps.regret)[m], want, atol=1e-5)
  with pytest.raises(ValueError, match="optimal_value must be"):
    run(keys, optimal_value=[v64, v64])  # one env: a number
  with pytest.raises(ValueError, match="regret=True"):
    lakejax.run_experiment(UNIFORM, ENV, keys, 20, log_every=10, progress=False,
                           optimal_value=v64)


# ------------------------------------------------------------------------------------------------
# Cumulative regret curves.


def test_cumulative_regret_against_numpy():
  x = np.random.default_rng(0).uniform(0, 1, (50, 7))
  band = stats.cumulative_regret(x, 10, method="normal")
  total = 10 * np.cumsum(x, axis=1)
  np.testing.assert_allclose(band.estimate, total.mean(axis=0), rtol=1e-5)
  half = 1.959964 * total.std(axis=0, ddof=1) / np.sqrt(50)
  np.testing.assert_allclose(band.high - band.estimate, half, rtol=1e-4)
  boot = stats.cumulative_regret(x, 10)
  assert (boot.low <= boot.estimate + 1e-4).all() and (boot.estimate <= boot.high + 1e-4).all()
  assert (np.diff(np.asarray(boot.estimate)) > 0).all()


@pytest.mark.parametrize("kwargs, field", [({"regret": np.zeros(3)}, "regret"),
                                           ({"regret": np.full((2, 2), np.nan)}, "regret"),
                                           ({"episodes_per_window": 0}, "episodes_per_window"),
                                           ({"episodes_per_window": 1.5}, "episodes_per_window")])
def test_cumulative_regret_bad_arguments(kwargs, field):
  args = {"regret": np.zeros((3, 2)), "episodes_per_window": 10} | kwargs
  with pytest.raises(ValueError, match=field):
    stats.cumulative_regret(**args)
