"""lakejax: FrozenLake, MCTS and tabular RL in pure JAX.

Environment dynamics identical to gymnasium's `FrozenLake-v1`, exact dynamic programming for the
optimum and for any policy, and agents that run thousands of seeds in one `jit`.
"""

from lakejax import agents
from lakejax import gymnasium_adapter
from lakejax import solve
from lakejax import stats
from lakejax import study
from lakejax.cpu_devices import use_cpu_devices
from lakejax.driver import run_experiment
from lakejax.env import EnvState
from lakejax.env import FrozenLake
from lakejax.env import Transitions
from lakejax.env import make
from lakejax.env import reset
from lakejax.env import step
from lakejax.env import step_auto_reset
from lakejax.env import to_desc
from lakejax.env import transitions
from lakejax.layout import RunLayout
from lakejax.layout import make_layout
from lakejax.maps import MAPS
from lakejax.maps import generate_random_map
from lakejax.maps import random_map
from lakejax.runner import Timing
from lakejax.runner import TrainResult
from lakejax.runner import train
from lakejax.runner import train_on_maps
from lakejax.runner import train_timed
from lakejax.solve import ChanceModel
from lakejax.solve import chance_model
from lakejax.solve import evaluate_policy
from lakejax.solve import optimal_success
from lakejax.solve import value_iteration

__version__ = "0.1.0"

# lakejax/FrozenLake-v1, lakejax/FrozenLake8x8-v1 for gymnasium.make; idempotent (no re-register).
gymnasium_adapter.register()


def gymnax_env(env: FrozenLake):
  """`(environment, params)`: `env` behind gymnax's `Environment` API (needs `lakejax[gymnax]`).

  Imports `lakejax.gymnax_adapter` (and with it gymnax) on call; see that module.
  """
  from lakejax import gymnax_adapter

  return gymnax_adapter.gymnax_env(env)

# `lakejax.plots` (matplotlib) and `lakejax.gymnax_adapter` (gymnax) are imported on demand:
# `from lakejax import plots`, `lakejax.gymnax_env(env)`.

__all__ = (
    "ChanceModel",
    "EnvState",
    "FrozenLake",
    "MAPS",
    "RunLayout",
    "Timing",
    "TrainResult",
    "Transitions",
    "agents",
    "chance_model",
    "evaluate_policy",
    "generate_random_map",
    "gymnasium_adapter",
    "gymnax_env",
    "make",
    "make_layout",
    "optimal_success",
    "random_map",
    "reset",
    "run_experiment",
    "solve",
    "stats",
    "study",
    "step",
    "step_auto_reset",
    "to_desc",
    "train",
    "train_on_maps",
    "train_timed",
    "transitions",
    "use_cpu_devices",
    "value_iteration",
)
