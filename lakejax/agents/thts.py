"""Trial-based heuristic tree search (THTS, Keller and Helmert, ICAPS 2013) on the exact model.

One factory, `thts(...)`, whose arguments are THTS's ingredients, and presets named after the
papers (`uct`, `max_uct`, `dp_uct`, `uct_star`, `lrtdp`, `brtdp`, `bts`, `dents`, `power_uct`).

The tree. Decision nodes are `(t, s)`, the elapsed time and the state; chance nodes `(t, s, a)`;
outcomes `c` are the three slip outcomes of `solve.chance_model` (landing, probability, reward,
terminal flag). All statistics live in tables indexed by time and state (`[T + 1, S]` for
decision nodes, `[T, S, A]` for chance nodes, `[T, S, A, C]` for outcome counts, `T` the
time limit): a transposition table that is exact for the finite horizon, since the optimal value
depends on `(t, s)` only. Time strictly increases along a trial, so the nodes of one trial are
distinct and its backups are written in one scatter at its end. `V[T, .] = 0` and terminal
states have value 0 (the episode is over; their reward was collected on landing), and both are
solved from the start.

One trial from the root `(t0, s0)`, repeated `num_simulations` times before every real move:

* Descent. At a decision node that is terminal, at the time limit, solved (with labels) or, with
  `trial_length="first_new"`, never visited before (and not the trial's root), the descent stops.
  Otherwise the action selection picks `a` among the node's unsolved actions (all of them without
  labels), one model call reads row `(s, a)` of the model, and the outcome selection picks `c`.
  BRTDP's descent also stops when the chosen action's expected bound gap is below the root's gap
  divided by `tau` (McMahan et al. 2005).
* Leaf value of a new node: a uniformly random rollout to the end of the episode (one model call
  per step, as MCTS with Policy), 0, or the optimistic bound 1. Unvisited decision nodes hold that
  constant in `V` (0 with rollouts), which Bellman reads of not-yet-visited landings use.
* Backup, from the deepest edge up, with `G` the sampled return-to-go (rewards plus leaf value):
  - `"mc"`: `Q(t,s,a)` and `V(t,s)` are running means of `G` (UCT);
  - `"max_mc"`: `Q = sum_c N_c (r_c + V(t+1, s'_c)) / N(t,s,a)`, `V = max` over tried actions
    (MaxUCT);
  - `"partial_bellman"`: `Q = sum_{c explicated} P_c (r_c + V(t+1, s'_c)) / sum_{c explicated}
    P_c`, the explicated outcomes (visited at least once) weighted by their exact probabilities,
    renormalised; `V = max` over tried actions (DP-UCT, UCT*);
  - `"full_bellman"`: every action's `Q` from all outcomes and `V` of unvisited landings the leaf
    constant; `V = max_a Q` (RTDP; with BRTDP a lower bound from 0 alongside);
  - `"power_mean"`: `Q` as max_mc, `V = (sum_a N_a / N Q_a^p)^(1/p)` over tried actions
    (Power-UCT, Dam et al. 2019).
* Solved labels (`labels=True`): a chance node is solved when every outcome of positive
  probability lands on a solved decision node; a decision node when all its actions are solved
  (with `"full_bellman"`: when its greedy action is solved, Bonet and Geffner's label on an
  acyclic graph, exact because every other action's `Q` is an upper bound). Its value is then
  exact.

Action selection: `"ucb1"` (untried actions first, uniformly among them; then `Q + c sqrt(ln N /
N_a)`, ties uniform), `"greedy"` (argmax `Q`, ties uniform; RTDP) or `"boltzmann"` (BTS and DENTS,
Painter et al. 2023: `pi = (1 - lam) softmax((Q + beta H_Q) / temperature) + lam / |A|` over the
node's actions with `lam = min(1, epsilon / log(e + N))`; DENTS adds the decaying entropy bonus
`beta = temperature / log(e + N)` with `H_Q` the visit-weighted entropy of the search policy in the
subtree, BTS has `beta = 0`). Outcome selection: `"sample"` (by `P`), `"unsolved"` (by `P`
renormalised over outcomes whose landing is unsolved) or `"gap"` (by `P (U - L)` of the landing,
BRTDP).

Real move: for `"mc"` the most visited root action (as MCTS with Policy), otherwise the root's
argmax `Q` over tried actions (all actions for `"full_bellman"`); ties uniformly at random. Greedy
policy `[S]`: the most visited action per state summed over time, ties to the lowest index.

One currency of compute: a model call is one read of the model's row at `(s, a)` (its outcomes'
landings, probabilities and rewards), whether a sample is drawn from it or a Bellman update reads
it whole. A trial edge costs one (the backup reuses the row the descent read), a rollout step one,
a `"full_bellman"` backup `A - 1` more per node (the other actions' rows), and BRTDP's stop test
one. `THTSState.model_steps` counts them. MCTS with Policy's `model_steps` counts one per sampled
step (tree and rollout), which is one model call each in this currency; mctx_planner counts the
same calls (one per sampled expansion, one per afterstate expansion of the stochastic search, one
per rollout step).

Randomness: each `update` splits its key in two, the real step (slip, next start, root tie-break)
from the first half and the planning from the second; planning step `g` of a move (descent and
rollout steps, counted over its trials) uses the two words of `fold_in(plan_key, g)`: word 0 the
outcome, word 1 the action. The simulations never see the real environment's bits.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import rng
from lakejax import solve
from lakejax.agents import base

# The module (the package re-exports its factory under the same name).

BACKUPS = ("mc", "max_mc", "partial_bellman", "full_bellman", "power_mean")
ACTION_SELECTIONS = ("ucb1", "greedy", "boltzmann")
OUTCOME_SELECTIONS = ("sample", "unsolved", "gap")
TRIAL_LENGTHS = ("horizon", "first_new")
LEAF_VALUES = ("rollout", "zero", "one")


@chex.dataclass(frozen=True)
class THTSParams:
  """Sweepable hyperparameters (pytree leaves); None where the configuration ignores the field.

  Attributes:
    c: `[] float`, UCB1's exploration weight, >= 0 (ucb1 only).
    temperature: `[] float`, Boltzmann temperature, > 0 (boltzmann only).
    epsilon: `[] float`, Boltzmann exploration mixture `lam = min(1, epsilon / log(e + N))`,
      >= 0 (boltzmann only).
    p: `[] float`, the power mean's exponent, >= 1 (power_mean only).
    persistent: `[] bool`, keep the tables across moves and episodes.
  """

  c: jax.Array | None
  temperature: jax.Array | None
  epsilon: jax.Array | None
  p: jax.Array | None
  persistent: jax.Array


@chex.dataclass(frozen=True)
class Tables:
  """The search statistics, indexed by elapsed time `t` and state.

  Attributes:
    v: `[T + 1, S]`, decision-node value (BRTDP: the upper bound).
    v_lo: `[T + 1, S]`, BRTDP's lower bound (0 and unused otherwise).
    n_node: `[T + 1, S] int32`, decision-node visits.
    solved: `[T + 1, S] bool`, solved labels (terminal and time-limit nodes from the start).
    h_v: `[T + 1, S]`, DENTS's subtree entropy of the search policy (0 otherwise).
    q: `[T, S, A]`, chance-node value (BRTDP: upper bound).
    q_lo: `[T, S, A]`, BRTDP's lower bound.
    n_sa: `[T, S, A] int32`, chance-node visits.
    solved_sa: `[T, S, A] bool`, chance-node labels.
    h_q: `[T, S, A]`, DENTS's entropy below a chance node.
    n_out: `[T, S, A, C] int32`, outcome visits (an outcome is explicated once visited).
  """

  v: jax.Array
  v_lo: jax.Array
  n_node: jax.Array
  solved: jax.Array
  h_v: jax.Array
  q: jax.Array
  q_lo: jax.Array
  n_sa: jax.Array
  solved_sa: jax.Array
  h_q: jax.Array
  n_out: jax.Array


@chex.dataclass(frozen=True)
class THTSState:
  """Attributes:
    tables: the `Tables`.
    model_steps: `[] int32`, model calls so far (see the module docstring); wraps past 2^31 - 1.
    trials: `[] int32`, trials run so far (a trial from a solved root is skipped and not counted).
    env_state, stats, params, env: as every agent.
  """

  tables: Tables
  model_steps: jax.Array
  trials: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: THTSParams
  env: env_lib.FrozenLake


def _fresh_tables(env: env_lib.FrozenLake, leaf_constant: float, dtype) -> Tables:
  horizon, num_states, num_actions = env.max_episode_steps, env.num_states, env.num_actions
  over = jnp.zeros((horizon + 1, num_states), bool).at[horizon].set(True)
  over = over | env_lib.terminal_mask(env)[None, :]
  node = (horizon + 1, num_states)
  edge = (horizon, num_states, num_actions)
  return Tables(
      v=jnp.where(over, 0.0, leaf_constant).astype(dtype), v_lo=jnp.zeros(node, dtype),
      n_node=jnp.zeros(node, jnp.int32), solved=over, h_v=jnp.zeros(node, dtype),
      q=jnp.zeros(edge, dtype), q_lo=jnp.zeros(edge, dtype), n_sa=jnp.zeros(edge, jnp.int32),
      solved_sa=jnp.zeros(edge, bool), h_q=jnp.zeros(edge, dtype),
      n_out=jnp.zeros(edge + (solve.NUM_OUTCOMES,), jnp.int32))


def _uniform(word: jax.Array, dtype) -> jax.Array:
  """`[0, 1)` from one uint32 word (24 bits)."""
  return (word >> jnp.uint32(8)).astype(dtype) * (1.0 / (1 << 24))


def _sample(word: jax.Array, weights: jax.Array) -> jax.Array:
  """Index drawn with probability `weights / sum(weights)` (`[K] >= 0`, positive sum); an entry
  of weight 0 is never drawn."""
  cum = jnp.cumsum(weights)
  x = _uniform(word, weights.dtype) * cum[-1]
  return jnp.minimum(jnp.sum(cum <= x), weights.shape[0] - 1).astype(jnp.int32)


def _boltzmann(q_row, hq_row, n_total, avail, temperature, epsilon, entropy_bonus):
  """`[A]` search policy of BTS/DENTS over `avail` actions."""
  dtype = q_row.dtype
  log_n = jnp.log(math.e + n_total.astype(dtype))
  beta = jnp.where(entropy_bonus, temperature / log_n, 0.0)
  logits = jnp.where(avail, (q_row + beta * hq_row) / temperature, -jnp.inf)
  soft = jax.nn.softmax(logits)
  lam = jnp.minimum(1.0, epsilon / log_n)
  uniform = avail.astype(dtype) / jnp.maximum(avail.sum(), 1)
  return (1.0 - lam) * soft + lam * uniform


def _entropy(pi):
  return -jnp.sum(jnp.where(pi > 0, pi * jnp.log(jnp.where(pi > 0, pi, 1.0)), 0.0))


def thts(*, backup: str = "mc", action_selection: str = "ucb1", outcome_selection: str = "sample",
         trial_length: str = "first_new", leaf_value: str = "rollout", labels: bool = False,
         c=None, temperature=None, epsilon=None, p=None, entropy_bonus: bool = False,
         tau: float = 10.0, num_simulations: int = 100, persistent=True,
         name: str = "thts") -> base.Agent:
  """A THTS planner from its ingredients (see the module docstring for exactly what each does).

  The defaults are UCT as MCTS with Policy runs it (Monte Carlo backups, UCB1, outcomes sampled
  by `P`, trials ending at the first new decision node, random-rollout leaves, no labels).

  Args:
    backup: one of `BACKUPS`.
    action_selection: one of `ACTION_SELECTIONS`.
    outcome_selection: one of `OUTCOME_SELECTIONS` (`"unsolved"` needs `labels`; `"gap"` is
      BRTDP's and needs `"full_bellman"` with `leaf_value="one"`).
    trial_length: `"horizon"` (to the end of the episode) or `"first_new"` (the trial ends at the
      first never-visited decision node below its root).
    leaf_value: `"rollout"`, `"zero"` or `"one"`, the value of a new decision node.
    labels: solved labels (trials skip solved nodes; a solved root skips its trials).
    c: UCB1's exploration weight, >= 0 (ucb1 only; default 1.4 there); may be traced.
    temperature: Boltzmann temperature, > 0 (boltzmann only; default 0.1 there).
    epsilon: Boltzmann exploration, >= 0 (boltzmann only; default 1.0 there).
    p: power mean exponent, >= 1 (power_mean only; default 2.0 there).
    entropy_bonus: DENTS's decaying entropy bonus (boltzmann only).
    tau: BRTDP's stop ratio, > 1 (gap outcome selection only).
    num_simulations: trials per real move, a static int >= 1.
    persistent: keep the tables across moves and episodes (True) or reset them before every
      move; a bool, may be traced.
    name: the agent's name.

  Returns:
    An `Agent` whose state is a `THTSState`. Hyperparameters a configuration ignores are None in
    its params, so a sweep over them is refused. Invalid arguments raise a one-line
    `ValueError` naming the field, before anything compiles.
  """
  return _build(**locals())[0]


def _build(*, backup, action_selection, outcome_selection, trial_length, leaf_value, labels, c,
           temperature, epsilon, p, entropy_bonus, tau, num_simulations, persistent, name):
  """`(agent, search)` of one configuration, validated."""
  _checks.check_choice("backup", backup, BACKUPS)
  _checks.check_choice("action_selection", action_selection, ACTION_SELECTIONS)
  _checks.check_choice("outcome_selection", outcome_selection, OUTCOME_SELECTIONS)
  _checks.check_choice("trial_length", trial_length, TRIAL_LENGTHS)
  _checks.check_choice("leaf_value", leaf_value, LEAF_VALUES)
  _checks.check_bool("labels", labels, static=True)
  _checks.check_bool("entropy_bonus", entropy_bonus, static=True)
  num_simulations = _checks.check_int("num_simulations", num_simulations, 1)
  _checks.check_bool("persistent", persistent)
  ucb = action_selection == "ucb1"
  boltz = action_selection == "boltzmann"
  if ucb:
    c = 1.4 if c is None else c
    base.check_exploration_constant(c)
  elif c is not None:
    raise ValueError(f"c must be None: {action_selection} selection does not read it, got {c!r}")
  if boltz:
    temperature = 0.1 if temperature is None else temperature
    epsilon = 1.0 if epsilon is None else epsilon
    _checks.check_real("temperature", temperature, 0.0, low_open=True)
    _checks.check_real("epsilon", epsilon, 0.0)
  else:
    for value, value_name in ((temperature, "temperature"), (epsilon, "epsilon")):
      if value is not None:
        raise ValueError(f"{value_name} must be None: only boltzmann selection reads it, "
                         f"got {value!r}")
    if entropy_bonus:
      raise ValueError("entropy_bonus must be False: only boltzmann selection reads it, got True")
  if backup == "power_mean":
    p = 2.0 if p is None else p
    _checks.check_real("p", p, 1.0)
  elif p is not None:
    raise ValueError(f"p must be None: only the power_mean backup reads it, got {p!r}")
  gap = outcome_selection == "gap"
  if outcome_selection == "unsolved" and not labels:
    raise ValueError("outcome_selection must not be 'unsolved' without labels, got 'unsolved'")
  if gap and (backup != "full_bellman" or leaf_value != "one" or labels):
    raise ValueError("outcome_selection must be 'gap' only with backup='full_bellman', "
                     "leaf_value='one' and no labels (BRTDP), got 'gap'")
  if backup == "full_bellman" and leaf_value == "rollout":
    raise ValueError("leaf_value must be 'zero' or 'one' with the full_bellman backup, "
                     "got 'rollout'")
  if gap:
    _checks.check_real("tau", tau, 1.0, low_open=True)
  tau = float(tau)
  leaf_constant = {"rollout": 0.0, "zero": 0.0, "one": 1.0}[leaf_value]
  rollout = leaf_value == "rollout"
  first_new = trial_length == "first_new"
  full = backup == "full_bellman"

  def plan(tables: Tables, params: THTSParams, env: env_lib.FrozenLake,
           root: env_lib.EnvState, key: jax.Array):
    """`num_simulations` trials from `root`. Returns `(tables, model_calls, trials)`."""
    model = solve.chance_model(env)
    dtype = tables.v.dtype
    horizon = env.max_episode_steps
    num_actions = env.num_actions
    terminal = env_lib.terminal_mask(env)
    raw = rng.raw_key(key)
    c_ = None if params.c is None else jnp.asarray(params.c, dtype)
    temp = None if params.temperature is None else jnp.asarray(params.temperature, dtype)
    eps = None if params.epsilon is None else jnp.asarray(params.epsilon, dtype)
    p_exp = None if params.p is None else jnp.asarray(params.p, dtype)
    path_len = horizon  # a trial takes at most `T - t0 <= T` edges

    def policy_row(tb, t, s, avail):
      return _boltzmann(tb.q[t, s], tb.h_q[t, s], tb.n_node[t, s], avail, temp, eps,
                        entropy_bonus)

    def select_action(tb, t, s, word):
      n_row = tb.n_sa[t, s]
      avail = ~tb.solved_sa[t, s] if labels else jnp.ones((num_actions,), bool)
      avail = jnp.where(avail.any(), avail, True)
      q_row = tb.q[t, s]
      if ucb:
        n = n_row.astype(dtype)
        log_total = jnp.log(jnp.maximum(n.sum(), 1.0))
        scores = jnp.where(n_row > 0, q_row + c_ * jnp.sqrt(log_total / jnp.maximum(n, 1.0)),
                           jnp.inf)
        scores = jnp.where(avail, scores, -jnp.inf)
        return env_lib.choose_index(word, scores == scores.max())
      if boltz:
        return _sample(word, policy_row(tb, t, s, avail))
      scores = jnp.where(avail, q_row, -jnp.inf)
      return env_lib.choose_index(word, scores == scores.max())

    def outcome_weights(tb, t, s, a):
      prob = model.prob[s, a]
      landing = model.next_state[s, a]
      if outcome_selection == "unsolved":
        w = prob * (~tb.solved[t + 1, landing]).astype(dtype)
      elif gap:
        w = prob * (tb.v[t + 1, landing] - tb.v_lo[t + 1, landing])
      else:
        w = prob
      return jnp.where(w.sum() > 0, w, prob)

    def descend(tb, root_gap, g0):
      """The descent: path arrays `[L]` of (t, s, a, c, r), its depth, the leaf node, the
      leaf's kind (new) and the model calls."""
      zeros = jnp.zeros((path_len,), jnp.int32)

      def cond(carry):
        return ~carry["done"]

      def body(carry):
        t, s, d, g = carry["t"], carry["s"], carry["depth"], carry["g"]
        t_safe = jnp.minimum(t, horizon - 1)
        stop_over = terminal[s] | (t >= horizon)
        stop_solved = tb.solved[jnp.minimum(t, horizon), s] if labels else jnp.zeros((), bool)
        is_new = (tb.n_node[jnp.minimum(t, horizon), s] == 0) & (d > 0)
        stop_new = is_new & first_new & ~stop_over & ~stop_solved
        stop = stop_over | stop_solved | stop_new
        bits = rng.fold_in(raw, g)
        a = select_action(tb, t_safe, s, bits[1])
        if gap:
          landing = model.next_state[s, a]
          b = jnp.sum(model.prob[s, a] * (tb.v[t_safe + 1, landing] - tb.v_lo[t_safe + 1, landing]))
          stop_gap = ~stop & (d > 0) & (b < root_gap / tau)
        else:
          stop_gap = jnp.zeros((), bool)
        step = ~stop & ~stop_gap
        cidx = _sample(bits[0], outcome_weights(tb, t_safe, s, a))
        slot = jnp.where(step, d, path_len)
        carry = dict(carry)
        carry["ts"] = carry["ts"].at[slot].set(t, mode="drop")
        carry["ss"] = carry["ss"].at[slot].set(s, mode="drop")
        carry["as_"] = carry["as_"].at[slot].set(a, mode="drop")
        carry["cs"] = carry["cs"].at[slot].set(cidx, mode="drop")
        carry["t"] = jnp.where(step, t + 1, t)
        carry["s"] = jnp.where(step, model.next_state[s, a, cidx], s)
        carry["depth"] = d + step.astype(jnp.int32)
        carry["g"] = g + step.astype(jnp.int32)
        carry["calls"] = carry["calls"] + (step | stop_gap).astype(jnp.int32)
        carry["done"] = ~step
        carry["new"] = stop_new
        return carry

      init = dict(t=root.time, s=root.pos, depth=jnp.int32(0), g=g0, ts=zeros, ss=zeros,
                  as_=zeros, cs=zeros, calls=jnp.int32(0), done=jnp.zeros((), bool),
                  new=jnp.zeros((), bool))
      return jax.lax.while_loop(cond, body, init)

    def rollout_from(t, s, g, active):
      """A uniformly random rollout from `(t, s)` if `active`: `(return, g after, steps)`."""

      def cond(carry):
        t, s, _, _, _ = carry
        return active & ~terminal[s] & (t < horizon)

      def body(carry):
        t, s, ret, g, k = carry
        bits = rng.fold_in(raw, g)
        a = (bits[1] >> jnp.uint32(30)).astype(jnp.int32)
        cidx = _sample(bits[0], model.prob[s, a])
        return (t + 1, model.next_state[s, a, cidx], ret + model.reward[s, a, cidx], g + 1,
                k + 1)

      _, _, ret, g, k = jax.lax.while_loop(cond, body, (t, s, jnp.zeros((), dtype), g,
                                                        jnp.int32(0)))
      return ret, g, k

    def backup_path(tb, path, leaf_t, leaf_s, leaf_v, leaf_new):
      """Backs up the path (deepest first) and writes every path node in one scatter."""
      depth = path["depth"]
      hz = horizon
      leaf_t_c = jnp.minimum(leaf_t, hz)
      child0 = dict(s=leaf_s, v=jnp.where(leaf_new, leaf_v, tb.v[leaf_t_c, leaf_s]),
                    v_lo=tb.v_lo[leaf_t_c, leaf_s], solved=tb.solved[leaf_t_c, leaf_s],
                    h_v=tb.h_v[leaf_t_c, leaf_s], g=leaf_v)
      out0 = dict(
          q=jnp.zeros((path_len, num_actions), dtype),
          q_lo=jnp.zeros((path_len, num_actions), dtype),
          solved_sa=jnp.zeros((path_len, num_actions), bool),
          h_q=jnp.zeros((path_len, num_actions), dtype), v=jnp.zeros((path_len,), dtype),
          v_lo=jnp.zeros((path_len,), dtype), solved=jnp.zeros((path_len,), bool),
          h_v=jnp.zeros((path_len,), dtype))

      def body(i, carry):
        child, out = carry
        d = depth - 1 - i
        valid = d >= 0
        d = jnp.maximum(d, 0)
        t, s, a, cidx = path["ts"][d], path["ss"][d], path["as_"][d], path["cs"][d]
        landing = model.next_state[s]  # [A, C]
        on_child = landing == child["s"]
        v_next = jnp.where(on_child, child["v"], tb.v[t + 1, landing])
        vlo_next = jnp.where(on_child, child["v_lo"], tb.v_lo[t + 1, landing])
        solved_next = jnp.where(on_child, child["solved"], tb.solved[t + 1, landing])
        hv_next = jnp.where(on_child, child["h_v"], tb.h_v[t + 1, landing])
        target = model.reward[s] + v_next  # [A, C]
        onehot_a = jnp.arange(num_actions) == a
        n_sa = tb.n_sa[t, s] + onehot_a.astype(jnp.int32)  # [A]
        n_out = tb.n_out[t, s] + (onehot_a[:, None] & (jnp.arange(solve.NUM_OUTCOMES) == cidx)
                                  ).astype(jnp.int32)  # [A, C]
        n_node = tb.n_node[t, s] + 1
        g = model.reward[s, a, cidx] + child["g"]
        q_row = tb.q[t, s]
        q_lo_row = tb.q_lo[t, s]
        tried = n_sa > 0
        n_sa_f = jnp.maximum(n_sa, 1).astype(dtype)
        empirical = jnp.sum(n_out.astype(dtype) * target, axis=-1) / n_sa_f
        # Labels: an action is solved when each outcome of positive probability lands solved;
        # its value is then exact, `sum_c P_c (r_c + V(t+1, s'_c))`, tried or not.
        solved_sa = jnp.all((model.prob[s] <= 0) | solved_next, axis=-1)
        known = solved_sa if labels and not full and backup != "mc" else jnp.zeros_like(tried)
        exact = jnp.sum(model.prob[s] * target, axis=-1)
        if backup == "mc":
          q_row = jnp.where(onehot_a, q_row + (g - q_row) / n_sa_f, q_row)
          v = tb.v[t, s] + (g - tb.v[t, s]) / n_node.astype(dtype)
        elif backup in ("max_mc", "power_mean"):
          q_row = jnp.where(onehot_a, empirical, q_row)
        elif backup == "partial_bellman":
          # Terminal and solved landings count as explicated: their value is known.
          w = model.prob[s] * ((n_out > 0) | solved_next).astype(dtype)
          partial = jnp.sum(w * target, axis=-1) / jnp.where(w.sum(-1) > 0, w.sum(-1), 1.0)
          q_row = jnp.where(onehot_a, partial, q_row)
        else:  # full_bellman: every action's row (A model calls in all)
          q_row = jnp.sum(model.prob[s] * target, axis=-1)
          q_lo_row = jnp.sum(model.prob[s] * (model.reward[s] + vlo_next), axis=-1)
        q_row = jnp.where(known, exact, q_row)
        tried = tried | known
        if backup in ("max_mc", "partial_bellman"):
          v = jnp.max(jnp.where(tried, q_row, -jnp.inf))
        elif backup == "power_mean":
          weights = n_sa.astype(dtype) / jnp.maximum(n_sa.sum(), 1).astype(dtype)
          mean_p = jnp.sum(weights * jnp.maximum(q_row, 0.0) ** p_exp)
          v = mean_p ** (1.0 / p_exp)
        elif full:
          v = q_row.max()
        v_lo = q_lo_row.max() if full else jnp.zeros((), dtype)
        if full:
          greedy = jnp.argmax(q_row)
          solved = solved_sa[greedy]
        else:
          solved = solved_sa.all()
        if labels:
          solved_out = solved
        else:
          solved_out = jnp.zeros((), bool)
          solved_sa = jnp.zeros_like(solved_sa)
        if entropy_bonus:
          h_q = jnp.where(onehot_a, jnp.sum(n_out.astype(dtype) * hv_next, -1) / n_sa_f,
                          tb.h_q[t, s])
          avail = ~solved_sa if labels else jnp.ones((num_actions,), bool)
          avail = jnp.where(avail.any(), avail, True)
          pi = _boltzmann(q_row, h_q, n_node, avail, temp, eps, True)
          h_v = _entropy(pi) + jnp.sum(pi * h_q)
        else:
          h_q = tb.h_q[t, s]
          h_v = tb.h_v[t, s]
        row = jnp.where(valid, d, path_len)
        out = dict(out)
        for field, value in (("q", q_row), ("q_lo", q_lo_row), ("solved_sa", solved_sa),
                             ("h_q", h_q), ("v", v), ("v_lo", v_lo), ("solved", solved_out),
                             ("h_v", h_v)):
          out[field] = out[field].at[row].set(value, mode="drop")
        new_child = dict(s=s, v=v, v_lo=v_lo, solved=solved_out, h_v=h_v, g=g)
        child = jax.tree.map(lambda n, o: jnp.where(valid, n, o), new_child, child)
        return child, out

      _, _, out = jax.lax.while_loop(lambda carry: carry[0] < depth,
                                     lambda carry: (carry[0] + 1,) + body(carry[0], carry[1:]),
                                     (jnp.int32(0), child0, out0))
      # One scatter per table: the path's nodes are distinct (time increases along it).
      idx = jnp.arange(path_len)
      ts = jnp.where(idx < depth, path["ts"], hz + 1)  # out of bounds: dropped
      ss, as_, cs = path["ss"], path["as_"], path["cs"]
      t_edge = jnp.where(idx < depth, path["ts"], hz)  # out of bounds for [T, ...] tables
      tb = tb.replace(
          v=tb.v.at[ts, ss].set(out["v"], mode="drop"),
          v_lo=tb.v_lo.at[ts, ss].set(out["v_lo"], mode="drop"),
          n_node=tb.n_node.at[ts, ss].add(1, mode="drop"),
          solved=tb.solved.at[ts, ss].set(out["solved"], mode="drop"),
          h_v=tb.h_v.at[ts, ss].set(out["h_v"], mode="drop"),
          q=tb.q.at[t_edge, ss].set(out["q"], mode="drop"),
          q_lo=tb.q_lo.at[t_edge, ss].set(out["q_lo"], mode="drop"),
          n_sa=tb.n_sa.at[t_edge, ss, as_].add(1, mode="drop"),
          solved_sa=tb.solved_sa.at[t_edge, ss].set(out["solved_sa"], mode="drop"),
          h_q=tb.h_q.at[t_edge, ss].set(out["h_q"], mode="drop"),
          n_out=tb.n_out.at[t_edge, ss, as_, cs].add(1, mode="drop"))
      # A new leaf is visited once and holds its leaf value.
      leaf_row = jnp.where(leaf_new, leaf_t, hz + 1)
      tb = tb.replace(v=tb.v.at[leaf_row, leaf_s].set(leaf_v, mode="drop"),
                      n_node=tb.n_node.at[leaf_row, leaf_s].add(1, mode="drop"))
      return tb

    root_t = jnp.minimum(root.time, horizon)

    def trial(_, carry):
      tb, g, calls, trials = carry
      skip = (tb.solved[root_t, root.pos] if labels else jnp.zeros((), bool))
      skip = skip | terminal[root.pos] | (root.time >= horizon)
      root_gap = tb.v[root_t, root.pos] - tb.v_lo[root_t, root.pos]
      path = descend(tb, root_gap, g)
      leaf_t, leaf_s, leaf_new = path["t"], path["s"], path["new"]
      g = path["g"]
      if rollout:
        ret, g, k = rollout_from(leaf_t, leaf_s, g, leaf_new)
      else:
        ret = jnp.where(leaf_new, jnp.asarray(leaf_constant, dtype), 0.0)
        k = jnp.int32(0)
      leaf_t_c = jnp.minimum(leaf_t, horizon)
      # The return-to-go below the last edge: a new leaf's value, else the leaf's table value
      # (0 at terminal and time-limit nodes; a solved or BRTDP-stopped node's value).
      leaf_v = jnp.where(leaf_new, ret, tb.v[leaf_t_c, leaf_s])
      # A skipped trial (solved or finished root) has an empty path: its backup writes nothing.
      tb = backup_path(tb, path, leaf_t, leaf_s, leaf_v, leaf_new)
      step_calls = path["calls"] + k + (path["depth"] * (num_actions - 1) if full else 0)
      return tb, g, calls + step_calls, trials + (~skip).astype(jnp.int32)

    tables, _, calls, trials = jax.lax.fori_loop(
        0, num_simulations, trial, (tables, jnp.int32(0), jnp.int32(0), jnp.int32(0)))
    return tables, calls, trials

  def make_params():
    return THTSParams(
        c=jnp.asarray(c, jnp.float32) if ucb else None,
        temperature=jnp.asarray(temperature, jnp.float32) if boltz else None,
        epsilon=jnp.asarray(epsilon, jnp.float32) if boltz else None,
        p=jnp.asarray(p, jnp.float32) if backup == "power_mean" else None,
        persistent=jnp.asarray(persistent, bool))

  def init(key: jax.Array, env: env_lib.FrozenLake) -> THTSState:
    _, env_state = env_lib.reset(key, env)
    dtype = solve.chance_model(env).prob.dtype
    return THTSState(tables=_fresh_tables(env, leaf_constant, dtype),
                     model_steps=jnp.zeros((), jnp.int32), trials=jnp.zeros((), jnp.int32),
                     env_state=env_state, stats=base.init_stats(), params=make_params(), env=env)

  def search(state: THTSState, plan_key: jax.Array):
    """The move's trials from the current real state: `(tables, calls, trials)`."""
    fresh = _fresh_tables(state.env, leaf_constant, state.tables.v.dtype)
    keep = state.params.persistent
    tables = jax.tree.map(lambda old, new: jnp.where(keep, old, new), state.tables, fresh)
    return plan(tables, state.params, state.env, state.env_state, plan_key)

  def root_action(tables: Tables, root: env_lib.EnvState, word: jax.Array) -> jax.Array:
    t = jnp.minimum(root.time, root.time.dtype.type(tables.q.shape[0] - 1))
    n_row = tables.n_sa[t, root.pos]
    if backup == "mc":
      return base.argmax_random_tie(word, n_row)
    mask = None if full else n_row > 0
    return base.argmax_random_tie(word, tables.q[t, root.pos], mask)

  def update(state: THTSState, key: jax.Array) -> THTSState:
    real_key, plan_key = jax.random.split(key)
    real_bits = jax.random.bits(real_key, (3,), jnp.uint32)  # slip, next start, root tie
    tables, calls, trials = search(state, plan_key)
    action = root_action(tables, state.env_state, real_bits[2])
    step = base.real_step(state.env, state.env_state, state.stats, action, real_bits[:2])
    return state.replace(tables=tables, model_steps=state.model_steps + calls,
                         trials=state.trials + trials, env_state=step.next_env_state,
                         stats=step.stats)

  def greedy_policy(state: THTSState) -> jax.Array:
    return jnp.argmax(state.tables.n_sa.sum(axis=0), axis=-1).astype(jnp.int32)

  agent = base.Agent(init=init, update=update, greedy_policy=greedy_policy, name=name,
                     model_steps=lambda state: state.model_steps)
  return agent, search


# ----------------------------------------------------------------------------------------------
# Presets: the papers' planners as points of the family. `**kwargs` passes `num_simulations`,
# `persistent`, `name` and any ingredient to override.


def _preset(name, defaults, kwargs):
  config = dict(defaults, name=name)
  config.update(kwargs)
  return thts(**config)


def uct(c=1.4, **kwargs) -> base.Agent:
  """UCT (Kocsis and Szepesvari 2006) as MCTS with Policy runs it.

  Paper: UCB1 at every node, `Q + c sqrt(ln N / N_a)` with untried actions first, Monte Carlo
  backups of the sampled return, one new node per trial valued by a random rollout. Ingredients:
  `backup="mc"`, `action_selection="ucb1"`, `outcome_selection="sample"`,
  `trial_length="first_new"`, `leaf_value="rollout"`, no labels. It differs from MCTS with Policy
  in its tables (indexed by time and state, not state alone) and in where a trial stops (at a new
  decision node rather than after a new edge); on a one-step horizon the two coincide.
  """
  return _preset("uct", dict(backup="mc", c=c), kwargs)


def max_uct(c=1.4, **kwargs) -> base.Agent:
  """MaxUCT (Keller and Helmert, ICAPS 2013).

  Paper: UCT with Max-Monte-Carlo backups, the chance node's value the visit-weighted mean of its
  children's values and the decision node's value the maximum over its children; trials to the
  horizon. Ingredients: `backup="max_mc"`, UCB1, outcomes sampled by `P`,
  `trial_length="horizon"`, `leaf_value="zero"` (unread: every node on a trial is expanded), no
  labels.
  """
  return _preset("max_uct", dict(backup="max_mc", c=c, trial_length="horizon",
                                 leaf_value="zero"), kwargs)


def dp_uct(c=1.4, **kwargs) -> base.Agent:
  """DP-UCT (Keller and Helmert, ICAPS 2013).

  Paper: UCT with Partial Bellman backups (a chance node's value the probability-weighted mean of
  its explicated children, renormalised; a decision node's the maximum), solved labels, outcomes
  sampled among the unsolved ones, trials to the horizon. Ingredients:
  `backup="partial_bellman"`, UCB1, `outcome_selection="unsolved"`, `trial_length="horizon"`,
  `leaf_value="zero"`, `labels=True`. Once the root is solved its value is the exact `V*[t, s]`.
  """
  return _preset("dp_uct", dict(backup="partial_bellman", c=c, outcome_selection="unsolved",
                                trial_length="horizon", leaf_value="zero", labels=True), kwargs)


def uct_star(c=1.4, **kwargs) -> base.Agent:
  """UCT* (Keller and Helmert, ICAPS 2013).

  Paper: DP-UCT whose trials end once a previously unvisited decision node is expanded and
  initialised by the heuristic, so the tree grows like a heuristic search. Ingredients: as
  `dp_uct` with `trial_length="first_new"`; the heuristic is a random rollout
  (`leaf_value="rollout"`).
  """
  return _preset("uct_star", dict(backup="partial_bellman", c=c, outcome_selection="unsolved",
                                  trial_length="first_new", leaf_value="rollout", labels=True),
                 kwargs)


def lrtdp(**kwargs) -> base.Agent:
  """Labeled RTDP (Bonet and Geffner, ICAPS 2003).

  Paper: greedy trials in the current value function from an admissible heuristic, a full
  Bellman backup at every visited state, states labelled solved when the greedy graph below them
  has converged; trials stop at solved states. Ingredients: `backup="full_bellman"`,
  `action_selection="greedy"`, outcomes sampled by `P`, `trial_length="horizon"`,
  `leaf_value="one"` (the upper bound of a success probability), `labels=True`. On the acyclic
  `(t, s)` graph the label is exact: a node is solved when its greedy action's outcomes are.
  """
  return _preset("lrtdp", dict(backup="full_bellman", action_selection="greedy",
                               trial_length="horizon", leaf_value="one", labels=True), kwargs)


def brtdp(tau=10.0, **kwargs) -> base.Agent:
  """Bounded RTDP (McMahan, Likhachev and Gordon, ICML 2005).

  Paper: upper and lower bounds `U >= V* >= L`, greedy actions in `U`, the next state sampled with
  probability proportional to `P(s' | s, a) (U(s') - L(s'))`, the trial ended when that expected
  gap falls below the root's gap over `tau`, both bounds backed up along the trial. Ingredients:
  `backup="full_bellman"` on both bounds (upper from 1, lower from 0), `action_selection="greedy"`,
  `outcome_selection="gap"`, `trial_length="horizon"`, `leaf_value="one"`, no labels.

  The real move is greedy in `U`, as every `"full_bellman"` preset's (RTDP acts on its optimistic
  value). The paper's anytime policy is greedy in the pessimistic bound (its cost upper bound,
  here `L`); this preset does not implement it. With fresh tables and few trials per move, `U` is
  still 1 on most of the lake, and a move greedy in it is not yet directed at the goal.
  """
  return _preset("brtdp", dict(backup="full_bellman", action_selection="greedy",
                               outcome_selection="gap", trial_length="horizon", leaf_value="one",
                               tau=tau), kwargs)


def bts(temperature=0.1, epsilon=1.0, **kwargs) -> base.Agent:
  """Boltzmann Tree Search (Painter, Baioumy, Hawes and Lacerda, NeurIPS 2023).

  Paper: Bellman value backups (a chance node the visit-weighted mean of its children, a decision
  node the maximum) with a Boltzmann search policy `(1 - lam) softmax(Q / temperature) + lam /
  |A|`, `lam = min(1, epsilon / log(e + N))`. Ingredients: `backup="max_mc"`,
  `action_selection="boltzmann"`, outcomes by `P`, `trial_length="first_new"`,
  `leaf_value="rollout"`, no labels.
  """
  return _preset("bts", dict(backup="max_mc", action_selection="boltzmann", c=None,
                             temperature=temperature, epsilon=epsilon), kwargs)


def dents(temperature=0.1, epsilon=1.0, **kwargs) -> base.Agent:
  """Decaying ENtropy Tree Search (Painter et al., NeurIPS 2023).

  Paper: BTS whose search policy adds an entropy bonus `beta(N) H_Q(s, a)` that decays with the
  visits (here `beta = temperature / log(e + N)`), `H_Q` the entropy of the search policy in the
  subtree; values are Bellman values, so the recommendation is unaffected by the entropy.
  Ingredients: as `bts` with `entropy_bonus=True`.
  """
  return _preset("dents", dict(backup="max_mc", action_selection="boltzmann", c=None,
                               temperature=temperature, epsilon=epsilon, entropy_bonus=True),
                 kwargs)


def power_uct(p=2.0, c=1.4, **kwargs) -> base.Agent:
  """Power-UCT (Dam, Klink, D'Eramo, Peters and Pajarinen, 2019).

  Paper: UCT whose decision-node value is the power mean `(sum_a N_a / N Q_a^p)^(1/p)` of its
  children (the mean at `p = 1`, the maximum as `p -> inf`), chance nodes the visit-weighted mean
  of their children. Ingredients: `backup="power_mean"` with `p`, UCB1, outcomes by `P`,
  `trial_length="first_new"`, `leaf_value="rollout"`, no labels.
  """
  return _preset("power_uct", dict(backup="power_mean", p=p, c=c), kwargs)


PRESETS = {"uct": uct, "max_uct": max_uct, "dp_uct": dp_uct, "uct_star": uct_star,
           "lrtdp": lrtdp, "brtdp": brtdp, "bts": bts, "dents": dents, "power_uct": power_uct}
