"""The layout of a run, and the checks on what a run is given (agent, env, keys).

Vocabulary, used the same way everywhere in lakejax:

* a *window* is `log_every` consecutive episodes of one seed; learning curves are window means;
* an *evaluation* is the exact scoring of a seed's greedy policy (`solve.evaluate_policy`) after
  every `eval_every` episodes;
* a *chunk* is the episodes `run_experiment` runs between two saves;
* a *checkpoint* is only ever a file on disk (see `lakejax.checkpoint`).

Every count here is a Python int: it fixes array shapes, so changing it recompiles.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from lakejax import env as env_lib
from lakejax.agents.base import Agent

MAX_EVALS = 100  # the default `eval_every` gives at most this many evaluations


class RunLayout(NamedTuple):
  """Static layout of a run (Python ints)."""

  num_episodes: int
  log_every: int  # episodes per window
  eval_every: int  # episodes between evaluations (a multiple of log_every)

  @property
  def num_windows(self) -> int:
    return self.num_episodes // self.log_every

  @property
  def num_evals(self) -> int:
    return self.num_episodes // self.eval_every

  @property
  def windows_per_eval(self) -> int:
    return self.eval_every // self.log_every

  def window_episodes(self) -> np.ndarray:
    """`[windows]`: episodes completed at the end of each window (the x of a learning curve)."""
    return self.log_every * np.arange(1, self.num_windows + 1)

  def eval_episodes(self) -> np.ndarray:
    """`[evals]`: episodes completed at each evaluation (the x of a greedy-success curve)."""
    return self.eval_every * np.arange(1, self.num_evals + 1)


def is_int(x) -> bool:
  """A Python or NumPy integer, not a bool."""
  return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def make_layout(num_episodes: int, log_every: int = 100,
                eval_every: int | None = None) -> RunLayout:
  """Validates the run layout. `eval_every=None` picks the finest one with at most `MAX_EVALS`
  evaluations."""
  if not is_int(num_episodes) or num_episodes < 1:
    raise ValueError(f"num_episodes must be an int >= 1, got {num_episodes!r}")
  if not is_int(log_every) or not 1 <= log_every <= num_episodes:
    raise ValueError(f"log_every must be an int in [1, num_episodes={num_episodes}], "
                     f"got {log_every!r}")
  if num_episodes % log_every:
    raise ValueError(
        f"num_episodes ({num_episodes}) must be a multiple of log_every ({log_every})")
  num_windows = num_episodes // log_every
  if eval_every is None:
    per = next(d for d in range(1, num_windows + 1)
               if num_windows % d == 0 and num_windows // d <= MAX_EVALS)
    eval_every = per * log_every
  if (not is_int(eval_every) or eval_every < log_every or eval_every % log_every
      or num_episodes % eval_every):
    raise ValueError(
        f"eval_every must be a multiple of log_every ({log_every}) that divides num_episodes "
        f"({num_episodes}), got {eval_every!r}")
  return RunLayout(int(num_episodes), int(log_every), int(eval_every))


def check_agent(agent) -> None:
  if not isinstance(agent, Agent):
    raise ValueError(
        f"agent must be an Agent (e.g. lakejax.agents.q_learning()), got {type(agent).__name__}")


def check_regret(agent, regret) -> None:
  """`ValueError` unless `regret` is a bool, and the agent gives `episode_policy` when it is
  True."""
  if not isinstance(regret, (bool, np.bool_)):
    raise ValueError(f"regret must be a bool, got {regret!r}")
  if regret and agent.episode_policy is None:
    raise ValueError(
        f"regret=True needs the policy the agent follows in each episode, but {agent.name} has no "
        "episode_policy (Agent.episode_policy is None); run it with regret=False")


def check_agent_env(agent, env) -> None:
  """`ValueError` unless `agent` is an `Agent` and `env` an unbatched `FrozenLake`."""
  check_agent(agent)
  if not isinstance(env, env_lib.FrozenLake):
    raise ValueError(f"env must be a FrozenLake (lakejax.make(...)), got {type(env).__name__}")
  if env.tiles.ndim != 2:
    raise ValueError(
        f"env must be a single (unbatched) FrozenLake, got tiles of shape {env.tiles.shape}; "
        "to run many maps, use lakejax.train_on_maps")


def _keys_error(got: str) -> ValueError:
  return ValueError(
      "keys must be a batch of PRNG keys: shape [seeds, 2] uint32 (jax.random.split(key, n)) "
      f"or typed keys [seeds]; got {got}")


def as_raw_keys(keys, batch_ndim: int = 1) -> jax.Array:
  """`[*batch, 2] uint32` raw keys from raw or typed keys; `ValueError` for anything else.

  `batch_ndim` leading axes (seeds, or maps and seeds) must each hold at least one key.
  """
  if not isinstance(keys, jax.Array):
    try:
      host_keys = np.asarray(keys)
    except (TypeError, ValueError):
      host_keys = None
    # Checked on the host: jnp would silently narrow uint64 (x64 off) to uint32.
    if (host_keys is None or host_keys.dtype != np.uint32 or host_keys.ndim != batch_ndim + 1
        or host_keys.shape[-1] != 2):
      raise _keys_error(f"{type(keys).__name__} {keys!r:.80}")
    keys = jax.device_put(host_keys)  # (jnp.asarray would compile a copy)
  if jnp.issubdtype(keys.dtype, jax.dtypes.prng_key):
    keys = jax.random.key_data(keys)
  if keys.dtype != jnp.uint32 or keys.ndim != batch_ndim + 1 or keys.shape[-1] != 2:
    raise _keys_error(f"shape {keys.shape} dtype {keys.dtype}")
  if min(keys.shape[:batch_ndim]) < 1:
    raise ValueError(f"keys must hold at least one seed, got shape {keys.shape}")
  return keys


def as_map_keys(keys, num_maps: int) -> jax.Array:
  """`[maps, seeds, 2] uint32` raw keys of a run over `num_maps` maps, one key per (map, seed)
  pair, from raw or typed keys; `ValueError` for anything else."""
  given = getattr(keys, "shape", type(keys).__name__)
  try:
    keys = as_raw_keys(keys, batch_ndim=2)
  except ValueError:
    keys = None
  if keys is None or keys.shape[0] != num_maps:
    raise ValueError(f"env is batched over {num_maps} maps, so keys must be [maps={num_maps}, "
                     f"seeds >= 1, 2] uint32 raw keys (or typed [maps, seeds]), got {given}")
  return keys
