"""The multi-seed runner: every seed for exactly `num_episodes` episodes inside one `jit`.

Layout of a run:

  checkpoints   (lax.scan)        -> exact greedy success of every seed after each
    swaps       (lax.while_loop)  -> a pool of slots; a slot whose seed has `eval_every` more
                                     episodes hands it back and takes the next waiting seed
      steps     (lax.while_loop)  -> a `vmap` of `agent.update` over the slots; each ended
                                     episode is added to its window's sums (`log_every`
                                     episodes per window, by the seed's own episode count)

A window holds exactly `log_every` episodes of its seed and memory grows only with
`num_episodes / log_every`, never with steps.

Randomness is counter based: seed `i` with key `k_i` initialises from `fold_in(k_i, 0)` and its
`t`-th real step uses `fold_in(fold_in(k_i, 1), t)`, where `t` counts that seed's own steps. So a
seed's results do not depend on the other seeds in the batch, on chunking, or on sharding.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import time
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import tqdm

from lakejax import checkpoint
from lakejax import env as env_lib
from lakejax import rng
from lakejax import solve
from lakejax.agents.base import Agent

MAX_CHECKPOINTS = 100


@chex.dataclass(frozen=True)
class Metrics:
  """Per-seed learning curves.

  Attributes:
    success: `[seeds, windows]`, fraction of the window's episodes that reached a goal.
    episode_return: `[seeds, windows]`, mean undiscounted return per episode in the window.
    episode_length: `[seeds, windows]`, mean steps per episode in the window.
    greedy_success: `[seeds, checkpoints]`, exact success probability (within the time limit)
      of the agent's greedy policy at each checkpoint, by `solve.evaluate_policy`.
  """

  success: jax.Array
  episode_return: jax.Array
  episode_length: jax.Array
  greedy_success: jax.Array


@chex.dataclass(frozen=True)
class TrainResult:
  """Everything `train` returns.

  Attributes:
    success, episode_return, episode_length: `[seeds, windows]` window means (see `Metrics`).
    greedy_success: `[seeds, checkpoints]`.
    env_steps: `[seeds] int32`, real environment steps taken by each seed.
    agent_state: the final agent states, batched over seeds.
  """

  success: jax.Array
  episode_return: jax.Array
  episode_length: jax.Array
  greedy_success: jax.Array
  env_steps: jax.Array
  agent_state: chex.ArrayTree


class Schedule(NamedTuple):
  """Static layout of a run (Python ints)."""

  num_episodes: int
  log_every: int  # episodes per window
  eval_every: int  # episodes per greedy-success checkpoint (a multiple of log_every)

  @property
  def num_windows(self) -> int:
    return self.num_episodes // self.log_every

  @property
  def num_checkpoints(self) -> int:
    return self.num_episodes // self.eval_every

  @property
  def windows_per_checkpoint(self) -> int:
    return self.eval_every // self.log_every

  def window_episodes(self) -> np.ndarray:
    """`[windows]`: episodes completed at the end of each window."""
    return self.log_every * np.arange(1, self.num_windows + 1)

  def checkpoint_episodes(self) -> np.ndarray:
    """`[checkpoints]`: episodes completed at each greedy-success checkpoint."""
    return self.eval_every * np.arange(1, self.num_checkpoints + 1)


def _is_int(x) -> bool:
  return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def make_schedule(num_episodes: int, log_every: int = 100, eval_every: int | None = None) -> Schedule:
  """Validates the run layout. `eval_every=None` picks the finest checkpointing with at most
  `MAX_CHECKPOINTS` checkpoints."""
  if not _is_int(num_episodes) or num_episodes < 1:
    raise ValueError(f"num_episodes must be an int >= 1, got {num_episodes!r}")
  if not _is_int(log_every) or not 1 <= log_every <= num_episodes:
    raise ValueError(f"log_every must be an int in [1, num_episodes={num_episodes}], got {log_every!r}")
  if num_episodes % log_every:
    raise ValueError(
        f"num_episodes ({num_episodes}) must be a multiple of log_every ({log_every})")
  num_windows = num_episodes // log_every
  if eval_every is None:
    per = next(d for d in range(1, num_windows + 1)
               if num_windows % d == 0 and num_windows // d <= MAX_CHECKPOINTS)
    eval_every = per * log_every
  if (not _is_int(eval_every) or eval_every < log_every or eval_every % log_every
      or num_episodes % eval_every):
    raise ValueError(
        f"eval_every must be a multiple of log_every ({log_every}) that divides num_episodes "
        f"({num_episodes}), got {eval_every!r}")
  return Schedule(int(num_episodes), int(log_every), int(eval_every))


def check_agent_env(agent, env) -> None:
  """`ValueError` unless `agent` is an `Agent` and `env` an unbatched `FrozenLake`."""
  if not isinstance(agent, Agent):
    raise ValueError(
        f"agent must be an Agent (e.g. lakejax.agents.q_learning()), got {type(agent).__name__}")
  if not isinstance(env, env_lib.FrozenLake):
    raise ValueError(f"env must be a FrozenLake (lakejax.make(...)), got {type(env).__name__}")
  if env.tiles.ndim != 2:
    raise ValueError(
        f"env must be a single (unbatched) FrozenLake, got tiles of shape {env.tiles.shape}; "
        "to run many maps, jax.vmap train over them")


def as_raw_keys(keys) -> jax.Array:
  """`[seeds, 2] uint32` raw keys from raw or typed keys; `ValueError` for anything else."""
  if not isinstance(keys, jax.Array):
    try:
      host_keys = np.asarray(keys)
    except (TypeError, ValueError):
      host_keys = None
    # Checked on the host: jnp would silently narrow uint64 (x64 off) to uint32.
    if host_keys is None or host_keys.dtype != np.uint32 or host_keys.shape[1:] != (2,):
      raise ValueError(
          "keys must be a batch of PRNG keys: shape [seeds, 2] uint32 (jax.random.split(key, n)) "
          f"or typed keys [seeds]; got {type(keys).__name__} {keys!r:.80}")
    if host_keys.shape[0] < 1:
      raise ValueError("keys must hold at least one seed, got 0")
    keys = jax.device_put(host_keys)  # (jnp.asarray would compile a copy)
  if jnp.issubdtype(keys.dtype, jax.dtypes.prng_key):
    keys = jax.random.key_data(keys)
  if keys.dtype != jnp.uint32 or keys.ndim != 2 or keys.shape[1] != 2:
    raise ValueError(
        "keys must be a batch of PRNG keys: shape [seeds, 2] uint32 (jax.random.split(key, n)) "
        f"or typed keys [seeds]; got shape {keys.shape} dtype {keys.dtype}")
  if keys.shape[0] < 1:
    raise ValueError("keys must hold at least one seed, got 0")
  return keys


# ------------------------------------------------------------------------------------------------
# One seed (unbatched). `vmap` lifts these over seeds.


def init_seed(agent: Agent, env: env_lib.FrozenLake, seed_key: jax.Array):
  """Initial agent state of one seed from its key `[2] uint32`."""
  return agent.init(rng.fold_in(seed_key, 0), env)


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

  return Agent(
      init=agent.init,
      update=with_env(agent.update),
      greedy_policy=lambda state: agent.greedy_policy(state.replace(env=env)),
      name=agent.name,
      partial_update=with_env(agent.partial_update))


def _select(mask: jax.Array, new, old):
  """Leaf-wise `where(mask, new, old)` with `mask: [B]` over the leading batch axis."""
  def pick(n, o):
    return jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - 1)), n, o)
  return jax.tree.map(pick, new, old)


def _run_checkpoint(agent: Agent, step_keys: jax.Array, states, schedule: Schedule,
                    num_slots: int):
  """Steps every seed until it has `schedule.eval_every` more episodes, `num_slots` at a time.

  Seeds differ a lot in how many steps their episodes take (a seed whose policy survives runs
  episodes several times longer than one that falls into a hole early), so stepping all seeds
  in lockstep until the slowest is done wastes most of the batch. Instead a fixed pool of
  `num_slots` slots is stepped together (a `vmap` of `agent.update`) until some slot's seed has
  its episodes; that seed's state is handed back and its slot takes the next waiting seed. Only
  the last seeds of the pass leave slots idle. The step loop carries only the slots, unmasked:
  a finished slot leaves the loop before its next step, and idle slots are never written back.
  (A `cond` for the swap inside the step loop would make XLA copy every seed's state on every
  step.) A seed's `t`-th step always uses `fold_in(step_key, t)`, so its results do not depend
  on which slot runs it, or when.

  Returns `(states, sums [N, windows_per_checkpoint, 3])`: per window the sums of success,
  return and length over its `log_every` episodes.
  """
  num_windows = schedule.windows_per_checkpoint
  num_seeds = step_keys.shape[0]
  first_episode = states.stats.episodes  # [N]
  # A planner steps in bounded pieces, so that no slot waits for another's planning; a piece
  # that did not reach its real step leaves `stats.steps` (and so the step's key) unchanged.
  update = jax.vmap(agent.update if agent.partial_update is None else agent.partial_update)
  slots = jnp.arange(num_slots)

  def gather(tree, index):
    return jax.tree.map(lambda x: x[jnp.minimum(index, num_seeds - 1)], tree)

  # What a slot needs from its seed is gathered once per swap, not on every step.
  class Slots(NamedTuple):
    valid: jax.Array  # [num_slots] bool, holds a seed
    key: jax.Array  # [num_slots, 2] the seed's step key
    first: jax.Array  # [num_slots] the seed's episodes at the start of the checkpoint

  def slots_for(index):
    return Slots(valid=index < num_seeds, key=gather(step_keys, index),
                 first=gather(first_episode, index))

  def finished_slots(info, slot_states):
    return info.valid & (slot_states.stats.episodes >= info.first + schedule.eval_every)

  # The hot loop carries only the slots: steps until some slot's seed is done. With one window
  # per checkpoint its sums are a plain add that fuses with the step; otherwise a scatter
  # (measured: a one-hot add over 10 windows costs more than the scatter).
  def step(carry):
    info, slot_states, slot_sums = carry
    steps_before = slot_states.stats.steps
    keys = jax.vmap(rng.fold_in)(info.key, steps_before)
    slot_states = update(slot_states, keys)
    stats = slot_states.stats
    values = jnp.stack([stats.last_success.astype(jnp.float32), stats.last_return,
                        stats.last_length.astype(jnp.float32)], axis=-1)
    ended = stats.done & (stats.steps != steps_before) & info.valid
    values = jnp.where(ended[:, None], values, 0.0)
    if num_windows == 1:
      slot_sums = slot_sums + values[:, None, :]
    else:
      window = jnp.clip((stats.episodes - 1 - info.first) // schedule.log_every, 0,
                        num_windows - 1)
      slot_sums = slot_sums.at[slots, window].add(values)
    return info, slot_states, slot_sums

  def stepping(carry):
    info, slot_states, _ = carry
    # "Some slot busy" matters under an outer vmap (e.g. over hyperparameters), where this loop
    # also runs for batch members whose slots are all idle already.
    return ~finished_slots(info, slot_states).any() & info.valid.any()

  # The outer loop hands finished seeds back and gives their slots the next waiting seeds.
  def swap(carry):
    all_states, all_sums, slot, slot_states, slot_sums, next_seed = carry
    info, slot_states, slot_sums = jax.lax.while_loop(
        stepping, step, (slots_for(slot), slot_states, slot_sums))
    finished = finished_slots(info, slot_states)
    back = jnp.where(finished, slot, num_seeds)  # out of range: dropped
    all_states = jax.tree.map(lambda a, x: a.at[back].set(x, mode="drop"), all_states,
                              slot_states)
    all_sums = all_sums.at[back].set(slot_sums, mode="drop")
    new_slot = jnp.where(finished, next_seed + jnp.cumsum(finished) - 1, slot)
    new_slot = jnp.where(finished & (new_slot >= num_seeds), num_seeds, new_slot)
    slot_states = _select(finished, gather(all_states, new_slot), slot_states)
    slot_sums = jnp.where(finished[:, None, None], 0.0, slot_sums)
    return (all_states, all_sums, new_slot, slot_states, slot_sums,
            next_seed + finished.sum())

  def busy(carry):
    return jnp.any(carry[2] < num_seeds)

  sums = jnp.zeros((num_seeds, num_windows, 3), jnp.float32)
  slot = slots  # num_slots <= num_seeds: every slot starts with a seed
  slot_states = gather(states, slot)
  slot_sums = jnp.zeros((num_slots, num_windows, 3), jnp.float32)
  carry = (states, sums, slot, slot_states, slot_sums, jnp.int32(num_slots))
  states, sums, *_ = jax.lax.while_loop(busy, swap, carry)
  return states, sums


def init_states(agent: Agent, env: env_lib.FrozenLake, keys: jax.Array):
  """Initial agent states for a batch of seeds `keys: [seeds, 2] uint32`."""
  return jax.vmap(init_seed, in_axes=(None, None, 0))(agent, env, keys)


# Slots stepped together. Measured on a 2-core CPU: the time per seed-step of the tabular agents
# is lowest around 128-256 seeds per batch and 2-3x higher at 1024 (the working set of every
# step's kernels falls out of cache), so more seeds than this queue for the slots.
NUM_SLOTS = 128


def advance(agent: Agent, keys: jax.Array, states, schedule: Schedule, num_checkpoints: int,
            env: env_lib.FrozenLake | None = None, num_slots: int = NUM_SLOTS):
  """Advances every seed by `num_checkpoints` checkpoints: `(states, Metrics [seeds, ...])`.

  Args:
    agent: the agent.
    keys: `[seeds, 2] uint32` seed keys (as given to `init_states`).
    states: batched agent states.
    schedule: the run layout.
    num_checkpoints: checkpoints to run now (static).
    env: the env shared by every seed; the loops then carry the states without their env, so
      XLA hoists everything derived from the map out of the step loop. None: each state's own.
    num_slots: seeds stepped at once (static; see `_run_checkpoint`). Results do not depend on
      it.
  """
  num_slots = min(num_slots, keys.shape[0])
  own_env = states.env
  if env is not None:
    agent = _shared_env_agent(agent, env)
    states = states.replace(env=None)
  step_keys = jax.vmap(rng.fold_in, in_axes=(0, None))(keys, 1)

  def checkpoint(states, _):
    states, sums = _run_checkpoint(agent, step_keys, states, schedule, num_slots)
    greedy = jax.vmap(greedy_success, in_axes=(None, 0, None))(agent, states, env)
    return states, (sums / schedule.log_every, greedy)

  states, (means, greedy) = jax.lax.scan(checkpoint, states, None, length=num_checkpoints)
  # [checkpoints, B, windows, 3] -> [B, checkpoints * windows] per metric.
  means = jnp.moveaxis(means, 1, 0).reshape(means.shape[1], -1, 3)
  metrics = Metrics(success=means[..., 0], episode_return=means[..., 1],
                    episode_length=means[..., 2], greedy_success=greedy.T)
  return states.replace(env=own_env), metrics


@functools.partial(jax.jit, static_argnames=("agent", "schedule"))
def _train(agent: Agent, env: env_lib.FrozenLake, keys: jax.Array, schedule: Schedule):
  states = init_states(agent, env, keys)
  states, metrics = advance(agent, keys, states, schedule, schedule.num_checkpoints, env)
  return TrainResult(success=metrics.success, episode_return=metrics.episode_return,
                     episode_length=metrics.episode_length,
                     greedy_success=metrics.greedy_success,
                     env_steps=states.stats.steps, agent_state=states)


def train(agent: Agent, env: env_lib.FrozenLake, keys, num_episodes: int, *,
          log_every: int = 100, eval_every: int | None = None) -> TrainResult:
  """Trains every seed for exactly `num_episodes` episodes, in one `jit`.

  Args:
    agent: an `Agent` (e.g. `lakejax.agents.q_learning()`); static.
    env: the `FrozenLake` every seed learns on.
    keys: `[seeds, 2] uint32` (or typed `[seeds]`) keys, one per seed.
    num_episodes: episodes per seed (static), a multiple of `log_every`.
    log_every: episodes per metrics window (static).
    eval_every: episodes between exact greedy-success checkpoints (static, a multiple of
      `log_every` dividing `num_episodes`); default: at most 100 checkpoints.

  Returns:
    A `TrainResult`: window means `[seeds, num_episodes // log_every]`, greedy success
    `[seeds, num_episodes // eval_every]`, `env_steps [seeds]`, final batched agent states.
    Pure and jittable: it can be `vmap`ped over hyperparameters or maps by the caller.
  """
  check_agent_env(agent, env)
  schedule = make_schedule(num_episodes, log_every, eval_every)
  return _train(agent, env, as_raw_keys(keys), schedule)


@functools.partial(jax.jit, static_argnames=("agent", "schedule"))
def _train_on_maps(agent: Agent, envs: env_lib.FrozenLake, keys: jax.Array, schedule: Schedule):
  num_maps, num_seeds = keys.shape[:2]
  flat_keys = keys.reshape(num_maps * num_seeds, 2)
  flat_envs = jax.tree.map(lambda x: jnp.repeat(x, num_seeds, axis=0), envs)
  states = jax.vmap(init_seed, in_axes=(None, 0, 0))(agent, flat_envs, flat_keys)
  # env=None: every run steps and is scored on the map its own state carries.
  states, metrics = advance(agent, flat_keys, states, schedule, schedule.num_checkpoints)
  result = TrainResult(success=metrics.success, episode_return=metrics.episode_return,
                       episode_length=metrics.episode_length,
                       greedy_success=metrics.greedy_success,
                       env_steps=states.stats.steps, agent_state=states)
  return jax.tree.map(lambda x: x.reshape((num_maps, num_seeds) + x.shape[1:]), result)


def train_on_maps(agent: Agent, envs: env_lib.FrozenLake, keys, num_episodes: int, *,
                  log_every: int = 100, eval_every: int | None = None) -> TrainResult:
  """`train` on many maps at once: every (map, seed) pair is one run of one flat batch.

  Equivalent to `jax.vmap(lambda e, k: train(agent, e, k, ...))(envs, keys)` but faster: under
  an outer `vmap` the runner's loop conditions become per-map and XLA selects every carried
  table on every step, while one flat batch of runs keeps the slot pool of `train`.

  Args:
    agent: an `Agent`; static.
    envs: a batched `FrozenLake` (`tiles: [maps, nrow, ncol]`, every other array leaf `[maps]`
      or `[maps, 3]`), one shape and time limit for all.
    keys: `[maps, seeds, 2] uint32`, a key per run.
    num_episodes, log_every, eval_every: as in `train`.

  Returns:
    A `TrainResult` whose arrays have leading axes `[maps, seeds]`.
  """
  if not isinstance(agent, Agent):
    raise ValueError(
        f"agent must be an Agent (e.g. lakejax.agents.q_learning()), got {type(agent).__name__}")
  if not isinstance(envs, env_lib.FrozenLake) or envs.tiles.ndim != 3:
    raise ValueError("envs must be a batched FrozenLake with tiles of shape [maps, nrow, ncol], "
                     f"got {getattr(getattr(envs, 'tiles', None), 'shape', type(envs).__name__)}")
  if not isinstance(keys, jax.Array):
    keys = np.asarray(keys)
  if jnp.issubdtype(keys.dtype, jax.dtypes.prng_key):
    keys = jax.random.key_data(keys)
  if keys.ndim != 3 or keys.shape[0] != envs.tiles.shape[0] or keys.shape[2] != 2 \
      or keys.dtype != np.uint32 or keys.shape[1] < 1:
    raise ValueError(f"keys must be [maps={envs.tiles.shape[0]}, seeds >= 1, 2] uint32, got "
                     f"shape {keys.shape} dtype {keys.dtype}")
  schedule = make_schedule(num_episodes, log_every, eval_every)
  return _train_on_maps(agent, envs, jnp.asarray(keys), schedule)


class Timing(NamedTuple):
  compile_s: float
  run_s: float


def train_timed(agent: Agent, env: env_lib.FrozenLake, keys, num_episodes: int, *,
                log_every: int = 100, eval_every: int | None = None):
  """`train`, with compile time and run time measured apart. Returns `(TrainResult, Timing)`."""
  check_agent_env(agent, env)
  schedule = make_schedule(num_episodes, log_every, eval_every)
  keys = as_raw_keys(keys)
  t0 = time.perf_counter()
  compiled = _train.lower(agent, env, keys, schedule).compile()
  t1 = time.perf_counter()
  result = jax.block_until_ready(compiled(env, keys))
  t2 = time.perf_counter()
  return result, Timing(compile_s=t1 - t0, run_s=t2 - t1)


# ------------------------------------------------------------------------------------------------
# The driver for long runs: chunks, progress, checkpoints, resume, devices, memory bounds.


def _tree_bytes(tree) -> int:
  return int(sum(np.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree)))


def estimate_memory(agent: Agent, env: env_lib.FrozenLake, num_seeds: int,
                    schedule: Schedule) -> dict[str, int]:
  """Bytes a run needs: host metrics, device agent states (in, out and scratch), keys, and the
  exact greedy evaluation (`solve.evaluate_policy` builds the `[S, A, S']` model per seed, with
  a `[S, A, 3, S']` one-hot on the way: 4 such tensors, which dominate on large maps)."""
  states = jax.eval_shape(lambda k: init_states(agent, env, k),
                          jax.ShapeDtypeStruct((num_seeds, 2), jnp.uint32))
  state_bytes = _tree_bytes(states)
  metrics_bytes = num_seeds * (3 * schedule.num_windows + schedule.num_checkpoints) * 4
  itemsize = np.dtype(env.success_rate.dtype).itemsize
  evaluation_bytes = num_seeds * 4 * env.num_states * env.num_actions * env.num_states * itemsize
  total = metrics_bytes + 3 * state_bytes + evaluation_bytes + num_seeds * 8
  return {"metrics": metrics_bytes, "agent_states": state_bytes,
          "evaluation": evaluation_bytes, "total": total}


def _fmt_bytes(n: float) -> str:
  for unit in ("B", "KiB", "MiB", "GiB"):
    if n < 1024 or unit == "GiB":
      return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
    n /= 1024
  return f"{n:.1f} GiB"


def available_memory_bytes() -> int:
  """Physical memory currently available (Linux `SC_AVPHYS_PAGES`), or 4 GiB if unknown."""
  try:
    return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
  except (ValueError, OSError, AttributeError):
    return 4 << 30


def check_memory(agent: Agent, env: env_lib.FrozenLake, num_seeds: int, schedule: Schedule,
                 max_memory_bytes: int | None = None) -> dict[str, int]:
  """Raises `ValueError` with the estimate and what would fit when a run would not fit."""
  if max_memory_bytes is not None and (not _is_int(max_memory_bytes) or max_memory_bytes < 1):
    raise ValueError(f"max_memory_bytes must be an int >= 1 or None, got {max_memory_bytes!r}")
  limit = int(0.8 * available_memory_bytes()) if max_memory_bytes is None else int(max_memory_bytes)
  need = estimate_memory(agent, env, num_seeds, schedule)
  if need["total"] > limit:
    per_seed = need["total"] / num_seeds
    max_seeds = int(limit // per_seed)
    per_episode = need["metrics"] / max(1, schedule.num_episodes)
    spare = limit - (need["total"] - need["metrics"])
    # At the same eval_every, metrics are linear in episodes: this many fit exactly.
    max_episodes = int(spare // per_episode) if spare > 0 else 0
    max_episodes -= max_episodes % schedule.eval_every
    raise ValueError(
        f"run needs about {_fmt_bytes(need['total'])} (metrics {_fmt_bytes(need['metrics'])}, "
        f"agent states {_fmt_bytes(need['agent_states'])} x3, greedy evaluation "
        f"{_fmt_bytes(need['evaluation'])}) but the limit is "
        f"{_fmt_bytes(limit)}; at most {max_seeds} seeds at {schedule.num_episodes} episodes, "
        f"or {max_episodes} episodes at {num_seeds} seeds (eval_every={schedule.eval_every}), "
        "would fit (or raise log_every)")
  return need


def env_config(env: env_lib.FrozenLake) -> dict:
  """A JSON-able description of an (unbatched) env."""
  return {"desc": env_lib.to_desc(env), "is_slippery": bool(env.is_slippery),
          "success_rate": float(env.success_rate),
          "reward_schedule": [float(x) for x in np.asarray(env.reward_schedule)],
          "max_episode_steps": env.max_episode_steps}


def _fingerprint(arrays) -> str:
  digest = hashlib.sha256()
  for a in jax.tree.leaves(arrays):
    a = np.asarray(a)
    digest.update(str((a.shape, a.dtype.str)).encode())
    digest.update(np.ascontiguousarray(a).tobytes())
  return digest.hexdigest()[:16]


def _program_fingerprint(agent: Agent, env: env_lib.FrozenLake) -> str:
  """Hash of the jaxprs of one `update` and of `greedy_policy`. It tells apart agents whose
  states look alike but whose programs differ: static flags, closed-over schedules (e.g.
  Q-learning's default epsilon decay, laid over its `num_episodes`), or another lakejax version."""
  key = jax.ShapeDtypeStruct((2,), jnp.uint32)
  state = jax.eval_shape(lambda k: init_seed(agent, env, k), key)
  text = str(jax.make_jaxpr(agent.update)(state, key))
  if agent.partial_update is not None:
    text += str(jax.make_jaxpr(agent.partial_update)(state, key))
  text += str(jax.make_jaxpr(agent.greedy_policy)(state))
  return hashlib.sha256(text.encode()).hexdigest()[:16]


def _seed_mesh(devices):
  devices = list(jax.devices() if devices is None else devices)
  return jax.sharding.Mesh(np.array(devices), ("seeds",))


def make_advance_fn(agent: Agent, env: env_lib.FrozenLake, schedule: Schedule,
                    chunk_checkpoints: int, mesh):
  """A jitted `(keys, states) -> (states, Metrics)` over `chunk_checkpoints` checkpoints, with
  the seed axis split over the devices of `mesh` (each device runs its own seeds)."""
  spec = jax.sharding.PartitionSpec("seeds")

  def local(keys, states):
    return advance(agent, keys, states, schedule, chunk_checkpoints, env)

  if mesh.size == 1:
    return jax.jit(local)
  # Seeds never talk to each other, so no varying-axis bookkeeping is needed.
  return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(spec, spec), out_specs=(spec, spec),
                               check_vma=False))


def _to_host(tree):
  """NumPy copies of (possibly sharded) arrays. With several processes
  (`jax.distributed.initialize`) each holds only its own devices' shards, so they are gathered
  first; every process then holds the whole result (and writes the same checkpoint)."""
  if jax.process_count() > 1:
    from jax.experimental import multihost_utils  # pylint: disable=g-import-not-at-top
    return jax.tree.map(np.asarray, multihost_utils.process_allgather(tree, tiled=True))
  return jax.device_get(tree)


def _pad_keys(keys: jax.Array, multiple: int) -> jax.Array:
  pad = (-keys.shape[0]) % multiple
  if pad:
    # Padding seeds are run and dropped; each seed's stream is its own, so they change nothing.
    keys = jnp.concatenate([keys, jnp.broadcast_to(keys[-1:], (pad, 2))], axis=0)
  return keys


def run_experiment(agent: Agent, env: env_lib.FrozenLake, keys, num_episodes: int, *,
                   log_every: int = 100, eval_every: int | None = None,
                   chunk_episodes: int | None = None, checkpoint_path: str | None = None,
                   resume: bool = False, config: dict | None = None, progress: bool = True,
                   devices=None, max_memory_bytes: int | None = None,
                   description: str | None = None, sweep: dict | None = None):
  """`train` for long runs: chunks of episodes, a progress bar with ETA, atomic checkpoints.

  Args:
    agent, env, keys, num_episodes, log_every, eval_every: as in `train`.
    chunk_episodes: episodes per chunk (a multiple of `eval_every` dividing `num_episodes`);
      default about 10 chunks. One compile serves every chunk.
    checkpoint_path: `.npz` file written atomically after every chunk (full carry: agent states,
      keys and metrics so far). None: no checkpoints.
    resume: continue from `checkpoint_path` if it exists. A checkpoint written for another
      config (agent, hyperparameters, env, seeds, keys, schedule or `config`) is refused.
    config: extra JSON-able identification of the run, compared on resume.
    progress: show a tqdm progress bar with ETA.
    devices: devices to split the seed axis over (default: all of `jax.devices()`).
    max_memory_bytes: refuse a run estimated to need more (default: 80% of available memory).
    sweep: optional `{param_name: [P] values}` over fields of the agent state's `params` (e.g.
      `{"c": [0, 0.5, 1.4]}`): every value runs with the same seed keys (common random numbers)
      in the same compiled batch, as one `vmap` of `P * seeds` runs.

  Returns:
    `(TrainResult, Timing)` with NumPy arrays; `Timing.run_s` excludes compilation and, on
    resume, counts only this process's chunks. With `sweep`, every array has a leading `[P]`
    axis before the seeds.
  """
  check_agent_env(agent, env)
  schedule = make_schedule(num_episodes, log_every, eval_every)
  keys = as_raw_keys(keys)
  seed_keys = keys
  sweep, num_values = _check_sweep(agent, env, sweep)
  if sweep:
    keys = jnp.tile(keys, (num_values, 1))
  num_seeds = keys.shape[0]
  if chunk_episodes is None:
    per = schedule.num_checkpoints
    chunk_checkpoints = next(d for d in range(1, per + 1) if per % d == 0 and per // d <= 10)
  else:
    if (not _is_int(chunk_episodes) or chunk_episodes < schedule.eval_every
        or chunk_episodes % schedule.eval_every or num_episodes % chunk_episodes):
      raise ValueError(
          f"chunk_episodes must be a multiple of eval_every ({schedule.eval_every}) dividing "
          f"num_episodes ({num_episodes}), got {chunk_episodes!r}")
    chunk_checkpoints = chunk_episodes // schedule.eval_every
  num_chunks = schedule.num_checkpoints // chunk_checkpoints
  if resume and checkpoint_path is None:
    raise ValueError("resume=True needs a checkpoint_path")
  # Checked now, not when the first chunk's checkpoint is written.
  if checkpoint_path is not None and (not isinstance(checkpoint_path, (str, os.PathLike))
                                      or not os.fspath(checkpoint_path)):
    raise ValueError(f"checkpoint_path must be a file path or None, got {checkpoint_path!r}")
  if config is not None:
    try:
      ok = isinstance(config, dict) and json.loads(json.dumps(config)) == config
    except (TypeError, ValueError):
      ok = False
    if not ok:
      raise ValueError(f"config must be a dict of JSON values (str keys), got {config!r:.200}")
  if devices is not None:
    if (not isinstance(devices, (list, tuple)) or not devices
        or not all(isinstance(d, jax.Device) for d in devices)):
      raise ValueError(f"devices must be a non-empty list of jax devices or None, got {devices!r}")
  check_memory(agent, env, num_seeds, schedule, max_memory_bytes)

  mesh = _seed_mesh(devices)
  padded = _pad_keys(keys, mesh.size)
  sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))
  padded = jax.device_put(padded, sharding)
  overrides = _sweep_overrides(sweep, seed_keys.shape[0], mesh.size)
  init_fn = jax.jit(lambda k, o: _with_params(init_states(agent, env, k), o),
                    out_shardings=sharding)
  states = init_fn(padded, overrides)
  identity = {
      "agent": agent.name, "env": env_config(env), "schedule": schedule._asdict(),
      "num_seeds": num_seeds, "keys": _fingerprint(keys),
      "initial_state": _fingerprint(jax.tree.map(lambda x: x[:1], states)),
      "program": _program_fingerprint(agent, env),
      "sweep": {k: [float(x) for x in v] for k, v in sweep.items()},
      "config": config or {},
  }

  windows_per_chunk = chunk_checkpoints * schedule.windows_per_checkpoint
  host = {
      "success": np.zeros((num_seeds, schedule.num_windows), np.float32),
      "episode_return": np.zeros((num_seeds, schedule.num_windows), np.float32),
      "episode_length": np.zeros((num_seeds, schedule.num_windows), np.float32),
      "greedy_success": np.zeros((num_seeds, schedule.num_checkpoints), np.float32),
  }
  start_chunk = 0
  elapsed_before = 0.0
  if resume and os.path.exists(checkpoint_path):
    arrays, meta = checkpoint.load_arrays(checkpoint_path)
    if meta.get("identity") != json.loads(json.dumps(identity)):
      theirs = meta.get("identity") if isinstance(meta.get("identity"), dict) else {}
      differ = sorted(k for k in set(identity) | set(theirs) if theirs.get(k) != json.loads(
          json.dumps(identity)).get(k))
      raise ValueError(
          f"checkpoint {checkpoint_path} was written for another run (differs in {differ}); "
          "use another checkpoint path or drop --resume")
    like = jax.eval_shape(lambda: jax.tree.map(lambda x: x[:num_seeds], states))
    restored = checkpoint.arrays_to_tree(arrays, "state", like)
    # Padding runs repeat the last run (same key, same params), so their state is its state.
    pad = padded.shape[0] - num_seeds
    restored = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]),
                            restored)
    states = jax.device_put(restored, sharding)
    for name in host:
      host[name] = arrays[f"metrics/{name}"]
    start_chunk = int(meta["chunks_done"])
    elapsed_before = float(meta.get("run_s", 0.0))

  compile_s = 0.0
  if start_chunk < num_chunks:
    advance_fn = make_advance_fn(agent, env, schedule, chunk_checkpoints, mesh)
    t0 = time.perf_counter()
    compiled = advance_fn.lower(padded, states).compile()
    compile_s = time.perf_counter() - t0

  bar = tqdm.tqdm(total=num_episodes, initial=start_chunk * chunk_checkpoints * schedule.eval_every,
                  unit="ep", desc=description or agent.name, disable=not progress,
                  dynamic_ncols=True, mininterval=1.0)
  run_s = 0.0
  try:
    for chunk in range(start_chunk, num_chunks):
      t1 = time.perf_counter()
      states, metrics = compiled(padded, states)
      metrics = _to_host(metrics)
      run_s += time.perf_counter() - t1
      w0, c0 = chunk * windows_per_chunk, chunk * chunk_checkpoints
      for name in ("success", "episode_return", "episode_length"):
        host[name][:, w0:w0 + windows_per_chunk] = getattr(metrics, name)[:num_seeds]
      host["greedy_success"][:, c0:c0 + chunk_checkpoints] = metrics.greedy_success[:num_seeds]
      if checkpoint_path is not None:
        arrays = checkpoint.tree_to_arrays(
            jax.tree.map(lambda x: x[:num_seeds], _to_host(states)), "state")
        arrays.update({f"metrics/{k}": v for k, v in host.items()})
        checkpoint.save_arrays(checkpoint_path, arrays, {
            "identity": identity, "chunks_done": chunk + 1, "num_chunks": num_chunks,
            "run_s": elapsed_before + run_s})
      bar.update(chunk_checkpoints * schedule.eval_every)
  finally:
    bar.close()
  final = jax.tree.map(lambda x: x[:num_seeds], _to_host(states))
  result = TrainResult(success=host["success"], episode_return=host["episode_return"],
                       episode_length=host["episode_length"],
                       greedy_success=host["greedy_success"],
                       env_steps=np.asarray(final.stats.steps), agent_state=final)
  if sweep:
    result = jax.tree.map(lambda x: np.reshape(x, (num_values, -1) + np.shape(x)[1:]), result)
  return result, Timing(compile_s=compile_s, run_s=run_s)


def _check_sweep(agent: Agent, env: env_lib.FrozenLake, sweep):
  """Validates `sweep` against the agent's params. Returns `(dict of float32 [P], P)`."""
  if sweep is not None and not isinstance(sweep, dict):
    raise ValueError(f"sweep must be a dict {{param_name: [values]}} or None, got {sweep!r}")
  if not sweep:
    return {}, 1
  params = jax.eval_shape(lambda: agent.init(jax.random.PRNGKey(0), env)).params
  names = sorted(k for k in params.keys()) if hasattr(params, "keys") else []
  lengths = set()
  out = {}
  for name, values in sweep.items():
    if name not in names:
      raise ValueError(f"sweep parameter {name!r} is not a field of {agent.name}'s params {names}")
    try:
      arr = np.asarray(values, np.float64)
    except (TypeError, ValueError):
      arr = np.zeros((0,))
    if arr.ndim != 1 or arr.size < 1 or not np.all(np.isfinite(arr)):
      raise ValueError(f"sweep[{name!r}] must be a non-empty 1-D list of finite numbers, got {values!r}")
    lengths.add(arr.size)
    out[name] = arr.astype(np.float32)
  if len(lengths) != 1:
    raise ValueError(f"sweep values must all have the same length, got lengths {sorted(lengths)}")
  return out, lengths.pop()


def _sweep_overrides(sweep: dict, num_seed_keys: int, num_devices: int) -> dict:
  """`{name: [P * seeds (+ padding)]}` per-run parameter values, sweep-major like the keys."""
  out = {}
  for name, values in sweep.items():
    flat = np.repeat(values, num_seed_keys)
    pad = (-flat.shape[0]) % num_devices
    out[name] = jnp.asarray(np.concatenate([flat, np.repeat(flat[-1:], pad)]))
  return out


def _with_params(states, overrides: dict):
  if not overrides:
    return states
  params = states.params.replace(**{k: v.astype(getattr(states.params, k).dtype)
                                    for k, v in overrides.items()})
  return states.replace(params=params)
