"""The agent protocol shared by every algorithm, and the bookkeeping of one real env step.

An agent is a pair of pure functions, like an optax transformation:

* `init(key, env) -> state`: fresh tables and a freshly reset environment.
* `update(state, key) -> state`: exactly one real environment step, with whatever learning that
  step triggers, and an auto-reset when the episode ends.

plus `greedy_policy(state) -> [S] int32`, the policy that `lakejax.train` scores exactly with
`lakejax.solve.evaluate_policy`. Every agent state carries an `EpisodeStats` in its `stats`
field and the env in `env`, which is all the runner needs to read.

An agent whose `update` does a variable amount of work (a planner) may also give
`partial_update(state, key) -> state`: a bounded piece of that work, such that calling it with
the same `key` until `state.stats.steps` advances is exactly one `update`. Under `vmap` a
`while_loop` runs until its slowest member is done, so seeds stepped together with `update`
wait for each other's planning; the runner steps them with `partial_update` instead, and a seed
whose planning is done takes its real step while the others go on planning.

An agent with a default that depends on the length of the run it is trained in (Q-learning's
default epsilon decay) gives `bind_run(num_episodes) -> Agent`: the same agent with that default
laid over the run. The runner calls it (through `for_run`) with the run's own `num_episodes`, so
such defaults follow the run they are used in; an agent built for one length refuses another.

An agent that can say exactly which policy it follows in the episode starting now gives
`episode_policy(state) -> [S, A]` (stationary) or `[T, S, A]` (row `t` at elapsed time `t`)
action probabilities, read at the start of every episode; `lakejax.train(..., regret=True)`
scores it exactly (`solve.evaluate_policy`) to give each episode's exact regret. It is read on
the state after the auto-reset (and after `begin_episode`), before the episode's first step.

An agent with work to do once at the start of every episode (PSRL's posterior sample and its
finite-horizon DP) gives `begin_episode(state, key) -> state` and `step_in_episode(state, key)
-> state`, such that `update(state, key)` is, bit for bit, `step_in_episode(begin_episode(state,
key), key)` at an episode start not yet begun and `step_in_episode(state, key)` otherwise. Under
`vmap` a `cond` in `update` becomes a select and every seed would pay the episode-start work on
every step; the runner instead calls `begin_episode` only on the slots whose episode starts
(a few at a time, `runner.NUM_BEGIN_SLOTS`), then `step_in_episode` on all of them.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import maps

InitFn = Callable[[jax.Array, env_lib.FrozenLake], chex.ArrayTree]  # (key, env) -> state
UpdateFn = Callable[[chex.ArrayTree, jax.Array], chex.ArrayTree]  # (state, key) -> state
GreedyPolicyFn = Callable[[chex.ArrayTree], jax.Array]  # state -> [S] int32
EpisodePolicyFn = Callable[[chex.ArrayTree], jax.Array]  # state -> [S, A] or [T, S, A] probs


class Agent(NamedTuple):
  """An algorithm as pure functions. Hyperparameters live in the state, so they vmap.

  `partial_update` is optional (see the module docstring); None means `update` is already a
  bounded amount of work. `bind_run` is optional too; None means nothing in the agent depends on
  the run's length. `episode_policy` is optional (None: the agent cannot give its episode's
  policy, and exact regret is refused for it). `begin_episode` and `step_in_episode` come
  together or not at all. `model_steps(state)` is optional: a planner's simulated env steps so
  far (`[]`, or `[seeds]` on batched states), which the runner reports as
  `TrainResult.model_steps` beside the real `env_steps`; None for an agent that does not plan.
  """

  init: InitFn
  update: UpdateFn
  greedy_policy: GreedyPolicyFn
  name: str = "agent"
  partial_update: UpdateFn | None = None
  bind_run: Callable[[int], "Agent"] | None = None
  episode_policy: EpisodePolicyFn | None = None
  begin_episode: UpdateFn | None = None
  step_in_episode: UpdateFn | None = None
  model_steps: Callable[[chex.ArrayTree], jax.Array] | None = None


def for_run(agent: Agent, num_episodes: int) -> Agent:
  """`agent` with its run-length defaults laid over a run of `num_episodes` episodes.

  Raises `ValueError` (before anything compiles) for an agent built for another run length.
  """
  return agent if agent.bind_run is None else agent.bind_run(num_episodes)


@chex.dataclass(frozen=True)
class EpisodeStats:
  """Per-seed episode bookkeeping, updated by every real env step.

  Attributes:
    episodes: `[] int32`, episodes completed so far.
    steps: `[] int32`, real env steps taken so far (over all episodes).
    episode_return: `[] float`, undiscounted return of the episode in progress.
    done: `[] bool`, the last update ended an episode (terminated or truncated).
    last_return: `[] float`, return of the last completed episode.
    last_length: `[] int32`, length of the last completed episode.
    last_success: `[] bool`, whether the last completed episode landed on a goal.
    last_action: `[] int32`, the action of the last real step, which the runner scores against
      the exact optimum (`runner.advance`'s decision gaps).
  """

  episodes: jax.Array
  steps: jax.Array
  episode_return: jax.Array
  done: jax.Array
  last_return: jax.Array
  last_length: jax.Array
  last_success: jax.Array
  last_action: jax.Array


def init_stats() -> EpisodeStats:
  return EpisodeStats(
      episodes=jnp.zeros((), jnp.int32),
      steps=jnp.zeros((), jnp.int32),
      episode_return=jnp.zeros((), jnp.float32),
      done=jnp.zeros((), bool),
      last_return=jnp.zeros((), jnp.float32),
      last_length=jnp.zeros((), jnp.int32),
      last_success=jnp.zeros((), bool),
      last_action=jnp.zeros((), jnp.int32),
  )


class RealStep(NamedTuple):
  """What one real env step produced (before the auto-reset replaced the state)."""

  obs: jax.Array  # [] int32, the landing position (not the reset one)
  reward: jax.Array  # [] float32
  terminated: jax.Array  # [] bool
  truncated: jax.Array  # [] bool
  next_env_state: env_lib.EnvState  # after auto-reset: the new episode's start when done
  stats: EpisodeStats


def real_step(env: env_lib.FrozenLake, env_state: env_lib.EnvState, stats: EpisodeStats,
              action: jax.Array, bits: jax.Array) -> RealStep:
  """One real step with auto-reset and episode bookkeeping.

  Args:
    env: the environment.
    env_state: current state.
    stats: current `EpisodeStats`.
    action: `[] int32`.
    bits: `[2] uint32` random words: slip, then the next episode's start tile.
  """
  landing, after, reward, terminated, truncated = env_lib.step_from_bits(
      bits[0], env_state, action, env)
  _, reset_state = env_lib.reset_from_bits(bits[1], env)
  done = terminated | truncated
  next_env_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, after)
  episode_return = stats.episode_return + reward
  success = terminated & (env.tiles.reshape(-1)[landing] == maps.GOAL)
  new_stats = EpisodeStats(
      episodes=stats.episodes + done.astype(jnp.int32),
      steps=stats.steps + 1,
      episode_return=jnp.where(done, 0.0, episode_return),
      done=done,
      last_return=jnp.where(done, episode_return, stats.last_return),
      last_length=jnp.where(done, after.time, stats.last_length),
      last_success=jnp.where(done, success, stats.last_success),
      last_action=jnp.asarray(action, jnp.int32),
  )
  return RealStep(obs=landing, reward=reward, terminated=terminated, truncated=truncated,
                  next_env_state=next_env_state, stats=new_stats)


def argmax_random_tie(bits: jax.Array, values: jax.Array,
                      mask: jax.Array | None = None) -> jax.Array:
  """Uniformly random index among the maximal entries of `values: [A]` (within `mask`).

  One uint32 word of randomness. NaN-free inputs are assumed; masked-out entries never win.
  Returns an int32 scalar; when `mask` has no True entry, a uniform index over all `A`.
  """
  if mask is None:
    mask = jnp.ones(values.shape, bool)
  any_valid = mask.any()
  mask = jnp.where(any_valid, mask, True)
  best = jnp.max(jnp.where(mask, values, -jnp.inf))
  return env_lib.choose_index(bits, mask & (values == best))


def tie_probabilities(values: jax.Array, mask: jax.Array | None = None) -> jax.Array:
  """`[..., A]` probabilities of `argmax_random_tie` / `choose_index` over the maximal entries.

  Uniform over the maximal entries of `values` within `mask` (all `A` when `mask` has no True
  entry), as `argmax_random_tie` draws them.
  """
  if mask is None:
    mask = jnp.ones(values.shape, bool)
  mask = jnp.where(mask.any(axis=-1, keepdims=True), mask, True)
  best = jnp.max(jnp.where(mask, values, -jnp.inf), axis=-1, keepdims=True)
  hit = (mask & (values == best)).astype(jnp.float32)
  return hit / hit.sum(axis=-1, keepdims=True)


def check_exploration_constant(c, name: str = "c", strict: bool = False) -> None:
  """`ValueError` unless `c` is a finite real number >= 0 (> 0 with `strict`: e.g. PSRL's prior);
  tracers pass (checked by the caller). `lakejax._checks.check_real` with the lower end 0."""
  _checks.check_real(name, c, 0, low_open=strict)
