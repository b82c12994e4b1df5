"""Tests of `lakejax.agents.mcts_with_policy`: UCT pieces, lazy backup, honesty, reference loop."""

from __future__ import annotations

import functools
import importlib
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers.stats import assert_above_in_se
from helpers.stats import assert_agree
from helpers.stats import assert_below_in_se
from helpers.stats import assert_close_in_se
from helpers.stats import binomial_se
from lakejax import env as env_lib
from lakejax import plain_loops as reference
from lakejax import rng
from lakejax.agents import base
from lakejax.agents import uct

# The module itself: `lakejax.agents.mcts_with_policy` is the re-exported factory.
mwp = importlib.import_module("lakejax.agents.mcts_with_policy")

OPTIMUM_4X4 = 0.744190  # optimal_success of 4x4 slippery, 100 steps (checked below)
# A working planner's success in its first episode (tables from zero), 200 simulations a move:
# 0.31 on the 64 seeds of the test below, 0.34 on 256 others.
FIRST_EPISODE_SUCCESS = 0.32


def _root(pos, time=0):
  return env_lib.EnvState(pos=jnp.asarray(pos, jnp.int32), time=jnp.asarray(time, jnp.int32))


def _zeros(env):
  shape = (env.num_states, env.num_actions)
  return jnp.zeros(shape, jnp.float32), jnp.zeros(shape, jnp.int32)


# ----------------------------------------------------------------------------------------------
# Harness: real episodes, vmapped over seeds, inside one jit.


def _episode_loop(update_fn, state, num_episodes):
  """Runs `update_fn(state, t)` until `num_episodes` episodes ended: (successes, steps, state)."""

  def cond(carry):
    return carry[0].stats.episodes < num_episodes

  def body(carry):
    st, t, succ = carry
    st = update_fn(st, t)
    return st, t + 1, succ + (st.stats.done & st.stats.last_success).astype(jnp.int32)

  st, t, succ = jax.lax.while_loop(cond, body, (state, jnp.int32(0), jnp.int32(0)))
  return succ, t, st


@functools.lru_cache(maxsize=None)
def _public_runner(num_simulations):
  """`(init_keys [B], step_keys [B], env, persistent, c [B], num_episodes) -> (successes [B],
  steps [B], states)`.

  Through the public API: each seed initialises with its `init_key` and takes its real step `t`
  with `fold_in(step_key, t)`, as the runner does. Everything but `num_simulations` is traced,
  so the tests share one compile per batch size (64 seeds throughout).
  """
  agent = mwp.mcts_with_policy(num_simulations=num_simulations)

  def one(init_key, step_key, env, persistent, c, num_episodes):
    state = agent.init(init_key, env)
    state = state.replace(params=mwp.MCTSWithPolicyParams(c=c, persistent=persistent))
    return _episode_loop(lambda s, t: agent.update(s, jax.random.fold_in(step_key, t)), state,
                         num_episodes)

  return jax.jit(jax.vmap(one, in_axes=(0, 0, None, None, 0, None)))


def _run_public(num_simulations, keys, env, persistent, num_episodes, c=1.4):
  """`_public_runner` with `split(keys[i])` as seed `i`'s (init key, step key)."""
  c = jnp.broadcast_to(jnp.asarray(c, jnp.float32), keys.shape)
  init_keys, step_keys = np.moveaxis(np.asarray(jax.vmap(jax.random.key_data)(
      jax.vmap(jax.random.split)(keys))), 1, 0)
  return _public_runner(num_simulations)(
      jax.random.wrap_key_data(init_keys), jax.random.wrap_key_data(step_keys), env,
      jnp.asarray(persistent), c, jnp.int32(num_episodes))


def _plan_with_slip_words(q_mean, n, c, env, root, key, num_simulations, slip_words):
  """`mwp.plan` with every simulated step's slip word replaced by `slip_words[depth]`.

  The agent's own pieces (`init_plan`, `model_step`, `finish_plan`) on the bits of `mwp.plan`
  (`step_bits(key, g)` for model step g), word 0 (the slip) swapped for the word of the step's
  depth below the root, `slip_words: [T] uint32`. One model step per loop iteration: the
  agent's chunking does not change results. `(q_mean, n)` after the phase.
  """
  raw = rng.raw_key(key)

  def step(p):
    bits = mwp.step_bits(raw, p.steps)
    if slip_words is not None:  # None: `mwp.plan` itself (checked below)
      bits = bits.at[0].set(slip_words[jnp.minimum(p.depth, slip_words.shape[0] - 1)])
    return mwp.model_step(p, bits, c, env, root, num_simulations)

  p = jax.lax.while_loop(lambda p: p.sim < num_simulations, step,
                         mwp.init_plan(q_mean, n, env, root, num_simulations))
  return mwp.finish_plan(p)


@functools.lru_cache(maxsize=None)
def _split_runner(num_simulations):
  """`(keys, env, persistent, cheat, num_episodes) -> (successes, steps)`: the agent's planner
  with the real env's bits and the model's slip bits from explicit streams.

  Real step `k` of a seed uses `bits(fold_in(real_key, k), (3,))` (slip, next start, root tie),
  exactly as a simulated step at depth `d` of the planning before real step `k` uses slip word
  `slip_bits[d]`, shared by all simulations of that move (`_plan_with_slip_words`). With `cheat`,
  `slip_bits[d]` is the real env's own slip word of step `k + d`: the planner sees the future
  slips, which is what a deepcopy of a gymnasium env (copying its `np_random`) amounts to.
  Without, `slip_bits` comes from a key of
  its own: the same sharing across simulations, but independent of the real env (the control).
  """
  agent = mwp.mcts_with_policy(num_simulations=num_simulations)

  def one(key, env, persistent, cheat, num_episodes):
    init_key, real_key, plan_key, slip_key = jax.random.split(key, 4)
    horizon = env.max_episode_steps

    def real_bits(k):
      return jax.random.bits(jax.random.fold_in(real_key, k), (3,), jnp.uint32)

    def update(st, k):
      future = jax.vmap(lambda d: real_bits(k + d)[0])(jnp.arange(horizon))
      own = jax.random.bits(jax.random.fold_in(slip_key, k), (horizon,), jnp.uint32)
      keep = st.params.persistent
      q_mean = jnp.where(keep, st.q_mean, 0.0)
      n = jnp.where(keep, st.n, 0)
      q_mean, n = _plan_with_slip_words(q_mean, n, st.params.c, env, st.env_state,
                                        jax.random.fold_in(plan_key, k), num_simulations,
                                        jnp.where(cheat, future, own))
      bits = real_bits(k)
      action = base.argmax_random_tie(bits[2], n[st.env_state.pos])
      step = base.real_step(env, st.env_state, st.stats, action, bits[:2])
      return st.replace(q_mean=q_mean, n=n, env_state=step.next_env_state, stats=step.stats)

    state = agent.init(init_key, env)
    state = state.replace(params=state.params.replace(persistent=persistent))
    succ, steps, _ = _episode_loop(update, state, num_episodes)
    return succ, steps

  return jax.jit(jax.vmap(one, in_axes=(0, None, None, None, None)))


def _keys(seed, num_seeds):
  return jax.random.split(jax.random.key(seed), num_seeds)


@functools.lru_cache(maxsize=None)
def _batched_plan(num_simulations, sequential=False):
  """`(q_mean, n, c, env, root, keys) -> (q_mean, n, steps)` batched over keys, one compile per
  env shape (the env, tables and root are arguments)."""
  fn = _sequential_plan if sequential else mwp.plan
  return jax.jit(jax.vmap(lambda q, n, c, env, root, key: fn(q, n, c, env, root, key,
                                                             num_simulations),
                          in_axes=(None, None, None, None, None, 0)))


_plan = jax.jit(mwp.plan, static_argnums=(6,))  # unbatched


@functools.lru_cache(maxsize=None)
def _batched_update(num_simulations):
  agent = mwp.mcts_with_policy(num_simulations=num_simulations)
  return agent, jax.jit(jax.vmap(agent.update))


# ----------------------------------------------------------------------------------------------
# Factory and state.


@pytest.mark.parametrize("kwargs, field", [
    ({"c": -0.1}, "c"), ({"c": float("nan")}, "c"), ({"c": float("inf")}, "c"),
    ({"c": [1.0, 2.0]}, "c"), ({"num_simulations": 0}, "num_simulations"),
    ({"num_simulations": 2.5}, "num_simulations"), ({"num_simulations": True}, "num_simulations"),
    ({"c": True}, "c"), ({"c": "1"}, "c"), ({"c": 1j}, "c"),
    ({"persistent": "yes"}, "persistent"), ({"persistent": 1}, "persistent"),
    ({"persistent": None}, "persistent"),
])
def test_factory_rejects_invalid_hyperparameters(kwargs, field):
  with pytest.raises(ValueError, match=f"^{field} "):
    mwp.mcts_with_policy(**kwargs)


def test_state_shapes_and_greedy_policy():
  env = lakejax.make()
  agent, update = _batched_update(8)
  keys = _keys(0, 16)
  state = update(jax.vmap(agent.init, in_axes=(0, None))(keys, env), keys)
  chex.assert_shape([state.q_mean, state.n], (16, 16, 4))
  assert state.n.dtype == jnp.int32 and state.q_mean.dtype == jnp.float32
  chex.assert_trees_all_close(state.q, state.q_mean * state.n)
  state = jax.tree.map(lambda x: np.asarray(x)[0], state)  # on the host: no slicing programs
  policy = agent.greedy_policy(state)
  chex.assert_shape(policy, (16,))
  assert policy.dtype == jnp.int32
  # Most visited action, ties to the lowest index (an unvisited state says 0).
  n = np.zeros((16, 4), np.int32)
  n[3], n[7] = [2, 5, 5, 1], [0, 0, 0, 9]
  policy = agent.greedy_policy(state.replace(n=n))
  assert policy[3] == 1 and policy[7] == 3 and policy[0] == 0


# ----------------------------------------------------------------------------------------------
# UCT pieces.


def test_uct_scores_formula():
  q_mean = jnp.array([0.5, 0.0, 0.25, 1.0])
  n = jnp.array([2, 1, 4, 3], jnp.int32)
  c = jnp.float32(1.4)
  expected = [0.5 + 1.4 * math.sqrt(math.log(10) / 2), 1.4 * math.sqrt(math.log(10) / 1),
              0.25 + 1.4 * math.sqrt(math.log(10) / 4), 1.0 + 1.4 * math.sqrt(math.log(10) / 3)]
  np.testing.assert_allclose(uct.uct_scores(q_mean, n, c), expected, rtol=1e-6)
  # c = 0 is pure greedy; N = 0 stays finite (UCT never chooses among untried actions anyway).
  np.testing.assert_allclose(uct.uct_scores(q_mean, n, jnp.float32(0.0)), q_mean)
  assert np.isfinite(uct.uct_scores(q_mean, jnp.zeros(4, jnp.int32), c)).all()


def test_select_action_untried_first_then_uct_with_random_ties():
  bits = jax.random.bits(jax.random.key(0), (4000,), jnp.uint32)
  select = jax.jit(jax.vmap(lambda q, n, c, b: uct.select_action(b, q, n, c),
                            in_axes=(None, None, None, 0)))
  c = jnp.float32(1.4)
  # Untried actions (1 and 3) first, uniformly, whatever the values of the tried ones.
  actions = np.asarray(select(jnp.array([9.0, 0.0, 9.0, 0.0]), jnp.array([5, 0, 1, 0]), c, bits))
  assert set(np.unique(actions)) == {1, 3}
  assert_close_in_se((actions == 1).mean(), 0.5, binomial_se(0.5, actions.size), "action 1")
  # All tried: the UCT argmax; 0 and 2 tie exactly and split evenly.
  actions = np.asarray(select(jnp.array([1.0, 0.0, 1.0, 0.5]), jnp.array([3, 3, 3, 3]), c, bits))
  assert set(np.unique(actions)) == {0, 2}
  assert_close_in_se((actions == 0).mean(), 0.5, binomial_se(0.5, actions.size), "action 0")
  # The exploration term can win: a rarely tried action with a lower mean.
  actions = np.asarray(select(jnp.array([0.6, 0.5, 0.0, 0.0]), jnp.array([100, 1, 100, 100]),
                              c, bits))
  assert (actions == 1).all()


def test_untried_root_actions_are_expanded_first():
  env = lakejax.make()
  q0, n0 = _zeros(env)
  _, n, _ = _batched_plan(4)(q0, n0, jnp.float32(1.4), env, _root(0), _keys(0, 32))
  # Four simulations from fresh tables try the four root actions once each (a rollout never
  # updates the tables, so the root is the only state a simulation can expand at first).
  np.testing.assert_array_equal(n[:, 0], np.ones((32, 4), np.int32))
  np.testing.assert_array_equal(n.sum(axis=(1, 2)), np.full(32, 4))


# ----------------------------------------------------------------------------------------------
# Backup.


def test_backup_return_to_go_by_hand():
  # 1x3 lake S F G, deterministic; landing on S or F costs 0.1, the goal pays 1.
  env = lakejax.make(desc=["SFG"], is_slippery=False, reward_schedule=(1.0, 0.0, -0.1),
                     max_episode_steps=4)
  right, left = env_lib.RIGHT, env_lib.LEFT
  n = jnp.zeros((3, 4), jnp.int32).at[:2].set(1)
  c = jnp.float32(0.0)  # pure greedy: the tree policy follows the argmax of q_mean
  q_right = jnp.zeros((3, 4)).at[0, right].set(1.0).at[1, right].set(1.0)
  q_mean, n_new, steps = _plan(q_right, n, c, env, _root(0), jax.random.key(0), 1)
  # Path (0, right) -> 1 (reward -0.1), (1, right) -> goal (+1): total 0.9. Return-to-go: 0.9
  # from the first edge, 1.0 from the second.
  assert int(steps) == 2
  assert n_new[0, right] == 2 and n_new[1, right] == 2 and int(n_new.sum()) == 10
  np.testing.assert_allclose(q_mean[0, right], (1.0 + 0.9) / 2, rtol=1e-6)
  np.testing.assert_allclose(q_mean[1, right], (1.0 + 1.0) / 2, rtol=1e-6)
  # Going left from S stays on S: four tree edges (0, left) until the time limit, each backed up
  # with its own return-to-go -0.4, -0.3, -0.2, -0.1.
  q_left = jnp.zeros((3, 4)).at[0, left].set(1.0)
  q_mean, n_new, steps = _plan(q_left, n, c, env, _root(0), jax.random.key(0), 1)
  assert int(steps) == 4 and n_new[0, left] == 5
  np.testing.assert_allclose(q_mean[0, left], (1.0 - 1.0) / 5, atol=1e-6)
  # From elapsed time 2 only two steps remain: edges -0.2, -0.1.
  q_mean, n_new, steps = _plan(q_left, n, c, env, _root(0, 2), jax.random.key(0), 1)
  assert int(steps) == 2 and n_new[0, left] == 3
  np.testing.assert_allclose(q_mean[0, left], (1.0 - 0.3) / 3, rtol=1e-6)


def _sequential_plan(q_mean, n, c, env, root, key, num_simulations):
  """The straightforward planner: record each simulation's path, back it up when it ends.

  Reads the same bits as `mwp.plan` (model step `g` of the phase, counting over all its
  simulations, uses the data of `jax.random.fold_in(key, g)`), so the two must agree exactly.
  """
  horizon = env.max_episode_steps
  stream = jax.vmap(lambda g: jax.random.key_data(jax.random.fold_in(key, g)))(
      jnp.arange(num_simulations * horizon))
  terminal = env_lib.terminal_mask(env)

  def simulation(_, carry):
    q_mean, n, offset = carry

    def cond(c_):
      return ~c_[2]

    def body(c_):
      state, in_tree, _, depth, total, states, actions, prefix, num_tree = c_
      s = state.pos
      bits = stream[offset + depth]
      tree_action = uct.select_action(bits[1], q_mean[s], n[s], c)
      action = jnp.where(in_tree, tree_action, (bits[1] >> 30).astype(jnp.int32))
      _, state_next, reward, term, trunc = env_lib.step_from_bits(bits[0], state, action, env)
      return (state_next, in_tree & (n[s] > 0).all(), term | trunc, depth + 1, total + reward,
              states.at[depth].set(s), actions.at[depth].set(action),
              prefix.at[depth].set(total), num_tree + in_tree.astype(jnp.int32))

    zeros_i = jnp.zeros(horizon, jnp.int32)
    done0 = terminal[root.pos] | (root.time >= horizon)
    out = jax.lax.while_loop(cond, body, (root, jnp.bool_(True), done0, jnp.int32(0),
                                          jnp.float32(0.0), zeros_i, zeros_i,
                                          jnp.zeros(horizon), jnp.int32(0)))
    _, _, _, depth, total, states, actions, prefix, num_tree = out
    valid = jnp.arange(horizon) < num_tree
    d_n = jnp.zeros_like(n).at[states, actions].add(valid.astype(jnp.int32))
    d_prefix = jnp.zeros_like(q_mean).at[states, actions].add(jnp.where(valid, prefix, 0.0))
    new_n = n + d_n
    d_n_f = d_n.astype(jnp.float32)
    q_new = q_mean + (total * d_n_f - d_prefix - d_n_f * q_mean) / jnp.maximum(new_n, 1)
    return jnp.where(d_n > 0, q_new, q_mean), new_n, offset + depth

  return jax.lax.fori_loop(0, num_simulations, simulation, (q_mean, n, jnp.int32(0)))


@pytest.mark.parametrize("env_kwargs, pos, time, warm", [
    ({}, 0, 0, False),
    ({}, 6, 90, True),
    ({"is_slippery": False}, 0, 0, True),
    ({"reward_schedule": (1.0, -1.0, -0.01)}, 4, 0, True),
])
def test_lazy_backup_equals_sequential_planner(env_kwargs, pos, time, warm):
  env = lakejax.make(**env_kwargs)
  q0, n0 = _zeros(env)
  c = jnp.float32(1.4)
  if warm:  # tables from earlier planning elsewhere, as the persistent agent carries them
    q0, n0, _ = _batched_plan(30)(q0, n0, c, env, _root(0), _keys(7, 8))
    q0, n0 = q0[0], n0[0]
  args = (q0, n0, c, env, _root(pos, time), _keys(1, 8))
  lazy = _batched_plan(30)(*args)
  seq = _batched_plan(30, sequential=True)(*args)
  np.testing.assert_array_equal(lazy[1], seq[1])
  np.testing.assert_array_equal(lazy[2], seq[2])
  if "reward_schedule" in env_kwargs:  # per-step rewards: sums in another order
    np.testing.assert_allclose(lazy[0], seq[0], rtol=1e-5, atol=1e-6)
  else:
    np.testing.assert_array_equal(lazy[0], seq[0])
  assert (lazy[1].sum(axis=(1, 2)) >= n0.sum() + 30).all()


# ----------------------------------------------------------------------------------------------
# Time limit, persistence, finiteness.


def test_simulations_stop_at_the_real_time_limit():
  env = lakejax.make()
  q0, n0 = _zeros(env)
  keys = _keys(2, 8)
  plan = lambda t: _batched_plan(30)(q0, n0, jnp.float32(1.4), env, _root(0, t), keys)
  # One step left: every simulation is one tree edge.
  _, n, steps = plan(99)
  np.testing.assert_array_equal(steps, np.full(8, 30))
  np.testing.assert_array_equal(n.sum(axis=(1, 2)), np.full(8, 30))
  # Three steps left: at most 3 model steps per simulation (slips may end them sooner).
  _, n, steps = plan(97)
  assert (steps <= 90).all() and (steps > 30).all()


def test_persistent_false_resets_tables_before_every_move():
  env = lakejax.make()
  keys = _keys(3, 16)
  agent, update = _batched_update(8)  # `persistent` is a leaf: one compile for both
  for persistent in (False, True):
    states = jax.vmap(agent.init, in_axes=(0, None))(keys, env)
    states = states.replace(params=states.params.replace(
        persistent=jnp.full((16,), persistent)))
    # Arbitrary earlier statistics.
    warm = states.replace(n=jnp.full_like(states.n, 3), q_mean=jnp.full_like(states.q_mean, 0.5))
    after_warm = update(warm, keys)
    after_fresh = update(states, keys)
    same = bool(jnp.all(after_warm.n == after_fresh.n) & jnp.all(after_warm.q_mean ==
                                                                 after_fresh.q_mean))
    assert same == (not persistent)
    if not persistent:
      # Only this move's 8 simulations are in the tables.
      root_visits = after_warm.n[jnp.arange(16), warm.env_state.pos].sum(-1)
      assert (root_visits >= 8).all()
      assert (after_warm.n.sum(axis=(1, 2)) <= 8 * env.max_episode_steps).all()
    else:
      assert (after_warm.n.sum(axis=(1, 2)) >= 3 * 64 + 8).all()


def test_tables_stay_finite_and_c_is_a_vmappable_leaf():
  env = lakejax.make()
  keys = jnp.concatenate([_keys(4, 32)] * 2)  # seeds i and i + 32 share a key
  c = jnp.concatenate([jnp.full(32, 1.4), jnp.full(16, 0.0), jnp.full(16, 1.4)])
  succ, steps, states = _run_public(10, keys, env, True, 5, c=c)
  assert np.isfinite(states.q_mean).all() and (states.n >= 0).all()
  assert ((states.q_mean >= 0) & (states.q_mean <= 1)).all()
  assert (states.stats.episodes == 5).all() and (states.model_steps >= 10 * steps).all()
  # Same key and c: identical; same key, c = 0 instead of 1.4: different statistics.
  np.testing.assert_array_equal(states.n[16:32], states.n[48:64])
  differ = [not np.array_equal(states.n[i], states.n[32 + i]) for i in range(16)]
  assert all(differ)


# ----------------------------------------------------------------------------------------------
# Deterministic lake: the planner finds shortest safe paths.


@pytest.mark.parametrize("pos, steps_left, allowed", [
    (10, 2, {env_lib.DOWN}),  # right is a hole; down then right
    (6, 3, {env_lib.DOWN}),  # left and right are holes
    (9, 3, {env_lib.DOWN, env_lib.RIGHT}),
])
def test_deterministic_root_action_is_on_a_shortest_safe_path(pos, steps_left, allowed):
  # With exactly the shortest path's length left, only its first moves can reach the goal in time.
  env = lakejax.make(is_slippery=False)
  q0, n0 = _zeros(env)
  root = _root(pos, env.max_episode_steps - steps_left)
  n = _batched_plan(200)(q0, n0, jnp.float32(1.4), env, root, _keys(5, 32))[1]
  chosen = set(np.unique(np.argmax(n[:, pos], axis=-1)).tolist())
  assert chosen <= allowed


def test_deterministic_lake_is_solved():
  env = lakejax.make(is_slippery=False)
  succ, _, _ = _run_public(10, _keys(6, 64), env, True, 2)
  assert succ.sum() / (64 * 2) >= 0.95


def test_update_plans_and_steps_with_disjoint_halves_of_its_key():
  # `update(state, key)` is exactly: plan with `split(key)[1]`, then the real step (slip, next
  # start, root tie) with the bits of `split(key)[0]`. The halves are independent keys, so no
  # simulation shares a random word with the real env.
  env = lakejax.make()
  agent, update = _batched_update(8)
  keys = _keys(11, 16)
  states = jax.vmap(agent.init, in_axes=(0, None))(keys, env)
  states = update(states, keys)  # non-trivial tables, and a state inside an episode
  step_keys = _keys(12, 16)

  @jax.jit
  @jax.vmap
  def by_hand(state, key):
    real_key, plan_key = jax.random.split(key)
    q_mean, n, steps = mwp.plan(state.q_mean, state.n, state.params.c, env, state.env_state,
                                plan_key, 8)
    bits = jax.random.bits(real_key, (3,), jnp.uint32)
    action = base.argmax_random_tie(bits[2], n[state.env_state.pos])
    step = base.real_step(env, state.env_state, state.stats, action, bits[:2])
    return q_mean, n, state.model_steps + steps, step.next_env_state, step.stats

  expected = by_hand(states, step_keys)
  after = update(states, step_keys)
  chex.assert_trees_all_equal(
      (after.q_mean, after.n, after.model_steps, after.env_state, after.stats), expected)


@functools.lru_cache(maxsize=None)
def _partial_update_moves():
  """`(keys [B], persistent) -> (whole, pieces, calls)`: six moves of `update` and of repeated
  `partial_update` (40 simulations, several chunks per move) from the same states. `persistent`
  is a leaf of the agent's params, traced here: one compile for both variants."""
  agent = mwp.mcts_with_policy(num_simulations=40)
  env = lakejax.make()

  def by_pieces(state, key):
    start = state.stats.steps
    state = agent.partial_update(state, key)  # at least one piece
    state, calls = jax.lax.while_loop(lambda c: c[0].stats.steps == start,
                                      lambda c: (agent.partial_update(c[0], key), c[1] + 1),
                                      (state, jnp.int32(1)))
    return state, calls

  def moves(key, persistent):
    init_key, step_key = jax.random.split(key)
    state = agent.init(init_key, env)
    state = state.replace(params=state.params.replace(persistent=persistent))

    def move(carry, t):  # a scan, not a Python loop: one copy of the step to compile, not six
      whole, pieces = carry
      k = jax.random.fold_in(step_key, t)
      pieces, n_calls = by_pieces(pieces, k)
      return (agent.update(whole, k), pieces), n_calls

    (whole, pieces), calls = jax.lax.scan(move, (state, state), jnp.arange(6))
    return whole, pieces, calls

  return jax.jit(jax.vmap(moves, in_axes=(0, None)))


@pytest.mark.parametrize("persistent", [True, False])
def test_partial_update_repeated_until_the_real_step_is_update(persistent):
  # The runner steps this agent with `partial_update`: one chunk of planning per call, the real
  # move when the planning is done. Repeated with the same key until `stats.steps` advances, it
  # must be `update` bit for bit (every field, the carried plan included), over several moves.
  whole, pieces, calls = _partial_update_moves()(_keys(21, 16), jnp.asarray(persistent))
  assert bool(np.all(np.asarray(whole.params.persistent) == persistent))
  chex.assert_trees_all_equal(whole, pieces)
  assert not bool(pieces.planning.any())
  # Planning took more than one piece (otherwise this would not test the resumption).
  assert int(calls.max()) > 1
  assert (whole.stats.steps == 6).all()


def test_runner_results_equal_a_plain_update_loop():
  # `lakejax.train` steps with `partial_update`; its results equal stepping `update` per seed with
  # the runner's keys (`fold_in(fold_in(seed_key, 1), t)`) until the episodes are done. The plain
  # loop is `_public_runner`'s (its 64-seed program, shared with the tests below): the 6 seeds
  # in its first lanes, other seeds in the rest (a seed's results do not depend on the others).
  env = lakejax.make()
  num_sims = 10
  agent = mwp.mcts_with_policy(num_simulations=num_sims)
  keys = jax.random.split(jax.random.PRNGKey(5), 6)
  num_episodes = 4
  result = lakejax.train(agent, env, keys, num_episodes, log_every=num_episodes)

  raw = np.asarray(keys)
  pad = np.asarray(jax.random.key_data(_keys(0, 64 - raw.shape[0])))
  seed_keys = np.concatenate([raw, pad])
  init_keys, step_keys = (jax.random.wrap_key_data(np.asarray(rng.fold_in(seed_keys, d)))
                          for d in (0, 1))
  c = np.full((64,), 1.4, np.float32)  # the agent's default c
  *_, state = _public_runner(num_sims)(init_keys, step_keys, env, jnp.asarray(True), c,
                                       jnp.int32(num_episodes))
  state = jax.tree.map(lambda x: np.asarray(x)[:6], (state.q_mean, state.n, state.model_steps,
                                                     state.stats))
  chex.assert_trees_all_equal((result.agent_state.q_mean, result.agent_state.n,
                               result.agent_state.model_steps, result.agent_state.stats), state)
  np.testing.assert_array_equal(result.env_steps, state[3].steps)


# ----------------------------------------------------------------------------------------------
# No cheating: the planner never sees the real env's random numbers.


@pytest.mark.slow  # 200 simulations per move for 64 + 2 x 256 seeds: 30 CPU s cold, 11 s warm
def test_honest_agent_never_beats_the_optimum_and_a_cheating_planner_does():
  env = lakejax.make()
  optimum = float(lakejax.optimal_success(env).success)
  assert abs(optimum - OPTIMUM_4X4) < 1e-4
  num_sims = 200  # enough for the cheat to win ~97% of its episodes

  def se_at_optimum(num_episodes):
    return binomial_se(optimum, num_episodes)

  # The public agent, both variants, with runner-style keys: never above the optimum.
  for persistent in (True, False):
    succ, *_ = _run_public(num_sims, _keys(7, 64), env, persistent, 1)
    rate = float(succ.mean())
    assert_below_in_se(rate, optimum, se_at_optimum(64), f"persistent={persistent}")
    if persistent:
      # And not below what a working planner reaches: in its first episode (tables from zero)
      # it succeeds about 0.32 of the time (0.31 on these 64 seeds, 0.34 on 256 others). A
      # uniform random policy succeeds 0.014 of the time; the same planner without its UCT bonus
      # (c = 0) 0.08 on these seeds.
      assert_below_in_se(FIRST_EPISODE_SUCCESS, rate, binomial_se(FIRST_EPISODE_SUCCESS, 64),
                         "a working planner's first-episode success")
  # The same planner with the slip bits of its model given explicitly (classic variant): the
  # control, independent of the real env, stays below; the cheat, the real env's future slips,
  # beats the optimum by far. The harness's planning loop is the agent's: without replaced slip
  # words it returns exactly `mwp.plan`'s tables, from a warm start at a later time.
  # (With the 30 simulations and 8 keys of `_batched_plan(30)` above: that program is shared
  # with the lazy-backup and time-limit tests; the harness loop does not depend on the count.)
  q0, n0 = _batched_plan(30)(*_zeros(env), jnp.float32(1.4), env, _root(0), _keys(9, 8))[:2]
  args = (q0[0], n0[0], jnp.float32(1.4), env, _root(4, 7), _keys(3, 8))
  harness = jax.jit(jax.vmap(lambda q, n, c, env, root, key: _plan_with_slip_words(
      q, n, c, env, root, key, 30, None), in_axes=(None, None, None, None, None, 0)))
  chex.assert_trees_all_equal(harness(*args), _batched_plan(30)(*args)[:2])
  keys = _keys(8, 256)
  control, _ = _split_runner(num_sims)(keys, env, False, False, 1)
  cheat, _ = _split_runner(num_sims)(keys, env, False, True, 1)
  assert_below_in_se(float(control.mean()), optimum, se_at_optimum(256), "control")
  assert_above_in_se(float(cheat.mean()), optimum, se_at_optimum(256), "cheat")


# ----------------------------------------------------------------------------------------------
# Agreement with the plain gymnasium loop.


@pytest.mark.parametrize("persistent, num_episodes, numpy_seeds", [
    pytest.param(True, 15, 40, marks=pytest.mark.slow),  # 40 plain reference loops
    (False, 30, 20),
])
def test_agrees_with_gymnasium_reference(persistent, num_episodes, numpy_seeds):
  env = lakejax.make()
  num_sims = 10
  succ, steps, _ = _run_public(num_sims, _keys(9, 64), env, persistent, num_episodes)
  jax_success = np.asarray(succ) / num_episodes
  jax_length = np.asarray(steps) / num_episodes
  ref = [reference.run_reference(num_episodes, seed=seed, num_simulations=num_sims,
                                 persistent=persistent) for seed in range(numpy_seeds)]
  ref_success = [r["success"].mean() for r in ref]
  ref_length = [r["length"].mean() for r in ref]
  for name, ours, theirs in [("success", jax_success, ref_success),
                             ("length", jax_length, ref_length)]:
    assert_agree(ours, theirs, name)
