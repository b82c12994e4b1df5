"""Exact dynamic programming over the transition tensor: the ceilings on every plot.

All functions are pure, jittable and vmappable over envs (of one shape and time limit) and over
policies. They compute in the env's float dtype: float32 by default, accurate to about 5e-6
(1/3 is not a float32); with `jax.config.update("jax_enable_x64", True)` before `make`, float64,
and e.g. `optimal_success` of 4x4 slippery is 0.744190 to 6 digits. The horizon is the env's
static `max_episode_steps`: an episode is a success when it lands on a goal within that many
steps.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from lakejax import env as env_lib
from lakejax import maps
from lakejax.env import FrozenLake
from lakejax.env import transitions

# Slip outcomes per (s, a): gymnasium's order, the directions `(a - 1) % 4, a, (a + 1) % 4`.
NUM_OUTCOMES = 3


def enable_x64():
  """Context manager turning on float64 (`jax.enable_x64` in new JAX, experimental in old).

  Make the env inside it (`lakejax.make` then stores float64 parameters) for 6-digit DP values.
  """
  if hasattr(jax, "enable_x64"):
    return jax.enable_x64(True)
  from jax.experimental import enable_x64 as legacy
  return legacy()


@chex.dataclass(frozen=True)
class OptimalSolution:
  """Finite-horizon optimum.

  Attributes:
    success: `[]`, the maximum probability of reaching a goal within the time limit, from the
      start distribution.
    success_by_state: `[S]`, the same from each state with the full time limit left.
    policy: `[T, S] int32`, the optimal action at step `t` (0-based, `T - t` steps left).
    values: `[T + 1, S]`, the optimal success probability from each state with `t` steps
      elapsed (`T - t` left): `values[0] == success_by_state`, `values[T] == 0`, and 0 at
      terminal states (the episode is over).
    q_values: `[T, S, A]`, the same after taking action `a` at elapsed time `t` and acting
      optimally after; 0 at terminal states. `values[t] == q_values[t].max(-1)` and
      `policy[t] == argmax q_values[t]` (ties to the lowest action).
  """

  success: jax.Array
  success_by_state: jax.Array
  policy: jax.Array
  values: jax.Array
  q_values: jax.Array


@chex.dataclass(frozen=True)
class ChanceModel:
  """The exact model per slip outcome, for planners with chance nodes.

  `C = NUM_OUTCOMES = 3` outcomes per `(s, a)`, in gymnasium's order: the directions
  `(a - 1) % 4, a, (a + 1) % 4`. Summed over outcomes (duplicate landings added) this is exactly
  `lakejax.transitions(env)`.

  Attributes:
    next_state: `[S, A, C] int32`, the landing state of each outcome.
    prob: `[S, A, C]`, its probability: `((1 - success_rate) / 2, success_rate,
      (1 - success_rate) / 2)` on a slippery lake, `(0, 1, 0)` on a non-slippery one. In the
      dtype of `lakejax.transitions` (float32, or float64 with x64).
    reward: `[S, A, C]`, the reward for that landing (0 from a terminal state).
    terminal: `[S, A, C] bool`, whether the landing ends the episode (a hole or a goal; always
      True from a terminal state, as gymnasium lists it). The time limit is not in the model.
  """

  next_state: jax.Array
  prob: jax.Array
  reward: jax.Array
  terminal: jax.Array


def chance_model(env: FrozenLake) -> ChanceModel:
  """The exact per-outcome model of `env` (jittable, vmappable over envs), `[S, A, C]` fields.

  Where gymnasium lists fewer than three outcomes this pads with probability-0 outcomes, so the
  listed one keeps index 1 (the intended direction):

  * non-slippery lake: gymnasium lists one outcome `(1.0, s', r, done)` per `(s, a)`; here it
    is outcome 1, and outcomes 0 and 2 are the perpendicular moves with probability 0 (their
    landing, reward and flag are what the move would give).
  * terminal states (holes, goals): gymnasium (1.4) lists one outcome `(1.0, s, 0, True)` per
    `(s, a)`, a self-loop; here all three outcomes are that self-loop, reward 0, terminal True,
    with probabilities `(0, 1, 0)`.

  Args:
    env: a `FrozenLake` (unbatched; vmap for many).

  Returns:
    A `ChanceModel`.
  """
  num_states = env.num_states
  dtype = jnp.result_type(env.success_rate, jnp.float32)
  fail = ((1.0 - env.success_rate) / 2.0).astype(dtype)
  rate = env.success_rate.astype(dtype)
  slippery = jnp.stack([fail, rate, fail])
  exact = jnp.array([0.0, 1.0, 0.0], dtype)
  offset_probs = jnp.where(env.is_slippery, slippery, exact)  # [C]
  states = jnp.arange(num_states)
  actions = jnp.arange(env_lib.NUM_ACTIONS)
  directions = (actions[:, None] + jnp.arange(-1, 2)[None, :]) % env_lib.NUM_ACTIONS  # [A, C]
  landing = env_lib.move(env, states[:, None, None], directions[None, :, :])  # [S, A, C]
  flat = env.tiles.reshape(-1)
  from_terminal = env_lib.terminal_mask(env)[:, None, None]
  shape = landing.shape
  next_state = jnp.where(from_terminal, states[:, None, None], landing).astype(jnp.int32)
  tile = flat[landing]
  lands_terminal = (tile == maps.HOLE) | (tile == maps.GOAL)
  reward = jnp.where(from_terminal, 0.0, env_lib.tile_reward(env, tile)).astype(dtype)
  prob = jnp.where(from_terminal, exact, jnp.broadcast_to(offset_probs, shape))
  return ChanceModel(next_state=next_state, prob=prob.astype(dtype), reward=reward,
                     terminal=jnp.broadcast_to(from_terminal | lands_terminal, shape))


@chex.dataclass(frozen=True)
class PolicyEvaluation:
  """Exact value of a (stationary or time-dependent) policy within the time limit, from the start
  distribution.

  Attributes:
    success: `[]`, probability of landing on a goal within the time limit.
    expected_return: `[]`, expected undiscounted sum of rewards under the reward schedule.
    expected_length: `[]`, expected number of steps (an episode ends at a hole, goal or limit).
    success_by_state: `[S]`, success probability from each state.
  """

  success: jax.Array
  expected_return: jax.Array
  expected_length: jax.Array
  success_by_state: jax.Array


def _goal_landing(model) -> jax.Array:
  """`[S, A]`: probability that one step from s lands on a goal (0 from terminal s)."""
  return jnp.einsum("sat,t->sa", model.probs, model.goal.astype(model.probs.dtype))


def optimal_success(env: FrozenLake) -> OptimalSolution:
  """Maximum probability of reaching a goal within `env.max_episode_steps` steps.

  Backward induction: with `k` steps left, `W_k(s) = max_a [P(goal | s, a) +
  sum_{s' non-terminal} P(s' | s, a) W_{k-1}(s')]` and `W_0 = 0`; terminal states have value 0
  (the episode is already over). Ties between actions go to the lowest action index.

  Besides the start-distribution optimum it returns the whole time-indexed solution: `values[t]
  = W_{T - t}` and `q_values[t]`, the exact ceiling of any state at any elapsed time `t`.
  """
  model = transitions(env)
  goal_now = _goal_landing(model)
  live = (~model.terminal).astype(model.probs.dtype)

  def backup(w_next, _):
    q = goal_now + jnp.einsum("sat,t->sa", model.probs, live * w_next)
    q = jnp.where(model.terminal[:, None], 0.0, q)
    w = q.max(axis=1)
    return w, (w, q, jnp.argmax(q, axis=1).astype(jnp.int32))

  w0 = jnp.zeros(env.num_states, model.probs.dtype)
  w, (ws, qs, policies) = jax.lax.scan(backup, w0, None, length=env.max_episode_steps)
  # scan produces k = 1..T steps left; time step t has T - t left.
  values = jnp.concatenate([ws[::-1], w0[None]], axis=0)
  return OptimalSolution(success=model.start @ w, success_by_state=w, policy=policies[::-1],
                         values=values, q_values=qs[::-1])


def _as_action_probs(policy: jax.Array, num_actions: int, dtype) -> jax.Array:
  if jnp.issubdtype(policy.dtype, jnp.integer):
    return jax.nn.one_hot(policy, num_actions, dtype=dtype)
  return policy.astype(dtype)


def evaluate_policy(env: FrozenLake, policy: jax.Array) -> PolicyEvaluation:
  """Exact success, expected return and expected length of a stationary or time-dependent policy.

  Args:
    env: a `FrozenLake` (unbatched; vmap for many).
    policy: stationary `[S] int` deterministic actions or `[S, A] float` action probabilities
      per state; or time-dependent `[T, S] int` / `[T, S, A] float` with `T` the env's
      `max_episode_steps`, row `t` the policy at elapsed time `t` (0-based: `T - t` steps left,
      as in `optimal_success(env).policy`).

  Returns:
    A `PolicyEvaluation` within the env's time limit, from its start distribution (an episode
    starts at elapsed time 0).
  """
  model = transitions(env)
  policy = jnp.asarray(policy)
  num_steps, num_states, num_actions = env.max_episode_steps, env.num_states, env.num_actions
  integer = jnp.issubdtype(policy.dtype, jnp.integer)
  time_dependent = policy.ndim == (2 if integer else 3)
  pi = _as_action_probs(policy, num_actions, model.probs.dtype)
  if time_dependent:
    chex.assert_shape(pi, (num_steps, num_states, num_actions))
  else:
    chex.assert_shape(pi, (num_states, num_actions))
  goal_landing = _goal_landing(model)  # [S, A]
  reward_landing = jnp.einsum("sat,sat->sa", model.probs, model.rewards)  # [S, A]
  live_s = ~model.terminal
  # Transitions into non-terminal states only: the episode goes on after them.
  p_live = model.probs * live_s.astype(model.probs.dtype)[None, None, :]

  def backup(carry, pi_t):
    success, ret, length = carry
    p_pi = jnp.einsum("sa,sat->st", pi_t, p_live)  # [S, S']
    success = jnp.where(live_s, jnp.einsum("sa,sa->s", pi_t, goal_landing) + p_pi @ success, 0.0)
    ret = jnp.where(live_s, jnp.einsum("sa,sa->s", pi_t, reward_landing) + p_pi @ ret, 0.0)
    length = jnp.where(live_s, 1.0 + p_pi @ length, 0.0)
    return (success, ret, length), None

  zeros = jnp.zeros(num_states, model.probs.dtype)
  if time_dependent:
    # Backward induction from the last step (t = T - 1, one step left) to t = 0.
    (success, ret, length), _ = jax.lax.scan(backup, (zeros, zeros, zeros), pi, reverse=True)
  else:
    (success, ret, length), _ = jax.lax.scan(lambda c, _: backup(c, pi), (zeros, zeros, zeros),
                                             None, length=num_steps)
  return PolicyEvaluation(success=model.start @ success, expected_return=model.start @ ret,
                          expected_length=model.start @ length, success_by_state=success)


@chex.dataclass(frozen=True)
class ValueIterationResult:
  """Discounted optimum (no time limit).

  Attributes:
    values: `[S]`, optimal discounted values.
    q_values: `[S, A]`.
    policy: `[S] int32`, greedy in `q_values`.
    residual: `[]`, the last sup-norm change (check it against your tolerance).
  """

  values: jax.Array
  q_values: jax.Array
  policy: jax.Array
  residual: jax.Array


def value_iteration(env: FrozenLake, gamma=0.99,
                    num_iterations: int = 2000) -> ValueIterationResult:
  """Discounted value iteration under the reward schedule, for reference.

  `num_iterations` is static (a `scan` length); `gamma` may be traced (vmap over it). Terminal
  states have value 0; reward is collected on landing.
  """
  if not isinstance(gamma, jax.core.Tracer) and not 0.0 <= float(gamma) < 1.0:
    raise ValueError(f"gamma must be in [0, 1), got {gamma!r}")
  if not isinstance(num_iterations, int) or num_iterations < 1:
    raise ValueError(f"num_iterations must be an int >= 1, got {num_iterations!r}")
  model = transitions(env)
  reward_now = jnp.einsum("sat,sat->sa", model.probs, model.rewards)
  live = (~model.terminal).astype(model.probs.dtype)

  def q_of(v):
    q = reward_now + gamma * jnp.einsum("sat,t->sa", model.probs, live * v)
    return jnp.where(model.terminal[:, None], 0.0, q)

  def backup(v, _):
    v_new = q_of(v).max(axis=1)
    return v_new, jnp.abs(v_new - v).max()

  v, residuals = jax.lax.scan(backup, jnp.zeros(env.num_states, model.probs.dtype), None,
                              length=num_iterations)
  q = q_of(v)
  return ValueIterationResult(values=v, q_values=q, policy=jnp.argmax(q, axis=1).astype(jnp.int32),
                              residual=residuals[-1])
