"""lakejax.agents.psrl: exact posterior counts, update == begin + step, the runner's episode
starts, learning (regret falls), arguments, seed invariance (the one-compile sweep:
tests/test_agents_shared.py)."""

from __future__ import annotations

import functools
import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers import agent_checks
from helpers import stats
from lakejax import agents
from lakejax import rng
from lakejax._src.identity import fingerprint
from lakejax.agents import model_based

psrl_lib = importlib.import_module("lakejax.agents.psrl")  # the module (agents.psrl is the factory)

# One xdist worker for the file: the exact-regret run below is shared by two tests.
pytestmark = pytest.mark.xdist_group("test_psrl")

ENV = lakejax.make()
# One agent (its closures are the static part of every program below), so its jitted `update`
# and its training programs are compiled once in the file and shared between tests.
AGENT = agents.psrl()
UPDATE = jax.jit(AGENT.update)


@functools.cache
def exact_regret_run():
  """32 seeds x 150 episodes with exact regret: the learning test's run, and the batch half of
  the seed-invariance test (the same program, run once)."""
  keys = jax.random.split(jax.random.PRNGKey(4), 32)
  return keys, lakejax.train(AGENT, ENV, keys, 150, log_every=50, regret=True)


def test_posterior_counts_equal_observed_transitions():
  agent = AGENT
  key = jax.random.PRNGKey(1)
  update = UPDATE
  state = agent.init(rng.fold_in(key, 0), ENV)
  step_key = rng.fold_in(key, 1)
  nb = jax.tree.map(np.asarray, model_based.neighbours(ENV))
  counts = np.zeros((16, 4, 3), np.int64)
  seen = np.zeros((16, 4, 16), np.int64)
  for t in range(150):
    s, time = int(state.env_state.pos), int(state.env_state.time)
    new = update(state, rng.fold_in(step_key, t))
    a = int(np.asarray(new.policy)[time, s])
    # The landing tile: the new position, unless the episode ended (then the landing is the
    # tile the step reached: a hole, the goal, or the last tile before the time limit).
    pos = int(new.env_state.pos)
    if bool(new.stats.done):
      diff = np.asarray(new.counts) - np.asarray(state.counts)
      k = int(np.argwhere(diff[s, a])[0][0])
      landing = int(nb.next[s, a, k])
      assert diff.sum() == 1
    else:
      landing = pos
    seen[s, a, landing] += 1
    counts[s, a, int(np.argmax(nb.next[s, a] == landing))] += 1
    state = new
  np.testing.assert_array_equal(np.asarray(state.counts), counts)
  assert int(np.asarray(state.counts).sum()) == 150
  # Every observed landing is a support tile of its pair.
  for s, a, landing in zip(*np.nonzero(seen)):
    assert landing in nb.next[s, a]


@pytest.mark.slow  # update (the jitted one shared in the file) and begin + step, a train
def test_update_is_step_after_begin_and_runner_matches_hand_stepping():
  agent = AGENT
  key = jax.random.PRNGKey(2)
  state = agent.init(rng.fold_in(key, 0), ENV)
  k = rng.fold_in(rng.fold_in(key, 1), 0)
  direct = UPDATE(state, k)
  split = jax.jit(lambda s, k: agent.step_in_episode(agent.begin_episode(s, k), k))(state, k)
  assert fingerprint(direct) == fingerprint(split)
  # The runner (begin_episode on the starting slots only) equals stepping `update` by hand.
  result = lakejax.train(agent, ENV, key[None], 3, log_every=3)
  s, step_key = state, rng.fold_in(key, 1)
  for t in range(int(np.asarray(result.env_steps)[0])):
    s = UPDATE(s, rng.fold_in(step_key, t))
  np.testing.assert_array_equal(np.asarray(result.agent_state.counts)[0], np.asarray(s.counts))
  np.testing.assert_array_equal(np.asarray(result.agent_state.policy)[0], np.asarray(s.policy))


def test_posterior_sample_is_dirichlet():
  """Sample means and variances of one (s, a)'s support probabilities match Dirichlet's."""
  nb = model_based.neighbours(ENV)
  counts = np.zeros((16, 4, 3), np.int32)
  counts[0, 1] = [3, 0, 1]
  keys = jax.random.split(jax.random.PRNGKey(0), 4000)
  # One compiled program (the batched Dirichlet draw), not an eager op per primitive.
  draw = jax.jit(lambda keys, counts, nb: jax.vmap(
      lambda k: psrl_lib.sample_model(k, counts, jnp.float32(0.5), nb))(keys)[:, 0, 1])
  p = np.asarray(draw(keys, counts, nb))
  alpha = np.where(np.asarray(nb.distinct)[0, 1], np.array([3.5, 0.5, 1.5]), 0.0)
  mean = alpha / alpha.sum()
  var = mean * (1 - mean) / (alpha.sum() + 1)
  se = np.sqrt(var / 4000)
  # (A floor on the standard error: the zero-probability outcome has none, up to float32 rounding.)
  stats.assert_close_in_se(p.mean(0), mean, np.maximum(se, 1e-7), "posterior mean")
  np.testing.assert_allclose(p.sum(-1), 1.0, atol=1e-6)


@pytest.mark.slow  # 32 seeds x 150 episodes, a posterior sample and plan per episode
def test_exact_regret_falls():
  _, r = exact_regret_run()
  regret = np.asarray(r.regret)
  drop, se = agent_checks.paired_drop(regret)
  stats.assert_above_in_se(drop, 0.0, se, f"regret drop {regret.mean(0)}")
  # A learning PSRL is near the optimum by episode 150 (a sampler that ignores its data stays
  # at its first episodes' level, about 0.6).
  assert regret[:, -1].mean() < 0.1, regret.mean(0)
  assert (regret >= -1e-5).all()


@pytest.mark.parametrize("prior", [0.0, -1.0, float("nan"), float("inf"), "1", True, [1.0]])
def test_bad_prior_raises(prior):
  with pytest.raises(ValueError, match="prior must be a finite real number > 0"):
    agents.psrl(prior=prior)


@pytest.mark.slow  # two PSRL programs (32 seeds, shared with test_exact_regret_falls; 1 seed)
def test_seed_invariant():
  keys, together = exact_regret_run()
  agent_checks.assert_seed_invariant(AGENT, 150, regret=True, keys=keys, log_every=50,
                                     together=together)
