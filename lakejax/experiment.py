"""The driver for long runs: chunks, progress with ETA, checkpoint files, resume, devices, hosts.

`run_experiment` is `runner.train` cut into chunks of episodes. After every chunk the whole carry
(agent states and metrics so far) goes to one checkpoint file, written atomically; a rerun with
`resume=True` continues from it, bit for bit, and refuses a file written for another run (its
identity: agent program, hyperparameters, env, seeds, keys, layout and the caller's `config`).

The seed axis is split over devices with `shard_map`; with several processes
(`jax.distributed.initialize`) the shards are gathered before saving, and process 0 alone writes.
"""

from __future__ import annotations

import json
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import tqdm

from lakejax import checkpoint
from lakejax import env as env_lib
from lakejax import layout as layout_lib
from lakejax import memory
from lakejax import runner
from lakejax import sweep as sweep_lib
from lakejax.agents.base import Agent
from lakejax.agents.base import for_run
from lakejax.layout import RunLayout
from lakejax.runner import Timing
from lakejax.runner import TrainResult

METRIC_NAMES = ("success", "episode_return", "episode_length", "greedy_success")
REGRET_METRIC_NAMES = ("regret", "realized_regret")  # only in runs with regret=True


def metric_names(regret: bool = False) -> tuple[str, ...]:
  """The metrics a run records (and its checkpoint carries)."""
  return METRIC_NAMES + (REGRET_METRIC_NAMES if regret else ())


def env_config(env: env_lib.FrozenLake) -> dict:
  """A JSON-able description of an (unbatched) env."""
  return {"desc": env_lib.to_desc(env), "is_slippery": bool(env.is_slippery),
          "success_rate": float(env.success_rate),
          "reward_schedule": [float(x) for x in np.asarray(env.reward_schedule)],
          "max_episode_steps": env.max_episode_steps}


def fingerprint(arrays) -> str:
  """A short hash of a pytree's shapes, dtypes and bytes."""
  import hashlib  # pylint: disable=g-import-not-at-top

  digest = hashlib.sha256()
  for a in jax.tree.leaves(arrays):
    a = np.asarray(a)
    digest.update(str((a.shape, a.dtype.str)).encode())
    digest.update(np.ascontiguousarray(a).tobytes())
  return digest.hexdigest()[:16]


def program_fingerprint(agent: Agent, env: env_lib.FrozenLake, regret: bool = False) -> str:
  """Hash of the jaxprs of one `update` (and `partial_update`) and of `greedy_policy`. It tells
  apart agents whose states look alike but whose programs differ: static flags, closed-over
  schedules, or another lakejax version."""
  import hashlib  # pylint: disable=g-import-not-at-top

  key = jax.ShapeDtypeStruct((2,), jnp.uint32)
  state = jax.eval_shape(lambda k: runner.init_seed(agent, env, k), key)
  text = str(jax.make_jaxpr(agent.update)(state, key))
  if agent.partial_update is not None:
    text += str(jax.make_jaxpr(agent.partial_update)(state, key))
  text += str(jax.make_jaxpr(agent.greedy_policy)(state))
  if agent.begin_episode is not None:
    text += str(jax.make_jaxpr(agent.begin_episode)(state, key))
    text += str(jax.make_jaxpr(agent.step_in_episode)(state, key))
  if regret:
    text += str(jax.make_jaxpr(agent.episode_policy)(state))
  return hashlib.sha256(text.encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------------------------
# Options, checked before anything compiles.


def chunk_evals_of(layout: RunLayout, chunk_episodes) -> int:
  """Evaluation periods per chunk: `chunk_episodes // eval_every`, default about 10 chunks."""
  if chunk_episodes is None:
    per = layout.num_evals
    return next(d for d in range(1, per + 1) if per % d == 0 and per // d <= 10)
  if (not layout_lib.is_int(chunk_episodes) or chunk_episodes < layout.eval_every
      or chunk_episodes % layout.eval_every or layout.num_episodes % chunk_episodes):
    raise ValueError(
        f"chunk_episodes must be a multiple of eval_every ({layout.eval_every}) dividing "
        f"num_episodes ({layout.num_episodes}), got {chunk_episodes!r}")
  return chunk_episodes // layout.eval_every


def _check_options(checkpoint_path, resume, config, devices) -> None:
  if resume and checkpoint_path is None:
    raise ValueError("resume=True needs a checkpoint_path")
  if checkpoint_path is not None and (not isinstance(checkpoint_path, (str, os.PathLike))
                                      or not os.fspath(checkpoint_path)):
    raise ValueError(f"checkpoint_path must be a file path or None, got {checkpoint_path!r}")
  if checkpoint_path is not None and os.path.isdir(checkpoint_path):
    raise ValueError(f"checkpoint_path {os.fspath(checkpoint_path)!r} is a folder; give a file "
                     "path such as results/run.npz")
  if config is not None:
    try:
      ok = isinstance(config, dict) and json.loads(json.dumps(config)) == config
    except (TypeError, ValueError):
      ok = False
    if not ok:
      raise ValueError(f"config must be a dict of JSON values (str keys), got {config!r:.200}")
  if devices is not None and (not isinstance(devices, (list, tuple)) or not devices
                              or not all(isinstance(d, jax.Device) for d in devices)):
    raise ValueError(f"devices must be a non-empty list of jax devices or None, got {devices!r}")


# ------------------------------------------------------------------------------------------------
# Devices and hosts.


def seed_mesh(devices=None) -> jax.sharding.Mesh:
  devices = list(jax.devices() if devices is None else devices)
  return jax.sharding.Mesh(np.array(devices), ("seeds",))


def make_advance_fn(agent: Agent, env: env_lib.FrozenLake, layout: RunLayout, chunk_evals: int,
                    mesh, regret: bool = False, given_optimum: bool = False):
  """A jitted `(keys, states) -> (states, Metrics)` over `chunk_evals` evaluation periods, with
  the seed axis split over the devices of `mesh` (each device runs its own seeds). With
  `given_optimum`, `(keys, states, optimal_value [seeds] float32) -> ...`: each seed's `V*` for
  its regret is an input, split over the devices like the keys (see `runner.advance`)."""
  spec = jax.sharding.PartitionSpec("seeds")

  def local(keys, states, *optimal_value):
    return runner.advance(agent, keys, states, layout, chunk_evals, env, regret=regret,
                          optimal_value=optimal_value[0] if optimal_value else None)

  if mesh.size == 1:
    return jax.jit(local)
  # Seeds never talk to each other, so no varying-axis bookkeeping is needed.
  in_specs = (spec,) * (3 if given_optimum else 2)
  return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=in_specs, out_specs=(spec, spec),
                               check_vma=False))


def _identity(*leaves):
  return leaves


def to_host(tree):
  """NumPy copies of (possibly sharded) arrays. With several processes each holds only its own
  devices' shards, so they are gathered first; every process then holds the whole result."""
  if jax.process_count() > 1:
    leaves, treedef = jax.tree.flatten(tree)
    spread = [i for i, x in enumerate(leaves) if isinstance(x, jax.Array)
              and not x.is_fully_addressable and isinstance(x.sharding, jax.sharding.NamedSharding)]
    if spread:
      # One program gathers every sharded leaf: `multihost_utils.process_allgather` launches a
      # collective (and compiles a program) per leaf, hundreds for an agent's state.
      whole = jax.jit(_identity, out_shardings=tuple(
          leaves[i].sharding.update(spec=jax.sharding.PartitionSpec()) for i in spread))(
              *[leaves[i] for i in spread])
      for i, x in zip(spread, whole):
        leaves[i] = x.addressable_data(0)
    if any(isinstance(x, jax.Array) and not x.is_fully_addressable for x in leaves):
      from jax.experimental import multihost_utils  # pylint: disable=g-import-not-at-top
      leaves = multihost_utils.process_allgather(leaves, tiled=True)
    return jax.tree.unflatten(treedef, [np.asarray(x) for x in leaves])
  return jax.device_get(tree)


def writes_files() -> bool:
  """Whether this process writes result files: process 0 alone, so hosts never race."""
  return jax.process_index() == 0


def _pad_keys(keys: jax.Array, multiple: int) -> jax.Array:
  pad = (-keys.shape[0]) % multiple
  if pad:
    # Padding seeds are run and dropped; each seed's stream is its own, so they change nothing.
    keys = jnp.concatenate([keys, jnp.broadcast_to(keys[-1:], (pad, 2))], axis=0)
  return keys


# ------------------------------------------------------------------------------------------------
# Checkpoint files: the carry between chunks.


class Progress(NamedTuple):
  """What a checkpoint file holds besides the agent states."""

  metrics: dict  # name -> [runs, windows or evals] float32, zeros where not yet run
  chunks_done: int
  run_s: float  # seconds spent running chunks, over every process that worked on the run
  # Seconds to lower and compile the run's chunk program, as measured by the process that last
  # ran chunks of it; None where the file does not record it.
  compile_s: float | None = None


def _empty_progress(num_runs: int, layout: RunLayout, regret: bool = False) -> Progress:
  shape = {"greedy_success": (num_runs, layout.num_evals)}
  return Progress(
      metrics={name: np.zeros(shape.get(name, (num_runs, layout.num_windows)), np.float32)
               for name in metric_names(regret)},
      chunks_done=0, run_s=0.0)


def restore_checkpoint(path: str, identity: dict, states_like, layout: RunLayout,
                       regret: bool = False):
  """`(host states, Progress)` from the checkpoint at `path`; `ValueError` saying what to do
  when it belongs to another run or cannot be read."""
  try:
    arrays, meta = checkpoint.load_arrays(path)
  except ValueError as e:
    raise ValueError(f"{e}; delete {path} to start this run over") from None
  if meta.get("identity") != identity:
    theirs = meta.get("identity") if isinstance(meta.get("identity"), dict) else {}
    differ = sorted(k for k in set(identity) | set(theirs) if theirs.get(k) != identity.get(k))
    raise ValueError(
        f"checkpoint {path} was written for another run (differs in {differ}); use another "
        "output path, or delete the file to start this run over")
  try:
    states = checkpoint.arrays_to_tree(arrays, "state", states_like)
    progress = _empty_progress(jax.tree.leaves(states_like)[0].shape[0], layout, regret)
    for name, empty in progress.metrics.items():
      value = arrays[f"metrics/{name}"]
      if value.shape != empty.shape or value.dtype != empty.dtype:
        raise ValueError(f"metrics/{name} has shape {value.shape}, expected {empty.shape}")
      progress.metrics[name] = value
    chunks_done, run_s = int(meta["chunks_done"]), float(meta["run_s"])
    compile_s = meta.get("compile_s")  # absent from files that predate its record
    compile_s = None if compile_s is None else float(compile_s)
  except (KeyError, TypeError, ValueError) as e:
    raise ValueError(f"checkpoint {path} is damaged ({e}); delete it to start this run over") from e
  return states, progress._replace(chunks_done=chunks_done, run_s=run_s, compile_s=compile_s)


def checkpoint_progress(path) -> tuple[int, int] | None:
  """`(chunks_done, num_chunks)` of the checkpoint at `path`, from its metadata alone; None
  where there is no file or it cannot be read (a run then says so when it resumes)."""
  try:
    meta = checkpoint.load_meta(path)
    return int(meta["chunks_done"]), int(meta["num_chunks"])
  except (FileNotFoundError, ValueError, KeyError, TypeError):
    return None


def save_checkpoint(path: str, identity: dict, host_states, progress: Progress,
                    num_chunks: int) -> None:
  """Writes the carry after a chunk, atomically (process 0 only: see `writes_files`)."""
  arrays = checkpoint.tree_to_arrays(host_states, "state")
  arrays.update({f"metrics/{k}": v for k, v in progress.metrics.items()})
  checkpoint.save_arrays(path, arrays, {
      "identity": identity, "chunks_done": progress.chunks_done, "num_chunks": num_chunks,
      "run_s": progress.run_s, "compile_s": progress.compile_s})


# ------------------------------------------------------------------------------------------------
# The driver.


class PreparedRun(NamedTuple):
  """A run checked whole and laid out, nothing compiled yet (`prepare_run`)."""

  agent: Agent  # laid over the run (`for_run`)
  env: env_lib.FrozenLake
  maps: int | None  # the number of maps of a batched env, None for one env
  layout: RunLayout
  keys: jax.Array  # [runs, 2]: seed keys, tiled over the sweep's values
  seed_keys: jax.Array  # [seeds or maps * seeds, 2]
  sweep: dict
  num_values: int
  chunk_evals: int
  one_env: env_lib.FrozenLake  # the first map, for shape-only work
  regret: bool
  optimal_value: np.ndarray | None  # [] or [maps] float64 V* for the regret; None: the runner's DP
  checkpoint_path: str | None
  resume: bool
  config: dict | None
  progress: bool
  devices: list | None
  description: str | None


def prepare_run(agent: Agent, env: env_lib.FrozenLake, keys, num_episodes: int, *,
                log_every: int = 100, eval_every: int | None = None,
                chunk_episodes: int | None = None, checkpoint_path: str | None = None,
                resume: bool = False, config: dict | None = None, progress: bool = True,
                devices=None, max_memory_bytes: int | None = None,
                description: str | None = None, sweep: dict | None = None,
                regret: bool = False, optimal_value=None) -> PreparedRun:
  """Every check of `run_experiment`, in Python, before anything compiles; the arguments as
  `run_experiment` takes them. `ValueError` names the argument and the allowed range."""
  maps = _check_agent_env_or_maps(agent, env)
  layout_lib.check_regret(agent, regret)
  layout = layout_lib.make_layout(num_episodes, log_every, eval_every)
  agent = for_run(agent, layout.num_episodes)
  seed_keys = _seed_keys(keys, maps)
  # The first map stands for all in the shape-only checks (host indexing: no compile).
  one_env = env if maps is None else jax.tree.map(lambda x: jnp.asarray(np.asarray(x)[0]), env)
  sweep, num_values = sweep_lib.check_sweep(agent, one_env, sweep)
  if sweep and maps is not None:
    raise ValueError("sweep over a batch of maps is not supported: run one sweep per map")
  keys = jnp.tile(seed_keys, (num_values, 1)) if sweep else seed_keys
  chunk_evals = chunk_evals_of(layout, chunk_episodes)
  _check_options(checkpoint_path, resume, config, devices)
  memory.check_memory(agent, one_env, keys.shape[0], layout, max_memory_bytes, regret)
  optimal_value = check_optimal_value(optimal_value, regret, maps)
  return PreparedRun(agent=agent, env=env, maps=maps, layout=layout, keys=keys,
                     seed_keys=seed_keys, sweep=sweep, num_values=num_values,
                     chunk_evals=chunk_evals, one_env=one_env, regret=bool(regret),
                     optimal_value=optimal_value,
                     checkpoint_path=checkpoint_path, resume=resume, config=config,
                     progress=progress, devices=devices, description=description)


def run_experiment(agent: Agent, env: env_lib.FrozenLake, keys, num_episodes: int, *,
                   log_every: int = 100, eval_every: int | None = None,
                   chunk_episodes: int | None = None, checkpoint_path: str | None = None,
                   resume: bool = False, config: dict | None = None, progress: bool = True,
                   devices=None, max_memory_bytes: int | None = None,
                   description: str | None = None, sweep: dict | None = None,
                   regret: bool = False, optimal_value=None):
  """`train` for long runs: chunks of episodes, a progress bar with ETA, atomic checkpoints.

  Args:
    agent, env, keys, num_episodes, log_every, eval_every: as in `train`; or, as in
      `train_on_maps`, an env batched over maps with keys `[maps, seeds, 2]` (every (map, seed)
      pair one run; results lead with `[maps, seeds]`).
    chunk_episodes: episodes per chunk (a multiple of `eval_every` dividing `num_episodes`);
      default about 10 chunks. One compile serves every chunk.
    checkpoint_path: `.npz` file written atomically after every chunk (full carry: agent states
      and metrics so far). None: no checkpoint file.
    resume: continue from `checkpoint_path` if it exists. A file written for another run
      (agent, hyperparameters, env, seeds, keys, layout or `config`) is refused.
    config: extra JSON-able identification of the run, compared on resume.
    progress: show a tqdm progress bar with ETA.
    devices: devices to split the seed axis over (default: all of `jax.devices()`).
    max_memory_bytes: refuse a run estimated to need more (default: 80% of available memory).
    description: the progress bar's label (default: the agent's name).
    sweep: optional `{param_name: [P] values}` over fields of the agent state's `params` (e.g.
      `{"c": [0, 0.5, 1.4]}`): every value runs with the same seed keys (common random numbers)
      in the same compiled batch, as one `vmap` of `P * seeds` runs (see `lakejax.sweep`).
    regret: as in `train` (static): also record `regret` and `realized_regret`, which the
      checkpoint then carries.
    optimal_value: with `regret`, the `V*` its regret is measured from: a number for one env,
      `[maps]` for a batch of maps (e.g. `study.exact_optimum(env)`, float64), rounded once to
      float32 and given to every run of its map (recorded in the checkpoint's identity). None:
      the runner's float32 DP of each run's env.

  Returns:
    `(TrainResult, Timing)` with NumPy arrays. `Timing.run_s` is the time spent running chunks
    (compilation excluded) summed over every process that worked on this checkpoint file, so a
    resumed run reports its whole cost; `Timing.compile_s` is the time to lower and compile the
    run's chunk program, as measured by the process that last ran chunks of it and recorded in
    the checkpoint (a complete file reports it without compiling; a program compiled earlier in
    this process reports what compiling it took then; None where a file does not record it).
    With `sweep`, every array has a leading `[P]` axis.
  """
  return run_prepared(prepare_run(
      agent, env, keys, num_episodes, log_every=log_every, eval_every=eval_every,
      chunk_episodes=chunk_episodes, checkpoint_path=checkpoint_path, resume=resume,
      config=config, progress=progress, devices=devices, max_memory_bytes=max_memory_bytes,
      description=description, sweep=sweep, regret=regret, optimal_value=optimal_value))


def check_optimal_value(optimal_value, regret: bool, maps: int | None):
  """`optimal_value` as a float64 array, `[]` for one env or `[maps]`, each in [0, 1]; None
  stays None. `ValueError` if it is given without `regret` or has another shape."""
  if optimal_value is None:
    return None
  if not regret:
    raise ValueError("optimal_value is the V* of the regret: give it with regret=True")
  try:
    value = np.asarray(optimal_value, np.float64)
  except (TypeError, ValueError):
    value = None
  want = () if maps is None else (maps,)
  if value is None or value.shape != want or not np.all((value >= 0) & (value <= 1)):
    raise ValueError(f"optimal_value must be success probabilities in [0, 1] of shape {want} "
                     f"({'one env' if maps is None else f'{maps} maps'}), got {optimal_value!r}")
  return value


def with_optimal_value(run: PreparedRun, optimal_value) -> PreparedRun:
  """`run` measuring its regret from `optimal_value` (checked as `run_experiment` checks it),
  for a caller that computes `V*` after the run's checks; None leaves `run` as it is."""
  if optimal_value is None:
    return run
  return run._replace(optimal_value=check_optimal_value(optimal_value, run.regret, run.maps))


def _run_optima(run: PreparedRun, num_runs: int) -> np.ndarray | None:
  """`[runs]` float32 `V*` of each run (a map's runs share its value), or None."""
  value = run.optimal_value  # checked by prepare_run or with_optimal_value
  if value is None:
    return None
  value = value.astype(np.float32)  # rounded once, from float64
  if run.maps is None:
    return np.full((num_runs,), value, np.float32)
  return np.repeat(value, num_runs // run.maps)  # (map, seed) runs are map-major


def run_prepared(run: PreparedRun):
  """Runs (or resumes) a `prepare_run`: `(TrainResult, Timing)` as `run_experiment` returns."""
  agent, env, maps, layout, keys, regret = run.agent, run.env, run.maps, run.layout, run.keys, run.regret
  checkpoint_path, chunk_evals = run.checkpoint_path, run.chunk_evals
  num_runs = keys.shape[0]
  num_chunks = layout.num_evals // chunk_evals
  mesh = seed_mesh(run.devices)
  sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))
  padded = jax.device_put(_pad_keys(keys, mesh.size), sharding)
  optima = _run_optima(run, num_runs)  # [runs] float32 or None
  inputs = (padded,)
  if optima is not None:  # padding runs repeat the last run's value, as their keys do
    tail = np.repeat(optima[-1:], padded.shape[0] - num_runs)
    inputs += (jax.device_put(np.concatenate([optima, tail]), sharding),)
  overrides = sweep_lib.sweep_overrides(run.sweep, run.seed_keys.shape[0], mesh.size)
  states = _initial_states(agent, env, maps, num_runs, padded, overrides, sharding)
  identity = json.loads(json.dumps({
      "agent": agent.name,
      "env": env_config(env) if maps is None else {"maps": maps, "arrays": fingerprint(env)},
      "layout": layout._asdict(), "num_seeds": num_runs, "keys": fingerprint(keys),
      "initial_state": fingerprint(jax.tree.map(lambda x: x[:1], states)),
      "program": program_fingerprint(agent, run.one_env, regret),
      "sweep": {k: [float(x) for x in v] for k, v in run.sweep.items()},
      "config": run.config or {}, "regret": regret,
      **({} if optima is None else {"optimal_value": fingerprint(optima)}),
  }))

  done = _empty_progress(num_runs, layout, regret)
  if run.resume and os.path.exists(checkpoint_path):
    like = jax.eval_shape(lambda: jax.tree.map(lambda x: x[:num_runs], states))
    restored, done = restore_checkpoint(os.fspath(checkpoint_path), identity, like, layout,
                                        regret)
    # Padding runs repeat the last run (same key, same params), so their state is its state.
    pad = padded.shape[0] - num_runs
    restored = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]),
                            restored)
    states = jax.device_put(restored, sharding)

  if done.chunks_done < num_chunks:
    compiled, compile_s = _compiled_advance(agent, env if maps is None else None, layout,
                                            chunk_evals, mesh, regret, inputs, states)
    done = done._replace(compile_s=compile_s)
    bar = tqdm.tqdm(total=layout.num_episodes,
                    initial=done.chunks_done * chunk_evals * layout.eval_every, unit="ep",
                    desc=run.description or agent.name, disable=not run.progress,
                    dynamic_ncols=True, mininterval=1.0)
    with bar:
      states, done = _run_chunks(compiled, inputs, states, done, layout, chunk_evals, num_chunks,
                                 num_runs, regret, checkpoint_path, identity, bar)
  final = jax.tree.map(lambda x: x[:num_runs], to_host(states))
  model_steps = None if agent.model_steps is None else np.asarray(agent.model_steps(final))
  result = TrainResult(**done.metrics, env_steps=np.asarray(final.stats.steps),
                       model_steps=model_steps, agent_state=final)
  if run.sweep or maps is not None:
    lead = run.num_values if run.sweep else maps
    result = jax.tree.map(lambda x: np.reshape(x, (lead, -1) + np.shape(x)[1:]), result)
  return result, Timing(compile_s=done.compile_s, run_s=done.run_s)


# Compiled chunk programs by their lowered program text (exact: shapes, shardings, constants), so
# that runs of one program in one process (the seed batches of a `study.Until` arm) compile once;
# each with the seconds its lowering and compiling took, which every run of it reports.
_COMPILED: dict = {}
_MAX_COMPILED = 8


def _compiled_advance(agent, shared_env, layout, chunk_evals, mesh, regret, inputs, states):
  """`(compiled chunk program, seconds its lowering and compiling took)`; `inputs`: `(padded
  keys,)`, or `(padded keys, [runs] V*)`. A program compiled earlier in this process is reused
  with the seconds it took then, so a run's compile time does not depend on what ran before."""
  import hashlib  # pylint: disable=g-import-not-at-top

  t0 = time.perf_counter()
  keys, *optima = inputs
  lowered = make_advance_fn(agent, shared_env, layout, chunk_evals, mesh, regret,
                            given_optimum=bool(optima)).lower(keys, states, *optima)
  key = hashlib.sha256(lowered.as_text().encode()).hexdigest()
  if key not in _COMPILED:
    if len(_COMPILED) >= _MAX_COMPILED:
      _COMPILED.pop(next(iter(_COMPILED)))
    compiled = lowered.compile()
    _COMPILED[key] = (compiled, time.perf_counter() - t0)
  return _COMPILED[key]


def _run_chunks(compiled, inputs, states, done: Progress, layout: RunLayout, chunk_evals: int,
                num_chunks: int, num_runs: int, regret: bool, checkpoint_path, identity: dict,
                bar):
  """Runs the chunks not done yet, saving after each; returns `(states, Progress)`."""
  windows_per_chunk = chunk_evals * layout.windows_per_eval
  for chunk in range(done.chunks_done, num_chunks):
    t1 = time.perf_counter()
    keys, *optima = inputs
    states, metrics = compiled(keys, states, *optima)
    metrics = to_host(metrics)
    elapsed = time.perf_counter() - t1
    for name in metric_names(regret):
      span = chunk_evals if name == "greedy_success" else windows_per_chunk
      done.metrics[name][:, chunk * span:(chunk + 1) * span] = getattr(metrics, name)[:num_runs]
    done = done._replace(chunks_done=chunk + 1, run_s=done.run_s + elapsed)
    if checkpoint_path is not None:
      host_states = jax.tree.map(lambda x: x[:num_runs], to_host(states))
      if writes_files():
        save_checkpoint(os.fspath(checkpoint_path), identity, host_states, done, num_chunks)
    bar.update(chunk_evals * layout.eval_every)
  return states, done


def _seed_keys(keys, maps: int | None) -> jax.Array:
  """`[runs, 2]` raw keys: `[seeds, 2]` for one env, `[maps, seeds, 2]` flattened map-major."""
  if maps is None:
    return layout_lib.as_raw_keys(keys)
  try:
    seed_keys = layout_lib.as_raw_keys(keys, batch_ndim=2)
  except ValueError:
    seed_keys = None
  if seed_keys is None or seed_keys.shape[0] != maps:
    raise ValueError(f"env is batched over {maps} maps, so keys must be [maps={maps}, seeds, 2] "
                     f"uint32, got shape {getattr(keys, 'shape', type(keys).__name__)}")
  return seed_keys.reshape(-1, 2)  # (map, seed) pairs, map-major: one run each


def _initial_states(agent: Agent, env, maps: int | None, num_runs: int, padded: jax.Array,
                    overrides: dict, sharding):
  """The runs' initial agent states (`padded` rows beyond `num_runs` repeat the last run),
  sharded, with the sweep's values applied."""
  if maps is None:
    return jax.jit(lambda k, o: sweep_lib.with_params(runner.init_states(agent, env, k), o),
                   out_shardings=sharding)(padded, overrides)
  # Every run carries its own map in its state; the step loop reads it from there.
  run_envs = jax.tree.map(lambda x: jnp.repeat(x, num_runs // maps, axis=0), env)
  run_envs = jax.tree.map(lambda x: jnp.concatenate(
      [x, jnp.repeat(x[-1:], padded.shape[0] - num_runs, axis=0)]), run_envs)
  return jax.jit(lambda k: jax.vmap(runner.init_seed, in_axes=(None, 0, 0))(agent, run_envs, k),
                 out_shardings=sharding)(padded)


def _check_agent_env_or_maps(agent: Agent, env) -> int | None:
  """Checks agent and env; returns the number of maps of a batched env, None for one env."""
  if isinstance(env, env_lib.FrozenLake) and env.tiles.ndim == 3:
    layout_lib.check_agent(agent)
    return int(env.tiles.shape[0])
  layout_lib.check_agent_env(agent, env)
  return None
