"""Tests of `lakejax.agents.mctx_planner`: mctx's searches on the exact model.

Compiles dominate the runtime, so each test compiles one or two programs and reuses them.
"""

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
import lakejax.sweep
from lakejax import env as env_lib
from lakejax.agents import base

mp = importlib.import_module("lakejax.agents.mctx_planner")
model_lib = importlib.import_module("lakejax.agents._mctx_model")

NUM_SE = 3.5  # statistical bounds: this many standard errors


def _keys(seed, n):
  return jax.random.split(jax.random.key(seed), n)


def _se(p, n):
  return math.sqrt(p * (1 - p) / n)


def _episode_loop(update_fn, state, num_episodes):
  """`update_fn(state, t)` until `num_episodes` episodes ended: `(successes, steps, state)`."""

  def body(carry):
    st, t, succ = carry
    st = update_fn(st, t)
    return st, t + 1, succ + (st.stats.done & st.stats.last_success).astype(jnp.int32)

  st, t, succ = jax.lax.while_loop(lambda c: c[0].stats.episodes < num_episodes, body,
                                   (state, jnp.int32(0), jnp.int32(0)))
  return succ, t, st


# ----------------------------------------------------------------------------------------------
# Arguments.


@pytest.mark.parametrize("kwargs, field", [
    ({"search": "alphazero"}, "search"), ({"search": 1}, "search"),
    ({"leaf_value": "network"}, "leaf_value"),
    ({"num_simulations": 0}, "num_simulations"), ({"num_simulations": 2.0}, "num_simulations"),
    ({"num_simulations": True}, "num_simulations"), ({"max_depth": 0}, "max_depth"),
    ({"pb_c_init": -1.0}, "pb_c_init"), ({"pb_c_init": float("nan")}, "pb_c_init"),
    ({"pb_c_base": 0.0}, "pb_c_base"), ({"pb_c_base": "1"}, "pb_c_base"),
    ({"dirichlet_fraction": 1.5}, "dirichlet_fraction"),
    ({"dirichlet_alpha": 0.0}, "dirichlet_alpha"),
    ({"expand_root_first": 1}, "expand_root_first"),
    # Knobs the configuration does not read.
    ({"gumbel_scale": 1.0}, "gumbel_scale"),
    ({"value_step_size": 0.1}, "value_step_size"),
    ({"search": "gumbel_muzero", "pb_c_init": 1.0}, "pb_c_init"),
    ({"search": "gumbel_muzero", "gumbel_scale": -0.5}, "gumbel_scale"),
    ({"search": "gumbel_muzero", "max_num_considered_actions": 0}, "max_num_considered_actions"),
    ({"search": "muzero", "max_num_considered_actions": 2}, "max_num_considered_actions"),
    ({"leaf_value": "learned", "value_step_size": 0.0}, "value_step_size"),
    ({"leaf_value": "learned", "value_step_size": 1.5}, "value_step_size"),
    ({"leaf_value": "learned", "prior_step_size": -0.1}, "prior_step_size"),
])
def test_factory_rejects_invalid_arguments(kwargs, field):
  with pytest.raises(ValueError, match=f"^{field} "):
    lakejax.agents.mctx_planner(**kwargs)


def test_params_left_unread_are_none_and_sweeps_over_them_are_refused():
  env = lakejax.make()
  for search in mp.SEARCHES:
    for leaf in mp.LEAF_VALUES:
      agent = lakejax.agents.mctx_planner(search, leaf, num_simulations=4)
      params = jax.eval_shape(lambda: agent.init(jax.random.PRNGKey(0), env)).params
      read = tuple(k for k, v in params.items() if v is not None)
      assert set(read) == set(mp.params_read(search, leaf)), (search, leaf, read)
  agent = lakejax.agents.mctx_planner("gumbel_muzero", "rollout", num_simulations=4)
  keys = jax.random.split(jax.random.PRNGKey(0), 2)
  # Refused before anything compiles.
  with pytest.raises(ValueError, match="'pb_c_init' is not read"):
    lakejax.run_experiment(agent, env, keys, 1, log_every=1, sweep={"pb_c_init": [1.0, 2.0]},
                           progress=False)
  with pytest.raises(ValueError, match="'value_step_size' is not read"):
    lakejax.run_experiment(agent, env, keys, 1, log_every=1, sweep={"value_step_size": [0.1]},
                           progress=False)
  # A knob it reads is sweepable.
  values, size = lakejax.sweep.check_sweep(agent, env, {"gumbel_scale": [0.0, 1.0]})
  assert size == 2 and list(values) == ["gumbel_scale"]


# ----------------------------------------------------------------------------------------------
# The recurrent functions.


def test_recurrent_functions_clip_the_discarded_branch_and_end_episodes():
  # mctx evaluates both recurrent functions of the stochastic search on every expansion, the
  # decision one with `action_or_chance` and the chance one with `action_or_chance - 4`: each
  # sees out-of-range indices in the branch mctx then discards.
  env = lakejax.make()
  horizon = env.max_episode_steps
  model = model_lib.make_model("rollout")
  sample_step_fn, decision_fn, chance_fn = model.sample_step, model.decision, model.chance
  agent = lakejax.agents.mctx_planner("stochastic_muzero", "rollout", num_simulations=4)
  state = agent.init(jax.random.PRNGKey(0), env)
  m = model_lib.ModelArrays(env=env, chance=lakejax.chance_model(env),
                            prior_logits=state.prior_logits, value=state.value,
                            optimal_values=state.optimal_values)
  false = jnp.asarray(False)

  @jax.jit
  def calls(key):
    node = model_lib.NodeState(pos=jnp.int32(0), time=jnp.int32(0), done=false,
                               steps=jnp.int32(0))
    after = lambda pos, time, action: model_lib.AfterState(
        pos=jnp.int32(pos), time=jnp.int32(time), action=jnp.int32(action), done=false,
        steps=jnp.int32(0))
    return {
        # chance outcomes seen as actions, actions seen as outcomes: discarded
        "decision_discarded": [decision_fn(None, key, jnp.int32(a), node, m) for a in (4, 6)],
        "chance_discarded": [chance_fn(None, key, jnp.int32(c), after(0, 0, 2), m)
                             for c in (-4, -1)],
        "decision_used": decision_fn(None, key, jnp.int32(2), node, m),
        "chance_frozen": chance_fn(None, key, jnp.int32(1), after(0, 0, 2), m),  # 0 -> 1
        "chance_hole": chance_fn(None, key, jnp.int32(1), after(1, 0, 1), m),  # 1 -> 5, a hole
        "chance_last_step": chance_fn(None, key, jnp.int32(1), after(0, horizon - 1, 2), m),
        # muzero / gumbel_muzero: one sampled step per edge.
        "sampled_last_step": sample_step_fn(None, key, jnp.int32(2), node._replace(
            time=jnp.int32(horizon - 1)), m),
        "sampled_after_end": sample_step_fn(None, key, jnp.int32(2), node._replace(
            pos=jnp.int32(5), done=jnp.asarray(True)), m),
        "sampled_out_of_range": sample_step_fn(None, key, jnp.int32(7), node, m),
    }

  out = calls(jax.random.PRNGKey(1))
  for (_, value), a in out["decision_discarded"]:
    assert np.isfinite(value) and int(a.steps) == 0 and 0 <= int(a.action) < 4
  for (_, value, reward, _), n in out["chance_discarded"]:
    assert np.isfinite(value) and np.isfinite(reward) and int(n.steps) == 0
  # The used branches do work (a rollout of at least one step) and end episodes where the env
  # does: discount 0 on landing in a hole and on the step that reaches the time limit.
  assert int(out["decision_used"][1].steps) >= 1
  (_, _, _, discount), n = out["chance_frozen"]
  assert float(discount) == 1.0 and int(n.pos) == 1 and int(n.steps) >= 1 and not bool(n.done)
  (_, value, _, discount), n = out["chance_hole"]
  assert float(discount) == 0.0 and int(n.pos) == 5 and bool(n.done) and float(value) == 0.0
  (_, value, _, discount), n = out["chance_last_step"]
  assert float(discount) == 0.0 and int(n.time) == horizon and bool(n.done)
  # The outcome reuses the row its afterstate's expansion read, and no rollout runs past the
  # limit: no model call.
  assert float(value) == 0.0 and int(n.steps) == 0
  (reward, discount, _, value), n = out["sampled_last_step"]
  assert float(discount) == 0.0 and bool(n.done) and float(value) == 0.0 and int(n.steps) == 1
  (reward, discount, _, value), n = out["sampled_after_end"]  # below a finished node
  assert (float(reward), float(discount), float(value), int(n.steps)) == (0.0, 0.0, 0.0, 0)
  (reward, discount, _, value), n = out["sampled_out_of_range"]  # clipped, never NaN
  assert np.isfinite(float(reward)) and np.isfinite(float(value))


@pytest.mark.parametrize("leaf", ["optimal", "learned"])
def test_the_stochastic_search_pays_one_model_call_per_afterstate_and_none_per_outcome(leaf):
  # lakejax's one currency (agents.thts): a call is one read of row (s, a). The afterstate's
  # expansion reads it; its outcome expansions reuse it; exact leaves read tables, not the model.
  env = lakejax.make()
  model = model_lib.make_model(leaf)
  state = lakejax.agents.mctx_planner("stochastic_muzero", leaf, num_simulations=4).init(
      jax.random.PRNGKey(0), env)
  m = model_lib.ModelArrays(env=env, chance=lakejax.chance_model(env),
                            prior_logits=state.prior_logits, value=state.value,
                            optimal_values=state.optimal_values)
  node = model_lib.NodeState(pos=jnp.int32(0), time=jnp.int32(0), done=jnp.asarray(False),
                             steps=jnp.int32(0))
  key = jax.random.PRNGKey(1)
  _, after = model.decision(None, key, jnp.int32(2), node, m)
  assert int(after.steps) == 1
  _, landed = model.chance(None, key, jnp.int32(1), after, m)
  assert int(landed.steps) == 0
  _, finished = model.decision(None, key, jnp.int32(2), node._replace(done=jnp.asarray(True)), m)
  assert int(finished.steps) == 0  # below a finished node nothing is read


# ----------------------------------------------------------------------------------------------
# Exact leaves: the plumbing.


_EXACT_BATCH = 200  # lanes of the one program of the two exact-leaf tests below


@functools.lru_cache(maxsize=None)
def _exact_stochastic():
  """`(agent, init, update)`: stochastic_muzero with exact leaves and 4 simulations, its
  `init(keys [B], env)` and one `update(states [B], keys [B])` (one search, then the real step)
  jitted for `B = _EXACT_BATCH` lanes. The mctx search program is the costliest to compile, so
  both exact-leaf tests run on this one: the first reads single decisions from chosen states,
  the second steps whole episodes with it."""
  agent = lakejax.agents.mctx_planner("stochastic_muzero", "optimal", num_simulations=4)
  return (agent, jax.jit(jax.vmap(agent.init, in_axes=(0, None))),
          jax.jit(jax.vmap(agent.update)))


def _decisions(pos, time, keys, expand_root_first):
  """`actions [N]`: the real move of one `update` (one stochastic search with exact leaves) from
  each real state `(pos[i], time[i])` with key `keys[i]`, read back from the greedy policy (the
  move last chosen at each state); lanes cut into batches of `_EXACT_BATCH`."""
  agent, init, update = _exact_stochastic()
  env = lakejax.make()
  b = _EXACT_BATCH
  states = init(_keys(0, b), env)
  states = states.replace(params=states.params.replace(
      expand_root_first=np.full((b,), expand_root_first, bool)))
  num = pos.size
  pad = -num % b
  pos_p, time_p = np.pad(pos, (0, pad)), np.pad(time, (0, pad))
  keys_p = jnp.concatenate([keys, keys[:pad]]) if pad else keys
  actions = []
  for i in range(0, num + pad, b):
    st = states.replace(env_state=env_lib.EnvState(pos=pos_p[i:i + b], time=time_p[i:i + b]))
    policy = np.asarray(jax.vmap(agent.greedy_policy)(update(st, keys_p[i:i + b])))
    actions.append(policy[np.arange(b), pos_p[i:i + b]])
  return np.concatenate(actions)[:num]


def _live_grid(env, times):
  terminal = np.asarray(env_lib.terminal_mask(env))
  pos = np.array([s for s in range(env.num_states) if not terminal[s] for _ in times], np.int32)
  time = np.array([t for s in range(env.num_states) if not terminal[s] for t in times], np.int32)
  return pos, time


def test_optimal_leaves_with_the_root_rule_choose_dp_optimal_actions():
  # Deterministic: with 4 simulations the root rule expands each root action once, and its
  # exact value Q*[t, s, a] decides. Every live state at every elapsed time of 4x4.
  env = lakejax.make()
  opt = lakejax.optimal_success(env)
  pos, time = _live_grid(env, range(env.max_episode_steps))
  actions = _decisions(pos, time, _keys(0, pos.size), True)
  q = np.asarray(opt.q_values)[time, pos]
  gap = q.max(-1) - q[np.arange(pos.size), actions]
  assert gap.max() <= 1e-6, (gap.max(), int((gap > 1e-6).sum()))
  # Without the rule, PUCT with a uniform prior expands few root actions and often misses the
  # best one: the check above can fail.
  actions = _decisions(pos, time, _keys(0, pos.size), False)
  gap = q.max(-1) - q[np.arange(pos.size), actions]
  assert (gap > 1e-6).mean() > 0.2


@functools.lru_cache(maxsize=None)
def _public_runner(search, leaf_value, num_simulations):
  agent = lakejax.agents.mctx_planner(search, leaf_value, num_simulations=num_simulations)

  def one(key, env, num_episodes):
    init_key, step_key = jax.random.split(key)
    state = agent.init(init_key, env)
    return _episode_loop(lambda s, t: agent.update(s, jax.random.fold_in(step_key, t)), state,
                         num_episodes)

  return jax.jit(jax.vmap(one, in_axes=(0, None, None)), static_argnums=2)


def test_optimal_leaves_success_equals_the_optimum():
  # Exactly optimal decisions make the successes Binomial(optimum): two-sided bound.
  env = lakejax.make()
  optimum = float(lakejax.optimal_success(env).success)
  num_seeds, num_episodes = _EXACT_BATCH, 5
  # Each seed's first `num_episodes` episodes, stepped with the program of the test above (a
  # seed's later episodes are not counted); keys as `_public_runner`'s.
  _, init, update = _exact_stochastic()
  keys = jax.vmap(jax.random.split)(_keys(1, num_seeds))
  states = init(keys[:, 0], env)
  fold = jax.jit(jax.vmap(jax.random.fold_in, in_axes=(0, None)))
  succ = np.zeros(num_seeds, np.int64)
  episodes = np.zeros(num_seeds, np.int64)
  t = 0
  while (episodes < num_episodes).any():
    active = episodes < num_episodes
    states = update(states, fold(keys[:, 1], t))
    done, success, episodes = (np.asarray(x) for x in (
        states.stats.done, states.stats.last_success, states.stats.episodes))
    succ += active & done & success
    t += 1
  n = num_seeds * num_episodes
  rate = float(succ.sum()) / n
  assert abs(rate - optimum) <= NUM_SE * _se(optimum, n), (rate, optimum)


# ----------------------------------------------------------------------------------------------
# Honesty: the search never sees the real env's random numbers.


def _lookahead_move(env, v_star, state, slip_words, tie_word):
  """The move of muzero with exact leaves, 4 simulations and the root rule, written out from the
  module docstring: each root action `a` expanded once by one model step with its own slip word
  `slip_words[a]`, valued `r + V*[t + 1, s']` (0 once the episode is over), the best taken (exact
  ties uniformly with `tie_word`)."""

  def q(action, slip):
    _, nxt, reward, terminated, truncated = env_lib.step_from_bits(slip, state, action, env)
    t = jnp.minimum(nxt.time, env.max_episode_steps)
    return reward + jnp.where(terminated | truncated, 0.0, v_star[t, nxt.pos])

  qs = jax.vmap(q)(jnp.arange(env.num_actions), slip_words)
  return env_lib.choose_index(tie_word, qs == qs.max())


def _sampled_lookahead_success(env, v_star):
  """The exact success probability of the move rule of `_lookahead_move` with independent slip
  words: at `(t, s)` each root action's one outcome `c_a` is drawn from its slip probabilities,
  independently across actions, and the move is uniform over the maximal `r + V*[t + 1, s']`
  (float32, as the search computes them). Enumerates the `C^A = 81` joint outcomes of every
  `(t, s)` into a `[T, S, A]` policy and scores it with `evaluate_policy`."""
  cm = lakejax.chance_model(env)
  horizon, num_actions = env.max_episode_steps, env.num_actions
  prob, reward = np.asarray(cm.prob, np.float64), np.asarray(cm.reward, np.float32)
  nxt, terminal = np.asarray(cm.next_state), np.asarray(cm.terminal)
  v = np.asarray(v_star, np.float32)  # [T + 1, S]
  t = np.arange(horizon)[:, None, None, None]
  live = ~terminal[None] & (t + 1 < horizon)  # [T, S, A, C]
  q = reward[None] + np.where(live, v[np.minimum(t + 1, horizon), nxt[None]], np.float32(0))
  joint = np.stack(np.meshgrid(*[np.arange(cm.prob.shape[-1])] * num_actions, indexing="ij"),
                   -1).reshape(-1, num_actions)  # [K, A]: the outcome of each root action
  arange = np.arange(num_actions)
  q_joint = q[:, :, arange, joint]  # [T, S, K, A]
  p_joint = prob[:, arange, joint].prod(-1)  # [S, K]
  best = q_joint == q_joint.max(-1, keepdims=True)
  policy = np.einsum("sk,tska->tsa", p_joint, best / best.sum(-1, keepdims=True))
  return float(lakejax.evaluate_policy(env, jnp.asarray(policy, jnp.float32)).success)


def test_honest_planner_succeeds_as_its_move_rule_does_and_a_cheating_one_beats_the_optimum():
  # muzero with exact leaves and 4 simulations, the root rule on: each root edge samples one
  # slip outcome with a word of the search's own key, so its move is `_lookahead_move`'s rule
  # with independent words, whose success probability `_sampled_lookahead_success` gives
  # exactly. The agent (public API) and the reference search given independent words (the
  # control) each succeed as that probability says, within NUM_SE standard errors: an agent
  # whose search saw a real slip word steers better and fails it. Given the real env's own next
  # slip word for every root edge (what a deepcopy of a gymnasium env amounts to), the
  # reference knows where every root action lands and beats the optimum by far.
  env = lakejax.make()
  opt = lakejax.optimal_success(env)
  optimum, v_star = float(opt.success), opt.values
  honest = _sampled_lookahead_success(env, v_star)
  n = 2048  # one episode each: the bound is +-0.015 around 0.038
  agent_success, _, _ = _public_runner("muzero", "optimal", 4)(_keys(4, n), env, 1)

  @jax.jit
  @jax.vmap
  def run(key):
    init_key, real_key, slip_key = jax.random.split(key, 3)

    def real_bits(k):
      return jax.random.bits(jax.random.fold_in(real_key, k), (3,), jnp.uint32)

    def episodes(cheat):
      def update(st, k):
        bits = real_bits(k)  # slip, next start, move tie
        own = jax.random.bits(jax.random.fold_in(slip_key, k), (env.num_actions,), jnp.uint32)
        words = jnp.where(cheat, jnp.broadcast_to(bits[0], own.shape), own)
        action = _lookahead_move(env, v_star, st.env_state, words, bits[2])
        step = base.real_step(env, st.env_state, st.stats, action, bits[:2])
        return st.replace(env_state=step.next_env_state, stats=step.stats)

      state = lakejax.agents.mctx_planner("muzero", "optimal", num_simulations=4).init(init_key,
                                                                                         env)
      return _episode_loop(update, state, 1)[0]

    return episodes(False), episodes(True)

  control, cheat = run(_keys(4, n))
  agent_rate, control_rate = float(agent_success.mean()), float(control.mean())
  tolerance = NUM_SE * _se(honest, n)
  assert abs(agent_rate - honest) <= tolerance, (agent_rate, honest, tolerance)
  assert abs(control_rate - honest) <= tolerance, (control_rate, honest, tolerance)
  # The reference is the agent's move rule: the two rates agree within their standard errors.
  assert abs(agent_rate - control_rate) <= NUM_SE * math.sqrt(2) * _se(honest, n), (
      agent_rate, control_rate)
  assert float(cheat.mean()) > optimum + 4 * _se(optimum, n), float(cheat.mean())


@functools.lru_cache(maxsize=None)
def _learning_runner(num_episodes):
  """`(keys [N], env, prior_step_size, value_step_size) -> (successes [N], exact greedy success
  [N])` of gumbel_muzero with learned leaves (8 simulations), the step sizes traced: one compile
  for learning on and off."""
  agent = lakejax.agents.mctx_planner("gumbel_muzero", "learned", num_simulations=8)

  def one(key, env, prior_step_size, value_step_size):
    init_key, step_key = jax.random.split(key)
    state = agent.init(init_key, env)
    state = state.replace(params=state.params.replace(prior_step_size=prior_step_size,
                                                      value_step_size=value_step_size))
    succ, _, state = _episode_loop(lambda s, t: agent.update(s, jax.random.fold_in(step_key, t)),
                                   state, num_episodes)
    return succ, lakejax.evaluate_policy(env, agent.greedy_policy(state)).success

  return jax.jit(jax.vmap(one, in_axes=(0, None, None, None)))


def _learned_something(greedy, reference):
  """The mean over seeds of the exact greedy success beats `reference` by NUM_SE standard
  errors (sample standard deviation over seeds)."""
  greedy = np.asarray(greedy, np.float64)
  se = greedy.std(ddof=1) / math.sqrt(greedy.size)
  return greedy.mean() - NUM_SE * se > reference


def test_learned_tables_learn_and_never_beat_the_optimum():
  # gumbel_muzero with learned leaves, 64 seeds x 100 episodes. Above: its success per episode
  # stays below the optimum. Below: the tables learn. The greedy policy of the learned prior
  # (`argmax prior_logits`) must beat the uniform random policy's exact success (0.0139) by
  # NUM_SE standard errors over seeds. Measured (exact greedy success, mean +- s.e. over 64
  # seeds): 0.215 +- 0.023 on these keys, 0.200 +- 0.019 on others, against 0.0022 after 2
  # episodes, 0.007 after 10 and 0.051 after 30. The same agent with its learning off (prior
  # step 0, value step 1e-9: its tables stay at 0, so its greedy policy is "always left",
  # success 0) fails the bound: the test can fail.
  env = lakejax.make()
  optimum = float(lakejax.optimal_success(env).success)
  uniform = float(lakejax.evaluate_policy(
      env, jnp.full((env.num_states, env.num_actions), 1.0 / env.num_actions)).success)
  assert abs(uniform - 0.01394) < 1e-4, uniform
  num_seeds, num_episodes = 64, 100
  run = _learning_runner(num_episodes)
  keys = _keys(5, num_seeds)
  succ, greedy = run(keys, env, jnp.float32(0.1), jnp.float32(0.1))
  n = num_seeds * num_episodes
  rate = float(succ.sum()) / n
  assert rate <= optimum + NUM_SE * _se(optimum, n), rate
  assert _learned_something(greedy, uniform), (np.mean(greedy), np.std(greedy))
  _, greedy_off = run(keys, env, jnp.float32(0.0), jnp.float32(1e-9))
  assert not _learned_something(greedy_off, uniform), np.mean(greedy_off)


# ----------------------------------------------------------------------------------------------
# The runner and the learned tables.


def test_seed_alone_equals_seed_in_a_batch_and_never_beats_the_optimum():
  # Through `lakejax.train`, with rollout leaves: while loops of different lengths per seed under
  # the runner's vmap. (The stochastic search's rollouts are checked on its recurrent functions
  # above; it compiles about twice as long, and two runner compiles of it dominated this file.)
  env = lakejax.make()
  optimum = float(lakejax.optimal_success(env).success)
  agent = lakejax.agents.mctx_planner("gumbel_muzero", "rollout", num_simulations=8)
  num_seeds, num_episodes = 64, 2
  keys = jax.random.split(jax.random.PRNGKey(7), num_seeds)
  together = lakejax.train(agent, env, keys, num_episodes, log_every=num_episodes)
  alone = lakejax.train(agent, env, keys[2:3], num_episodes, log_every=num_episodes)
  chex.assert_trees_all_equal(jax.tree.map(lambda x: x[2:3], together), alone)
  n = num_seeds * num_episodes
  rate = float(np.mean(together.success))
  assert rate <= optimum + NUM_SE * _se(optimum, n), rate


@pytest.mark.slow  # three searches and a runner program compiled: 16 CPU s cold, 6 s warm
def test_update_is_a_search_then_the_real_step_on_the_other_key_half_and_table_updates():
  # `update(state, key)`: a search with `split(key)[1]`, then the real step (slip, next start;
  # gumbel_muzero takes mctx's move, no tie word) with the bits of `split(key)[0]`, then the
  # learned tables' documented SGD steps towards the search's targets. Through the public API:
  # the real step is `base.real_step` of the move chosen (read from `last_action`) on exactly
  # those bits. The search does not read the step sizes, so two agents that differ only in them
  # make the same move and, recovered from each one's SGD step, the same targets: a policy target
  # that is a distribution over the actions and a value target that is a success probability.
  # (That the search's bits are independent of the real step's: the bounds by the optimum, above
  # and in the honesty test.)
  env = lakejax.make()
  num = 8
  updated = []
  for prior_step_size, value_step_size in [(0.5, 0.25), (0.2, 0.6)]:
    agent = lakejax.agents.mctx_planner("gumbel_muzero", "learned", num_simulations=8,
                                        prior_step_size=prior_step_size,
                                        value_step_size=value_step_size)
    # Jitted, not eager: the two agents' programs are the same, so the second is a cache hit.
    states = jax.jit(jax.vmap(agent.init, in_axes=(0, None)))(_keys(2, num), env)
    prior_logits = np.array(states.prior_logits)
    prior_logits[:, :, 3] = 1.0
    value = np.broadcast_to(np.linspace(0.0, 0.5, env.num_states, dtype=np.float32),
                            states.value.shape)
    states = states.replace(prior_logits=prior_logits, value=value)
    after = jax.jit(jax.vmap(agent.update))(states, _keys(3, num))
    updated.append((prior_step_size, value_step_size, agent,
                    jax.tree.map(np.asarray, after)))

  rows = np.arange(num)
  s = np.asarray(states.env_state.pos)
  action = updated[0][3].last_action[rows, s]

  @jax.jit
  def real_step(states, action, keys):
    real_bits = jax.vmap(lambda k: jax.random.bits(jax.random.split(k)[0], (3,), jnp.uint32))(
        keys)
    return jax.vmap(lambda st, es, a, b: base.real_step(env, es, st, a, b[:2]))(
        states.stats, states.env_state, action, real_bits)

  step = jax.tree.map(np.asarray, real_step(states, action, _keys(3, num)))
  logits = prior_logits[rows, s]
  softmax = np.asarray(jax.nn.softmax(logits))
  v = value[rows, s]
  targets = []
  for prior_step_size, value_step_size, agent, after in updated:
    chex.assert_trees_all_equal((after.env_state, after.stats), (step.next_env_state, step.stats))
    np.testing.assert_array_equal(after.last_action[rows, s], action)
    # One sampled model step per expansion (8 simulations, none from a finished node here).
    np.testing.assert_array_equal(after.model_steps, 8)
    policy_target = softmax + (after.prior_logits[rows, s] - logits) / np.float32(prior_step_size)
    value_target = v + (after.value[rows, s] - v) / np.float32(value_step_size)
    targets.append((policy_target, value_target))
    changed = np.zeros((num, env.num_states), bool)
    changed[rows, s] = True
    np.testing.assert_array_equal(after.prior_logits[~changed], prior_logits[~changed])
    np.testing.assert_array_equal(after.value[~changed], value[~changed])
    np.testing.assert_array_equal(jax.vmap(agent.greedy_policy)(after),
                                  np.argmax(after.prior_logits, -1))
  (policy_a, value_a), (policy_b, value_b) = targets
  np.testing.assert_allclose(policy_a, policy_b, atol=1e-5)
  np.testing.assert_allclose(value_a, value_b, atol=1e-5)
  np.testing.assert_allclose(policy_a.sum(-1), 1.0, atol=1e-5)
  assert (policy_a >= -1e-5).all() and (value_a >= -1e-5).all() and (value_a <= 1 + 1e-5).all()
  # The targets are informative: the search moved the prior away from its start at every seed.
  assert (np.abs(policy_a - softmax).max(-1) > 1e-3).all()
