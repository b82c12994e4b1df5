"""A small study run as a script, for the tests that kill, rerun and distribute studies.

Used by `tests/test_study.py` (SIGKILL at random points, reruns, two runs on one folder),
`tests/test_multihost.py` (two processes over `jax.distributed` on localhost) and the session's
in-process reference run (the `finished` fixture of tests/conftest.py). Not a test itself.

  python tests/_study_worker.py --out DIR [--no-progress] [--arms q omcts] \
      [--coordinator-address ... ]

Its three arms (Q-learning, Optimized MCTS with a sweep over c, MCTS with Policy) each save
several chunks, so a kill can land before, between or after arms, or while the report is written.
It keeps one standard figure (a study's figures are the slowest part of its report, about half a
second each to draw and save, and every test here runs this study several times); the figures
themselves are tested in tests/test_plots.py and by the experiments' end-to-end tests.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

import lakejax
from lakejax import agents
from lakejax import study


@dataclasses.dataclass(frozen=True)
class WorkerConfig(study.Launch):
  """A tiny study."""

  out: str = "results/worker"
  seeds: int = 6
  """seeds per arm"""
  episodes: int = 600
  """episodes per seed (Q-learning, Optimized MCTS)"""
  arms: tuple[str, ...] = ("q", "omcts", "mwp")
  """the arms to run (a subset keeps their curves those of the whole study's)"""

  def __post_init__(self):
    self.check_choices("arms", ("q", "omcts", "mwp"))


def make_study(config: WorkerConfig) -> study.Study:
  env = lakejax.make("FrozenLake-v1")
  budget = study.Budget(config.seeds, config.episodes, log_every=20, chunk_episodes=100)
  arms = (
      study.Arm("q", agents.q_learning(), env, budget, "Q-learning"),
      study.Arm("omcts", agents.optimized_mcts(), env, budget, "Optimized MCTS",
                sweep={"c": [0.5, 1.4]}, reference={"c": 1.4}),
      study.Arm("mwp", agents.mcts_with_policy(num_simulations=4), env,
                study.Budget(2, 20, log_every=5, chunk_episodes=5), "MCTS with Policy"))
  return study.Study("worker", tuple(a for a in arms if a.name in config.arms),
                     figures=("learning_curves",))


def read_curves(out: str) -> dict[str, np.ndarray]:
  """The curves a run of the study wrote to `out/curves.npz`, by key (without its metadata)."""
  with np.load(os.path.join(out, "curves.npz"), allow_pickle=False) as f:
    return {k: f[k] for k in f.files if k != "__meta_json__"}


def main(argv=None):
  lakejax.use_cpu_devices(1)
  done = study.main(WorkerConfig, make_study, argv=argv)
  print("done", flush=True)
  return done


if __name__ == "__main__":
  main()
