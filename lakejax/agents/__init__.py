"""Agents: each a factory returning an `Agent(init, update, greedy_policy)` of pure functions."""

from lakejax.agents import thts
from lakejax.agents.base import Agent
from lakejax.agents.base import EpisodeStats
from lakejax.agents.base import for_run
from lakejax.agents.fixed_policy import FixedPolicyState
from lakejax.agents.fixed_policy import fixed_policy
from lakejax.agents.mcts_with_policy import MCTSWithPolicyState
from lakejax.agents.mcts_with_policy import mcts_with_policy
from lakejax.agents.mctx_planner import MctxPlannerState
from lakejax.agents.mctx_planner import mctx_planner
from lakejax.agents.optimized_mcts import OptimizedMCTSState
from lakejax.agents.optimized_mcts import optimized_mcts
from lakejax.agents.psrl import PSRLState
from lakejax.agents.psrl import psrl
from lakejax.agents.q_learning import QLearningState
from lakejax.agents.q_learning import default_epsilon_schedule
from lakejax.agents.q_learning import q_learning
from lakejax.agents.thts import THTSState
from lakejax.agents.ucb_q_learning import UCBQLearningState
from lakejax.agents.ucb_q_learning import ucb_q_learning
from lakejax.agents.ucbvi import UCBVIState
from lakejax.agents.ucbvi import ucbvi

__all__ = (
    "Agent",
    "EpisodeStats",
    "FixedPolicyState",
    "MCTSWithPolicyState",
    "MctxPlannerState",
    "OptimizedMCTSState",
    "PSRLState",
    "QLearningState",
    "THTSState",
    "UCBQLearningState",
    "UCBVIState",
    "default_epsilon_schedule",
    "fixed_policy",
    "for_run",
    "mcts_with_policy",
    "mctx_planner",
    "optimized_mcts",
    "psrl",
    "q_learning",
    "thts",
    "ucb_q_learning",
    "ucbvi",
)
