"""The pure multi-seed runner: every seed for exactly `num_episodes` episodes inside one `jit`.

Layout of a run (see `lakejax.layout` for the words):

  evaluations   (lax.scan)        -> exact greedy success of every seed after each
    swaps       (lax.while_loop)  -> a pool of slots (`lakejax._src.slots`); a slot whose seed
                                     has `eval_every` more episodes hands it back and takes the
                                     next waiting seed
      steps     (lax.while_loop)  -> a `vmap` of `agent.update` over the slots; each ended
                                     episode is added to its window's sums (`log_every`
                                     episodes per window, by the seed's own episode count)

A window holds exactly `log_every` episodes of its seed and memory grows only with
`num_episodes / log_every`, never with steps.

Exact regret (`regret=True`, static; off by default, and then the program is the one without
it): at the start of every episode the runner scores the policy the agent commits to for it,
`agent.episode_policy(state)` (`[S, A]` or `[T, S, A]`), exactly with `solve.evaluate_policy`,
and adds that success probability `V^{pi_k}` to the episode's window when the episode ends.
Per window, `regret = V* - mean_k V^{pi_k}` and `realized_regret = V* - mean_k success_k`, with
`V* = optimal_success(env).success`: success probabilities within the time limit from the
env's start distribution (so the expectation over the start tile, not the tile drawn; for a
frozen policy both regrets have the same mean). `advance` can take `V*` as an input instead (as
`run_experiment(optimal_value=...)` passes a study's float64 optimum, rounded once to float32).
Decision gaps (`decision_gaps=True`, static; on by default): every real step from elapsed time
`t` in state `s` with action `a` is scored by its exact loss `gap_t = V*_t(s) - Q*_t(s, a) >= 0`
(`solve.optimal_success(env).q_values`, float32), and each window records the mean over its
episodes of the episode's summed gaps (`Metrics.decision_gap`). By the performance difference
identity, for any policy, adaptive or not,

    success = V*_0(s_0) - sum_t gap_t + sum_t M_t,
    M_t = r_t + V*_{t+1}(s_{t+1}) - Q*_t(s_t, a_t)   (mean zero given the past),

so `V* - decision_gap` estimates the same mean as `success` without the slip noise, and
`success - beta * (success - V* + decision_gap)` is a control-variate twin of it for any fixed
beta (`lakejax.stats.twins`). The cost is one row of Q* read per step.
Episode starts are handled, like an agent's `begin_episode`, a few slots at a time
(`NUM_BEGIN_SLOTS`): only the slots whose episode starts pay for the `T`-step evaluation.

Randomness is counter based: seed `i` with key `k_i` initialises from `fold_in(k_i, 0)` and its
`t`-th real step uses `fold_in(fold_in(k_i, 1), t)`, where `t` counts that seed's own steps. So a
seed's results do not depend on the other seeds in the batch, on chunking, or on sharding.
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import layout as layout_lib
from lakejax import rng
from lakejax import solve
from lakejax._src import slots
from lakejax.agents.base import Agent
from lakejax.agents.base import for_run
from lakejax.layout import RunLayout

# Slots stepped together. Measured on a 2-core CPU: the time per seed-step of the tabular agents
# is lowest around 128-256 seeds per batch and 2-3x higher at 1024 (the working set of every
# step's kernels falls out of cache), so more seeds than this queue for the slots.
NUM_SLOTS = 128
# Slots handled together at episode starts (see `lakejax._src.slots`).
NUM_BEGIN_SLOTS = slots.NUM_BEGIN_SLOTS



@chex.dataclass(frozen=True)
class Metrics:
  """Per-seed learning curves.

  Attributes:
    success: `[seeds, windows]`, fraction of the window's episodes that reached a goal.
    episode_return: `[seeds, windows]`, mean undiscounted return per episode in the window.
    episode_length: `[seeds, windows]`, mean steps per episode in the window.
    greedy_success: `[seeds, evals]`, exact success probability (within the time limit) of the
      agent's greedy policy at each evaluation, by `solve.evaluate_policy`.
    regret: `[seeds, windows]` with `regret=True` (else None): mean over the window's episodes
      of `V* - V^{pi_k}`, the exact regret of the policy each episode started with.
    realized_regret: `[seeds, windows]` with `regret=True` (else None): `V* - success`.
    decision_gap: `[seeds, windows]` with `decision_gaps=True` (else None): mean over the
      window's episodes of the episode's summed exact decision gaps `V*_t(s_t) - Q*_t(s_t,
      a_t)` (success-probability units, >= 0; 0 for an optimal policy).
  """

  success: jax.Array
  episode_return: jax.Array
  episode_length: jax.Array
  greedy_success: jax.Array
  regret: jax.Array | None = None
  realized_regret: jax.Array | None = None
  decision_gap: jax.Array | None = None


@chex.dataclass(frozen=True)
class TrainResult:
  """Everything `train` returns.

  Attributes:
    success, episode_return, episode_length: `[seeds, windows]` window means (see `Metrics`).
    greedy_success: `[seeds, evals]`.
    env_steps: `[seeds] int32`, real environment steps taken by each seed.
    model_steps: `[seeds] int32`, model calls of a planner's seeds (`Agent.model_steps`);
      None for an agent that does not plan.
    agent_state: the final agent states, batched over seeds.
    regret, realized_regret: `[seeds, windows]` with `regret=True`, else None (see `Metrics`).
    decision_gap: `[seeds, windows]` with `decision_gaps=True`, else None (see `Metrics`).
  """

  success: jax.Array
  episode_return: jax.Array
  episode_length: jax.Array
  greedy_success: jax.Array
  env_steps: jax.Array
  agent_state: chex.ArrayTree
  model_steps: jax.Array | None = None
  regret: jax.Array | None = None
  realized_regret: jax.Array | None = None
  decision_gap: jax.Array | None = None


def result_of(agent: Agent, metrics: Metrics, states) -> TrainResult:
  model_steps = None if agent.model_steps is None else agent.model_steps(states)
  return TrainResult(model_steps=model_steps, success=metrics.success,
                     episode_return=metrics.episode_return,
                     episode_length=metrics.episode_length,
                     greedy_success=metrics.greedy_success, env_steps=states.stats.steps,
                     agent_state=states, regret=metrics.regret,
                     realized_regret=metrics.realized_regret,
                     decision_gap=metrics.decision_gap)


class Timing(NamedTuple):
  compile_s: float
  run_s: float


# ------------------------------------------------------------------------------------------------
# One seed (unbatched). `vmap` lifts these over seeds.


def init_seed(agent: Agent, env: env_lib.FrozenLake, seed_key: jax.Array):
  """Initial agent state of one seed from its key `[2] uint32`."""
  return agent.init(rng.fold_in(seed_key, 0), env)


def init_states(agent: Agent, env: env_lib.FrozenLake, keys: jax.Array):
  """Initial agent states for a batch of seeds `keys: [seeds, 2] uint32`."""
  return jax.vmap(init_seed, in_axes=(None, None, 0))(agent, env, keys)


def greedy_success(agent: Agent, state, env: env_lib.FrozenLake | None = None) -> jax.Array:
  """Exact success probability of one seed's greedy policy (`[]`), on `env` or the state's."""
  env = state.env if env is None else env
  return solve.evaluate_policy(env, agent.greedy_policy(state)).success


def _shared_env_agent(agent: Agent, env: env_lib.FrozenLake) -> Agent:
  """`agent` acting on states whose `env` field is stripped, with `env` supplied from outside."""
  def with_env(update):
    if update is None:
      return None
    return lambda state, key: update(state.replace(env=env), key).replace(env=None)

  episode_policy = agent.episode_policy
  return agent._replace(
      update=with_env(agent.update),
      greedy_policy=lambda state: agent.greedy_policy(state.replace(env=env)),
      partial_update=with_env(agent.partial_update),
      episode_policy=None if episode_policy is None else (
          lambda state: episode_policy(state.replace(env=env))),
      begin_episode=with_env(agent.begin_episode),
      step_in_episode=with_env(agent.step_in_episode))


def optimal_q(env: env_lib.FrozenLake) -> jax.Array:
  """`[T, S, A]` float32 `Q*_t(s, a)` of one env, the table decision gaps are read from."""
  return solve.optimal_success(env).q_values.astype(jnp.float32)


def advance(agent: Agent, keys: jax.Array, states, layout: RunLayout, num_evals: int,
            env: env_lib.FrozenLake | None = None, num_slots: int = NUM_SLOTS,
            regret: bool = False, optimal_value: jax.Array | None = None,
            decision_gaps: bool = True, q_table: jax.Array | None = None,
            q_rows: jax.Array | None = None):
  """Advances every seed by `num_evals` evaluation periods: `(states, Metrics [seeds, ...])`.

  Args:
    agent: the agent (already laid over the run: `agents.for_run`).
    keys: `[seeds, 2] uint32` seed keys (as given to `init_states`).
    states: batched agent states.
    layout: the run layout.
    num_evals: evaluation periods to run now (static).
    env: the env shared by every seed; the loops then carry the states without their env, so
      XLA hoists everything derived from the map out of the step loop. None: each state's own.
    num_slots: seeds stepped at once (static; see `lakejax._src.slots`). Results do not depend on
      it.
    regret: static; also record each episode's exact regret (`Metrics.regret`,
      `realized_regret`; the agent must give `episode_policy`).
    optimal_value: with `regret`, `V*` of each seed's env, `[seeds]` float32 (e.g. the float64
      optimum of `study.exact_optimum` rounded once); None: the float32 DP of each seed's env,
      computed here. Unused without `regret`.
    decision_gaps: static; also record each episode's summed exact decision gaps
      (`Metrics.decision_gap`).
    q_table: with `decision_gaps`, the Q* tables to read: `[T, S, A]` for every seed, or `[R,
      T, S, A]` with seed i's on row `q_rows[i]` (e.g. one per map); None: `optimal_q` of the
      shared env, or of each seed's own env (`[seeds, T, S, A]`).
    q_rows: `[seeds] int32` rows of a batched `q_table`; None: row i for seed i.
  """
  num_slots = min(num_slots, keys.shape[0])
  own_env = states.env
  if decision_gaps and q_table is None:
    q_table = optimal_q(env) if env is not None else jax.vmap(optimal_q)(own_env)
  if not decision_gaps:
    q_table = q_rows = None
  if regret and optimal_value is not None:
    v_star = jnp.asarray(optimal_value, jnp.float32)  # [seeds]
  elif regret:
    optimum = lambda e: solve.optimal_success(e).success.astype(jnp.float32)
    v_star = optimum(env) if env is not None else jax.vmap(optimum)(own_env)  # [] or [seeds]
  if env is not None:
    agent = _shared_env_agent(agent, env)
    states = states.replace(env=None)
  step_keys = jax.vmap(rng.fold_in, in_axes=(0, None))(keys, 1)

  def period(states, _):
    states, sums = slots.run_eval_period(agent, step_keys, states, layout, num_slots, env,
                                         regret, q_table, q_rows)
    greedy = jax.vmap(greedy_success, in_axes=(None, 0, None))(agent, states, env)
    return states, (sums / layout.log_every, greedy)

  states, (means, greedy) = jax.lax.scan(period, states, None, length=num_evals)
  # [evals, B, windows, M] -> [B, evals * windows] per metric.
  means = jnp.moveaxis(means, 1, 0).reshape(means.shape[1], -1, means.shape[-1])
  extra = {}
  if regret:
    v = jnp.reshape(v_star, (-1, 1))  # [1 or seeds, 1]
    extra = dict(regret=v - means[..., 3], realized_regret=v - means[..., 0])
  if decision_gaps:
    extra["decision_gap"] = means[..., -1]
  metrics = Metrics(success=means[..., 0], episode_return=means[..., 1],
                    episode_length=means[..., 2], greedy_success=greedy.T, **extra)
  return states.replace(env=own_env), metrics


# ------------------------------------------------------------------------------------------------
# Whole runs.


@functools.partial(jax.jit, static_argnames=("agent", "layout", "regret", "decision_gaps"))
def _train(agent: Agent, env: env_lib.FrozenLake, keys: jax.Array, layout: RunLayout,
           regret: bool = False, decision_gaps: bool = True):
  states = init_states(agent, env, keys)
  states, metrics = advance(agent, keys, states, layout, layout.num_evals, env, regret=regret,
                            decision_gaps=decision_gaps)
  return result_of(agent, metrics, states)


def _prepare(agent, env, keys, num_episodes, log_every, eval_every, regret=False,
             decision_gaps=True):
  layout_lib.check_agent_env(agent, env)
  layout_lib.check_regret(agent, regret)
  _checks.check_bool("decision_gaps", decision_gaps, static=True)
  layout = layout_lib.make_layout(num_episodes, log_every, eval_every)
  return for_run(agent, layout.num_episodes), layout, layout_lib.as_raw_keys(keys)


def train(agent: Agent, env: env_lib.FrozenLake, keys, num_episodes: int, *,
          log_every: int = 100, eval_every: int | None = None,
          regret: bool = False, decision_gaps: bool = True) -> TrainResult:
  """Trains every seed for exactly `num_episodes` episodes, in one `jit`.

  Args:
    agent: an `Agent` (e.g. `lakejax.agents.q_learning()`); static. Run-length defaults (such as
      Q-learning's default epsilon decay) are laid over this run's `num_episodes`.
    env: the `FrozenLake` every seed learns on.
    keys: `[seeds, 2] uint32` (or typed `[seeds]`) keys, one per seed.
    num_episodes: episodes per seed (static), a multiple of `log_every`.
    log_every: episodes per metrics window (static).
    eval_every: episodes between exact greedy-success evaluations (static, a multiple of
      `log_every` dividing `num_episodes`); default: at most 100 evaluations.
    regret: static; also record the exact regret of every episode's starting policy and the
      realised regret (`TrainResult.regret`, `realized_regret`; see the module docstring). The
      agent must give `episode_policy`. Off, the program is exactly the one without it.
    decision_gaps: static; also record each episode's summed exact decision gaps
      (`TrainResult.decision_gap`; see the module docstring). Off, `decision_gap` is None.

  Returns:
    A `TrainResult`: window means `[seeds, num_episodes // log_every]`, greedy success
    `[seeds, num_episodes // eval_every]`, `env_steps [seeds]`, final batched agent states.
    Pure and jittable: it can be `vmap`ped over hyperparameters or maps by the caller.
  """
  agent, layout, keys = _prepare(agent, env, keys, num_episodes, log_every, eval_every, regret,
                                 decision_gaps)
  return _train(agent, env, keys, layout, bool(regret), bool(decision_gaps))


def train_timed(agent: Agent, env: env_lib.FrozenLake, keys, num_episodes: int, *,
                log_every: int = 100, eval_every: int | None = None, regret: bool = False,
                decision_gaps: bool = True):
  """`train`, with compile time and run time measured apart. Returns `(TrainResult, Timing)`."""
  agent, layout, keys = _prepare(agent, env, keys, num_episodes, log_every, eval_every, regret,
                                 decision_gaps)
  t0 = time.perf_counter()
  compiled = _train.lower(agent, env, keys, layout, bool(regret), bool(decision_gaps)).compile()
  t1 = time.perf_counter()
  result = jax.block_until_ready(compiled(env, keys))
  t2 = time.perf_counter()
  return result, Timing(compile_s=t1 - t0, run_s=t2 - t1)


@functools.partial(jax.jit, static_argnames=("agent", "layout", "regret", "decision_gaps"))
def _train_on_maps(agent: Agent, envs: env_lib.FrozenLake, keys: jax.Array, layout: RunLayout,
                   regret: bool = False, decision_gaps: bool = True):
  num_maps, num_seeds = keys.shape[:2]
  flat_keys = keys.reshape(num_maps * num_seeds, 2)
  flat_envs = jax.tree.map(lambda x: jnp.repeat(x, num_seeds, axis=0), envs)
  states = jax.vmap(init_seed, in_axes=(None, 0, 0))(agent, flat_envs, flat_keys)
  # One Q* table per map, not per run; runs are map-major.
  q_table = jax.vmap(optimal_q)(envs) if decision_gaps else None
  q_rows = jnp.arange(num_maps * num_seeds, dtype=jnp.int32) // num_seeds
  # env=None: every run steps and is scored on the map its own state carries.
  states, metrics = advance(agent, flat_keys, states, layout, layout.num_evals, regret=regret,
                            decision_gaps=decision_gaps, q_table=q_table, q_rows=q_rows)
  result = result_of(agent, metrics, states)
  return jax.tree.map(lambda x: x.reshape((num_maps, num_seeds) + x.shape[1:]), result)


def train_on_maps(agent: Agent, envs: env_lib.FrozenLake, keys, num_episodes: int, *,
                  log_every: int = 100, eval_every: int | None = None,
                  regret: bool = False, decision_gaps: bool = True) -> TrainResult:
  """`train` on many maps at once: every (map, seed) pair is one run of one flat batch.

  Equivalent to `jax.vmap(lambda e, k: train(agent, e, k, ...))(envs, keys)` but faster: under
  an outer `vmap` the runner's loop conditions become per-map and XLA selects every carried
  table on every step, while one flat batch of runs keeps the slot pool of `train`.

  Args:
    agent: an `Agent`; static.
    envs: a batched `FrozenLake` (`tiles: [maps, nrow, ncol]`, every other array leaf `[maps]`
      or `[maps, 3]`), one shape and time limit for all.
    keys: `[maps, seeds, 2] uint32`, a key per run.
    num_episodes, log_every, eval_every, regret, decision_gaps: as in `train`.

  Returns:
    A `TrainResult` whose arrays have leading axes `[maps, seeds]`.
  """
  layout_lib.check_agent(agent)
  layout_lib.check_regret(agent, regret)
  _checks.check_bool("decision_gaps", decision_gaps, static=True)
  if not isinstance(envs, env_lib.FrozenLake) or envs.tiles.ndim != 3:
    raise ValueError("envs must be a batched FrozenLake with tiles of shape [maps, nrow, ncol], "
                     f"got {getattr(getattr(envs, 'tiles', None), 'shape', type(envs).__name__)}")
  keys = layout_lib.as_map_keys(keys, envs.tiles.shape[0])
  layout = layout_lib.make_layout(num_episodes, log_every, eval_every)
  return _train_on_maps(for_run(agent, layout.num_episodes), envs, keys, layout, bool(regret),
                        bool(decision_gaps))
