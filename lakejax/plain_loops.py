"""Plain NumPy + gymnasium loops of the three paper agents, one seed each, written the obvious way.

They share no code with lakejax: they step gymnasium's own `FrozenLake-v1` (with the `TimeLimit`
that `gym.make` adds), draw from Python's `random` and keep their tables in plain lists of
floats (float64). Two uses: the tests compare the JAX agents with them over many seeds
(independent references), and the paper's timing table times them as "the plain loop".

MCTS with Policy (`run_reference`): the real environment is gymnasium's `FrozenLake-v1`, and the
planner's model is a copy of `env.unwrapped.P` sampled with the planner's own random generator,
so the simulations never see the real env's random numbers. Same algorithm as
`lakejax.agents.mcts_with_policy`: before each real move, `num_simulations` simulations from the
current state and elapsed time; descend by UCT `Q/N + c sqrt(ln N(s) / N(s, a))`
(`N(s) = sum_a N(s, a)`, random ties) while every action of the current state is tried, expand
one untried action (uniformly), roll out uniformly at random until termination or the time
limit; back up `N += 1`, `Q += return-to-go` on the tree edges. `Q` is the cumulative return (the
paper's table), `N` the visit count; both tables are indexed by state and persist across moves
and episodes (or are reset before every move with `persistent=False`). The real move is the most
visited root action, ties random.
"""

from __future__ import annotations

import math
import random
import time
from typing import Callable, NamedTuple

import gymnasium as gym
import numpy as np


class Run(NamedTuple):
  """One seed's run.

  Attributes:
    success: `[num_episodes] bool`, the episode landed on the goal.
    length: `[num_episodes] int`, steps in the episode.
    q: `[S, A]` the final Q table.
    n: `[S, A]` the final visit counts (Optimized MCTS only, else None).
  """

  success: np.ndarray
  length: np.ndarray
  q: np.ndarray
  n: np.ndarray | None = None


def make_env(map_name: str = "4x4", is_slippery: bool = True):
  return gym.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery)


def linear_epsilon(episode: int, num_episodes: int, start: float = 1.0, end: float = 0.01):
  """1.0 -> 0.01 linearly over the first half of the run, then held at 0.01."""
  decay_episodes = max(1, num_episodes // 2)
  frac = min(episode / decay_episodes, 1.0)
  return start + frac * (end - start)


def q_learning_numpy(num_episodes: int, seed: int, alpha: float = 0.1, gamma: float = 0.99,
                     epsilon: float | None = None, map_name: str = "4x4") -> Run:
  """Tabular Q-learning with epsilon-greedy (random tie-breaking), bootstrap cut on termination.

  Args:
    epsilon: a constant, or None for `linear_epsilon` over `num_episodes`.

  Returns:
    A `Run`.
  """
  env = make_env(map_name)
  rng = random.Random(seed)
  num_states, num_actions = env.observation_space.n, env.action_space.n
  q = [[0.0] * num_actions for _ in range(num_states)]
  success = np.zeros(num_episodes, bool)
  length = np.zeros(num_episodes, int)
  state, _ = env.reset(seed=seed)
  for episode in range(num_episodes):
    eps = linear_epsilon(episode, num_episodes) if epsilon is None else epsilon
    done = False
    while not done:
      if rng.random() < eps:
        action = rng.randrange(num_actions)
      else:
        best = max(q[state])
        action = rng.choice([a for a in range(num_actions) if q[state][a] == best])
      next_state, reward, terminated, truncated, _ = env.step(action)
      target = reward if terminated else reward + gamma * max(q[next_state])
      q[state][action] += alpha * (target - q[state][action])
      state = next_state
      done = terminated or truncated
      length[episode] += 1
      if terminated and reward > 0:
        success[episode] = True
    state, _ = env.reset()
  env.close()
  return Run(success=success, length=length, q=np.array(q))


def optimized_mcts_numpy(num_episodes: int, seed: int, c: float = 1.4, first_visit: bool = False,
                         map_name: str = "4x4") -> Run:
  """The paper's Optimized MCTS: UCT on the real trajectory, backup of the return along the path.

  Untried actions (N = 0) first, uniformly; else argmax Q/N + c sqrt(ln N(s) / N(s, a)) with
  N(s) = sum_a N(s, a), ties uniformly at random. At the end of each episode (terminated or
  truncated), `for (s, a) in path: N[s, a] += 1; Q[s, a] += G` (every visit; with `first_visit`
  each distinct pair once).

  Returns:
    A `Run`.
  """
  env = make_env(map_name)
  rng = random.Random(seed)
  num_states, num_actions = env.observation_space.n, env.action_space.n
  q = [[0.0] * num_actions for _ in range(num_states)]
  n = [[0] * num_actions for _ in range(num_states)]
  success = np.zeros(num_episodes, bool)
  length = np.zeros(num_episodes, int)
  state, _ = env.reset(seed=seed)
  for episode in range(num_episodes):
    path = []
    episode_return = 0.0
    done = False
    while not done:
      q_s, n_s = q[state], n[state]
      untried = [a for a in range(num_actions) if n_s[a] == 0]
      if untried:
        action = rng.choice(untried)
      else:
        log_total = math.log(sum(n_s))
        uct = [q_s[a] / n_s[a] + c * math.sqrt(log_total / n_s[a]) for a in range(num_actions)]
        best = max(uct)
        action = rng.choice([a for a in range(num_actions) if uct[a] == best])
      path.append((state, action))
      state, reward, terminated, truncated, _ = env.step(action)
      episode_return += reward
      done = terminated or truncated
      length[episode] += 1
      if terminated and reward > 0:
        success[episode] = True
    if first_visit:
      path = list(dict.fromkeys(path))  # distinct pairs, in order
    for s, a in path:
      n[s][a] += 1
      q[s][a] += episode_return
    state, _ = env.reset()
  env.close()
  return Run(success=success, length=length, q=np.array(q), n=np.array(n))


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


def time_per_step(run_fn: Callable[[int], int], budget_s: float, max_episodes: int) -> dict:
  """Times a plain loop: `run_fn(num_episodes)` runs that many episodes of one seed and returns
  the env steps taken; the episode count doubles until a run lasts `budget_s` (or reaches
  `max_episodes`). Early episodes are shorter than late ones (a policy that avoids holes survives
  longer), so the time per env step, not per episode, is what extrapolates to a long run."""
  episodes = 1
  while True:
    t0 = time.perf_counter()
    steps = int(run_fn(episodes))
    elapsed = time.perf_counter() - t0
    if elapsed >= budget_s or episodes >= max_episodes:
      break
    episodes = min(max_episodes, episodes * 2)
  return {"episodes_timed": episodes, "steps_timed": steps, "seconds_timed": elapsed,
          "seconds_per_step": elapsed / max(steps, 1)}
