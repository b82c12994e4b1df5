"""The command line of a study script: typed flags (tyro), presets, hosts, one-line errors.

A script is its config (a frozen dataclass subclassing `Launch`), `make_study(config)` and
optionally `analyse(done, config)`; its entry is one call:

    if __name__ == "__main__":
      study.main(MyConfig, make_study, analyse=analyse, presets={"quick": QUICK})
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
import re
import sys
from typing import Any, Callable, Mapping, Sequence

import jax

from lakejax import layout as layout_lib
from lakejax.study.running import run_study
from lakejax.study.summary import provenance

__all__ = ("Launch", "cli", "launch_config", "main", "start_distributed")


@dataclasses.dataclass(frozen=True)
class Launch:
  """Options every study script takes besides its science.

  Attributes:
    out: output folder (created; one run per folder at a time).
    resume: continue from OUT/checkpoints (a changed arm is refused); --no-resume starts over.
    progress: progress bars with ETA.
    quick: the smoke-run preset (few seeds and episodes); flags given beside it still win.
    coordinator_address: HOST:PORT of process 0, to run on several hosts (jax.distributed).
    num_processes: processes in a multi-host run.
    process_id: this process's index, 0 .. num_processes - 1.
    distributed: start jax.distributed from a cluster manager JAX detects (e.g. SLURM).
  """

  out: str = ""
  resume: bool = True
  progress: bool = True
  quick: bool = False
  coordinator_address: str | None = None
  num_processes: int | None = None
  process_id: int | None = None
  distributed: bool = False

  def check_positive_ints(self, *names: str) -> None:
    """For a subclass's `__post_init__`: `ValueError` naming the first field that is not an
    int >= 1."""
    for name in names:
      value = getattr(self, name)
      if not layout_lib.is_int(value) or value < 1:
        raise ValueError(f"{flag(name)} must be an int >= 1, got {value!r}")

  def check_choices(self, name: str, allowed, allow_empty: bool = False) -> None:
    """`ValueError` unless field `name` holds distinct values of `allowed` (at least one)."""
    values = list(getattr(self, name))
    if (not values and not allow_empty) or not set(values) <= set(allowed) or \
        len(set(values)) != len(values):
      raise ValueError(f"{flag(name)} must be distinct names of {sorted(allowed)}"
                       f"{' (or none)' if allow_empty else ''}, got {values}")

  def check_counts(self, *names: str, allow_empty: bool = False) -> None:
    """`ValueError` unless each field of `names` holds distinct ints >= 1 (at least one)."""
    for name in names:
      values = list(getattr(self, name))
      if (not values and not allow_empty) or len(set(values)) != len(values) or any(
          not layout_lib.is_int(v) or v < 1 for v in values):
        none = " (or none)" if allow_empty else ""
        raise ValueError(f"{flag(name)} must be distinct ints >= 1{none}, got {values}")

  def check_range(self, name: str, low: float, high: float = math.inf,
                  include_low: bool = True, include_high: bool = True) -> None:
    """`ValueError` unless field `name` is a finite number between `low` and `high` (each bound
    included or not)."""
    value = getattr(self, name)
    if not (_is_number(value) and math.isfinite(value)
            and (low <= value if include_low else low < value)
            and (value <= high if include_high else value < high)):
      bounds = (f"{'[' if include_low else '('}{low:g}, {high:g}"
                f"{']' if include_high and math.isfinite(high) else ')'}")
      raise ValueError(f"{flag(name)} must be a finite number in {bounds}, got {value!r}")

  def check_multiple(self, of: str, *names: str) -> None:
    """`ValueError` naming the first field of `names` that is not a multiple of field `of`."""
    step = getattr(self, of)
    for name in names:
      if getattr(self, name) % step:
        raise ValueError(f"{flag(name)} ({getattr(self, name)}) must be a multiple of {flag(of)} "
                         f"({step})")

  def check_grid(self, name: str) -> None:
    """`ValueError` unless field `name` holds distinct finite numbers >= 0 (at least one)."""
    values = list(getattr(self, name))
    if not values or len(set(values)) != len(values) or not all(
        _is_number(v) and math.isfinite(v) and v >= 0 for v in values):
      raise ValueError(f"{flag(name)} must be distinct finite numbers >= 0, got {values}")


def flag(name: str) -> str:
  """The command-line flag of a config field: `max_seeds` -> `--max-seeds`."""
  return "--" + name.replace("_", "-")


def name_flags(message: str, config) -> str:
  """A library error about a script's study (`arm 'x': budget.num_seeds (Until): max_seeds must
  be an int >= 1, got 0`) led by the script's flag that holds the offending value (`--seeds:
  ...`), where exactly one of the config's own fields (not `Launch`'s) holds it; else as it is."""
  found = re.search(r"got (.+?)\)?$", message)
  if found is None or not dataclasses.is_dataclass(config):
    return message
  launch = {f.name for f in dataclasses.fields(Launch)}
  value = found.group(1)
  holders = [f.name for f in dataclasses.fields(config)
             if f.name not in launch and repr(getattr(config, f.name)) == value]
  if len(holders) != 1:
    return message
  return f"{flag(holders[0])} ({getattr(config, holders[0])!r}): {message}"


def _is_number(value) -> bool:
  """A real number, Python or NumPy (`np.float32`, `np.int64`), not a bool (nor `np.bool_`,
  which is no `numbers.Real`)."""
  return isinstance(value, numbers.Real) and not isinstance(value, bool)


def cli(config_cls, argv: Sequence[str] | None = None, *, presets: Mapping[str, dict] | None = None,
        description: str | None = None):
  """Parses a study's config: a frozen dataclass (subclassing `Launch`) whose fields are flags.

  `presets` maps a bool field (e.g. `"quick"`) to the values it sets; flags given on the command
  line override them. Validation errors from `config_cls.__post_init__` (a `ValueError`) end the
  program with the message, not a traceback. Starts `jax.distributed` when asked.
  """
  import tyro

  argv = list(sys.argv[1:] if argv is None else argv)
  try:
    default = None
    for flag, values in (presets or {}).items():
      if f"--{flag.replace('_', '-')}" in argv:
        default = config_cls(**{**(dataclasses.asdict(default) if default else {}), flag: True,
                                **values})
    config = tyro.cli(config_cls, args=argv, default=default, description=description)
  except ValueError as e:
    raise SystemExit(f"error: {e}") from None
  start_distributed(config)
  return config


def main(config_cls, make_study: Callable[[Any], Any], *,
         analyse: Callable[[Any, Any], Any] | None = None,
         presets: Mapping[str, dict] | None = None, description: str | None = None,
         argv: Sequence[str] | None = None):
  """A study script's whole entry: parse `config_cls` from `argv` (`cli`), build
  `make_study(config)`, `run_study` it into `config.out` with `analyse(done, config) ->
  Extra`, and return the `StudyResult`.

  A refusal (`ValueError`: a bad value, a folder in use, a checkpoint of another run) ends the
  program with a one-line error, led by the script's flag where one holds the bad value
  (`name_flags`), and Ctrl-C with a hint to rerun. `description` defaults to the
  docstring of the caller's module (the script's `--help`).
  """
  if description is None:
    description = inspect.currentframe().f_back.f_globals.get("__doc__")
  config = None
  try:
    config = cli(config_cls, argv, presets=presets, description=description)
    hook = None if analyse is None else (lambda done: analyse(done, config))
    command = [sys.argv[0]] + list(sys.argv[1:] if argv is None else argv)
    return run_study(make_study(config), config.out, config=launch_config(config),
                     analyse=hook, resume=config.resume, progress=config.progress,
                     provenance=provenance(command))
  except ValueError as e:
    raise SystemExit(f"error: {name_flags(str(e), config)}") from None
  except KeyboardInterrupt:
    raise SystemExit("interrupted: rerun the same command to continue where it stopped") from None


def start_distributed(config: Launch) -> None:
  """`jax.distributed.initialize` from the launch options; nothing when none is given."""
  explicit = (config.coordinator_address, config.num_processes, config.process_id)
  if config.distributed:
    jax.distributed.initialize()
  elif any(v is not None for v in explicit):
    if any(v is None for v in explicit):
      raise SystemExit("error: --coordinator-address, --num-processes and --process-id go "
                       "together (or use --distributed under a cluster manager)")
    if not 0 <= config.process_id < config.num_processes:
      raise SystemExit(f"error: --process-id must be in [0, {config.num_processes}), got "
                       f"{config.process_id}")
    jax.distributed.initialize(config.coordinator_address, config.num_processes,
                               config.process_id)


def launch_config(config) -> dict:
  """The config as recorded in `summary.json`: everything but where and how it ran."""
  drop = {f.name for f in dataclasses.fields(Launch)} - {"quick"}
  return {k: v for k, v in dataclasses.asdict(config).items() if k not in drop}
