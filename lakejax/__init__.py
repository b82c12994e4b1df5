"""lakejax: FrozenLake, MCTS and tabular RL in pure JAX.

Environment dynamics identical to gymnasium's `FrozenLake-v1`, exact dynamic programming for the
optimum and for any policy, and agents that run thousands of seeds in one `jit`.
"""

from lakejax import agents
from lakejax import solve
from lakejax import stats
from lakejax.env import EnvState
from lakejax.env import FrozenLake
from lakejax.env import Transitions
from lakejax.env import make
from lakejax.env import reset
from lakejax.env import step
from lakejax.env import step_auto_reset
from lakejax.env import to_desc
from lakejax.env import transitions
from lakejax.maps import MAPS
from lakejax.maps import generate_random_map
from lakejax.maps import random_map
from lakejax.run import TrainResult
from lakejax.run import Timing
from lakejax.run import run_experiment
from lakejax.run import train
from lakejax.run import train_on_maps
from lakejax.run import train_timed
from lakejax.solve import ChanceModel
from lakejax.solve import chance_model
from lakejax.solve import evaluate_policy
from lakejax.solve import optimal_success
from lakejax.solve import value_iteration

__version__ = "0.1.0"

# `lakejax.plots` (matplotlib) is imported on demand: `from lakejax import plots`.

__all__ = (
    "ChanceModel",
    "EnvState",
    "FrozenLake",
    "MAPS",
    "Timing",
    "TrainResult",
    "Transitions",
    "agents",
    "chance_model",
    "evaluate_policy",
    "generate_random_map",
    "make",
    "optimal_success",
    "random_map",
    "reset",
    "run_experiment",
    "solve",
    "stats",
    "step",
    "step_auto_reset",
    "to_desc",
    "train",
    "train_on_maps",
    "train_timed",
    "transitions",
    "value_iteration",
)
