"""A plain-Python reference of "MCTS with Policy", written the obvious way, stepping gymnasium.

Independent of lakejax: the real environment is gymnasium's `FrozenLake-v1` (under its
`TimeLimit`), and the planner's model is a copy of `env.unwrapped.P` sampled with the planner's
own random generator, so the simulations never see the real env's random numbers.

Same algorithm as `lakejax.agents.mcts_with_policy`: before each real move, `num_simulations`
simulations from the current state and elapsed time; descend by UCT
`Q/N + c sqrt(ln N(s) / N(s, a))` (`N(s) = sum_a N(s, a)`, random ties) while every action of the
current state is tried, expand one untried action (uniformly), roll out uniformly at random until
termination or the time limit; back up `N += 1`, `Q += return-to-go` on the tree edges. `Q` is the
cumulative return (the paper's table), `N` the visit count; both tables are indexed by state and
persist across moves and episodes (or are reset before every move with `persistent=False`). The
real move is the most visited root action, ties random.

Run as a script for a rough speed figure of the plain loop:
`python tests/reference_mcts_with_policy.py`.
"""

from __future__ import annotations

import math
import random
import time

import gymnasium as gym
import numpy as np


class ReferencePlanner:
  """UCT over transposition tables `Q[s][a]` (sum of returns) and `N[s][a]` (visits)."""

  def __init__(self, P, num_states, num_actions, max_episode_steps, c=1.4, num_simulations=100,
               persistent=True, seed=0):
    self.P = P
    self.num_states = num_states
    self.num_actions = num_actions
    self.horizon = max_episode_steps
    self.c = c
    self.num_simulations = num_simulations
    self.persistent = persistent
    self.rng = random.Random(seed)  # the planner's own generator
    self.model_steps = 0
    self.reset_tables()

  def reset_tables(self):
    self.Q = [[0.0] * self.num_actions for _ in range(self.num_states)]
    self.N = [[0] * self.num_actions for _ in range(self.num_states)]

  def model_step(self, s, a):
    """Samples `P[s][a]` (gymnasium's categorical sampling) with the planner's generator."""
    u = self.rng.random()
    cum = 0.0
    outcomes = self.P[s][a]
    for prob, s_next, reward, terminated in outcomes:
      cum += prob
      if u < cum:
        return s_next, reward, terminated
    _, s_next, reward, terminated = outcomes[-1]
    return s_next, reward, terminated

  def uct_action(self, s):
    n_row, q_row = self.N[s], self.Q[s]
    log_total = math.log(sum(n_row))
    scores = [q_row[a] / n_row[a] + self.c * math.sqrt(log_total / n_row[a])
              for a in range(self.num_actions)]
    best = max(scores)
    return self.rng.choice([a for a in range(self.num_actions) if scores[a] == best])

  def simulate(self, s, t):
    path = []  # tree edges: (state, action, reward collected before the edge)
    total = 0.0
    in_tree = True
    while True:
      if in_tree:
        untried = [a for a in range(self.num_actions) if self.N[s][a] == 0]
        if untried:
          a = self.rng.choice(untried)
          in_tree = False  # expanded: the rest is the rollout
        else:
          a = self.uct_action(s)
        path.append((s, a, total))
      else:
        a = self.rng.randrange(self.num_actions)
      s, reward, terminated = self.model_step(s, a)
      self.model_steps += 1
      total += reward
      t += 1
      if terminated or t >= self.horizon:
        break
    for s_d, a_d, before in path:
      self.N[s_d][a_d] += 1
      self.Q[s_d][a_d] += total - before  # return-to-go from this edge

  def act(self, s, t):
    if not self.persistent:
      self.reset_tables()
    for _ in range(self.num_simulations):
      self.simulate(s, t)
    n_row = self.N[s]
    most = max(n_row)
    return self.rng.choice([a for a in range(self.num_actions) if n_row[a] == most])


def run_reference(num_episodes, *, seed=0, c=1.4, num_simulations=10, persistent=True,
                  env_kwargs=None):
  """Runs one seed for `num_episodes` real episodes.

  Returns:
    A dict of NumPy arrays over episodes: `success` (bool), `length` (int); and `model_steps`.
  """
  env = gym.make("FrozenLake-v1", **(env_kwargs or {}))
  horizon = env.spec.max_episode_steps
  planner = ReferencePlanner(env.unwrapped.P, env.observation_space.n, env.action_space.n,
                             horizon, c=c, num_simulations=num_simulations,
                             persistent=persistent, seed=10_000 + seed)
  success = np.zeros(num_episodes, bool)
  length = np.zeros(num_episodes, np.int64)
  s, _ = env.reset(seed=seed)
  for episode in range(num_episodes):
    if episode:
      s, _ = env.reset()
    t = 0
    while True:
      a = planner.act(s, t)
      s, reward, terminated, truncated, _ = env.step(a)
      t += 1
      if terminated or truncated:
        break
    success[episode] = terminated and env.unwrapped.desc.flat[s] == b"G"
    length[episode] = t
  env.close()
  return {"success": success, "length": length, "model_steps": planner.model_steps}


if __name__ == "__main__":
  start = time.perf_counter()
  result = run_reference(20, seed=0, num_simulations=100)
  elapsed = time.perf_counter() - start
  print(f"20 episodes, 100 simulations: success {result['success'].mean():.2f}, "
        f"{result['model_steps'] / elapsed:,.0f} model steps/s")
