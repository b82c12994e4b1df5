"""A run's identity: what a checkpoint file is compared against before a run resumes from it.

The identity is a JSON dict of the run's agent program, env, layout, seeds, keys, initial state,
sweep, regret and the caller's `config`. Its keys and values are part of the checkpoint format:
a file resumes only where they match exactly, so they never change for an unchanged run.
"""

from __future__ import annotations

import hashlib
import json

import jax
import jax.numpy as jnp
import numpy as np

from lakejax import env as env_lib
from lakejax import runner
from lakejax.agents.base import Agent
from lakejax.layout import RunLayout


def env_config(env: env_lib.FrozenLake) -> dict:
  """A JSON-able description of an (unbatched) env."""
  return {"desc": env_lib.to_desc(env), "is_slippery": bool(env.is_slippery),
          "success_rate": float(env.success_rate),
          "reward_schedule": [float(x) for x in np.asarray(env.reward_schedule)],
          "max_episode_steps": env.max_episode_steps}


def fingerprint(arrays) -> str:
  """A short hash of a pytree's shapes, dtypes and bytes."""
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


def run_identity(*, agent: Agent, env: env_lib.FrozenLake, one_env: env_lib.FrozenLake,
                 maps: int | None, layout: RunLayout, keys, states, sweep: dict,
                 config: dict | None, regret: bool, optima: np.ndarray | None) -> dict:
  """The identity of a run, as JSON values (a dict that survives a JSON round trip unchanged).

  Args:
    agent: the agent, laid over the run.
    env: the run's env, unbatched or batched over `maps`.
    one_env: an unbatched env standing for every map (for the program's shapes).
    maps: the number of maps of a batched env, None for one env.
    layout: the run layout.
    keys: `[runs, 2]` raw keys of every run (sweep copies included).
    states: the initial states, batched over runs (only the first run's is hashed).
    sweep: `{name: [P] float32}` checked sweep values, `{}` without a sweep.
    config: the caller's JSON identification of the run, or None.
    regret: whether the run records regret.
    optima: `[runs] float32` V* each run's regret is measured from, or None.
  """
  return json.loads(json.dumps({
      "agent": agent.name,
      "env": env_config(env) if maps is None else {"maps": maps, "arrays": fingerprint(env)},
      "layout": layout._asdict(), "num_seeds": keys.shape[0], "keys": fingerprint(keys),
      "initial_state": fingerprint(jax.tree.map(lambda x: x[:1], states)),
      "program": program_fingerprint(agent, one_env, regret),
      "sweep": {k: [float(x) for x in v] for k, v in sweep.items()},
      "config": config or {}, "regret": regret,
      **({} if optima is None else {"optimal_value": fingerprint(optima)}),
  }))
