"""lakejax.env against gymnasium's FrozenLake-v1: exact model, time limits, sampling, bad input."""

from __future__ import annotations

import chex
import gymnasium as gym
import hypothesis
import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from gymnasium.envs.toy_text import frozen_lake as gym_frozen_lake

import lakejax
from lakejax import env as env_lib
from lakejax import maps

SUCCESS_RATES = (0.0, 0.25, 1.0 / 3.0, 0.5, 0.9, 1.0)
REWARD_SCHEDULES = ((1.0, 0.0, 0.0), (1.0, -1.0, -0.01), (2.5, -3.0, 0.5))
# Named maps, maps with several S tiles (one not square, one with two goals).
DESCS = {
    "4x4": maps.MAPS["4x4"],
    "8x8": maps.MAPS["8x8"],
    "multi_s": ("SFFS", "FHFH", "SFFH", "HFFG"),
    "rect_2g": ("SFHFG", "FSFFH", "GFHFS"),
}
SIGNIFICANCE = 1e-3  # chi-square tests fail below this p-value
HYPOTHESIS = hypothesis.settings(max_examples=50, deadline=None)

_transitions = jax.jit(lakejax.transitions)


def assert_same_model(env, gym_env, model_of):
  """lakejax.transitions(env) equals gymnasium's P (summed duplicates) and start distribution."""
  ref = model_of(gym_env)
  model = _transitions(env)
  chex.assert_shape(model.probs, ref.probs.shape)
  np.testing.assert_allclose(model.probs, ref.probs, atol=1e-6, rtol=0)
  np.testing.assert_allclose(np.asarray(model.probs).sum(-1), 1.0, atol=1e-6)
  # Rewards per landing wherever gymnasium lists an outcome (also of probability 0).
  np.testing.assert_allclose(np.asarray(model.rewards)[ref.listed], ref.rewards[ref.listed],
                             atol=1e-6, rtol=0)
  # gymnasium's terminated flag of an outcome is whether its landing tile is terminal.
  landing_terminal = np.broadcast_to(np.asarray(model.terminal)[None, None, :], ref.done.shape)
  np.testing.assert_array_equal(landing_terminal[ref.listed], ref.done[ref.listed])
  np.testing.assert_array_equal(model.terminal, ref.terminal)
  np.testing.assert_array_equal(model.goal, ref.goal)
  np.testing.assert_allclose(model.start, ref.start, atol=1e-7, rtol=0)


# ----------------------------------------------------------------------------------------------
# The exact model.


@pytest.mark.parametrize("desc_name", sorted(DESCS))
@pytest.mark.parametrize("is_slippery", [True, False])
@pytest.mark.parametrize("success_rate", SUCCESS_RATES)
def test_transitions_equal_gymnasium(gym_ref, desc_name, is_slippery, success_rate):
  desc = list(DESCS[desc_name])
  for schedule in REWARD_SCHEDULES:
    kwargs = dict(desc=desc, is_slippery=is_slippery, success_rate=success_rate,
                  reward_schedule=schedule)
    assert_same_model(lakejax.make(**kwargs), gym.make("FrozenLake-v1", **kwargs),
                      gym_ref.model_of)


@pytest.mark.parametrize("seed", range(24))
def test_transitions_equal_gymnasium_random_maps(gym_ref, seed):
  rng = np.random.default_rng(seed)
  size = int(rng.integers(2, 9))
  desc = gym_frozen_lake.generate_random_map(
      size=size, p=float(rng.uniform(0.6, 0.95)), seed=seed)
  kwargs = dict(desc=desc, is_slippery=bool(seed % 4 != 0),
                success_rate=float(rng.choice(SUCCESS_RATES + (rng.uniform(),))),
                reward_schedule=tuple(float(x) for x in rng.normal(size=3)))
  assert_same_model(lakejax.make(**kwargs), gym.make("FrozenLake-v1", **kwargs),
                    gym_ref.model_of)


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "FrozenLake8x8-v1"])
def test_transitions_equal_gymnasium_default_ids(gym_ref, env_id):
  env = lakejax.make(env_id)
  gym_env = gym.make(env_id)
  assert env.num_states == gym_env.observation_space.n
  assert env.num_actions == gym_env.action_space.n
  assert_same_model(env, gym_env, gym_ref.model_of)


def test_transitions_vmap_over_success_rates(gym_ref):
  rates = (0.1, 1.0 / 3.0, 0.8)
  envs = [lakejax.make(success_rate=r, reward_schedule=(1.0, -1.0, 0.1)) for r in rates]
  batch = jax.tree.map(lambda *x: jnp.stack(x), *envs)
  probs = jax.jit(jax.vmap(lakejax.transitions))(batch).probs
  chex.assert_shape(probs, (3, 16, 4, 16))
  for i, rate in enumerate(rates):
    ref = gym_ref.model_of(gym.make("FrozenLake-v1", success_rate=rate))
    np.testing.assert_allclose(probs[i], ref.probs, atol=1e-6, rtol=0)


# ----------------------------------------------------------------------------------------------
# Time limits and terminated/truncated semantics.


@pytest.mark.parametrize("env_id,kwargs,expected", [
    ("FrozenLake-v1", {}, 100),
    ("FrozenLake-v1", {"map_name": "8x8"}, 100),  # gymnasium keeps 100 steps here
    ("FrozenLake8x8-v1", {}, 200),
    ("FrozenLake8x8-v1", {"map_name": "4x4"}, 200),
    ("FrozenLake-v1", {"max_episode_steps": 7}, 7),
    ("FrozenLake8x8-v1", {"desc": ["SFFG"], "max_episode_steps": 3}, 3),
])
def test_time_limits_and_maps_match_gymnasium(env_id, kwargs, expected):
  env = lakejax.make(env_id, **kwargs)
  gym_env = gym.make(env_id, **kwargs)
  assert gym_env.spec.max_episode_steps == expected
  assert env.max_episode_steps == expected
  assert lakejax.to_desc(env) == [row.tobytes().decode() for row in gym_env.unwrapped.desc]


def _run_deterministic(env, state, actions):
  step = jax.jit(lakejax.step)
  key = jax.random.PRNGKey(0)
  out = []
  for a in actions:
    obs, state, reward, terminated, truncated = step(key, state, a, env)
    out.append((int(obs), float(reward), bool(terminated), bool(truncated)))
  return out, state


def test_terminating_exactly_at_limit_reports_terminated_only():
  # 4x4 path S(0) down 4, down 8, right 9, down 13, right 14, right 15 = G: six steps.
  path = [1, 1, 2, 1, 2, 2]
  env = lakejax.make(is_slippery=False, max_episode_steps=6)
  _, state = lakejax.reset(jax.random.PRNGKey(0), env)
  out, state = _run_deterministic(env, state, path)
  assert [o[0] for o in out] == [4, 8, 9, 13, 14, 15]
  assert out[-1] == (15, 1.0, True, False)
  assert all(not t and not tr for _, _, t, tr in out[:-1])
  assert int(state.time) == 6
  # gymnasium's TimeLimit flags both on that step.
  gym_env = gym.make("FrozenLake-v1", is_slippery=False, max_episode_steps=6)
  gym_env.reset(seed=0)
  for a in path:
    _, reward, terminated, truncated, _ = gym_env.step(a)
  assert (reward, terminated, truncated) == (1.0, True, True)


def test_truncated_at_limit_when_not_terminated():
  env = lakejax.make(is_slippery=False, max_episode_steps=5)
  _, state = lakejax.reset(jax.random.PRNGKey(0), env)
  out, state = _run_deterministic(env, state, [0] * 5)  # bump into the left wall
  assert [o[3] for o in out] == [False] * 4 + [True]
  assert not any(o[2] for o in out)
  assert [o[0] for o in out] == [0] * 5
  assert int(state.time) == 5


@pytest.mark.parametrize("desc,limit,seed", [
    (maps.MAPS["4x4"], 8, 0),
    (maps.MAPS["8x8"], 20, 1),
    (("SFG", "HFF"), 2, 2),  # terminates exactly at the limit sometimes
    (("SFFS", "FHFF", "SFFF", "FFHG"), 7, 3),  # several S tiles
])
def test_trajectories_match_gymnasium_deterministic(desc, limit, seed):
  env = lakejax.make(desc=list(desc), is_slippery=False, max_episode_steps=limit)
  gym_env = gym.make("FrozenLake-v1", desc=list(desc), is_slippery=False, max_episode_steps=limit)
  step = jax.jit(lakejax.step)
  key = jax.random.PRNGKey(seed)
  rng = np.random.default_rng(seed)
  starts = set(np.flatnonzero(np.asarray(env_lib.start_mask(env))).tolist())
  counts = {"terminated": 0, "truncated": 0, "both_in_gym": 0}
  gym_obs, _ = gym_env.reset(seed=seed)
  # The start draw differs between the two RNGs: start lakejax where gymnasium started.
  assert gym_obs in starts
  state = lakejax.EnvState(pos=jnp.int32(gym_obs), time=jnp.int32(0))
  for action in rng.integers(0, 4, size=400).tolist():
    obs, state, reward, terminated, truncated = step(key, state, action, env)
    g_obs, g_reward, g_terminated, g_truncated, _ = gym_env.step(action)
    assert (int(obs), float(reward), bool(terminated)) == (g_obs, g_reward, g_terminated)
    assert bool(truncated) == (g_truncated and not g_terminated)
    assert not (terminated and truncated)
    counts["terminated"] += bool(terminated)
    counts["truncated"] += bool(truncated)
    counts["both_in_gym"] += g_truncated and g_terminated
    if g_terminated or g_truncated:
      gym_obs, _ = gym_env.reset()
      assert gym_obs in starts
      state = lakejax.EnvState(pos=jnp.int32(gym_obs), time=jnp.int32(0))
  # The run must exercise both ways an episode ends.
  assert counts["terminated"] > 0 and counts["truncated"] > 0
  if seed == 2:
    assert counts["both_in_gym"] > 0


# ----------------------------------------------------------------------------------------------
# Sampling agrees with the model.


def _chi_square_pvalue(counts, probs):
  """p-value of `counts` under `probs`; asserts no count where probability is 0."""
  counts = np.asarray(counts, np.float64)
  probs = np.asarray(probs, np.float64)
  assert counts[probs == 0].sum() == 0, "sampled an outcome of probability 0"
  support = probs > 0
  if support.sum() == 1:
    return 1.0
  expected = counts.sum() * probs[support] / probs[support].sum()
  return scipy.stats.chisquare(counts[support], expected).pvalue


@jax.jit
def _sample_steps(key, pos, action, env):
  keys = jax.random.split(key, 200_000)
  state = lakejax.EnvState(pos=jnp.int32(pos), time=jnp.int32(0))
  obs, _, reward, terminated, _ = jax.vmap(lakejax.step, in_axes=(0, None, None, None))(
      keys, state, action, env)
  return jnp.bincount(obs, length=env.num_states), reward, obs, terminated


@pytest.mark.parametrize("map_name,pos,action,success_rate", [
    ("4x4", 0, 0, 1.0 / 3.0),  # corner: two outcomes bump into walls and merge
    ("4x4", 6, 1, 0.25),
    ("4x4", 14, 2, 0.9),  # into the goal
    ("8x8", 27, 3, 0.5),
    ("8x8", 9, 1, 0.0),  # never the intended direction
    ("8x8", 9, 2, 1.0),  # always the intended direction
])
def test_step_frequencies_match_probs(map_name, pos, action, success_rate):
  env = lakejax.make(map_name=map_name, success_rate=success_rate,
                     reward_schedule=(1.0, -1.0, 0.5))
  key = jax.random.fold_in(jax.random.PRNGKey(0), pos * 4 + action)
  counts, reward, obs, terminated = _sample_steps(key, pos, action, env)
  model = lakejax.transitions(env)
  probs = np.asarray(model.probs[pos, action], np.float64)
  assert _chi_square_pvalue(counts, probs) > SIGNIFICANCE
  # Reward and terminated are those of the landing tile.
  np.testing.assert_allclose(reward, np.asarray(model.rewards[pos, action])[obs])
  np.testing.assert_array_equal(terminated, np.asarray(model.terminal)[obs])


def test_chi_square_has_power():
  # The same sample is rejected against a slightly wrong distribution (so the test can fail).
  env = lakejax.make(success_rate=1.0 / 3.0)
  counts, *_ = _sample_steps(jax.random.PRNGKey(1), 6, 1, env)
  probs = np.asarray(lakejax.transitions(env).probs[6, 1], np.float64)
  wrong = probs.copy()
  support = np.flatnonzero(probs)
  wrong[support[0]] += 0.01
  wrong[support[1]] -= 0.01
  assert _chi_square_pvalue(counts, probs) > SIGNIFICANCE
  assert _chi_square_pvalue(counts, wrong) < SIGNIFICANCE


def test_reset_is_uniform_over_start_tiles():
  env = lakejax.make(desc=["SFFS", "FHFH", "SFFH", "HFFG", "FSFF"])
  keys = jax.random.split(jax.random.PRNGKey(2), 200_000)
  obs, state = jax.jit(jax.vmap(lakejax.reset, in_axes=(0, None)))(keys, env)
  np.testing.assert_array_equal(obs, state.pos)
  np.testing.assert_array_equal(state.time, 0)
  counts = np.bincount(np.asarray(obs), minlength=env.num_states)
  expected = np.asarray(lakejax.transitions(env).start, np.float64)
  np.testing.assert_array_equal(np.flatnonzero(expected), [0, 3, 8, 17])
  assert _chi_square_pvalue(counts, expected) > SIGNIFICANCE


def test_step_auto_reset_resets_on_done():
  env = lakejax.make(desc=["SFFS", "FHFH", "SFFH", "HFFG"], is_slippery=False,
                     reward_schedule=(2.0, -1.0, 0.25), max_episode_steps=10)
  step = jax.jit(jax.vmap(lakejax.step_auto_reset, in_axes=(0, None, None, None)))
  keys = jax.random.split(jax.random.PRNGKey(3), 60_000)
  starts = np.array([0, 3, 8])

  # Into a hole (4 -> 5): terminated, hole reward, then a fresh start.
  state = lakejax.EnvState(pos=jnp.int32(4), time=jnp.int32(3))
  obs, new, reward, terminated, truncated = step(keys, state, 2, env)
  np.testing.assert_array_equal(terminated, True)
  np.testing.assert_array_equal(truncated, False)
  np.testing.assert_allclose(reward, -1.0)
  np.testing.assert_array_equal(obs, new.pos)
  np.testing.assert_array_equal(new.time, 0)
  counts = np.bincount(np.asarray(obs), minlength=16)
  assert _chi_square_pvalue(counts, np.isin(np.arange(16), starts) / 3.0) > SIGNIFICANCE

  # At the time limit: truncated, frozen reward, then a fresh start.
  state = lakejax.EnvState(pos=jnp.int32(6), time=jnp.int32(9))
  obs, new, reward, terminated, truncated = step(keys[:100], state, 1, env)  # 6 -> 10, frozen
  np.testing.assert_array_equal(terminated, False)
  np.testing.assert_array_equal(truncated, True)
  np.testing.assert_allclose(reward, 0.25)
  assert np.isin(np.asarray(obs), starts).all()
  np.testing.assert_array_equal(new.time, 0)

  # Not done: no reset.
  state = lakejax.EnvState(pos=jnp.int32(6), time=jnp.int32(2))
  obs, new, reward, terminated, truncated = step(keys[:100], state, 3, env)  # 6 -> 2
  np.testing.assert_array_equal(obs, 2)
  np.testing.assert_array_equal(new.pos, 2)
  np.testing.assert_allclose(reward, 0.25)
  np.testing.assert_array_equal(new.time, 3)
  np.testing.assert_array_equal(terminated | truncated, False)


# ----------------------------------------------------------------------------------------------
# Bad input. (`lakejax.make`'s argument checks: tests/test_robustness.py.)


def _error_message(fn, *args, **kwargs) -> str:
  with pytest.raises(ValueError) as info:
    fn(*args, **kwargs)
  return str(info.value)


@HYPOTHESIS
@hypothesis.given(action=st.one_of(st.integers(max_value=-1), st.integers(min_value=4)))
def test_out_of_range_action_raises_eagerly(action):
  env = lakejax.make()
  _, state = lakejax.reset(jax.random.PRNGKey(0), env)
  assert "action" in _error_message(lakejax.step, jax.random.PRNGKey(0), state, action, env)
  assert "action" in _error_message(lakejax.step_auto_reset, jax.random.PRNGKey(0), state,
                                    action, env)


@pytest.mark.parametrize("step_fn", [lakejax.step, lakejax.step_auto_reset])
def test_out_of_range_action_in_jit_gives_nan_and_unchanged_state(step_fn):
  env = lakejax.make(max_episode_steps=3)
  state = lakejax.EnvState(pos=jnp.int32(6), time=jnp.int32(2))  # one step from the limit
  step = jax.jit(jax.vmap(step_fn, in_axes=(None, None, 0, None)))
  actions = jnp.array([-1, 4, 1000, 2], jnp.int32)
  obs, new, reward, terminated, truncated = step(jax.random.PRNGKey(0), state, actions, env)
  np.testing.assert_array_equal(np.isnan(reward), [True, True, True, False])
  np.testing.assert_array_equal(obs[:3], 6)
  np.testing.assert_array_equal(new.pos[:3], 6)
  np.testing.assert_array_equal(new.time[:3], 2)
  np.testing.assert_array_equal(terminated[:3] | truncated[:3], False)
  assert bool(terminated[3] | truncated[3])  # the valid action did reach the limit
