"""Tests of `lakejax.agents.thts`: exact roots, the NumPy spec, UCT's agreement, honesty, sweeps.

Compiles dominate: each search program is compiled once per (preset, simulations, env shape) and
shared through `_root_search`.
"""

from __future__ import annotations

import functools
import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers import stats as test_stats
from helpers import thts_reference as reference
from lakejax import maps
from lakejax import solve
from lakejax import sweep as sweep_lib
from lakejax.agents import base
from lakejax.agents import thts

mwp = importlib.import_module("lakejax.agents.mcts_with_policy")

OPTIMUM_4X4 = 0.744190  # optimal_success of 4x4 slippery, 100 steps


def _keys(seed, num):
  return jax.random.split(jax.random.key(seed), num)


@functools.lru_cache(maxsize=None)
def _root_search(preset, num_simulations, **kwargs):
  """`(keys [B], env) -> (q [B, A], n [B, A], v [B], solved [B], calls [B])` at the root
  `(0, start)` after one `update` from fresh tables (the search before the first real move)."""
  agent = thts.PRESETS[preset](num_simulations=num_simulations, **kwargs)

  def one(key, env):
    init_key, step_key = jax.random.split(key)
    state = agent.update(agent.init(init_key, env), step_key)
    tb = state.tables
    s0 = jnp.argmax(env.tiles.reshape(-1) == maps.START)
    solved = jnp.zeros((), bool) if tb.solved is None else tb.solved[0, s0]  # labels only
    return tb.q[0, s0], tb.n_sa[0, s0], tb.v[0, s0], solved, state.model_steps

  return jax.jit(jax.vmap(one, in_axes=(0, None)))


# ----------------------------------------------------------------------------------------------
# Factory.


@pytest.mark.parametrize("kwargs, field", [
    ({"backup": "bellman"}, "backup"), ({"action_selection": "ucb"}, "action_selection"),
    ({"outcome_selection": "uniform"}, "outcome_selection"), ({"trial_length": 3}, "trial_length"),
    ({"leaf_value": "two"}, "leaf_value"), ({"labels": 1}, "labels"), ({"c": -1.0}, "c"),
    ({"c": float("nan")}, "c"), ({"num_simulations": 0}, "num_simulations"),
    ({"num_simulations": True}, "num_simulations"), ({"persistent": "yes"}, "persistent"),
    ({"action_selection": "boltzmann", "temperature": 0.0}, "temperature"),
    ({"action_selection": "boltzmann", "epsilon": -0.1}, "epsilon"),
    ({"backup": "power_mean", "p": 0.5}, "p"), ({"temperature": 0.1}, "temperature"),
    ({"p": 2.0}, "p"), ({"action_selection": "greedy", "c": 1.0}, "c"),
    ({"outcome_selection": "unsolved"}, "outcome"),
    ({"outcome_selection": "gap"}, "outcome"),
    ({"backup": "full_bellman"}, "leaf"),
    ({"entropy_bonus": True}, "entropy_bonus"),
    ({"action_selection": "boltzmann", "entropy_bonus": "yes"}, "entropy_bonus"),
    ({"action_selection": "boltzmann", "temperature": True}, "temperature"),
    ({"backup": "full_bellman", "leaf_value": "one", "outcome_selection": "gap", "tau": 1.0},
     "tau"),
])
def test_factory_rejects_invalid_ingredients(kwargs, field):
  with pytest.raises(ValueError, match=f"^{field} "):
    thts.thts(**kwargs)


def test_presets_build_and_mark_ignored_leaves():
  env = lakejax.make()
  expected = {"uct": {"c"}, "max_uct": {"c"}, "dp_uct": {"c"}, "uct_star": {"c"}, "lrtdp": set(),
              "brtdp": set(), "bts": {"temperature", "epsilon"},
              "dents": {"temperature", "epsilon"}, "power_uct": {"c", "p"}}
  for name, make in thts.PRESETS.items():
    params = jax.eval_shape(lambda make=make: make().init(jax.random.key(0), env)).params
    read = {k for k, v in params.items() if v is not None and k != "persistent"}
    assert read == expected[name], name


def test_a_sweep_over_an_ignored_leaf_is_refused():
  env = lakejax.make()
  with pytest.raises(ValueError, match="'temperature' is not read by this uct"):
    sweep_lib.check_sweep(thts.uct(), env, {"temperature": [0.1, 1.0]})
  with pytest.raises(ValueError, match="'c' is not read by this lrtdp"):
    sweep_lib.check_sweep(thts.lrtdp(), env, {"c": [0.1, 1.0]})
  sweep_lib.check_sweep(thts.bts(), env, {"temperature": [0.1, 1.0]})


# ----------------------------------------------------------------------------------------------
# Exact roots.


@pytest.mark.parametrize("success_rate", [1.0 / 3.0, 0.6])
def test_dp_uct_solves_the_root_of_4x4_exactly(success_rate):
  # At 1/3 the three outcomes are equally likely; 0.6 checks the weighting by exact P.
  with solve.enable_x64():
    env = lakejax.make(success_rate=success_rate)
    exact = float(solve.optimal_success(env).values[0, 0])
    _, _, v, solved, calls = _root_search("dp_uct", 1500)(_keys(0, 2), env)
  if success_rate < 0.5:
    assert abs(exact - OPTIMUM_4X4) < 5e-7
  assert np.asarray(solved).all()
  np.testing.assert_allclose(np.asarray(v), exact, atol=1e-6)
  assert (np.asarray(calls) > 0).all()


def test_lrtdp_solves_a_short_horizon_root_exactly():
  # 4x4 with 12 steps: few enough (t, s) nodes that labelled trials solve the root quickly.
  with solve.enable_x64():
    env = lakejax.make(max_episode_steps=12)
    exact = float(solve.optimal_success(env).values[0, 0])
    _, _, v, solved, _ = _root_search("lrtdp", 1500)(_keys(1, 2), env)
  assert np.asarray(solved).all()
  np.testing.assert_allclose(np.asarray(v), exact, atol=1e-6)


@pytest.mark.slow  # 20,000 trials of up to 100 steps (about 30 s)
def test_lrtdp_converges_to_the_4x4_optimum():
  with solve.enable_x64():
    env = lakejax.make()
    _, _, v, _, _ = _root_search("lrtdp", 20000)(_keys(2, 1), env)
  np.testing.assert_allclose(np.asarray(v), OPTIMUM_4X4, atol=1e-6)


def test_bounds_bracket_the_optimum():
  """LRTDP's value is an upper bound at every (t, s); BRTDP's bounds bracket V*."""
  assert thts.lrtdp().init(jax.random.key(0), lakejax.make()).tables.v_lo is None
  with solve.enable_x64():
    env = lakejax.make(max_episode_steps=12)
    values = np.asarray(solve.optimal_success(env).values)
    keys = _keys(1, 8)
    for preset in ("lrtdp", "brtdp"):
      agent = thts.PRESETS[preset](num_simulations=50)
      start = agent.init(jax.random.key(0), env)
      state = jax.jit(jax.vmap(agent.update, in_axes=(None, 0)))(start, keys)
      assert (np.asarray(state.tables.v) >= values - 1e-12).all(), preset
      if preset == "brtdp":  # LRTDP keeps no lower bound
        assert (np.asarray(state.tables.v_lo) <= values + 1e-12).all(), preset
    # BRTDP's real move is the paper's anytime policy: greedy in the lower bound, ties by the real
    # step's third word; greedy in the upper bound would have moved elsewhere on some seeds.
    s0, t0 = start.env_state.pos, start.env_state.time
    moved = {}
    for rule in ("q_lo", "q"):
      def landing(key, tables, rule=rule):
        real_bits = jax.random.bits(jax.random.split(key)[0], (3,), jnp.uint32)
        action = base.argmax_random_tie(real_bits[2], getattr(tables, rule)[t0, s0])
        step = base.real_step(env, start.env_state, start.stats, action, real_bits[:2])
        return step.next_env_state.pos
      moved[rule] = np.asarray(jax.vmap(landing)(keys, state.tables))
    np.testing.assert_array_equal(np.asarray(state.env_state.pos), moved["q_lo"])
    assert not np.array_equal(moved["q"], moved["q_lo"])


# ----------------------------------------------------------------------------------------------
# The independent NumPy spec.


def _spec_choices(desc, horizon, num_trials, seeds, success_rate, **kwargs):
  """Root-choice frequencies `[A]` and root values `[seeds]` of the spec."""
  lake = reference.Lake(desc, success_rate)
  rng = np.random.default_rng(12345)
  counts, values = np.zeros(4), []
  for _ in range(seeds):
    a, v = reference.plan(lake, horizon, 0, lake.start, num_trials, 1.4, rng, **kwargs)
    counts[a] += 1
    values.append(v)
  return counts / seeds, np.asarray(values)


def _agent_choices(preset, env, num_trials, seeds):
  q, n, v, _, _ = _root_search(preset, num_trials)(_keys(7, seeds), env)
  # The real move's rule: argmax Q over the tried actions, ties uniform (exact probabilities).
  probs = base.tie_probabilities(q, n > 0)
  return np.asarray(probs).mean(axis=0), np.asarray(v)


DP = dict(backup="partial_bellman", labels=True, unsolved_outcomes=True)
# The spec is plain Python: DP-UCT's trials run to the horizon (unsolved outcomes avoid the holes),
# so its cases take 30 s to minutes; all but the cheapest are slow.
SLOW = pytest.mark.slow
SPEC_CASES = [  # (preset, map, trials, success rate, spec ingredients)
    ("max_uct", "4x4", 8, 1.0 / 3.0, dict(backup="max_mc")),
    pytest.param("max_uct", "4x4", 16, 1.0 / 3.0, dict(backup="max_mc"), marks=SLOW),
    pytest.param("dp_uct", "4x4", 12, 1.0 / 3.0, DP, marks=SLOW),
    # Unequal outcome probabilities: the renormalised weights of the partial Bellman backup.
    pytest.param("dp_uct", "4x4", 12, 0.6, DP, marks=SLOW),
    pytest.param("max_uct", "8x8", 16, 1.0 / 3.0, dict(backup="max_mc"), marks=SLOW),
    pytest.param("dp_uct", "8x8", 8, 1.0 / 3.0, DP, marks=SLOW),
]


@pytest.mark.timeout(900)
@pytest.mark.parametrize("preset, map_name, trials, success_rate, spec", SPEC_CASES)
def test_choices_and_values_agree_with_the_numpy_spec(preset, map_name, trials, success_rate,
                                                      spec):
  env = lakejax.make(map_name=map_name, max_episode_steps=100 if map_name == "4x4" else 200,
                     success_rate=success_rate)
  seeds_spec, seeds_agent = 150, 400
  p_spec, v_spec = _spec_choices(maps.named_map(map_name), env.max_episode_steps, trials,
                                 seeds_spec, success_rate, **spec)
  p_agent, v_agent = _agent_choices(preset, env, trials, seeds_agent)
  # Per action, the difference of two frequencies within the suite's Z standard errors (pooled
  # p; 1e-9 for the actions neither side ever chooses).
  pooled = (p_spec * seeds_spec + p_agent * seeds_agent) / (seeds_spec + seeds_agent)
  se = np.sqrt(pooled * (1 - pooled) * (1 / seeds_spec + 1 / seeds_agent)) + 1e-9
  test_stats.assert_close_in_se(p_agent, p_spec, se, "root choice frequencies")
  se_v = np.sqrt(v_spec.var() / seeds_spec + v_agent.var() / seeds_agent) + 1e-9
  test_stats.assert_close_in_se(v_agent.mean(), v_spec.mean(), se_v, "root value")


# ----------------------------------------------------------------------------------------------
# UCT against MCTS with Policy, where their definitions coincide.


def test_uct_matches_mcts_with_policy_on_a_one_step_horizon():
  """With one step to go both are UCB1 on the root's actions (untried first, then
  `Q + c sqrt(ln N / N_a)`), backed up with the step's reward: the root visit counts have the
  same law. On "SG" three actions reach the goal with probability 1/3, "left" never."""
  env = lakejax.make(desc=["SG"], max_episode_steps=1)
  num_simulations, seeds = 20, 1000
  agent = thts.uct(num_simulations=num_simulations, c=0.5)
  reference_agent = mwp.mcts_with_policy(num_simulations=num_simulations, c=0.5)

  def visits(agent, read):
    def one(key):
      init_key, step_key = jax.random.split(key)
      return read(agent.update(agent.init(init_key, env), step_key))
    return np.asarray(jax.jit(jax.vmap(one))(_keys(11, seeds)), np.float64)

  n_thts = visits(agent, lambda st: st.tables.n_sa[0, 0])
  n_mwp = visits(reference_agent, lambda st: st.n[0])
  assert (n_thts.sum(-1) == num_simulations).all() and (n_mwp.sum(-1) == num_simulations).all()
  se = np.sqrt(n_thts.var(0) / seeds + n_mwp.var(0) / seeds) + 1e-9
  test_stats.assert_close_in_se(n_thts.mean(0), n_mwp.mean(0), se, "root visit counts")
  # And the searches do work: "left" (never the goal) is visited least.
  assert n_thts.mean(0)[0] < n_thts.mean(0)[1:].min()


# ----------------------------------------------------------------------------------------------
# Honesty and sweeps.


def _episodes(agent, env, keys, num_episodes):
  """Successes `[B]` over `num_episodes` real episodes per seed."""

  def one(key):
    init_key, step_key = jax.random.split(key)

    def cond(carry):
      return carry[0].stats.episodes < num_episodes

    def body(carry):
      st, t, succ = carry
      st = agent.update(st, jax.random.fold_in(step_key, t))
      return st, t + 1, succ + (st.stats.done & st.stats.last_success).astype(jnp.int32)

    _, _, succ = jax.lax.while_loop(cond, body, (agent.init(init_key, env), 0, 0))
    return succ

  return np.asarray(jax.jit(jax.vmap(one))(keys))


HONESTY_FAST = ["dp_uct"]


@pytest.mark.parametrize("preset", [
    p if p in HONESTY_FAST else pytest.param(p, marks=pytest.mark.slow) for p in thts.PRESETS])
def test_no_planner_scores_above_the_optimum(preset):
  """Real episodes on 4x4 with a 25-step limit (persistent tables, 16 trials a move): the
  success rate is not above that lake's exact optimum by more than the suite's Z standard errors
  (`tests/helpers/stats`). The short limit keeps episodes and trials short."""
  env = lakejax.make(max_episode_steps=25)
  optimum = float(solve.optimal_success(env).success)
  seeds, episodes = 64, 2
  succ = _episodes(thts.PRESETS[preset](num_simulations=16), env, _keys(5, seeds), episodes)
  rate = succ.sum() / (seeds * episodes)
  test_stats.assert_below_in_se(rate, optimum, test_stats.binomial_se(optimum, seeds * episodes),
                                f"{preset}'s success rate")


def test_a_c_sweep_is_one_compile_and_changes_the_search():
  env = lakejax.make()
  agent = thts.uct(num_simulations=8)

  def one(key, c):
    init_key, step_key = jax.random.split(key)
    state = agent.init(init_key, env)
    state = state.replace(params=state.params.replace(c=c))
    return agent.update(state, step_key).tables.n_sa[0, 0]

  run = jax.jit(jax.vmap(one))
  keys = jnp.stack([jax.random.key(3)] * 2)
  low = np.asarray(run(keys, jnp.asarray([0.0, 0.0], jnp.float32)))
  both = np.asarray(run(keys, jnp.asarray([0.0, 50.0], jnp.float32)))
  assert run._cache_size() == 1  # a new c is data, not a new program
  np.testing.assert_array_equal(low[0], both[0])
  assert not np.array_equal(both[0], both[1])


def test_model_calls_count_one_per_trial_edge_and_rollout_step():
  """`uct` on a 1-step horizon: each trial is one edge and no rollout (one call); LRTDP pays A
  calls per backed-up node."""
  env = lakejax.make(desc=["SG"], max_episode_steps=1)
  _, _, _, _, calls = _root_search("uct", 20)(_keys(0, 3), env)
  np.testing.assert_array_equal(np.asarray(calls), 20)
  _, _, _, solved, calls = _root_search("lrtdp", 20)(_keys(0, 3), env)
  assert np.asarray(solved).all()  # solved by the first trial: one edge, 4 rows read
  np.testing.assert_array_equal(np.asarray(calls), 4)


# ----------------------------------------------------------------------------------------------
# Ingredients as values: combinations, tables, a user's own ingredient, partial updates.


@pytest.mark.parametrize("kwargs, message", [
    (dict(backup=thts.full_bellman(), leaf=thts.rollout()),
     r"^leaf rollout\(\) cannot go with backup full_bellman\(bounds=False\): "),
    (dict(outcome=thts.unsolved()), r"^outcome unsolved\(\) cannot go with labels=False: "),
    (dict(backup=thts.partial_bellman(), outcome=thts.gap(), leaf=thts.one()),
     r"^outcome gap\(tau=10.0\) cannot go with backup partial_bellman\(\): "),
    (dict(backup=thts.full_bellman(bounds=True), outcome=thts.gap(), leaf=thts.one(),
          labels=True), r"^outcome gap\(tau=10.0\) cannot go with labels=True: "),
    (dict(backup=thts.full_bellman(bounds=True), leaf=thts.zero()),
     r"^leaf zero\(\) cannot go with backup full_bellman\(bounds=True\): "),
    (dict(backup=thts.full_bellman(), leaf=thts.one(), recommend=thts.lower_bound()),
     r"^recommend lower_bound\(\) cannot go with backup full_bellman\(bounds=False\): "),
    (dict(select=thts.ucb1(1.0), c=2.0), "^c must be None: "),
    (dict(select=thts.ucb1(1.0), action_selection="greedy"), "^action_selection must be None "),
    (dict(select="ucb"), "^select must be one of "),
    (dict(leaf=3), "^leaf must be a Leaf or one of "),
])
def test_combinations_that_cannot_work_are_refused_in_one_line(kwargs, message):
  with pytest.raises(ValueError, match=message):
    thts.thts(**kwargs)


def test_each_preset_allocates_only_the_tables_its_ingredients_read():
  env = lakejax.make()
  expected = {"uct": set(), "max_uct": {"n_out"}, "dp_uct": {"n_out", "solved", "solved_sa"},
              "uct_star": {"n_out", "solved", "solved_sa"}, "lrtdp": {"solved", "solved_sa"},
              "brtdp": {"v_lo", "q_lo"}, "bts": {"n_out"}, "dents": {"n_out", "h_v", "h_q"},
              "power_uct": {"n_out"}}
  for name, make in thts.PRESETS.items():
    tables = jax.eval_shape(lambda make=make: make().init(jax.random.key(0), env)).tables
    optional = {k for k in thts.tables.OPTIONAL if getattr(tables, k) is not None}
    assert optional == expected[name], name


def test_a_user_written_selection_runs_sweeps_and_matches_ucb1():
  """An `ActionSelection` from the user's own file (`tests/helpers/custom_ucb.py`): UCB1 written
  from its formula is bit for bit `thts.ucb1` in DP-UCT, its `c` a leaf that changes the search;
  another bonus builds and sweeps."""
  from helpers import custom_ucb

  env = lakejax.make(max_episode_steps=12)
  keys = _keys(4, 8)

  def search(select):
    agent = thts.dp_uct(num_simulations=24, select=select)

    def one(key, c):
      init_key, step_key = jax.random.split(key)
      state = agent.init(init_key, env)
      state = state.replace(params=state.params.replace(c=c))
      return agent.update(state, step_key).tables.n_sa

    return jax.jit(jax.vmap(one, in_axes=(0, None)))

  c = jnp.float32(1.4)
  mine = search(custom_ucb.my_ucb1())
  np.testing.assert_array_equal(np.asarray(mine(keys, c)),
                                np.asarray(search(thts.ucb1())(keys, c)))
  assert not np.array_equal(np.asarray(mine(keys, jnp.float32(0.0))), np.asarray(mine(keys, c)))
  # Another bonus builds as any preset's slot would, and its `c` is a sweepable leaf.
  other = thts.dp_uct(select=custom_ucb.ucb_sqrt(0.5))
  assert jax.eval_shape(lambda: other.init(jax.random.key(0), env)).params.temperature is None
  sweep_lib.check_sweep(other, env, {"c": [0.5, 1.0]})


def test_partial_update_is_update_bit_for_bit():
  """UCT* (labels, rollouts, partial Bellman backups): `partial_update` called with one key until
  its real move gives exactly `update`'s state, tables and counters included, on a move that
  takes several chunks."""
  env = lakejax.make(max_episode_steps=25)
  agent = thts.uct_star(num_simulations=24)

  def both(key):
    init_key, step_key = jax.random.split(key)
    state = agent.init(init_key, env)
    state = agent.update(state, jax.random.fold_in(step_key, 0))  # a second move: warm tables
    key_1 = jax.random.fold_in(step_key, 1)
    moved = agent.update(state, key_1)

    def body(carry):
      return agent.partial_update(carry[0], key_1), carry[1] + 1

    stepped, calls = jax.lax.while_loop(lambda c: (c[1] == 0) | c[0].planning, body, (state, 0))
    return moved, stepped, calls

  moved, stepped, calls = jax.jit(jax.vmap(both))(_keys(9, 4))
  assert (np.asarray(calls) > 1).all()
  for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(moved)[0],
                          jax.tree.leaves(stepped), strict=True):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=str(path))
