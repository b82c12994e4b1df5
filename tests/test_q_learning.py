"""lakejax.agents.q_learning: epsilon schedule and exploration, the TD update (bootstrap cut on
termination only), agreement with an independent gymnasium loop, exact DP."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import lakejax
from helpers.stats import Z
from helpers.stats import assert_agree
from helpers.stats import binomial_se
from lakejax import plain_loops as reference_loops
from lakejax.agents import default_epsilon_schedule
from lakejax.agents import q_learning

BEST_STATIONARY_4X4 = 0.740165  # best stationary policy, 4x4 slippery, 100 steps (exact DP)


# ----------------------------------------------------------------------------------------------
# Epsilon.


def test_default_schedule_values():
  schedule = default_epsilon_schedule(1000)
  for episode, eps in [(0, 1.0), (250, 0.505), (500, 0.01), (750, 0.01), (1000, 0.01),
                       (10**6, 0.01)]:
    np.testing.assert_allclose(float(schedule(episode)), eps, rtol=1e-6, err_msg=str(episode))
  # The same line as the reference loop's, at every episode.
  episodes = np.arange(1001)
  np.testing.assert_allclose(np.asarray(jax.vmap(schedule)(episodes)),
                             [reference_loops.linear_epsilon(k, 1000) for k in episodes],
                             rtol=1e-6, atol=1e-7)
  # A one-episode run starts at 1.0 and is at 0.01 from the next episode on.
  one = default_epsilon_schedule(1)
  np.testing.assert_allclose([float(one(0)), float(one(1))], [1.0, 0.01], rtol=1e-6)


def test_constant_epsilon_is_a_param():
  state = q_learning(epsilon=0.3).init(jax.random.PRNGKey(0), lakejax.make())
  np.testing.assert_allclose(float(state.params.epsilon), 0.3, rtol=1e-7)


NUM_DRAWS = 20_000


def taken_actions(agent, episodes=0, q_row0=(0.2, 0.2, 1.0, 0.2)):
  """Actions of `NUM_DRAWS` independent updates from state 0, read off the Q entry that changed.

  Every other row is 0.5, and state 0's neighbours (1, 4) are frozen, so each update changes
  exactly one entry of row 0 (its target is 0.99 * 0.5 or 0.99 * 1.0, never its old value).
  """
  state = agent.init(jax.random.PRNGKey(0), lakejax.make())
  q = jnp.full((16, 4), 0.5).at[0].set(jnp.asarray(q_row0))
  state = state.replace(q=q, stats=state.stats.replace(episodes=jnp.int32(episodes)))
  assert int(state.env_state.pos) == 0
  keys = jax.random.split(jax.random.PRNGKey(1), NUM_DRAWS)
  new_q = jax.jit(jax.vmap(agent.update, in_axes=(None, 0)))(state, keys).q
  changed = np.asarray(new_q[:, 0] != q[0])
  np.testing.assert_array_equal(changed.sum(axis=1), 1)
  return changed.argmax(axis=1)


def assert_frequencies(actions, probs):
  freq = np.bincount(actions, minlength=4) / len(actions)
  probs = np.asarray(probs)
  se = binomial_se(probs, len(actions))
  assert (np.abs(freq - probs) <= Z * se).all(), (freq, probs)


@pytest.mark.parametrize("agent_kwargs,episodes,eps", [
    (dict(num_episodes=1000), 0, 1.0),
    (dict(num_episodes=1000), 250, 0.505),
    (dict(num_episodes=1000), 600, 0.01),
    (dict(epsilon=0.2), 0, 0.2),
    (dict(epsilon=0.2), 777, 0.2),  # a constant ignores the episode count
    (dict(epsilon=0.0), 0, 0.0),
    (dict(epsilon=lambda k: jnp.where(k < 10, 0.7, 0.3)), 12, 0.3),  # any callable schedule
])
def test_exploration_frequency_matches_epsilon(agent_kwargs, episodes, eps):
  # Greedy is action 2; with probability eps a uniform action (which may also be 2).
  actions = taken_actions(q_learning(**agent_kwargs), episodes)
  assert_frequencies(actions, [eps / 4, eps / 4, 1 - 3 * eps / 4, eps / 4])


def test_greedy_ties_are_random():
  actions = taken_actions(q_learning(epsilon=0.0), q_row0=(0.3, 0.3, 0.0, 0.3))
  assert_frequencies(actions, [1 / 3, 1 / 3, 0.0, 1 / 3])


# ----------------------------------------------------------------------------------------------
# The TD update on a deterministic lake: bootstrap on truncation, not on termination.


def one_greedy_step(pos, time, q_rows, reward_schedule=(1.0, 0.0, 0.0), alpha=0.5, gamma=0.9):
  env = lakejax.make(is_slippery=False, reward_schedule=reward_schedule)
  agent = q_learning(alpha=alpha, gamma=gamma, epsilon=0.0)
  state = agent.init(jax.random.PRNGKey(0), env)
  q = np.zeros((16, 4), np.float32)
  for s, row in q_rows.items():
    q[s] = row
  state = state.replace(q=jnp.asarray(q),
                        env_state=state.env_state.replace(pos=jnp.int32(pos), time=jnp.int32(time)))
  return q, jax.jit(agent.update)(state, jax.random.PRNGKey(3))


def test_truncation_still_bootstraps():
  # Right from 0 lands on 1 (frozen) at the time limit: truncated, target 0 + 0.9 * max Q(1).
  q, state = one_greedy_step(0, 99, {0: [0, 0, 1, 0], 1: [0.3, 0.7, 0.1, 0.2]})
  assert bool(state.stats.done) and int(state.stats.last_length) == 100
  expected = q.copy()
  expected[0, 2] = 1.0 + 0.5 * (0.9 * 0.7 - 1.0)
  np.testing.assert_allclose(state.q, expected, rtol=1e-6)
  assert int(state.env_state.pos) == 0 and int(state.env_state.time) == 0


@pytest.mark.parametrize("pos,time,reward", [(4, 3, -1.0), (14, 5, 1.0), (14, 99, 1.0)])
def test_termination_cuts_bootstrap(pos, time, reward):
  # Right from 4 lands in the hole 5 (reward -1); right from 14 on the goal 15 (reward 1), also
  # on the last allowed step. The (artificial) values of the terminal rows must not leak in.
  q, state = one_greedy_step(pos, time, {pos: [0, 0, 0.25, 0], 5: [9.0] * 4, 15: [9.0] * 4},
                             reward_schedule=(1.0, -1.0, 0.0))
  assert bool(state.stats.done)
  assert bool(state.stats.last_success) == (reward > 0)
  expected = q.copy()
  expected[pos, 2] = 0.25 + 0.5 * (reward - 0.25)
  np.testing.assert_allclose(state.q, expected, rtol=1e-6)


# ----------------------------------------------------------------------------------------------
# Hyperparameters.


@pytest.mark.parametrize("kwargs,field", [
    (dict(alpha=0.0), "alpha"), (dict(alpha=1.5), "alpha"), (dict(alpha=float("nan")), "alpha"),
    (dict(gamma=-0.1), "gamma"), (dict(gamma=1.01), "gamma"), (dict(epsilon=1.5), "epsilon"),
    (dict(epsilon=-0.2), "epsilon"),
])
def test_bad_hyperparameters_raise(kwargs, field):
  with pytest.raises(ValueError, match=field):
    q_learning(**kwargs)


# ----------------------------------------------------------------------------------------------
# Against an independent gymnasium loop, and against exact DP.

NUM_EPISODES = 2000
FINAL = NUM_EPISODES // 5  # last 20% of episodes (epsilon is 0.01 there)
LOG_EVERY = 100


@pytest.mark.slow  # 200 seeds x 2000 episodes, 25 reference loops
def test_agrees_with_gymnasium_loop():
  env = lakejax.make()
  keys = jax.random.split(jax.random.PRNGKey(11), 200)
  result = lakejax.train(q_learning(alpha=0.1, gamma=0.99, num_episodes=NUM_EPISODES), env,
                         keys, NUM_EPISODES, log_every=LOG_EVERY, eval_every=NUM_EPISODES // 4)
  ref = [reference_loops.q_learning_numpy(NUM_EPISODES, seed, alpha=0.1, gamma=0.99)
         for seed in range(25)]
  assert_agree(np.asarray(result.success)[:, -FINAL // LOG_EVERY:].mean(axis=1),
               [r.success[-FINAL:].mean() for r in ref], "final success")
  assert_agree(np.asarray(result.episode_length).mean(axis=1), [r.length.mean() for r in ref],
               "mean episode length")
  # The exact success of each seed's final greedy policy (argmax Q, ties to the lowest action,
  # as `greedy_policy`), scored by the same DP for both: the reference's policies come from its
  # own Q tables. A greedy policy taken from a wrong table, or the wrong way, fails this.
  ref_policies = jnp.asarray(np.stack([r.q.argmax(axis=1) for r in ref]), jnp.int32)
  ref_greedy = jax.vmap(lambda p: lakejax.evaluate_policy(env, p).success)(ref_policies)
  assert_agree(np.asarray(result.greedy_success)[:, -1], np.asarray(ref_greedy),
               "final greedy success")


@pytest.mark.slow  # 64 seeds x 10,000 episodes
def test_greedy_policy_approaches_best_stationary_policy():
  # With alpha = 0.05, gamma = 0.99 (whose optimal greedy policy is a best stationary policy,
  # by value iteration) and the default schedule over 10,000 episodes, most seeds end on a best
  # stationary policy. Constant alpha keeps Q fluctuating, so a seed may sit on a near-best
  # policy at the end; a wrong action in the closest near-tied state (2) costs 0.0104. Required:
  # at least half of the seeds exactly at the best stationary value, the mean less than that one
  # wrong action (0.01) below it, and improvement over the run. (No greedy policy, of any
  # agent, can beat the optimum, so that is not checked here: it would test no agent.)
  env = lakejax.make()
  np.testing.assert_allclose(
      float(lakejax.evaluate_policy(env, lakejax.value_iteration(env, gamma=0.99).policy).success),
      BEST_STATIONARY_4X4, atol=1e-5)
  num_episodes = 10_000
  keys = jax.random.split(jax.random.PRNGKey(21), 64)
  result = lakejax.train(q_learning(alpha=0.05, gamma=0.99, num_episodes=num_episodes), env,
                         keys, num_episodes, log_every=500, eval_every=2500)
  greedy = np.asarray(result.greedy_success)
  final = greedy[:, -1]
  print(f"final greedy success: mean {final.mean():.5f}, min {final.min():.5f}, at best "
        f"{(final >= BEST_STATIONARY_4X4 - 1e-4).mean():.2f}; by checkpoint {greedy.mean(0)}")
  assert (final >= BEST_STATIONARY_4X4 - 1e-4).mean() >= 0.5
  assert final.mean() >= BEST_STATIONARY_4X4 - 0.01
  assert final.mean() > greedy[:, 0].mean()  # it improves with episodes


# ----------------------------------------------------------------------------------------------
# The default epsilon decay follows the run it is trained in.


@pytest.mark.slow  # three 8-seed x 2000-episode programs
def test_default_decay_follows_the_run():
  """`q_learning()` trained for 2,000 episodes decays over 1,000 of them, exactly as an agent
  built for 2,000 episodes, and not over the 100,000 of some other run."""
  env = lakejax.make()
  keys = jax.random.split(jax.random.PRNGKey(0), 8)
  follows = lakejax.train(q_learning(), env, keys, 2000, log_every=100)
  built = lakejax.train(q_learning(num_episodes=2000), env, keys, 2000, log_every=100)
  for a, b in zip(jax.tree.leaves(follows), jax.tree.leaves(built)):
    np.testing.assert_array_equal(a, b)
  # The old silent default: a decay laid over 100,000 episodes still explores at 0.98 here.
  stale = lakejax.train(q_learning(epsilon=optax.linear_schedule(1.0, 0.01, 50_000)), env, keys,
                        2000, log_every=100)
  final = lambda r: np.asarray(r.success)[:, -5:].mean()
  assert final(follows) > final(stale) + 0.2, (final(follows), final(stale))


def test_a_decay_built_for_another_run_length_is_refused_before_compiling():
  env = lakejax.make()
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  with pytest.raises(ValueError, match="laid over num_episodes=100000, but the run has 2000"):
    lakejax.train(q_learning(num_episodes=100_000), env, keys, 2000)
  with pytest.raises(ValueError, match="laid over num_episodes=100000, but the run has 2000"):
    lakejax.run_experiment(q_learning(num_episodes=100_000), env, keys, 2000, progress=False)
  with pytest.raises(ValueError, match="leave num_episodes=None"):
    q_learning(epsilon=0.1, num_episodes=10)


def test_stepping_the_unbound_default_by_hand_says_how_to_bind_it():
  agent = q_learning()
  state = agent.init(jax.random.PRNGKey(0), lakejax.make())
  with pytest.raises(ValueError, match="follows the run"):
    agent.update(state, jax.random.PRNGKey(1))
  bound = lakejax.agents.for_run(agent, 500)
  assert bound is lakejax.agents.for_run(agent, 500)  # cached: jit sees one agent per length
  bound.update(state, jax.random.PRNGKey(1))
