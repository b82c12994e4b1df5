"""lakejax.solve: exact finite-horizon optimum and policy evaluation, against gymnasium's P and
against Monte Carlo rollouts of `lakejax.step`."""

from __future__ import annotations

import contextlib

import chex
import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.envs.toy_text import frozen_lake as gym_frozen_lake

import lakejax
from lakejax import maps
from lakejax import solve

NUM_SE = 4.0


enable_x64 = solve.enable_x64


@contextlib.contextmanager
def precision(name):
  with (enable_x64() if name == "float64" else contextlib.nullcontext()):
    yield


KNOWN_OPTIMA = [("FrozenLake-v1", 100, 0.744190), ("FrozenLake8x8-v1", 200, 0.913220)]


@pytest.mark.slow  # float64 programs of its own, and gymnasium's model in NumPy
@pytest.mark.parametrize("env_id,steps,expected", KNOWN_OPTIMA)
def test_optimal_success_known_values_float64(gym_ref, env_id, steps, expected):
  with enable_x64():
    env = lakejax.make(env_id)
    assert env.max_episode_steps == steps
    solution = jax.jit(lakejax.optimal_success)(env)
    assert solution.success.dtype == jnp.float64
    chex.assert_shape(solution.policy, (steps, env.num_states))
    chex.assert_shape(solution.success_by_state, (env.num_states,))
    success = float(solution.success)
    assert round(success, 6) == expected, success
    # Independent float64 DP on gymnasium's own P.
    model = gym_ref.model_of(gym.make(env_id))
    ref_success, _ = gym_ref.optimal_success(model, steps)
    assert abs(success - ref_success) < 1e-10
    # The returned time-dependent policy attains the optimum (forward evaluation on gym's P).
    pi_t = np.eye(4)[np.asarray(solution.policy)]  # [T, S, A]
    assert abs(gym_ref.evaluate(model, pi_t, steps)[0] - success) < 1e-10
    # Its time-0 action alone, used as a stationary policy, cannot beat the optimum.
    time0 = float(lakejax.evaluate_policy(env, solution.policy[0]).success)
    assert time0 <= success + 1e-12


@pytest.mark.parametrize("env_id,steps,expected", KNOWN_OPTIMA)
def test_optimal_success_known_values_float32(env_id, steps, expected):
  solution = lakejax.optimal_success(lakejax.make(env_id))
  assert solution.success.dtype == jnp.float32
  assert abs(float(solution.success) - expected) < 1e-5


def test_best_stationary_policy_4x4():
  with enable_x64():
    env = lakejax.make()
    vi = lakejax.value_iteration(env, gamma=0.999)
    assert float(vi.residual) < 1e-10
    value = float(lakejax.evaluate_policy(env, vi.policy).success)
    assert round(value, 6) == 0.740165, value
    assert value < float(lakejax.optimal_success(env).success)
    # Locally optimal among stationary policies: no change of one state's action helps.
    live = np.flatnonzero(~np.asarray(lakejax.transitions(env).terminal))
    base = np.asarray(vi.policy)
    deviations = []
    for s in live:
      for a in range(4):
        if a != base[s]:
          policy = base.copy()
          policy[s] = a
          deviations.append(policy)
    values = jax.jit(jax.vmap(lakejax.evaluate_policy, in_axes=(None, 0)))(
        env, jnp.asarray(np.stack(deviations))).success
    assert float(values.max()) <= value + 1e-12
    assert float(values.min()) < value - 1e-3  # the deviations do change something


def test_hand_solved_corridor():
  # "SG": RIGHT reaches G w.p. 1/3 per step, its perpendiculars (UP, DOWN) bump and stay.
  with enable_x64():
    env = lakejax.make(desc=["SG"], max_episode_steps=5, reward_schedule=(3.0, 0.0, -1.0))
    q = 2.0 / 3.0
    solution = lakejax.optimal_success(env)
    np.testing.assert_allclose(solution.success, 1 - q**5, rtol=1e-12)
    assert set(np.asarray(solution.policy[:, 0]).tolist()) <= {1, 2, 3}  # never LEFT
    result = lakejax.evaluate_policy(env, jnp.array([2, 0]))
    np.testing.assert_allclose(result.success, 1 - q**5, rtol=1e-12)
    np.testing.assert_allclose(result.expected_length, sum(q**t for t in range(5)), rtol=1e-12)
    # Each step that stays on S pays -1 (S counts as frozen), the landing on G pays 3.
    expected_return = 3 * (1 - q**5) - sum(q**t * q for t in range(5))
    np.testing.assert_allclose(result.expected_return, expected_return, rtol=1e-12)
    left = lakejax.evaluate_policy(env, jnp.array([0, 0]))
    np.testing.assert_allclose(left.success, 0.0, atol=1e-15)
    np.testing.assert_allclose(left.expected_length, 5.0, rtol=1e-12)


EVAL_CASES = {
    "4x4": dict(desc=list(maps.MAPS["4x4"]), success_rate=1.0 / 3.0, max_episode_steps=100),
    "multi_s": dict(desc=["SFFS", "FHFH", "SFFH", "HFFG"], success_rate=0.6, max_episode_steps=12),
    "rect": dict(desc=["SFHFG", "FSFFH", "GFHFS"], success_rate=0.8, max_episode_steps=30),
}


@pytest.mark.parametrize("case", sorted(EVAL_CASES))
@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_evaluate_policy_equals_reference(gym_ref, case, dtype):
  kwargs = dict(EVAL_CASES[case], reward_schedule=(2.5, -3.0, 0.5))
  steps = kwargs.pop("max_episode_steps")
  model = gym_ref.model_of(gym.make("FrozenLake-v1", **kwargs))
  num_states = model.probs.shape[0]
  rng = np.random.default_rng(len(case))
  stochastic = rng.dirichlet(np.ones(4) * 0.7, size=num_states)
  deterministic = rng.integers(0, 4, size=num_states)
  tol = 1e-10 if dtype == "float64" else 2e-5
  with precision(dtype):
    env = lakejax.make(**kwargs, max_episode_steps=steps)
    for policy, pi in ((stochastic, stochastic), (deterministic, np.eye(4)[deterministic])):
      result = jax.jit(lakejax.evaluate_policy)(env, jnp.asarray(policy))
      success, ret, length = gym_ref.evaluate(model, pi, steps)
      np.testing.assert_allclose(result.success, success, atol=tol, rtol=0)
      np.testing.assert_allclose(result.expected_return, ret, atol=tol * 10, rtol=tol)
      np.testing.assert_allclose(result.expected_length, length, atol=tol * 10, rtol=tol)
    # The optimum on these maps too.
    ref_success, _ = gym_ref.optimal_success(model, steps)
    np.testing.assert_allclose(lakejax.optimal_success(env).success, ref_success, atol=tol)


def _monte_carlo(env, pi, key, num_episodes):
  """Per-episode (success, return, length) of `num_episodes` rollouts of `pi: [S, A]`."""
  goal = env.tiles.reshape(-1) == maps.GOAL
  log_pi = jnp.log(pi)

  def episode(key):
    reset_key, steps_key = jax.random.split(key)
    _, state = lakejax.reset(reset_key, env)

    def body(carry, key_t):
      state, done, success, ret, length = carry
      action_key, step_key = jax.random.split(key_t)
      action = jax.random.categorical(action_key, log_pi[state.pos])
      _, state, reward, terminated, truncated = lakejax.step(step_key, state, action, env)
      live = ~done
      success = success | (live & terminated & goal[state.pos])
      ret = ret + jnp.where(live, reward, 0.0)
      length = length + live.astype(jnp.int32)
      return (state, done | terminated | truncated, success, ret, length), None

    init = (state, jnp.array(False), jnp.array(False), jnp.float32(0.0), jnp.int32(0))
    keys = jax.random.split(steps_key, env.max_episode_steps)
    (_, done, success, ret, length), _ = jax.lax.scan(body, init, keys)
    return done, success, ret, length

  return jax.jit(jax.vmap(episode))(jax.random.split(key, num_episodes))


@pytest.mark.slow  # 50,000 simulated episodes per case
@pytest.mark.parametrize("case,policy_kind,num_episodes", [
    ("4x4", "uniform", 50_000),
    ("multi_s", "dirichlet", 50_000),
    ("rect", "dirichlet", 50_000),
])
def test_evaluate_policy_equals_monte_carlo(case, policy_kind, num_episodes):
  kwargs = dict(EVAL_CASES[case], reward_schedule=(2.5, -3.0, 0.5))
  env = lakejax.make(**kwargs)
  if policy_kind == "uniform":
    pi = jnp.full((env.num_states, 4), 0.25)
  else:
    pi = jnp.asarray(np.random.default_rng(7).dirichlet(np.ones(4), size=env.num_states),
                     jnp.float32)
  exact = lakejax.evaluate_policy(env, pi)
  done, success, ret, length = _monte_carlo(env, pi, jax.random.PRNGKey(11), num_episodes)
  assert bool(done.all())  # every episode ended within the limit
  for name, sample, value in (("success", success, exact.success),
                              ("return", ret, exact.expected_return),
                              ("length", length, exact.expected_length)):
    sample = np.asarray(sample, np.float64)
    se = sample.std(ddof=1) / np.sqrt(num_episodes)
    assert se > 0, name
    assert abs(sample.mean() - float(value)) <= NUM_SE * se, (name, sample.mean(), float(value), se)


@pytest.mark.slow  # one batched program and four separate evaluations
def test_jit_vmap_over_envs_matches_separate_calls():
  rates = (0.1, 1.0 / 3.0, 0.75, 1.0)
  schedules = ((1.0, 0.0, 0.0), (1.0, -1.0, -0.01), (2.5, -3.0, 0.5), (1.0, 0.0, 0.0))
  envs = [lakejax.make(success_rate=r, reward_schedule=s) for r, s in zip(rates, schedules)]
  batch = jax.tree.map(lambda *x: jnp.stack(x), *envs)
  policies = jnp.asarray(np.random.default_rng(0).integers(0, 4, size=(len(envs), 16)))
  optimum = jax.jit(jax.vmap(lakejax.optimal_success))(batch)
  evaluation = jax.jit(jax.vmap(lakejax.evaluate_policy))(batch, policies)
  vi = jax.jit(jax.vmap(lakejax.value_iteration, in_axes=(0, None)))(batch, 0.95)
  chex.assert_shape(optimum.policy, (len(envs), 100, 16))
  for i, env in enumerate(envs):
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], optimum), lakejax.optimal_success(env),
                                atol=1e-6)
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], evaluation),
                                lakejax.evaluate_policy(env, policies[i]), atol=1e-5)
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], vi.values),
                                lakejax.value_iteration(env, 0.95).values, atol=1e-5)
  # Different parameters give different answers (the batch is not collapsed).
  assert len(set(np.round(np.asarray(optimum.success), 6).tolist())) == len(envs)
  np.testing.assert_allclose(optimum.success[-1], 1.0)  # never slips: 4x4 is solvable surely


def test_value_iteration_equals_reference(gym_ref):
  schedule = (2.5, -3.0, 0.5)
  env = lakejax.make(reward_schedule=schedule, success_rate=0.5)
  model = gym_ref.model_of(gym.make("FrozenLake-v1", reward_schedule=schedule, success_rate=0.5))
  gamma = 0.9
  v = np.zeros(16)
  r = np.einsum("sat,sat->sa", model.probs, np.nan_to_num(model.rewards))
  for _ in range(500):
    q = r + gamma * model.probs @ (v * ~model.terminal)
    q[model.terminal] = 0.0
    v = q.max(axis=1)
  result = lakejax.value_iteration(env, gamma)
  np.testing.assert_allclose(result.values, v, atol=1e-4)
  np.testing.assert_allclose(result.q_values, q, atol=1e-4)


@pytest.mark.parametrize("gamma", [1.0, -0.1, 1.5, float("nan")])
def test_value_iteration_bad_gamma(gamma):
  with pytest.raises(ValueError, match="gamma"):
    lakejax.value_iteration(lakejax.make(), gamma)


# ----------------------------------------------------------------------------------------------
# The per-outcome model and the time-indexed optimum.

CHANCE_DESCS = {
    "4x4": maps.MAPS["4x4"],
    "8x8": maps.MAPS["8x8"],
    "multi_s": ("SFFS", "FHFH", "SFFH", "HFFG"),
    "rect_2g": ("SFHFG", "FSFFH", "GFHFS"),
    "one_row": ("SFHG",),
}
CHANCE_RATES = (0.0, 0.25, 1.0 / 3.0, 0.9, 1.0)
_chance_model = jax.jit(solve.chance_model)


def _summed_over_outcomes(model: solve.ChanceModel, num_states: int):
  """`(probs [S, A, S'], rewards [S, A, S'])` from the outcomes: probabilities added per landing,
  the reward of any outcome with that landing (NaN where none lands)."""
  probs = np.zeros(model.prob.shape[:2] + (num_states,), np.asarray(model.prob).dtype)
  rewards = np.full(probs.shape, np.nan)
  next_state, prob, reward = (np.asarray(x) for x in (model.next_state, model.prob, model.reward))
  for s in range(probs.shape[0]):
    for a in range(probs.shape[1]):
      for c in range(solve.NUM_OUTCOMES):
        probs[s, a, next_state[s, a, c]] += prob[s, a, c]
        rewards[s, a, next_state[s, a, c]] = reward[s, a, c]
  return probs, rewards


def _assert_chance_model_equals_gymnasium(env, gym_env):
  model = _chance_model(env)
  num_states = env.num_states
  chex.assert_shape([model.next_state, model.prob, model.reward, model.terminal],
                    (num_states, 4, 3))
  assert model.next_state.dtype == jnp.int32 and model.terminal.dtype == jnp.bool_
  # On the host from here: indexing a device array element by element below would dispatch (and
  # compile, once per map shape) a slice per element.
  model = jax.tree.map(np.asarray, model)
  # Summed over outcomes: lakejax.transitions bit for bit.
  exact = lakejax.transitions(env)
  probs, rewards = _summed_over_outcomes(model, num_states)
  np.testing.assert_array_equal(probs, np.asarray(exact.probs))
  landed = ~np.isnan(rewards)
  np.testing.assert_array_equal(rewards[landed], np.asarray(exact.rewards)[landed])
  # Per outcome, element by element against gymnasium's lists: three entries in the order
  # (a - 1) % 4, a, (a + 1) % 4 on a slippery lake; one entry (index 1 here) otherwise.
  u = gym_env.unwrapped
  flat = u.desc.ravel()
  for s in range(num_states):
    for a in range(4):
      listed = u.P[s][a]
      got = [(float(model.prob[s, a, c]), int(model.next_state[s, a, c]),
              float(model.reward[s, a, c]), bool(model.terminal[s, a, c])) for c in range(3)]
      if len(listed) == 3:
        indices = range(3)
      else:
        assert len(listed) == 1
        indices = [1]
        for c in (0, 2):  # the padding outcomes: probability 0
          assert got[c][0] == 0.0, (s, a, c, got)
          if flat[s] in b"GH":  # gymnasium's self-loop, repeated
            assert got[c][1:] == (s, 0.0, True), (s, a, c, got)
      for c, (p, s_next, r, done) in zip(indices, listed):
        assert abs(got[c][0] - p) < 1e-6, (s, a, c, got, listed)
        assert got[c][1:] == (s_next, pytest.approx(r, abs=1e-6), done), (s, a, c, got, listed)


@pytest.mark.parametrize("desc_name", sorted(CHANCE_DESCS))
@pytest.mark.parametrize("is_slippery", [True, False])
@pytest.mark.parametrize("success_rate", CHANCE_RATES)
def test_chance_model_equals_transitions_and_gymnasium(desc_name, is_slippery, success_rate):
  kwargs = dict(desc=list(CHANCE_DESCS[desc_name]), is_slippery=is_slippery,
                success_rate=success_rate, reward_schedule=(2.5, -3.0, 0.5))
  _assert_chance_model_equals_gymnasium(lakejax.make(**kwargs),
                                        gym.make("FrozenLake-v1", **kwargs))


@pytest.mark.parametrize("seed", range(8))
def test_chance_model_random_maps(seed):
  rng = np.random.default_rng(100 + seed)
  size = int(rng.integers(2, 9))
  desc = gym_frozen_lake.generate_random_map(size=size, p=float(rng.uniform(0.6, 0.95)), seed=seed)
  kwargs = dict(desc=desc, is_slippery=bool(seed % 4 != 0), success_rate=float(rng.uniform()),
                reward_schedule=tuple(float(x) for x in rng.normal(size=3)))
  _assert_chance_model_equals_gymnasium(lakejax.make(**kwargs),
                                        gym.make("FrozenLake-v1", **kwargs))


def test_chance_model_vmaps_over_envs():
  envs = [lakejax.make(success_rate=r, is_slippery=r < 1.0) for r in (0.1, 1.0 / 3.0, 1.0)]
  batch = jax.tree.map(lambda *x: jnp.stack(x), *envs)
  out = jax.jit(jax.vmap(solve.chance_model))(batch)
  chex.assert_shape(out.prob, (3, 16, 4, 3))
  for i, env in enumerate(envs):
    chex.assert_trees_all_equal(jax.tree.map(lambda x: x[i], out), solve.chance_model(env))
  # Non-slippery: (0, 1, 0) everywhere.
  np.testing.assert_array_equal(out.prob[2], np.broadcast_to([0.0, 1.0, 0.0], (16, 4, 3)))


def _numpy_time_indexed_optimum(model, horizon):
  """`(values [T + 1, S], q [T, S, A])` by backward induction on gymnasium's dense P."""
  goal_now = model.probs @ model.goal.astype(float)
  live = (~model.terminal).astype(float)
  values = np.zeros((horizon + 1, model.probs.shape[0]))
  q_values = np.zeros((horizon,) + model.probs.shape[:2])
  for t in range(horizon - 1, -1, -1):
    q = goal_now + model.probs @ (live * values[t + 1])
    q[model.terminal] = 0.0
    q_values[t] = q
    values[t] = q.max(axis=1)
  return values, q_values


@pytest.mark.parametrize("kwargs", [
    {"env_id": "FrozenLake-v1"},
    {"env_id": "FrozenLake8x8-v1"},
    {"env_id": "FrozenLake-v1", "success_rate": 0.8, "max_episode_steps": 9},
    {"env_id": "FrozenLake-v1", "desc": ["SFHFG", "FSFFH", "GFHFS"], "max_episode_steps": 6},
])
def test_time_indexed_values_equal_numpy_backward_induction(gym_ref, kwargs):
  kwargs = dict(kwargs)
  env_id = kwargs.pop("env_id")
  with enable_x64():
    env = lakejax.make(env_id, **kwargs)
    solution = jax.tree.map(np.asarray, jax.jit(lakejax.optimal_success)(env))
  assert solution.values.dtype == np.float64
  horizon = env.max_episode_steps
  chex.assert_shape(solution.values, (horizon + 1, env.num_states))
  chex.assert_shape(solution.q_values, (horizon, env.num_states, 4))
  gym_kwargs = {k: v for k, v in kwargs.items() if k != "max_episode_steps"}
  model = gym_ref.model_of(gym.make(env_id, **gym_kwargs))
  values, q_values = _numpy_time_indexed_optimum(model, horizon)
  np.testing.assert_allclose(solution.values, values, atol=1e-12, rtol=0)
  np.testing.assert_allclose(solution.q_values, q_values, atol=1e-12, rtol=0)
  # The existing fields are the t = 0 slice and the argmax of each slice.
  np.testing.assert_array_equal(solution.values[0], solution.success_by_state)
  np.testing.assert_array_equal(solution.values[horizon], 0.0)
  np.testing.assert_array_equal(solution.policy, np.argmax(solution.q_values, axis=-1))
  np.testing.assert_array_equal(solution.values[:-1], np.max(solution.q_values, axis=-1))
  # Not constant in t (the time limit matters): a state far from the goal loses value.
  if horizon < 50:
    assert float(solution.values[horizon - 1].max()) < float(solution.values[0].max())


def test_time_indexed_values_float32_default():
  solution = lakejax.optimal_success(lakejax.make())
  assert solution.values.dtype == jnp.float32
  np.testing.assert_array_equal(solution.values[0], solution.success_by_state)
