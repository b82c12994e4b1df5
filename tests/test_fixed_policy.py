"""lakejax.agents.fixed_policy: a stationary policy and its time-indexed copy act alike, bit for
bit; its episodes succeed as often as DP says; bad shapes are refused."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers.stats import assert_close_in_se
from helpers.stats import mean_se
from lakejax import agents

ENV = lakejax.make("FrozenLake-v1", max_episode_steps=20)


def test_stationary_and_time_indexed_copies_act_alike_and_score_what_dp_says():
  pi = jnp.asarray(np.random.default_rng(0).dirichlet(np.ones(4), ENV.num_states), jnp.float32)
  keys = jax.random.split(jax.random.PRNGKey(0), 512)
  runs = [lakejax.train(agents.fixed_policy(p), ENV, keys, 20, log_every=20)
          for p in (pi, jnp.broadcast_to(pi, (20,) + pi.shape))]
  np.testing.assert_array_equal(np.asarray(runs[0].success), np.asarray(runs[1].success))
  mean, se = mean_se(np.asarray(runs[0].success))
  assert_close_in_se(mean, float(lakejax.evaluate_policy(ENV, pi).success), se, "success")


@pytest.mark.parametrize("shape", [(16,), (16, 3), (2, 3, 16, 4)])
def test_bad_shapes_are_refused(shape):
  with pytest.raises(ValueError, match="probs must be"):
    agents.fixed_policy(jnp.ones(shape) / 4)
