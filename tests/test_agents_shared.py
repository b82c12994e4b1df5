"""Checks every agent passes, parametrised over the agents: a hyperparameter given as a traced
array vmaps in one compile and matches single runs; a sweep through `run_experiment` is one
compile. (Seed invariance: `helpers.agent_checks.assert_seed_invariant`, called by each agent's
file, where it shares that file's batched run.)"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lakejax
from helpers import agent_checks
from lakejax import agents
from lakejax.agents.optimized_mcts import optimized_mcts
from lakejax.agents.q_learning import q_learning

VMAP_NUM_EPISODES = 200

# (factory of one traced value, the values, a second batch's scale, the table that must differ
# between the first and `differ` values).
VMAP_CASES = {
    "q_learning_alpha": (lambda a: q_learning(alpha=a, num_episodes=VMAP_NUM_EPISODES),
                         [0.05, 0.1, 0.5, 1.0], 0.5, "q", 3),
    "optimized_mcts_c": (lambda c: optimized_mcts(c=c), [0.0, 0.5, 1.4, 3.0], 1.5, "n", 2),
}


@pytest.mark.slow  # two programs per agent (batched, single), five runs
@pytest.mark.parametrize("case", list(VMAP_CASES))
def test_vmap_over_a_hyperparameter_is_one_compile_and_matches_single_runs(case):
  make_agent, values, scale, table, differ = VMAP_CASES[case]
  env = lakejax.make()
  keys = jax.random.split(jax.random.PRNGKey(7), 4)
  traces = {"batched": 0, "single": 0}

  def run(value, counter):
    traces[counter] += 1
    result = lakejax.train(make_agent(value), env, keys, VMAP_NUM_EPISODES, log_every=50)
    tables = {name: getattr(result.agent_state, name) for name in ("q", "n")
              if hasattr(result.agent_state, name)}
    return dict(success=result.success, episode_length=result.episode_length, **tables)

  batched = jax.jit(jax.vmap(lambda v: run(v, "batched")))
  single = jax.jit(lambda v: run(v, "single"))
  values = jnp.array(values, jnp.float32)
  out = batched(values)
  batched(values * scale)
  assert traces["batched"] == 1
  for i, value in enumerate(values):
    got = single(value)
    assert got.keys() == out.keys()
    for name in out:
      np.testing.assert_array_equal(got[name], out[name][i], err_msg=name)
    assert np.isfinite(np.asarray(out["q"][i])).all()
  assert traces["single"] == 1
  # The runs differ: the value reaches the agent.
  assert not np.array_equal(out[table][0], out[table][differ])


# (agent, the swept field, its grid).
SWEEP_CASES = {
    "psrl_prior": (agents.psrl, "prior", [0.1, 1.0, 3.0]),
    "ucb_q_learning_c": (agents.ucb_q_learning, "c", [0.0, 1e-4, 1e-3]),
    "ucbvi_c": (agents.ucbvi, "c", [0.0, 0.003, 0.03]),
}


@pytest.mark.slow  # two programs per agent (one value, the grid)
@pytest.mark.parametrize("case", list(SWEEP_CASES))
def test_sweep_is_one_compile(case):
  make_agent, name, grid = SWEEP_CASES[case]
  agent_checks.assert_sweep_is_one_compile(make_agent(), name, grid, 10)
