"""What a run needs in memory, checked before anything compiles."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from lakejax import env as env_lib
from lakejax import runner
from lakejax.agents.base import Agent
from lakejax.layout import RunLayout
from lakejax.layout import is_int


def tree_bytes(tree) -> int:
  """Bytes of a pytree of arrays (or of `jax.ShapeDtypeStruct`s)."""
  return int(sum(np.prod(x.shape) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree)))


def estimate_memory(agent: Agent, env: env_lib.FrozenLake, num_seeds: int,
                    layout: RunLayout, regret: bool = False,
                    per_run_env: bool = False) -> dict[str, int]:
  """Bytes a run needs: host metrics, device agent states (in, out and scratch), keys, the
  exact greedy evaluation (`solve.evaluate_policy` builds the `[S, A, S']` model per seed, with
  a `[S, A, 3, S']` one-hot on the way: 4 such tensors, which dominate on large maps) and the
  `[T, S, A]` float32 Q* table of the decision gaps (one per run with `per_run_env`, each run on
  its own map; else one)."""
  states = jax.eval_shape(lambda k: runner.init_states(agent, env, k),
                          jax.ShapeDtypeStruct((num_seeds, 2), jnp.uint32))
  state_bytes = tree_bytes(states)
  # regret=True adds regret and realized_regret; every run records decision_gap.
  window_metrics = 6 if regret else 4
  metrics_bytes = num_seeds * (window_metrics * layout.num_windows + layout.num_evals) * 4
  itemsize = np.dtype(env.success_rate.dtype).itemsize
  evaluation_bytes = num_seeds * 4 * env.num_states * env.num_actions * env.num_states * itemsize
  q_table_bytes = ((num_seeds if per_run_env else 1) * env.max_episode_steps * env.num_states
                   * env.num_actions * 4)
  total = metrics_bytes + 3 * state_bytes + evaluation_bytes + q_table_bytes + num_seeds * 8
  return {"metrics": metrics_bytes, "agent_states": state_bytes,
          "evaluation": evaluation_bytes, "q_table": q_table_bytes, "total": total}


def format_bytes(n: float) -> str:
  """`1.5 MiB`-style text."""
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


def check_memory(agent: Agent, env: env_lib.FrozenLake, num_seeds: int, layout: RunLayout,
                 max_memory_bytes: int | None = None, regret: bool = False,
                 per_run_env: bool = False) -> dict[str, int]:
  """Raises `ValueError` with the estimate and what would fit when a run would not fit."""
  if max_memory_bytes is not None and (not is_int(max_memory_bytes) or max_memory_bytes < 1):
    raise ValueError(f"max_memory_bytes must be an int >= 1 or None, got {max_memory_bytes!r}")
  limit = int(0.8 * available_memory_bytes()) if max_memory_bytes is None else int(max_memory_bytes)
  need = estimate_memory(agent, env, num_seeds, layout, regret, per_run_env)
  if need["total"] > limit:
    per_seed = need["total"] / num_seeds
    max_seeds = int(limit // per_seed)
    per_episode = need["metrics"] / max(1, layout.num_episodes)
    spare = limit - (need["total"] - need["metrics"])
    # At the same eval_every, metrics are linear in episodes: this many fit exactly.
    max_episodes = int(spare // per_episode) if spare > 0 else 0
    max_episodes -= max_episodes % layout.eval_every
    raise ValueError(
        f"run needs about {format_bytes(need['total'])} (metrics {format_bytes(need['metrics'])}, "
        f"agent states {format_bytes(need['agent_states'])} x3, greedy evaluation "
        f"{format_bytes(need['evaluation'])}) but the limit is "
        f"{format_bytes(limit)}; at most {max_seeds} seeds at {layout.num_episodes} episodes, "
        f"or {max_episodes} episodes at {num_seeds} seeds (eval_every={layout.eval_every}), "
        "would fit (or raise log_every)")
  return need
