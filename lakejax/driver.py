"""The driver for long runs: chunks, progress with ETA, checkpoint files, resume, devices, hosts.

`run_experiment` is `runner.train` cut into chunks of episodes, configured by one `RunConfig`.
After every chunk the whole carry (agent states and metrics so far) goes to one checkpoint file,
written atomically; a rerun with `resume=True` continues from it, bit for bit, and refuses a file
written for another run (its identity: agent program, hyperparameters, env, seeds, keys, layout
and the caller's `config`).

The seed axis is split over devices with `shard_map`; with several processes
(`jax.distributed.initialize`) the shards are gathered before saving, and process 0 alone writes.

The layers below, each one idea: `lakejax.runner` (the pure runner), `lakejax._src.identity`
(what a checkpoint is compared against), `lakejax._src.sharding` (devices and hosts),
`lakejax._src.programs` (the compiled chunk program), `lakejax._src.carry` (what a checkpoint
holds) and `lakejax.checkpoint` (the file format).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import tqdm

from lakejax import env as env_lib
from lakejax import layout as layout_lib
from lakejax import memory
from lakejax import runner
from lakejax import sweep as sweep_lib
from lakejax._src import carry
from lakejax._src import identity as identity_lib
from lakejax._src import programs
from lakejax._src import sharding as sharding_lib
from lakejax._src.sharding import writes_files
from lakejax.agents.base import Agent
from lakejax.agents.base import for_run
from lakejax.layout import RunLayout
from lakejax.runner import Timing
from lakejax.runner import TrainResult

__all__ = (
    "PreparedRun",
    "RunConfig",
    "prepare_run",
    "run_experiment",
    "run_prepared",
    "with_optimal_value",
    "writes_files",
)


@dataclasses.dataclass(frozen=True)
class RunConfig:
  """How a long run is laid out and driven: every option of `run_experiment` but the agent, env
  and keys. Checked whole on construction; `ValueError` names the option and the allowed range.

  Attributes: as the arguments of `run_experiment`.
  """

  num_episodes: int
  log_every: int = 100
  eval_every: int | None = None
  chunk_episodes: int | None = None
  checkpoint_path: str | os.PathLike | None = None
  resume: bool = False
  config: dict | None = None
  progress: bool = True
  devices: list | tuple | None = None
  max_memory_bytes: int | None = None
  description: str | None = None
  sweep: dict | None = None
  regret: bool = False
  optimal_value: object = None

  def __post_init__(self):
    layout = self.layout  # checks num_episodes, log_every, eval_every
    if not isinstance(self.regret, (bool, np.bool_)):
      raise ValueError(f"regret must be a bool, got {self.regret!r}")
    object.__setattr__(self, "regret", bool(self.regret))
    _chunk_evals(layout, self.chunk_episodes)
    _check_options(self.checkpoint_path, self.resume, self.config, self.devices)
    if self.optimal_value is not None and not self.regret:
      raise ValueError("optimal_value is the V* of the regret: give it with regret=True")

  @property
  def layout(self) -> RunLayout:
    return layout_lib.make_layout(self.num_episodes, self.log_every, self.eval_every)

  @property
  def chunk_evals(self) -> int:
    """Evaluation periods per chunk: `chunk_episodes // eval_every`, default about 10 chunks."""
    return _chunk_evals(self.layout, self.chunk_episodes)


def _chunk_evals(layout: RunLayout, chunk_episodes) -> int:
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


class PreparedRun(NamedTuple):
  """A run checked whole and laid out, nothing compiled yet (`prepare_run`)."""

  options: RunConfig
  agent: Agent  # laid over the run (`agents.for_run`)
  env: env_lib.FrozenLake  # unbatched, or batched over `maps`
  maps: int | None  # the number of maps of a batched env, None for one env
  layout: RunLayout
  keys: jax.Array  # [runs, 2]: seed keys, tiled once per sweep value
  seed_keys: jax.Array  # [seeds, 2] (maps: [maps * seeds, 2], map-major)
  sweep: dict  # {name: [P] float32}, {} without a sweep
  num_values: int  # P, 1 without a sweep
  one_env: env_lib.FrozenLake  # unbatched: the env, or the first map
  optimal_value: np.ndarray | None  # float64 [] or [maps], checked


def prepare_run(agent: Agent, env: env_lib.FrozenLake, keys, options: RunConfig) -> PreparedRun:
  """Every check of a run that needs its agent, env and keys, in Python, before anything
  compiles (`options` checked itself on construction). `ValueError` names the argument."""
  maps = _check_agent_env_or_maps(agent, env)
  layout_lib.check_regret(agent, options.regret)
  layout = options.layout
  agent = for_run(agent, layout.num_episodes)
  if maps is None:
    seed_keys = layout_lib.as_raw_keys(keys)
  else:  # (map, seed) pairs, map-major: one run each
    seed_keys = layout_lib.as_map_keys(keys, maps).reshape(-1, 2)
  # The first map stands for all in the shape-only checks (host indexing: no compile).
  one_env = env if maps is None else jax.tree.map(lambda x: jnp.asarray(np.asarray(x)[0]), env)
  sweep, num_values = sweep_lib.check_sweep(agent, one_env, options.sweep)
  if sweep and maps is not None:
    raise ValueError("sweep over a batch of maps is not supported: run one sweep per map")
  keys = jnp.tile(seed_keys, (num_values, 1)) if sweep else seed_keys
  memory.check_memory(agent, one_env, keys.shape[0], layout, options.max_memory_bytes,
                      options.regret, per_run_env=maps is not None)
  optimal_value = _check_optimal_value(options.optimal_value, options.regret, maps)
  return PreparedRun(options=options, agent=agent, env=env, maps=maps, layout=layout, keys=keys,
                     seed_keys=seed_keys, sweep=sweep, num_values=num_values, one_env=one_env,
                     optimal_value=optimal_value)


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

  Every option but `agent`, `env` and `keys` goes into one `RunConfig`, checked there.

  Returns:
    `(TrainResult, Timing)` with NumPy arrays. `Timing.run_s` is the time spent running chunks
    (compilation excluded) summed over every process that worked on this checkpoint file, so a
    resumed run reports its whole cost; `Timing.compile_s` is the time to lower and compile the
    run's chunk program, as measured by the process that last ran chunks of it and recorded in
    the checkpoint (a complete file reports it without compiling; a program compiled earlier in
    this process reports what compiling it took then; None where a file does not record it).
    With `sweep`, every array has a leading `[P]` axis.
  """
  options = RunConfig(
      num_episodes, log_every=log_every, eval_every=eval_every, chunk_episodes=chunk_episodes,
      checkpoint_path=checkpoint_path, resume=resume, config=config, progress=progress,
      devices=devices, max_memory_bytes=max_memory_bytes, description=description, sweep=sweep,
      regret=regret, optimal_value=optimal_value)
  return run_prepared(prepare_run(agent, env, keys, options))


def _check_optimal_value(optimal_value, regret: bool, maps: int | None):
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
  return run._replace(optimal_value=_check_optimal_value(
      optimal_value, run.options.regret, run.maps))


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
  agent, env, maps, layout, keys = run.agent, run.env, run.maps, run.layout, run.keys
  options = run.options
  regret, checkpoint_path = options.regret, options.checkpoint_path
  chunk_evals = options.chunk_evals
  num_runs = keys.shape[0]
  num_chunks = layout.num_evals // chunk_evals
  mesh = sharding_lib.seed_mesh(options.devices)
  sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))
  padded = jax.device_put(sharding_lib.pad_keys(keys, mesh.size), sharding)
  optima = _run_optima(run, num_runs)  # [runs] float32 or None
  inputs = (padded,)
  if optima is not None:  # padding runs repeat the last run's value, as their keys do
    tail = np.repeat(optima[-1:], padded.shape[0] - num_runs)
    inputs += (jax.device_put(np.concatenate([optima, tail]), sharding),)
  overrides = sweep_lib.sweep_overrides(run.sweep, run.seed_keys.shape[0], mesh.size)
  states = _initial_states(agent, env, maps, num_runs, padded, overrides, sharding)
  identity = identity_lib.run_identity(
      agent=agent, env=env, one_env=run.one_env, maps=maps, layout=layout, keys=keys,
      states=states, sweep=run.sweep, config=options.config, regret=regret, optima=optima)

  done = carry.empty_progress(num_runs, layout, regret)
  if options.resume and os.path.exists(checkpoint_path):
    like = jax.eval_shape(lambda: jax.tree.map(lambda x: x[:num_runs], states))
    restored, done = carry.restore_checkpoint(os.fspath(checkpoint_path), identity, like,
                                              layout, regret)
    # Padding runs repeat the last run (same key, same params), so their state is its state.
    pad = padded.shape[0] - num_runs
    restored = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], pad, axis=0)]),
                            restored)
    states = jax.device_put(restored, sharding)

  if done.chunks_done < num_chunks:
    compiled, compile_s = programs.compiled_advance(
        agent, env if maps is None else None, layout, chunk_evals, mesh, regret, inputs, states)
    done = done._replace(compile_s=compile_s)
    bar = tqdm.tqdm(total=layout.num_episodes,
                    initial=done.chunks_done * chunk_evals * layout.eval_every, unit="ep",
                    desc=options.description or agent.name, disable=not options.progress,
                    dynamic_ncols=True, mininterval=1.0)
    with bar:
      states, done = _run_chunks(compiled, inputs, states, done, layout, chunk_evals, num_chunks,
                                 num_runs, regret, checkpoint_path, identity, bar)
  final = jax.tree.map(lambda x: x[:num_runs], sharding_lib.to_host(states))
  model_steps = None if agent.model_steps is None else np.asarray(agent.model_steps(final))
  result = TrainResult(**done.metrics, env_steps=np.asarray(final.stats.steps),
                       model_steps=model_steps, agent_state=final)
  if run.sweep or maps is not None:
    lead = run.num_values if run.sweep else maps
    result = jax.tree.map(lambda x: np.reshape(x, (lead, -1) + np.shape(x)[1:]), result)
  return result, Timing(compile_s=done.compile_s, run_s=done.run_s)


def _run_chunks(compiled, inputs, states, done: carry.Progress, layout: RunLayout,
                chunk_evals: int, num_chunks: int, num_runs: int, regret: bool, checkpoint_path,
                identity: dict, bar):
  """Runs the chunks not done yet, saving after each; returns `(states, Progress)`."""
  windows_per_chunk = chunk_evals * layout.windows_per_eval
  for chunk in range(done.chunks_done, num_chunks):
    t1 = time.perf_counter()
    keys, *optima = inputs
    states, metrics = compiled(keys, states, *optima)
    metrics = sharding_lib.to_host(metrics)
    elapsed = time.perf_counter() - t1
    for name in carry.metric_names(regret):
      span = chunk_evals if name == "greedy_success" else windows_per_chunk
      done.metrics[name][:, chunk * span:(chunk + 1) * span] = getattr(metrics, name)[:num_runs]
    done = done._replace(chunks_done=chunk + 1, run_s=done.run_s + elapsed)
    if checkpoint_path is not None:
      host_states = jax.tree.map(lambda x: x[:num_runs], sharding_lib.to_host(states))
      if sharding_lib.writes_files():
        carry.save_checkpoint(os.fspath(checkpoint_path), identity, host_states, done,
                              num_chunks)
    bar.update(chunk_evals * layout.eval_every)
  return states, done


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
