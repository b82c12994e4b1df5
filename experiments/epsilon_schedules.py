"""How long should Q-learning explore? Epsilon schedules on FrozenLake8x8-v1 (200-step limit).

Linear decays from 1.0 to 0.01 over 10%, 25%, 50% and 90% of the run, and an exponential decay
to 0.01 at half the run; every schedule with the same seed keys, against the exact optimum.
The schedules share their seeds (common random numbers), so the paired differences between them
are much narrower than each schedule's own interval: 400 seeds resolve differences of a few
points of success (raise `--seeds` for finer ones).

Examples:
  python -m experiments.epsilon_schedules           # 400 seeds x 20,000 episodes per schedule
  python -m experiments.epsilon_schedules --quick   # a smoke run
"""

from __future__ import annotations

import dataclasses

import optax

import lakejax
from lakejax import agents
from lakejax import study


@dataclasses.dataclass(frozen=True)
class EpsilonConfig(study.Launch):
  """Q-learning's epsilon schedule on FrozenLake8x8-v1."""

  out: str = "results/epsilon_schedules"
  seeds: int = 400
  """seeds per schedule"""
  episodes: int = 20_000
  """episodes per seed"""
  fractions: tuple[float, ...] = (0.1, 0.25, 0.5, 0.9)
  """linear decays from 1.0 to 0.01 over these fractions of the run"""

  def __post_init__(self):
    self.check_positive_ints("seeds", "episodes")
    if not self.fractions or not all(0 < f <= 1 for f in self.fractions):
      raise ValueError(f"fractions must be numbers in (0, 1], got {list(self.fractions)}")


def make_study(config: EpsilonConfig) -> study.Study:
  env = lakejax.make("FrozenLake8x8-v1")
  budget = study.Budget(config.seeds, config.episodes, log_every=100)
  horizon = lambda f: max(1, round(f * config.episodes))  # in episodes: epsilon's clock
  schedules = {f"linear_{f:g}": (f"linear over {f:.0%}",
                                 optax.linear_schedule(1.0, 0.01, horizon(f)))
               for f in config.fractions}
  schedules["exponential"] = ("exponential, 0.01 at 50%",  # 1.0 * 0.01 ** (episode / horizon)
                              optax.exponential_decay(1.0, horizon(0.5), 0.01, end_value=0.01))
  arms = tuple(study.Arm(name, agents.q_learning(epsilon=schedule), env, budget, label,
                         tags={"schedule": name},
                         key_path=(0,))  # one key path: every schedule sees the same seeds
               for name, (label, schedule) in schedules.items())
  return study.Study("epsilon_schedules", arms, title="Q-learning: how long to explore",
                     intro="Q-learning (alpha 0.1, gamma 0.99) on FrozenLake8x8-v1.")


PRESETS = {"quick": dict(seeds=32, episodes=2_000)}

def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(EpsilonConfig, make_study, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
