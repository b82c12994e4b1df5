"""lakejax.gymnax_env: gymnax's Environment API over lakejax's step (needs lakejax[gymnax])."""

from __future__ import annotations

import chex
import gymnax  # noqa: F401  (in lakejax[test]: an import error here fails, never skips)
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from gymnax.environments import spaces
from gymnax.wrappers import purerl

import lakejax
from lakejax import env as env_lib
from lakejax import gymnax_adapter
from lakejax.rng import random_words


def rollout(environment, params, key, num_envs, num_steps):
  """gymnax-style vmapped random rollout; returns every step's outputs `[T, N]`."""
  reset_key, key = jax.random.split(key)
  _, state = jax.vmap(environment.reset, in_axes=(0, None))(
      jax.random.split(reset_key, num_envs), params)

  def body(state, key_t):
    action_key, step_key = jax.random.split(key_t)
    actions = jax.random.randint(action_key, (num_envs,), 0, 4)
    keys = jax.random.split(step_key, num_envs)
    obs, next_state, reward, terminated, truncated, info = jax.vmap(
        environment.step, in_axes=(0, 0, 0, None))(keys, state, actions, params)
    return next_state, (keys, state, actions, obs, next_state, reward, terminated, truncated,
                        info)

  return jax.lax.scan(body, state, jax.random.split(key, num_steps))[1]


def test_reset_and_step_equal_lakejax_bit_for_bit():
  lake = lakejax.make("FrozenLake-v1", max_episode_steps=8)  # truncations happen too
  environment, params = lakejax.gymnax_env(lake)
  key = jax.random.PRNGKey(0)
  obs, state = environment.reset(key, params)
  ref_obs, ref_state = lakejax.reset(key, lake)
  chex.assert_trees_all_equal((obs, state), (ref_obs, ref_state))
  out = jax.jit(lambda k: rollout(environment, params, k, 64, 200))(key)
  keys, state, actions, obs, next_state, reward, terminated, truncated, info = out
  ref = jax.vmap(jax.vmap(lakejax.step_auto_reset, in_axes=(0, 0, 0, None)),
                 in_axes=(0, 0, 0, None))(keys, state, actions, lake)
  ref_obs, ref_next, ref_reward, ref_terminated, ref_truncated = ref
  chex.assert_trees_all_equal((obs, next_state, reward, terminated),
                              (ref_obs, ref_next, ref_reward, ref_terminated))
  # gymnax (like gymnasium's TimeLimit) also truncates a step that terminates at the limit.
  at_limit = state.time + 1 >= lake.max_episode_steps
  np.testing.assert_array_equal(truncated, ref_truncated | (ref_terminated & at_limit))
  assert np.any(ref_truncated) and np.any(ref_terminated & at_limit)
  np.testing.assert_array_equal(info["terminated"], terminated)
  np.testing.assert_array_equal(info["truncated"], truncated)
  # final_observation is the landing tile before the auto-reset (the first word slips).
  slip_bits = jax.vmap(jax.vmap(lambda k: random_words(k, 2)[0]))(keys)
  landing = jax.vmap(jax.vmap(env_lib.step_from_bits, in_axes=(0, 0, 0, None)),
                     in_axes=(0, 0, 0, None))(slip_bits, state, actions, lake)[0]
  np.testing.assert_array_equal(info["final_observation"], landing)
  assert np.any(landing != obs)
  # prob: the probability of the slip taken, one of gymnasium's values.
  prob = np.asarray(info["prob"])
  assert np.all(np.isclose(prob, 1.0 / 3.0))  # slippery, never from a terminal (auto-reset)


def test_vmap_over_params_matches_each_unbatched_run():
  lakes = [
      lakejax.make("FrozenLake-v1", max_episode_steps=20),
      lakejax.make("FrozenLake-v1", desc=["SFFF", "FFHF", "HFFF", "FFHG"],
                   success_rate=0.8, reward_schedule=(2.0, -1.0, -0.1), max_episode_steps=20),
      lakejax.make("FrozenLake-v1", is_slippery=False, max_episode_steps=20),
  ]
  environment, _ = lakejax.gymnax_env(lakes[0])
  params = [lakejax.gymnax_env(lake)[1] for lake in lakes]
  params = params[:2] + [params[2].replace(max_steps_in_episode=jnp.int32(5))]
  batched = jax.tree.map(lambda *x: jnp.stack(x), *params)
  key = jax.random.PRNGKey(3)
  run = jax.jit(lambda p: rollout(environment, p, key, 16, 50))
  out = jax.vmap(run)(batched)
  for i, p in enumerate(params):
    chex.assert_trees_all_equal(jax.tree.map(lambda x, i=i: x[i], out), run(p))
  # The members really differ: rewards, and the shorter time limit of the third.
  reward, truncated = out[5], out[7]
  assert float(reward[1].min()) == -1.0 and float(reward[0].min()) == 0.0
  assert int(truncated[2].sum()) > int(truncated[0].sum())


def test_api_spaces_and_wrappers():
  environment, params = lakejax.gymnax_env(lakejax.make("FrozenLake8x8-v1"))
  assert environment.num_actions == 4 and environment.name == "lakejax/FrozenLake-v1"
  assert int(params.max_steps_in_episode) == 200
  assert isinstance(environment.action_space(params), spaces.Discrete)
  assert environment.action_space(params).n == 4
  assert environment.observation_space(params).n == 64
  assert environment.state_space(params).spaces["time"].n == 201
  wrapped = purerl.LogWrapper(gymnax_adapter.OneHotObservation(environment))
  assert wrapped.observation_space(params).shape == (64,)
  key = jax.random.PRNGKey(0)
  obs, state = wrapped.reset(key, params)
  chex.assert_shape(obs, (64,))
  assert float(obs.sum()) == 1.0 and int(obs.argmax()) == int(state.env_state.pos)
  obs, state, _, _, _, info = wrapped.step(key, state, 1, params)
  chex.assert_shape(info["final_observation"], (64,))
  assert int(obs.argmax()) == int(state.env_state.pos)
  with pytest.raises(ValueError, match="env must be a lakejax.FrozenLake"):
    lakejax.gymnax_env("FrozenLake-v1")


def make_train(config):
  """PureJaxRL-style: linear Q over one-hot observations, optax SGD, LogWrapper metrics."""
  lake = config["LAKE"]
  environment, env_params = lakejax.gymnax_env(lake)
  environment = purerl.LogWrapper(gymnax_adapter.OneHotObservation(environment))
  num_states = environment.observation_space(env_params).shape[0]
  optimizer = optax.sgd(config["LR"])

  def q_fn(weights, obs):
    return obs @ weights  # [N, S] @ [S, A]

  def train(rng):
    # INIT ENV
    rng, _rng = jax.random.split(rng)
    obs, env_state = jax.vmap(environment.reset, in_axes=(0, None))(
        jax.random.split(_rng, config["NUM_ENVS"]), env_params)
    weights = jnp.zeros((num_states, 4))
    opt_state = optimizer.init(weights)

    # TRAINING LOOP
    def _update_step(runner_state, unused):
      del unused
      weights, opt_state, env_state, obs, rng = runner_state
      rng, _rng = jax.random.split(rng)
      explore_key, random_key, step_key = jax.random.split(_rng, 3)
      q = q_fn(weights, obs)
      greedy = jnp.argmax(q + 1e-6 * jax.random.uniform(random_key, q.shape), axis=-1)
      random_action = jax.random.randint(explore_key, greedy.shape, 0, 4)
      explore = jax.random.uniform(jax.random.fold_in(explore_key, 1), greedy.shape)
      action = jnp.where(explore < config["EPSILON"], random_action, greedy)
      next_obs, env_state, reward, terminated, _, info = jax.vmap(
          environment.step, in_axes=(0, 0, 0, None))(
              jax.random.split(step_key, config["NUM_ENVS"]), env_state, action, env_params)
      bootstrap = q_fn(weights, info["final_observation"]).max(-1)
      target = jax.lax.stop_gradient(reward + config["GAMMA"] * (1.0 - terminated) * bootstrap)

      def loss_fn(weights):
        q_taken = jnp.take_along_axis(q_fn(weights, obs), action[:, None], axis=-1)[:, 0]
        return 0.5 * jnp.sum((target - q_taken) ** 2)

      grads = jax.grad(loss_fn)(weights)
      updates, opt_state = optimizer.update(grads, opt_state)
      weights = optax.apply_updates(weights, updates)
      metric = (info["returned_episode_returns"] * info["returned_episode"]).sum() / jnp.maximum(
          info["returned_episode"].sum(), 1)
      return (weights, opt_state, env_state, next_obs, rng), metric

    runner_state = (weights, opt_state, env_state, obs, rng)
    runner_state, metrics = jax.lax.scan(_update_step, runner_state, None,
                                         config["NUM_UPDATES"])
    return {"runner_state": runner_state, "metrics": metrics}

  return train


@pytest.mark.slow  # 4 seeds x 1500 updates x 32 envs
def test_purejaxrl_style_training_learns(gym_ref):
  config = {"LAKE": lakejax.make("FrozenLake-v1"), "NUM_ENVS": 32, "NUM_UPDATES": 1500,
            "LR": 0.1, "GAMMA": 0.99, "EPSILON": 0.2}
  keys = jax.random.split(jax.random.PRNGKey(0), 4)
  out = jax.jit(jax.vmap(make_train(config)))(keys)
  weights = out["runner_state"][0]  # [seeds, S, A]
  lake = config["LAKE"]
  # Each seed's greedy policy is scored in gymnasium's own FrozenLake-v1 (its `P`, not lakejax's
  # model): a policy learnt in a lake other than that one scores low there. A uniform random
  # policy succeeds 0.015 of the time, the optimum 0.74.
  policies = np.eye(4)[np.argmax(np.asarray(weights), -1)]  # [seeds, S, A]
  model = gym_ref.model_of(gym_ref.make("FrozenLake-v1"))
  success = np.array([gym_ref.evaluate(model, p, 100)[0] for p in policies])
  assert np.all(success > 0.5), success
  # lakejax's exact evaluation of the same policies agrees with gymnasium's model.
  np.testing.assert_allclose(
      jax.vmap(lambda p: lakejax.evaluate_policy(lake, p).success)(jnp.asarray(policies)),
      success, atol=1e-5)
  chex.assert_shape(out["metrics"], (4, config["NUM_UPDATES"]))


def test_docs_gymnax_example_is_checked():
  """The docs' gymnax example runs in tests/test_docs.py, which checks that it prints (3, 16)."""
  import test_docs
  [code] = [b[4] for b in test_docs.BLOCKS if b[2] == "run" and "lakejax.gymnax_env(" in b[4]]
  assert "(3, 16)" in test_docs.expected_per_line(code).values()
