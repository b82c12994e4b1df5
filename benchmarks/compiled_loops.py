"""The compiled loops of `benchmarks.compiled_baseline`: lakejax's agents as numba `prange` loops.

One seed per iteration of a `prange` over seeds, for Q-learning, Optimized MCTS and MCTS with
Policy, making lakejax's choices step for step (see `benchmarks.compiled_baseline` for the
contract and `lakejax.plain_loops` for the spec). The loops are defined only where numba (the
`bench` extra) is importable, so that the orchestrator and the lakejax arms run without it;
`run_numba` then exits with a hint. lakejax itself is imported only inside the functions, so that
an arm can time another checkout's lakejax (`--compare-src`).
"""

from __future__ import annotations

import time

import numpy as np

try:
  import numba
  from numba import njit
  from numba import prange
except ImportError:  # pragma: no cover - the bench extra is not installed
  numba = None

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11, _S62 = (np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11),
                                np.uint64(62))
_TO_UNIT = 2.0 ** -53

if numba is not None:

  @njit(inline="always")
  def _next(s):
    """splitmix64: `(new_state, 64 random bits)`."""
    s = s + _GOLDEN
    z = s
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return s, z ^ (z >> _S31)

  @njit(inline="always")
  def _uniform(z):
    return np.float64(z >> _S11) * _TO_UNIT

  @njit(inline="always")
  def _seed_state(base, i):
    s = np.uint64(base) * _MIX1 + np.uint64(i) * _GOLDEN
    s, z = _next(s)
    s, z = _next(s ^ z)
    return s

  @njit(inline="always")
  def _reset(s, starts):
    if starts.shape[0] == 1:
      return s, starts[0]
    s, z = _next(s)
    k = min(int(_uniform(z) * starts.shape[0]), starts.shape[0] - 1)
    return s, starts[k]

  @njit(inline="always")
  def _slip(s, pos, action, move, fail, success_rate):
    """One FrozenLake move: `(state, new_pos)`; slips to a perpendicular side with `fail` each."""
    s, z = _next(s)
    u = _uniform(z)
    if u < fail:
      direction = (action + 3) % 4
    elif u < fail + success_rate:
      direction = action
    else:
      direction = (action + 1) % 4
    return s, move[pos, direction]

  @njit(inline="always")
  def _pick(s, count, rank_of):
    """A uniform index in 0..count-1 (no draw when count == 1)."""
    if count == 1:
      return s, 0
    s, z = _next(s)
    return s, min(int(_uniform(z) * count), count - 1)

  @njit(inline="always")
  def _argmax_random_tie(s, row):
    """The index of the largest of `row[0..3]`, ties broken uniformly (as the agents do)."""
    best = row[0]
    for b in range(1, 4):
      best = max(best, row[b])
    count = 0
    for b in range(4):
      if row[b] == best:
        count += 1
    s, k = _pick(s, count, 0)
    for b in range(4):
      if row[b] == best:
        if k == 0:
          return s, b
        k -= 1
    return s, 3

  @njit(parallel=True)
  def q_learning_loop(move, terminal, goal, starts, fail, success_rate, max_steps, num_episodes,
                      alpha, gamma, decay_episodes, window, base_seed, q):
    """Tabular Q-learning, epsilon linear 1.0 -> 0.01 over `decay_episodes` then held.

    `q: [seeds, S, 4]` zeros in, final tables out. Returns `(steps [seeds], wins [seeds])`,
    wins counted over the last `window` episodes.
    """
    num_seeds = q.shape[0]
    steps = np.zeros(num_seeds, np.int64)
    wins = np.zeros(num_seeds, np.int64)
    for i in prange(num_seeds):
      s = _seed_state(base_seed, i)
      s, pos = _reset(s, starts)
      t = 0
      episode = 0
      n = 0
      w = 0
      while episode < num_episodes:
        eps = 1.0 + (0.01 - 1.0) * min(episode / decay_episodes, 1.0)
        s, z = _next(s)
        if _uniform(z) < eps:
          s, z = _next(s)
          a = np.int64(z >> _S62)
        else:
          s, a = _argmax_random_tie(s, q[i, pos])
        s, new_pos = _slip(s, pos, a, move, fail, success_rate)
        reward = 1.0 if goal[new_pos] else 0.0
        term = terminal[new_pos]
        t += 1
        if term:
          target = reward
        else:
          nxt = q[i, new_pos, 0]
          for b in range(1, 4):
            nxt = max(nxt, q[i, new_pos, b])
          target = reward + gamma * nxt
        q[i, pos, a] += alpha * (target - q[i, pos, a])
        n += 1
        if term or t >= max_steps:
          if episode >= num_episodes - window and goal[new_pos]:
            w += 1
          episode += 1
          t = 0
          s, pos = _reset(s, starts)
        else:
          pos = new_pos
      steps[i] = n
      wins[i] = w
    return steps, wins

  @njit(inline="always")
  def _uct_choice(s, q_row_sum, n_row, c):
    """Untried actions first (uniformly), else argmax Q/N + c sqrt(ln N(s) / N), random ties.

    `q_row_sum`: cumulative returns, `n_row`: visit counts, of one state."""
    untried = 0
    for b in range(4):
      if n_row[b] == 0:
        untried += 1
    if untried > 0:
      s, k = _pick(s, untried, 0)
      for b in range(4):
        if n_row[b] == 0:
          if k == 0:
            return s, b
          k -= 1
    total = 0
    for b in range(4):
      total += n_row[b]
    log_total = np.log(np.float64(total))
    scores = np.empty(4)
    for b in range(4):
      scores[b] = q_row_sum[b] / n_row[b] + c * np.sqrt(log_total / n_row[b])
    return _argmax_random_tie(s, scores)

  @njit(parallel=True)
  def optimized_mcts_loop(move, terminal, goal, starts, fail, success_rate, max_steps,
                          num_episodes, c, window, base_seed, q, n):
    """The paper's Optimized MCTS: UCT along the real path, every-visit backup of the episode's
    return at its end. `q, n: [seeds, S, 4]` zeros in (float64, int64), final tables out."""
    num_seeds = q.shape[0]
    steps = np.zeros(num_seeds, np.int64)
    wins = np.zeros(num_seeds, np.int64)
    path = np.zeros((num_seeds, max_steps, 2), np.int64)
    for i in prange(num_seeds):
      s = _seed_state(base_seed, i)
      s, pos = _reset(s, starts)
      t = 0
      episode = 0
      m = 0
      w = 0
      ret = 0.0
      while episode < num_episodes:
        s, a = _uct_choice(s, q[i, pos], n[i, pos], c)
        path[i, t, 0] = pos
        path[i, t, 1] = a
        s, new_pos = _slip(s, pos, a, move, fail, success_rate)
        ret += 1.0 if goal[new_pos] else 0.0
        t += 1
        m += 1
        if terminal[new_pos] or t >= max_steps:
          for j in range(t):
            n[i, path[i, j, 0], path[i, j, 1]] += 1
            q[i, path[i, j, 0], path[i, j, 1]] += ret
          if episode >= num_episodes - window and goal[new_pos]:
            w += 1
          episode += 1
          t = 0
          ret = 0.0
          s, pos = _reset(s, starts)
        else:
          pos = new_pos
      steps[i] = m
      wins[i] = w
    return steps, wins

  @njit(parallel=True)
  def mcts_with_policy_loop(move, terminal, goal, starts, fail, success_rate, max_steps,
                            num_episodes, c, num_simulations, base_seed, q, n):
    """MCTS with Policy: before every real move `num_simulations` simulations from the real
    state and elapsed time (UCT descent while every action is tried, one expansion, a uniform
    rollout to termination or the time limit; `N += 1`, `Q += return-to-go` on the tree edges),
    then the most visited root action (random ties). Tables persist (transposition tables).

    Returns `(steps [seeds], model_steps [seeds], wins [seeds])`, wins over every episode."""
    num_seeds = q.shape[0]
    steps = np.zeros(num_seeds, np.int64)
    model_steps = np.zeros(num_seeds, np.int64)
    wins = np.zeros(num_seeds, np.int64)
    path = np.zeros((num_seeds, max_steps, 2), np.int64)
    before = np.zeros((num_seeds, max_steps))
    for i in prange(num_seeds):
      s = _seed_state(base_seed, i)
      s, pos = _reset(s, starts)
      t = 0
      episode = 0
      m = 0
      sim_steps = 0
      w = 0
      while episode < num_episodes:
        for _ in range(num_simulations):
          sp = pos
          st = t
          total = 0.0
          in_tree = True
          depth = 0
          while True:
            if in_tree:
              untried = False
              for b in range(4):
                if n[i, sp, b] == 0:
                  untried = True
              s, a = _uct_choice(s, q[i, sp], n[i, sp], c)
              if untried:
                in_tree = False  # the expansion: the rest is the rollout
              path[i, depth, 0] = sp
              path[i, depth, 1] = a
              before[i, depth] = total
              depth += 1
            else:
              s, z = _next(s)
              a = np.int64(z >> _S62)
            s, sp = _slip(s, sp, a, move, fail, success_rate)
            sim_steps += 1
            total += 1.0 if goal[sp] else 0.0
            st += 1
            if terminal[sp] or st >= max_steps:
              break
          for j in range(depth):
            n[i, path[i, j, 0], path[i, j, 1]] += 1
            q[i, path[i, j, 0], path[i, j, 1]] += total - before[i, j]
        s, a = _argmax_random_tie(s, n[i, pos])
        s, new_pos = _slip(s, pos, a, move, fail, success_rate)
        t += 1
        m += 1
        if terminal[new_pos] or t >= max_steps:
          if goal[new_pos]:
            w += 1
          episode += 1
          t = 0
          s, pos = _reset(s, starts)
        else:
          pos = new_pos
      steps[i] = m
      model_steps[i] = sim_steps
      wins[i] = w
    return steps, model_steps, wins


# ------------------------------------------------------------------------------------------------
# One arm's numba side: the env tables, the timed call, the exact greedy success.

ENV_IDS = {"4x4": "FrozenLake-v1", "8x8": "FrozenLake8x8-v1"}


def env_tables(map_name):
  """`(move [S, 4], terminal [S], goal [S], starts [k], fail, success_rate, max_steps)` from
  lakejax's own env (the map, slip rate and time limit lakejax runs)."""
  import lakejax
  from lakejax import maps

  env = lakejax.make(ENV_IDS[map_name])
  tiles = np.asarray(env.tiles)
  nrow, ncol = tiles.shape
  drow, dcol = [0, 1, 0, -1], [-1, 0, 1, 0]
  move = np.zeros((nrow * ncol, 4), np.int64)
  for r in range(nrow):
    for col in range(ncol):
      for a in range(4):
        move[r * ncol + col, a] = (min(max(r + drow[a], 0), nrow - 1) * ncol
                                   + min(max(col + dcol[a], 0), ncol - 1))
  flat = tiles.reshape(-1)
  terminal = (flat == maps.HOLE) | (flat == maps.GOAL)
  # Holes and goals never step (an episode ends on them), so their rows of `move` are unused.
  goal = flat == maps.GOAL
  starts = np.flatnonzero(flat == maps.START).astype(np.int64)
  rate = float(env.success_rate)
  if not bool(env.is_slippery):
    raise ValueError("the compiled loops assume a slippery lake")
  return env, (move, terminal, goal, starts, (1.0 - rate) / 2.0, rate, env.max_episode_steps)


def exact_greedy_success(env, policies):
  """`[seeds]` exact success of greedy policies `[seeds, S]` (lakejax.solve)."""
  import jax
  import jax.numpy as jnp

  from lakejax import solve

  f = jax.jit(jax.vmap(lambda p: solve.evaluate_policy(env, p).success))
  return np.asarray(f(jnp.asarray(policies, jnp.int32)), np.float64)


def run_numba(args):
  if numba is None:
    raise SystemExit("numba is not installed: pip install -e '.[bench]'")
  numba.set_num_threads(args.cores)
  env, tables = env_tables(args.map)
  episodes = args.episodes
  c, alpha, gamma = 1.4, 0.1, 0.99

  def call(seeds, num_episodes, base):
    shape = (seeds,) + tables[0].shape
    if args.agent == "q_learning":
      q = np.zeros(shape)
      steps, wins = q_learning_loop(*tables, num_episodes, alpha, gamma,
                                    max(1, num_episodes // 2), max(1, num_episodes // 10), base, q)
      return dict(steps=steps, wins=wins, policy=np.argmax(q, axis=-1))
    if args.agent == "optimized_mcts":
      q, n = np.zeros(shape), np.zeros(shape, np.int64)
      steps, wins = optimized_mcts_loop(*tables, num_episodes, c, max(1, num_episodes // 10),
                                        base, q, n)
      mean = np.where(n > 0, q / np.maximum(n, 1), -np.inf)
      return dict(steps=steps, wins=wins, policy=np.argmax(mean, axis=-1))
    q, n = np.zeros(shape), np.zeros(shape, np.int64)
    steps, model, wins = mcts_with_policy_loop(*tables, num_episodes, c, args.simulations, base,
                                               q, n)
    return dict(steps=steps, model_steps=model, wins=wins, policy=np.argmax(n, axis=-1))

  call(4, 2, 12345)  # compile (and warm up) on a tiny run
  t0 = time.perf_counter()
  out = call(args.seeds, episodes, args.base_seed)
  run_s = time.perf_counter() - t0
  per_window = episodes if args.agent == "mcts_with_policy" else max(1, episodes // 10)
  return dict(run_s=run_s, steps=int(out["steps"].sum()),
              model_steps=int(out.get("model_steps", out["steps"]).sum()),
              last_success=(out["wins"] / per_window).tolist(),
              greedy_success=exact_greedy_success(env, out["policy"]).tolist())
