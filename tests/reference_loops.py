"""Plain NumPy + gymnasium reference loops, written the obvious way a researcher would.

They share no code with lakejax: they step gymnasium's own `FrozenLake-v1` (with the `TimeLimit`
that `gym.make` adds), draw from Python's `random` and keep their tables in plain lists of
floats (float64). The agreement tests compare their success rates and episode lengths with the
JAX agents' over many seeds.
"""

from __future__ import annotations

import math
import random
from typing import NamedTuple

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


def _se(x):
  x = np.asarray(x, np.float64)
  return x.std(ddof=1) / math.sqrt(len(x))


def assert_agree(jax_values, ref_values, what):
  """Seed means agree within 3 combined standard errors."""
  diff = abs(np.mean(jax_values) - np.mean(ref_values))
  bound = 3.0 * math.hypot(_se(jax_values), _se(ref_values))
  print(f"{what}: jax {np.mean(jax_values):.4f} +- {_se(jax_values):.4f}, reference "
        f"{np.mean(ref_values):.4f} +- {_se(ref_values):.4f}")
  assert diff <= bound, (f"{what}: jax {np.mean(jax_values):.4f} vs reference "
                         f"{np.mean(ref_values):.4f}, |diff| {diff:.4f} > 3 s.e. {bound:.4f}")
