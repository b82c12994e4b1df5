"""Shared checks for the exploration agents' tests: one-compile sweeps and seed invariance."""

from __future__ import annotations

import jax
import numpy as np

import lakejax
from helpers import stats


def count_update_traces(agent):
  """`(agent, counter)`: `counter["traces"]` counts the Python traces of the stepping functions
  the runner uses (`update`, `step_in_episode`, `partial_update`): a compiled program traces
  them a fixed number of times however many seeds or sweep values it batches."""
  counter = {"traces": 0}

  def counted(fn):
    def traced(state, key):
      counter["traces"] += 1
      return fn(state, key)
    return traced

  fields = {"update": counted(agent.update)}
  for name in ("step_in_episode", "partial_update"):
    if getattr(agent, name) is not None:
      fields[name] = counted(getattr(agent, name))
  return agent._replace(**fields), counter


def assert_sweep_is_one_compile(agent, name, grid, num_episodes=20):
  """A sweep of `len(grid)` values traces the stepping function as often as one value does."""
  env = lakejax.make()
  keys = jax.random.split(jax.random.PRNGKey(3), 3)
  traces = []
  for values in ([grid[0]], grid):
    counted, counter = count_update_traces(agent)
    result, _ = lakejax.run_experiment(counted, env, keys, num_episodes, log_every=10,
                                       sweep={name: values}, progress=False)
    traces.append(counter["traces"])
  assert traces[0] >= 1 and traces[1] == traces[0], traces
  return result


def assert_seed_invariant(agent, num_episodes=30, regret=False, *, keys=None, log_every=None,
                          together=None, seed=1, **run):
  """Seed `seed` trained alone equals that seed of a batch, leaf for leaf (two programs: the
  batch and the one seed). `keys` (default 4 keys), `log_every` (default `num_episodes`) and
  `run` (more `train` arguments, e.g. `eval_every`) give the run; `together`: the batch's `train`
  result with exactly these arguments, if a test already has it (so the batch program is not
  compiled and run a second time)."""
  env = lakejax.make()
  if keys is None:
    keys = jax.random.split(jax.random.PRNGKey(9), 4)
  log_every = num_episodes if log_every is None else log_every
  args = dict(log_every=log_every, regret=regret, **run)
  if together is None:
    together = lakejax.train(agent, env, keys, num_episodes, **args)
  alone = lakejax.train(agent, env, keys[seed:seed + 1], num_episodes, **args)
  leaves = jax.tree.leaves(together)
  assert leaves and len(leaves) == len(jax.tree.leaves(alone))
  for a, b in zip(leaves, jax.tree.leaves(alone)):
    np.testing.assert_array_equal(np.asarray(a)[seed:seed + 1], np.asarray(b))


def paired_drop(regret):
  """`(mean, standard error)` over seeds of first-window minus last-window regret."""
  regret = np.asarray(regret, np.float64)
  return stats.mean_se(regret[:, 0] - regret[:, -1])
