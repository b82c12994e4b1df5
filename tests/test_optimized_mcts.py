"""lakejax.agents.optimized_mcts: UCT selection, the path backup, NaN safety, agreement with an
independent gymnasium loop, and the exact-DP ceiling. (vmap over c: tests/test_agents_shared.py.)"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers.stats import assert_agree
from helpers.stats import assert_close_in_se
from helpers.stats import binomial_se
from lakejax import plain_loops as reference_loops
from lakejax.agents import uct
from lakejax.agents.optimized_mcts import optimized_mcts

# Under pytest-xdist the file's tests share one worker, so the module fixture `runs` (200 seeds x
# 2000 episodes of each variant, and their reference loops) is computed once.
pytestmark = pytest.mark.xdist_group("test_optimized_mcts")
NUM_DRAWS = 4000  # selections per frequency check



# Optimized MCTS keeps cumulative returns `Q`; the shared UCT module reads means `Q / N`.
def uct_scores(q_s, n_s, c):
  return uct.uct_scores(q_s / jnp.maximum(n_s, 1).astype(jnp.float32), n_s, c)


def select_action(bits, q_s, n_s, c):
  return uct.select_action(bits, q_s / jnp.maximum(n_s, 1).astype(jnp.float32), n_s, c)


_select = jax.jit(jax.vmap(select_action, in_axes=(0, None, None, None)))


def draw_actions(q_s, n_s, c, seed=0):
  bits = jax.random.bits(jax.random.PRNGKey(seed), (NUM_DRAWS,), jnp.uint32)
  return np.asarray(_select(bits, jnp.asarray(q_s, jnp.float32), jnp.asarray(n_s, jnp.int32),
                            jnp.float32(c)))


def assert_uniform_over(actions, allowed, num_actions=4):
  """Only `allowed` actions occur, each with frequency 1/len(allowed) within `stats.Z`
  binomial standard errors."""
  counts = np.bincount(actions, minlength=num_actions)
  others = [a for a in range(num_actions) if a not in allowed]
  assert counts[others].sum() == 0, counts
  p = 1.0 / len(allowed)
  assert_close_in_se(counts[list(allowed)] / len(actions), p, binomial_se(p, len(actions)),
                     f"frequencies {counts}")


# ----------------------------------------------------------------------------------------------
# UCT selection on hand-made tables.


@pytest.mark.parametrize("c", [0.0, 1.4])
def test_untried_actions_first_uniformly(c):
  # Actions 1 and 3 are untried; the tried ones have high means and must never be chosen.
  assert_uniform_over(draw_actions([3.0, 0.0, 2.0, 0.0], [3, 0, 2, 0], c), {1, 3})
  assert_uniform_over(draw_actions([0.0, 0.0, 0.0, 0.0], [0, 0, 0, 0], c), {0, 1, 2, 3})
  # One untried action with a zero table entry beats tried actions of mean 1.
  assert_uniform_over(draw_actions([5.0, 5.0, 5.0, 0.0], [5, 5, 5, 0], c), {3})


def test_uct_scores_match_hand_computation():
  # Q = [1, 2, 0, 2], N = [2, 4, 1, 3], N(s) = 10:
  # UCT(a) = Q/N + c sqrt(ln 10 / N), ln 10 = 2.302585.
  q_s, n_s = [1.0, 2.0, 0.0, 2.0], [2, 4, 1, 3]
  hand = {
      1.4: ([2.0021762, 1.5621990, 2.1243980, 1.8931884], 2),  # exploration picks a=2
      0.5: ([1.0364915, 0.8793568, 0.7587136, 1.1047101], 3),
      0.0: ([0.5, 0.5, 0.0, 2.0 / 3.0], 3),  # pure greedy on Q/N
  }
  for c, (values, best) in hand.items():
    scores = uct_scores(jnp.asarray(q_s), jnp.asarray(n_s, jnp.int32), jnp.float32(c))
    np.testing.assert_allclose(scores, values, rtol=1e-6)
    np.testing.assert_array_equal(draw_actions(q_s, n_s, c), best)


def test_c_zero_is_greedy_with_random_ties():
  # Q/N = [0.5, 0.5, 0.5, 0]: c = 0 picks uniformly among the first three, never action 3
  # (which has the fewest visits and would win any exploration bonus).
  assert_uniform_over(draw_actions([1.0, 2.0, 1.0, 0.0], [2, 4, 2, 1], 0.0), {0, 1, 2})


def test_exact_ties_with_exploration_are_random():
  # Actions 0 and 1 have equal Q and N, so equal UCT, above actions 2 (lower mean) and 3 (more
  # visits, smaller bonus).
  assert_uniform_over(draw_actions([1.0, 1.0, 0.0, 3.0], [2, 2, 2, 6], 1.4), {0, 1})


def test_no_nan_or_inf():
  cases = [([0.0] * 4, [0] * 4), ([1.0, 0.0, 0.0, 0.0], [1, 0, 0, 0]),
           ([0.0] * 4, [1] * 4), ([1e7, 0.0, 5.0, 1.0], [10_000_000, 1, 7, 3])]
  for q_s, n_s in cases:
    for c in (0.0, 1.4, 100.0):
      scores = uct_scores(jnp.asarray(q_s), jnp.asarray(n_s, jnp.int32), jnp.float32(c))
      assert np.isfinite(np.asarray(scores)).all(), (q_s, n_s, c)
      assert_uniform_over(draw_actions(q_s, n_s, c), reference_choices(q_s, n_s, c))


def reference_choices(q_s, n_s, c):
  """The actions UCT may pick, in float64 NumPy: the untried ones if any, else the maxima of
  `Q/N + c sqrt(ln N(s) / N)`."""
  q_s, n_s = np.asarray(q_s, np.float64), np.asarray(n_s, np.float64)
  if (n_s == 0).any():
    return set(np.flatnonzero(n_s == 0).tolist())
  scores = q_s / n_s + c * np.sqrt(np.log(n_s.sum()) / n_s)
  return set(np.flatnonzero(scores == scores.max()).tolist())


def test_greedy_policy_over_tried_actions():
  agent = optimized_mcts()
  state = agent.init(jax.random.PRNGKey(0), lakejax.make())
  q = np.zeros((16, 4), np.float32)
  n = np.zeros((16, 4), np.int32)
  q[0], n[0] = [1, 0, 0, 3], [2, 0, 0, 10]  # means 0.5, -, -, 0.3: action 0
  q[1], n[1] = [0, 0, -1, 0], [0, 0, 4, 0]  # only action 2 tried, negative mean: still 2
  q[2], n[2] = [1, 1, 0, 0], [2, 2, 0, 0]  # tie: lowest index
  # Row 3 onwards: nothing tried -> action 0.
  policy = agent.greedy_policy(state.replace(q=jnp.asarray(q), n=jnp.asarray(n)))
  chex.assert_shape(policy, (16,))
  assert policy.dtype == jnp.int32
  np.testing.assert_array_equal(policy, [0, 2, 0] + [0] * 13)


# ----------------------------------------------------------------------------------------------
# The path backup, on hand-made episodes of a deterministic lake.

ROUTE = {0: 2, 1: 2, 2: 1, 6: 1, 10: 1, 14: 2}  # right, right, down, down, down, right -> goal


def route_tables(first_row=None):
  """N = 1 everywhere; Q = 1 on the route's actions, else 0: c = 0 follows the route."""
  n = np.ones((16, 4), np.int32)
  q = np.zeros((16, 4), np.float32)
  for s, a in ROUTE.items():
    q[s, a] = 1.0
  if first_row is not None:
    q[0] = first_row
  return q, n


def run_episode(agent, env, q0, n0, seed, first_visit=False):
  """Steps one episode from hand-made tables. Returns (final state, positions before each step)."""
  state = agent.init(jax.random.PRNGKey(seed), env)
  state = state.replace(q=jnp.asarray(q0), n=jnp.asarray(n0))
  assert int(state.env_state.pos) == 0
  update = jax.jit(agent.update)
  positions = []
  for t in range(env.max_episode_steps):
    positions.append(int(state.env_state.pos))
    state = update(state, jax.random.fold_in(jax.random.PRNGKey(seed), t))
    if bool(state.stats.done):
      return state, positions
    # Nothing is backed up before the episode ends.
    np.testing.assert_array_equal(state.q, q0)
    np.testing.assert_array_equal(state.n, n0)
    if first_visit:
      assert int(state.episode_counts.max()) == 1
    else:
      assert int(state.episode_counts.sum()) == t + 1
  raise AssertionError("the episode did not end within the time limit")


def assert_after_episode(state, q_expected, n_expected, episode_return, length):
  np.testing.assert_allclose(state.q, q_expected, rtol=1e-6, atol=1e-6)
  np.testing.assert_array_equal(state.n, n_expected)
  np.testing.assert_array_equal(state.episode_counts, 0)
  assert int(state.stats.episodes) == 1
  assert int(state.stats.last_length) == length
  np.testing.assert_allclose(float(state.stats.last_return), episode_return, rtol=1e-6)
  assert int(state.env_state.pos) == 0 and int(state.env_state.time) == 0  # reset


def test_backup_of_a_successful_episode():
  env = lakejax.make(is_slippery=False)
  q0, n0 = route_tables()
  state, positions = run_episode(optimized_mcts(c=0.0), env, q0, n0, seed=0)
  assert positions == [0, 1, 2, 6, 10, 14]
  q, n = q0.copy(), n0.copy()
  for s, a in ROUTE.items():
    q[s, a] += 1.0
    n[s, a] += 1
  assert_after_episode(state, q, n, episode_return=1.0, length=6)
  assert bool(state.stats.last_success)


@pytest.mark.parametrize("first_visit", [False, True])
def test_backup_with_repeated_pairs(first_visit):
  # At state 0, left (into the wall: stays) and right tie, so the episode repeats (0, left) a
  # random number k of times before following the route. Every step on F/S earns -0.01.
  env = lakejax.make(is_slippery=False, reward_schedule=(1.0, 0.0, -0.01))
  q0, n0 = route_tables(first_row=[1.0, 0.0, 1.0, 0.0])
  agent = optimized_mcts(c=0.0, first_visit=first_visit)
  for seed in range(20):
    state, positions = run_episode(agent, env, q0, n0, seed, first_visit)
    k = len(positions) - len(ROUTE)
    if k >= 2:
      break
  else:
    raise AssertionError("no seed repeated (0, left) twice")
  assert positions == [0] * (k + 1) + [1, 2, 6, 10, 14]
  episode_return = 1.0 - 0.01 * (k + len(ROUTE) - 1)
  repeats = 1 if first_visit else k
  q, n = q0.copy(), n0.copy()
  for s, a in ROUTE.items():
    q[s, a] += episode_return
    n[s, a] += 1
  q[0, 0] += repeats * episode_return
  n[0, 0] += repeats
  assert_after_episode(state, q, n, episode_return, length=k + len(ROUTE))


def test_backup_of_a_truncated_episode():
  # Left at state 0 forever: truncated at the time limit, return 100 * -0.01 = -1.
  env = lakejax.make(is_slippery=False, reward_schedule=(1.0, 0.0, -0.01))
  q0, n0 = route_tables(first_row=[1.0, 0.0, 0.0, 0.0])
  state, positions = run_episode(optimized_mcts(c=0.0), env, q0, n0, seed=0)
  assert positions == [0] * 100
  q, n = q0.copy(), n0.copy()
  q[0, 0] += 100 * -1.0
  n[0, 0] += 100
  assert_after_episode(state, q, n, episode_return=-1.0, length=100)
  assert not bool(state.stats.last_success)


def test_backup_of_a_hole_episode():
  # Down then right: 0 -> 4 -> 5 (a hole, reward -1).
  env = lakejax.make(is_slippery=False, reward_schedule=(1.0, -1.0, 0.0))
  q0, n0 = route_tables(first_row=[0.0, 1.0, 0.0, 0.0])
  q0[4] = [0.0, 0.0, 1.0, 0.0]
  state, positions = run_episode(optimized_mcts(c=0.0), env, q0, n0, seed=0)
  assert positions == [0, 4]
  q, n = q0.copy(), n0.copy()
  q[0, 1] -= 1.0
  q[4, 2] -= 1.0
  n[0, 1] += 1
  n[4, 2] += 1
  assert_after_episode(state, q, n, episode_return=-1.0, length=2)


# ----------------------------------------------------------------------------------------------
# Hyperparameters.


@pytest.mark.parametrize("c", [-0.1, float("nan"), float("inf"), [1.0, 2.0], "big", True, 1j,
                               None])
def test_bad_c_raises(c):
  with pytest.raises(ValueError, match="c must be"):
    optimized_mcts(c=c)


def test_bad_first_visit_raises():
  with pytest.raises(ValueError, match="first_visit"):
    optimized_mcts(first_visit=1)


# ----------------------------------------------------------------------------------------------
# Against an independent gymnasium loop, and against exact DP.

NUM_EPISODES = 2000
FINAL = NUM_EPISODES // 5  # the final-success window: last 20% of episodes
LOG_EVERY = 100
NUM_JAX_SEEDS = 200


NUM_REF_SEEDS = {False: 30, True: 20}


def _exact_greedy_success(env, tables):
  """Exact success of the greedy policy of each reference `(Q, N)`: the best mean Q/N over the
  tried actions, ties to the lowest action, action 0 where nothing was tried (as the agent's
  `greedy_policy`, written again here in NumPy)."""
  policies = []
  for q, n in tables:
    mean = np.where(n > 0, q / np.maximum(n, 1), -np.inf)
    policies.append(mean.argmax(axis=1))
  policies = jnp.asarray(np.stack(policies), jnp.int32)
  return np.asarray(jax.vmap(lambda p: lakejax.evaluate_policy(env, p).success)(policies))


@pytest.fixture(scope="module")
def runs():
  """Both variants, JAX and reference, run once per module: `runs(first_visit)`."""
  cache = {}

  def get(first_visit):
    if first_visit not in cache:
      keys = jax.random.split(jax.random.PRNGKey(11), NUM_JAX_SEEDS)
      result = lakejax.train(optimized_mcts(c=1.4, first_visit=first_visit), lakejax.make(),
                             keys, NUM_EPISODES, log_every=LOG_EVERY,
                             eval_every=NUM_EPISODES // 4)
      ref = [reference_loops.optimized_mcts_numpy(NUM_EPISODES, seed, c=1.4,
                                                  first_visit=first_visit)
             for seed in range(NUM_REF_SEEDS[first_visit])]
      cache[first_visit] = {
          "jax_final": np.asarray(result.success)[:, -FINAL // LOG_EVERY:].mean(axis=1),
          "jax_length": np.asarray(result.episode_length).mean(axis=1),
          "greedy": np.asarray(result.greedy_success),
          "ref_final": np.array([r.success[-FINAL:].mean() for r in ref]),
          "ref_length": np.array([r.length.mean() for r in ref]),
          "ref_greedy": _exact_greedy_success(lakejax.make(), [(r.q, r.n) for r in ref]),
      }
    return cache[first_visit]

  return get


@pytest.mark.slow  # the `runs` fixture: 2 x 200 seeds x 2000 episodes, 50 reference loops
@pytest.mark.parametrize("first_visit", [False, True])
def test_agrees_with_gymnasium_loop(runs, first_visit):
  r = runs(first_visit)
  assert_agree(r["jax_final"], r["ref_final"], "final success")
  assert_agree(r["jax_length"], r["ref_length"], "mean episode length")


@pytest.mark.slow
def test_agreement_test_has_power(runs):
  # Every-visit and first-visit backups are different algorithms; the comparison must tell them
  # apart (else it could not catch a bug of that size).
  every, first = runs(False), runs(True)
  for what in ("final", "length"):
    with pytest.raises(AssertionError):
      assert_agree(every[f"jax_{what}"], first[f"ref_{what}"], what)


@pytest.mark.slow
@pytest.mark.parametrize("first_visit", [False, True])
def test_greedy_agrees_with_gymnasium_loop(runs, first_visit):
  # The exact success of each seed's final greedy policy, the reference's taken from its own
  # tables: a greedy policy read from wrong tables, or the wrong way, fails this. (That no greedy
  # policy beats the optimum holds for every policy, so it would test no agent.)
  r = runs(first_visit)
  assert np.isfinite(r["greedy"]).all()
  assert_agree(r["greedy"][:, -1], r["ref_greedy"], "final greedy success")


@pytest.mark.slow
def test_runs_on_8x8():
  # The larger map (64 states, 200 steps), checked exactly: every real step is backed up once
  # (N sums to the seed's steps, also the mean episode length times the episodes), the tables
  # reach beyond the 4x4 board's 16 states, and the greedy success logged at the end is that of
  # the final tables' greedy policy read again in NumPy. (After 500 episodes the greedy success
  # itself, 0.0075 on these seeds, is 2.5 standard errors above a random policy's 0.0019: a bound
  # at `stats.Z` would need several times the episodes.)
  env = lakejax.make("FrozenLake8x8-v1")
  num_episodes = 500
  keys = jax.random.split(jax.random.PRNGKey(12), 16)
  result = lakejax.train(optimized_mcts(), env, keys, num_episodes, log_every=100)
  greedy = np.asarray(result.greedy_success)
  assert np.isfinite(greedy).all()
  q, n = np.asarray(result.agent_state.q), np.asarray(result.agent_state.n)
  chex.assert_shape(n, (16, 64, 4))
  steps = np.asarray(result.env_steps)
  np.testing.assert_array_equal(n.sum(axis=(1, 2)), steps)
  np.testing.assert_allclose(np.asarray(result.episode_length).mean(axis=1) * num_episodes, steps,
                             rtol=1e-5)
  assert (n[:, 16:].sum(axis=(1, 2)) > 0).all()
  np.testing.assert_allclose(greedy[:, -1], _exact_greedy_success(env, zip(q, n)), atol=1e-6)
