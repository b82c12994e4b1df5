"""The compiled baseline of `benchmarks.compiled_baseline` makes lakejax's choices.

Not a timing test: the numba loops are only worth comparing against if they run the same
algorithms, so their final exact greedy success and their success over the last tenth of the
episodes must agree with lakejax's on the same workload (different random numbers, so within
the CIs of the difference). Skipped where numba (the `bench` extra) is not installed.
"""

import types

import numpy as np
import pytest

from benchmarks import compiled_baseline as cb
from benchmarks.compiled_loops import run_numba

pytest.importorskip("numba")


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["q_learning", "optimized_mcts"])
def test_numba_loop_agrees_with_lakejax(agent):
  args = types.SimpleNamespace(agent=agent, map="4x4", seeds=256, episodes=1000, simulations=8,
                               base_seed=0, cores=1)
  numba_out, lakejax_out = run_numba(args), cb.run_lakejax(args)
  assert numba_out["steps"] > 0 and lakejax_out["steps"] > 0
  # Both greedy policies are well past chance on this workload, so agreement is not 0 == 0.
  assert np.mean(numba_out["greedy_success"]) > 0.2
  assert np.mean(lakejax_out["greedy_success"]) > 0.2
  for metric in ("greedy_success", "last_success"):
    a, b = np.asarray(numba_out[metric]), np.asarray(lakejax_out[metric])
    assert cb.agree(a, b), (metric, cb.mean_ci(a), cb.mean_ci(b))
