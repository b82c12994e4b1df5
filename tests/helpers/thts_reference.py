"""An independent plain-NumPy THTS (Keller and Helmert, ICAPS 2013): MaxUCT and DP-UCT, the spec.

Written from the paper, not from `lakejax.agents.thts`: one Python object per node in dicts keyed
by `(t, s)`, the lake's moves computed from its map strings here (gymnasium's rules: the intended
direction with probability `success_rate`, each perpendicular one with `(1 - success_rate) / 2`,
moves clipped at the edges, holes and goals end the episode, reward 1 on the goal). One trial:

* at a decision node `(t, s)` that is terminal, at the time limit or (with labels) solved, stop;
* UCB1: an untried action first (uniformly), else `argmax Q + c sqrt(ln N / N_a)` (ties uniform),
  among the unsolved actions with labels;
* outcome: sampled by its probability (MaxUCT), or among the outcomes whose landing is unsolved,
  renormalised (DP-UCT);
* backup from the deepest edge: Max-Monte-Carlo (`Q = sum_c N_c (r_c + V_c) / N`) or Partial
  Bellman (`Q = sum_c P_c (r_c + V_c) / sum_c P_c` over the outcomes visited, solved or terminal);
  `V = max` over the tried (or solved) actions; labels as in the paper.

`plan(...)` returns the root action recommended after the trials (argmax `Q` over tried actions,
ties uniform) and the root value.
"""

from __future__ import annotations

import math

_DROW = (0, 1, 0, -1)  # left, down, right, up
_DCOL = (-1, 0, 1, 0)


class Lake:
  """The model from map strings: `outcomes[s][a]` is a list of `(prob, landing, reward, done)`,
  one per slip direction (probability-0 ones kept, for the non-slippery case)."""

  def __init__(self, desc, success_rate=1.0 / 3.0, is_slippery=True):
    rows = [list(r) for r in desc]
    self.nrow, self.ncol = len(rows), len(rows[0])
    flat = [ch for r in rows for ch in r]
    self.num_states = len(flat)
    self.terminal = [ch in "HG" for ch in flat]
    self.start = flat.index("S")
    fail = (1.0 - success_rate) / 2.0
    probs = (fail, success_rate, fail) if is_slippery else (0.0, 1.0, 0.0)
    self.outcomes = []
    for s in range(self.num_states):
      row, col = divmod(s, self.ncol)
      per_action = []
      for a in range(4):
        outs = []
        for k, d in enumerate(((a - 1) % 4, a, (a + 1) % 4)):
          r2 = min(max(row + _DROW[d], 0), self.nrow - 1)
          c2 = min(max(col + _DCOL[d], 0), self.ncol - 1)
          s2 = r2 * self.ncol + c2
          outs.append((probs[k], s2, 1.0 if flat[s2] == "G" else 0.0, flat[s2] in "HG"))
        per_action.append(outs)
      self.outcomes.append(per_action)


class _Node:
  # Plain Python lists, not NumPy arrays: the spec's cost is its per-step bookkeeping on 4 actions
  # and 3 outcomes, where NumPy's per-call overhead is most of the time.
  __slots__ = ("n", "v", "solved", "n_a", "q", "n_c", "solved_a")

  def __init__(self):
    self.n, self.v, self.solved = 0, 0.0, False
    self.n_a = [0] * 4
    self.q = [0.0] * 4
    self.n_c = [[0] * 3 for _ in range(4)]
    self.solved_a = [False] * 4


def plan(lake: Lake, horizon: int, t0: int, s0: int, num_trials: int, c: float, rng,
         backup: str = "max_mc", labels: bool = False, unsolved_outcomes: bool = False):
  """`num_trials` trials from `(t0, s0)` with fresh tables: `(root action, root value)`."""
  nodes = {}
  everything = [True] * 4

  def node(t, s):
    if (t, s) not in nodes:
      nodes[(t, s)] = _Node()
    return nodes[(t, s)]

  def over(t, s):
    return t >= horizon or lake.terminal[s]

  def is_solved(t, s):
    return over(t, s) or (labels and (t, s) in nodes and nodes[(t, s)].solved)

  def value(t, s):
    return 0.0 if over(t, s) else (nodes[(t, s)].v if (t, s) in nodes else 0.0)

  def choose(mask, rng):
    """Uniform over the indices where `mask` holds."""
    hits = [i for i, m in enumerate(mask) if m]
    return hits[int(rng.random() * len(hits))]

  def draw(w, rng):
    """An index drawn with probability proportional to `w`."""
    cum, total = [], 0.0
    for x in w:
      total += x
      cum.append(total)
    u = rng.random() * total
    return min(sum(x <= u for x in cum), len(w) - 1)

  for _ in range(num_trials):
    if is_solved(t0, s0):
      break
    t, s, path = t0, s0, []
    while not is_solved(t, s):
      nd = node(t, s)
      allowed = [not x for x in nd.solved_a] if labels else everything
      if not any(allowed):
        allowed = everything
      untried = [ok and n == 0 for ok, n in zip(allowed, nd.n_a)]
      if any(untried):
        a = choose(untried, rng)
      else:
        total = math.log(max(sum(nd.n_a), 1))
        scores = [q + c * math.sqrt(total / max(n, 1)) if ok else -math.inf
                  for ok, q, n in zip(allowed, nd.q, nd.n_a)]
        top = max(scores)
        a = choose([x == top for x in scores], rng)
      outs = lake.outcomes[s][a]
      w = [p for p, _, _, _ in outs]
      if unsolved_outcomes:
        w2 = [p * (not is_solved(t + 1, s2)) for p, s2, _, _ in outs]
        w = w2 if sum(w2) > 0 else w
      k = draw(w, rng)
      path.append((t, s, a, k))
      t, s = t + 1, outs[k][1]
    for t, s, a, k in reversed(path):
      nd = node(t, s)
      nd.n += 1
      nd.n_a[a] += 1
      nd.n_c[a][k] += 1
      for b in (range(4) if labels else (a,)):  # without labels only the edge taken changes
        outs = lake.outcomes[s][b]
        targets = [r + value(t + 1, s2) for _, s2, r, _ in outs]
        done = [p <= 0 or is_solved(t + 1, s2) for p, s2, _, _ in outs]
        nd.solved_a[b] = all(done)
        probs = [p for p, _, _, _ in outs]
        if labels and nd.solved_a[b]:
          nd.q[b] = _dot(probs, targets)  # every outcome known: the exact value
        elif b == a and backup == "max_mc":
          nd.q[b] = _dot(nd.n_c[b], targets) / nd.n_a[b]
        elif b == a:
          w = [p if (n > 0 or d) else 0.0 for p, n, d in zip(probs, nd.n_c[b], done)]
          nd.q[b] = _dot(w, targets) / sum(w)
      known = [n > 0 or (labels and sa) for n, sa in zip(nd.n_a, nd.solved_a)]
      nd.v = max(q for q, k in zip(nd.q, known) if k)
      if labels:
        nd.solved = all(nd.solved_a)
  root = nodes[(t0, s0)]
  best = [q if n > 0 else -math.inf for q, n in zip(root.q, root.n_a)]
  top = max(best)
  return choose([x == top for x in best], rng), root.v


def _dot(x, y) -> float:
  return sum(a * b for a, b in zip(x, y))
