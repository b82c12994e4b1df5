"""lakejax.sweep through run_experiment: one compile for a whole grid, common random numbers, and
refusal of a sweep over a parameter the agent does not read."""

import jax
import numpy as np
import optax
import pytest

import lakejax
from helpers.agent_checks import count_update_traces
from lakejax import agents

ENV = lakejax.make("FrozenLake-v1")
KEYS = jax.random.split(jax.random.PRNGKey(3), 4)
SWEEP_KEYS = jax.random.split(jax.random.PRNGKey(3), 7)


@pytest.mark.slow  # two programs per agent (one value, the grid)
@pytest.mark.parametrize("make_agent", [agents.optimized_mcts,
                                        lambda: agents.mcts_with_policy(num_simulations=2)])
def test_a_grid_compiles_once(make_agent):
  """The agent's step is traced, and the backend compiles, as often for 4 values of c as for 1
  (a Python loop over c would multiply both by 4)."""
  compiles = []

  def listener(name, *_, **__):
    if name == "/jax/core/compile/backend_compile_duration":
      compiles.append(name)

  def counts(grid):
    jax.clear_caches()  # count from a cold cache: other tests' programs must not be reused here
    compiles.clear()
    agent, counter = count_update_traces(make_agent())
    result, _ = lakejax.run_experiment(agent, ENV, SWEEP_KEYS, 4, log_every=2,
                                       sweep={"c": grid}, progress=False)
    return result, counter["traces"], len(compiles)

  jax.monitoring.register_event_duration_secs_listener(listener)
  try:
    one, traces_one, compiles_one = counts([1.4])
    four, traces_four, compiles_four = counts([0.0, 0.5, 1.4, 8.0])
  finally:
    jax.monitoring.unregister_event_duration_listener(listener)
  assert traces_one >= 1 and traces_four == traces_one
  assert compiles_four == compiles_one
  assert np.asarray(four.success).shape == (4, 7, 2)
  # Common random numbers: the c = 1.4 row of the sweep is the single-value run.
  for a, b in zip(jax.tree.leaves(four), jax.tree.leaves(one)):
    np.testing.assert_array_equal(np.asarray(a)[2], np.asarray(b)[0])


def test_the_values_really_run():
  result, _ = lakejax.run_experiment(agents.optimized_mcts(), ENV, KEYS, 20, log_every=10,
                                     sweep={"c": [0.0, 8.0]}, progress=False)
  n = np.asarray(result.agent_state.n)
  assert not np.array_equal(n[0], n[1])
  np.testing.assert_array_equal(np.asarray(result.agent_state.params.c), [[0.0] * 4, [8.0] * 4])


@pytest.mark.parametrize("agent", [agents.q_learning(),
                                   agents.q_learning(epsilon=optax.linear_schedule(1.0, 0.0, 10))])
def test_a_sweep_over_a_leaf_the_agent_ignores_is_refused(agent):
  # Under an epsilon schedule there is no constant epsilon to sweep: it would change nothing.
  with pytest.raises(ValueError, match="'epsilon' is not read by this q_learning"):
    lakejax.run_experiment(agent, ENV, KEYS, 10, log_every=10, sweep={"epsilon": [0.1, 0.5]},
                           progress=False)


def test_a_sweep_over_constant_epsilon_is_accepted_and_used():
  result, _ = lakejax.run_experiment(agents.q_learning(epsilon=0.5), ENV, KEYS, 10, log_every=10,
                                     sweep={"epsilon": [0.0, 1.0]}, progress=False)
  np.testing.assert_array_equal(np.asarray(result.agent_state.params.epsilon)[:, 0], [0.0, 1.0])


def test_unknown_sweep_parameters_are_refused():
  with pytest.raises(ValueError, match="'cc' is not a field of optimized_mcts's params"):
    lakejax.run_experiment(agents.optimized_mcts(), ENV, KEYS, 10, log_every=10,
                           sweep={"cc": [1.0]}, progress=False)
