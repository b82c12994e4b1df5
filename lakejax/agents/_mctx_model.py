"""The exact FrozenLake model as mctx's recurrent functions (private to `mctx_planner`).

Unbatched: `mctx_planner` vmaps each function over mctx's batch of 1. A decision node's embedding
is a `NodeState`, a chance node's (stochastic search) an `AfterState`; the arrays the functions
read per seed and per move are a `ModelArrays`; `make_model(leaf_value)` returns the functions as
an `MctxModel`. What each function computes is `mctx_planner`'s contract (its module docstring):
the leaf values, the outcomes of an edge, where an episode ends, and the model steps counted.

mctx evaluates both recurrent functions of the stochastic search on every expansion, the
decision one with `action` and the chance one with `action - num_actions` whatever the node type,
so each receives out-of-range indices in the branch mctx then discards: both clip their index (the
env's NaN-reward path for out-of-range actions never fires) and skip their rollout there, so a
rollout runs once per expansion. mctx has no rollout phase: the rollouts are inside these
functions.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax import rng
from lakejax import solve


class NodeState(NamedTuple):
  """A decision node's embedding (unbatched; mctx stores `[B, N]` of each).

  pos: `[] int32`; time: `[] int32`, elapsed steps; done: `[] bool`, the episode is over at or
  above this node; steps: `[] int32`, model calls spent creating this node (0 in the branch mctx
  discards).
  """

  pos: jax.Array
  time: jax.Array
  done: jax.Array
  steps: jax.Array


class AfterState(NamedTuple):
  """A chance node's embedding (stochastic search): the state, its time and the action taken."""

  pos: jax.Array
  time: jax.Array
  action: jax.Array
  done: jax.Array
  steps: jax.Array


def rollout(key, pos, time, active, env):
  """Uniform random rollout from `(pos, time)` to termination or the time limit.

  Step `k` uses the two words of `fold_in(key, k)` (slip, then the action from the top two
  bits). Returns `(return, steps)`; `(0, 0)` when not `active`.
  """
  key = rng.raw_key(key)

  def cond(c):
    return c[3]

  def body(c):
    state, ret, k, _ = c
    bits = rng.fold_in(key, k)
    action = (bits[1] >> jnp.uint32(30)).astype(jnp.int32)
    _, state, reward, terminated, truncated = env_lib.step_from_bits(bits[0], state, action, env)
    return state, ret + reward, k + 1, ~(terminated | truncated)

  start = env_lib.EnvState(pos=pos, time=time)
  _, ret, steps, _ = jax.lax.while_loop(
      cond, body, (start, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32), active))
  return ret, steps


class ModelArrays(NamedTuple):
  """What the recurrent functions read, per seed and per move (all arrays)."""

  env: env_lib.FrozenLake
  chance: solve.ChanceModel
  prior_logits: jax.Array  # [S, A] or a [1, A] placeholder
  value: jax.Array  # [S] or a [1] placeholder
  optimal_values: jax.Array  # [T + 1, S] or a [1, S] placeholder


class MctxModel(NamedTuple):
  """The model of one leaf choice, as functions of a `ModelArrays` `m` (all unbatched).

  Attributes:
    state_value: `(key, m, pos, time, done, active) -> (value [] float32, steps [] int32)`, the
      leaf value of a new decision node (and of the root); `steps`: the model steps it spent
      (a rollout's), 0 unless `active`.
    prior: `(m, pos) -> [A] float32`, a decision node's prior logits.
    sample_step: `(params, key, action, node, m) -> ((reward, discount, prior_logits, value),
      NodeState)`, mctx's `recurrent_fn` of muzero and gumbel_muzero: one sampled outcome.
    decision: `(params, key, action, node, m) -> ((chance_logits [C], afterstate_value),
      AfterState)`, the stochastic search's decision function.
    chance: `(params, key, outcome, after, m) -> ((prior_logits, value, reward, discount),
      NodeState)`, the stochastic search's chance function.
  """

  state_value: Callable
  prior: Callable
  sample_step: Callable
  decision: Callable
  chance: Callable


def make_model(leaf_value: str) -> MctxModel:
  """The recurrent functions and the leaf value for `leaf_value` ("rollout", "optimal" or
  "learned"; see `mctx_planner`)."""
  num_actions = env_lib.NUM_ACTIONS
  num_outcomes = solve.NUM_OUTCOMES

  def state_value(key, m: ModelArrays, pos, time, done, active):
    """`(value, steps)` of a new decision node."""
    if leaf_value == "optimal":
      t = jnp.minimum(time, m.env.max_episode_steps)
      return jnp.where(done, 0.0, m.optimal_values[t, pos]).astype(jnp.float32), jnp.int32(0)
    if leaf_value == "learned":
      return jnp.where(done, 0.0, m.value[pos]), jnp.int32(0)
    return rollout(key, pos, time, active & ~done, m.env)

  def prior(m: ModelArrays, pos):
    if leaf_value == "learned":
      return m.prior_logits[pos]
    return jnp.zeros((num_actions,), jnp.float32)

  def outcome_flags(m: ModelArrays, pos, time, action, done):
    """`(next_state [C], prob [C], reward [C], live [C])` of the afterstate; `live`: the
    episode goes on after the outcome."""
    ns = m.chance.next_state[pos, action]
    live = ~m.chance.terminal[pos, action] & (time + 1 < m.env.max_episode_steps) & ~done
    reward = jnp.where(done, 0.0, m.chance.reward[pos, action])
    return ns, m.chance.prob[pos, action], reward, live

  def sample_step_fn(params, key, action, node: NodeState, m: ModelArrays):
    """muzero / gumbel_muzero: one outcome of the env's own step, fixed for the edge."""
    del params
    action = jnp.clip(action, 0, num_actions - 1)
    raw = rng.raw_key(key)
    slip = rng.fold_in(raw, 0)[0]
    _, nxt, reward, terminated, truncated = env_lib.step_from_bits(
        slip, env_lib.EnvState(pos=node.pos, time=node.time), action, m.env)
    done = node.done | terminated | truncated
    value, steps = state_value(rng.fold_in(raw, 1), m, nxt.pos, nxt.time, done, True)
    out = (jnp.where(node.done, 0.0, reward).astype(jnp.float32),
           jnp.where(done, 0.0, 1.0).astype(jnp.float32), prior(m, nxt.pos), value)
    return out, NodeState(pos=nxt.pos, time=nxt.time, done=done,
                          steps=steps + (~node.done).astype(jnp.int32))

  def decision_fn(params, key, action, node: NodeState, m: ModelArrays):
    """Stochastic search, decision node -> afterstate `(s, a, t)`."""
    del params
    used = (action >= 0) & (action < num_actions)  # else mctx discards this branch
    action = jnp.clip(action, 0, num_actions - 1)
    ns, prob, reward, live = outcome_flags(m, node.pos, node.time, action, node.done)
    logits = jnp.where(prob > 0, jnp.log(jnp.where(prob > 0, prob, 1.0)),
                       jnp.finfo(jnp.float32).min).astype(jnp.float32)
    active = used & ~node.done
    steps = active.astype(jnp.int32)  # the model call: row (s, a), read once for every outcome
    if leaf_value == "rollout":
      raw = rng.raw_key(key)
      u = env_lib.uniform_from_bits(rng.fold_in(raw, 2)[0])
      cum = jnp.cumsum(prob.astype(jnp.float32))
      c = jnp.minimum(jnp.sum(u >= cum), num_outcomes - 1)
      c = jnp.where(prob[c] > 0, c, jnp.argmax(prob))  # float round-off at the top of cum
      ret, rsteps = rollout(rng.fold_in(raw, 3), ns[c], node.time + 1, active & live[c], m.env)
      value = reward[c] + jnp.where(live[c], ret, 0.0)
      steps = steps + rsteps
    else:
      v_next = (m.optimal_values[jnp.minimum(node.time + 1, m.env.max_episode_steps), ns]
                if leaf_value == "optimal" else m.value[ns])
      value = jnp.sum(prob * (reward + jnp.where(live, v_next, 0.0)))
    value = jnp.where(node.done, 0.0, value).astype(jnp.float32)
    after = AfterState(pos=node.pos, time=node.time, action=action, done=node.done,
                       steps=jnp.where(used, steps, 0))
    return (logits, value), after

  def chance_fn(params, key, outcome, after: AfterState, m: ModelArrays):
    """Stochastic search, afterstate -> the outcome's decision node."""
    del params
    used = (outcome >= 0) & (outcome < num_outcomes)  # else mctx discards this branch
    c = jnp.clip(outcome, 0, num_outcomes - 1)
    ns, _, reward, live = outcome_flags(m, after.pos, after.time, after.action, after.done)
    done = ~live[c]
    # The outcome's row was read by the afterstate's expansion: only its leaf value costs calls.
    value, steps = state_value(key, m, ns[c], after.time + 1, done, used)
    node = NodeState(pos=ns[c], time=after.time + 1, done=done, steps=jnp.where(used, steps, 0))
    out = (prior(m, ns[c]), value, reward[c].astype(jnp.float32),
           jnp.where(done, 0.0, 1.0).astype(jnp.float32))
    return out, node

  return MctxModel(state_value=state_value, prior=prior, sample_step=sample_step_fn,
                   decision=decision_fn, chance=chance_fn)
