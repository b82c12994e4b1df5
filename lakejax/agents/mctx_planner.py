"""mctx's planners (DeepMind's `mctx`) on lakejax's exact model, before every real move.

What lakejax implements (issue 12):

* Before each real move, one mctx search of `num_simulations` simulations runs from the current
  real state *and its elapsed time*, with batch size 1 inside the per-seed function (the runner
  vmaps over seeds; mctx's `[B, num_simulations + 1, ...]` tree arrays are `[1, ...]` per seed).
  The recurrent state (the node embedding) is `(pos, time, done, steps)`: `done` is set once the
  path has landed on a hole or a goal or reached `max_episode_steps`; the edge that ends the
  episode gets discount 0 and every edge below a done node reward 0 and discount 0, so nothing
  past the end of the episode reaches a value. Rewards are the env's, undiscounted (discount 1
  on every other edge), so with the default reward schedule a node's value is a success
  probability.
* `search`:

  - `"stochastic_muzero"` (`mctx.stochastic_muzero_policy`): decision nodes and chance nodes.
    A chance node is the afterstate `(s, a, t)`; its three outcomes are the slip outcomes of
    `lakejax.chance_model(env)` with their exact probabilities as chance logits (`log p`, and
    the most negative float for probability 0, which mctx's chance selection never picks). The
    tree therefore plans over every outcome, and a chance node's value is the visit-weighted
    mean of its outcomes, whose visit shares follow mctx's deterministic rule
    `argmax p / (N + 1)`.
  - `"muzero"` (`mctx.muzero_policy`) and `"gumbel_muzero"` (`mctx.gumbel_muzero_policy`): no
    chance nodes. Expanding an edge `(s, a)` samples one outcome with the env's own step
    (`env.step_from_bits`) and that outcome becomes the edge's child for good: on a slippery
    lake the tree treats the sampled outcome as deterministic for that edge (every later
    simulation through the edge lands on the same child), so these two plan in a lake where
    each edge's slip was drawn once. Only re-expansion at `max_depth` redraws an outcome.

* `leaf_value`, the value of a newly expanded node (and of the root):

  - `"rollout"`: a uniformly random rollout from the node's state and time to termination or the
    time limit (as MCTS with Policy), its undiscounted return. In the stochastic search a chance
    node's value is one outcome sampled from its probabilities plus a rollout from there.
  - `"optimal"`: the exact `V*[t, s]` of `lakejax.optimal_success(env).values` (and, for a
    chance node, `sum_c p_c (r_c + V*[t + 1, s'_c])` over the live outcomes): an oracle for
    checking the plumbing. It is the success probability, so it is exact only under the default
    reward schedule `(1, 0, 0)`. The table `[T + 1, S]` is computed once in `init`.
  - `"learned"`: tables kept in the agent state, the AlphaZero recipe with tables instead of
    networks: `prior_logits [S, A]` (the prior of every node at state `s`) and `value [S]` (a
    new node's value; a chance node gets `sum_c p_c (r_c + value[s'_c])` over live outcomes).
    Both start at 0 (uniform prior, value 0) and are trained after every real move from the
    search's own outputs at the root state `s`: the policy target is mctx's `action_weights`
    (the root visit distribution for the PUCT searches, `softmax(logits + completed Q)` for
    Gumbel), the value target is the root's search value `node_values[root]`; one SGD step each,
    `prior_logits[s] += prior_step_size * (target - softmax(prior_logits[s]))` (the gradient of
    the cross-entropy) and `value[s] += value_step_size * (target - value[s])`. The tables are
    indexed by the state alone (the observation), not by elapsed time.

* Root rule (`expand_root_first`, PUCT searches): mctx's PUCT with a uniform prior scores an
  unvisited action by its prior term only, and at low counts visits few root actions. With the
  rule, an unvisited root action scores `2 + sqrt(N) * pb_c`, above anything a visited action
  can score (normalised Q <= 1, prior term <= `sqrt(N) * pb_c`), so the first 4 simulations
  expand each root action once (in index order), then PUCT takes over. It is a wrapper around
  mctx's `qtransform_by_parent_and_siblings`, used at the root only.
* The real move: for the PUCT searches the most visited root action, ties broken by the larger
  root Q value and then uniformly at random with a word of the real step's half of the key (as
  MCTS with Policy breaks its root ties; a search that learned nothing, e.g. learned leaves
  still at 0, then walks at random instead of always moving left); mctx's own `action` would
  sample the visit distribution. For Gumbel, mctx's `action` (the best of the most visited by
  `gumbel + logits + sigma(Q)`, ties to the lowest index).
  With `leaf_value="optimal"`, the stochastic search and the root rule, 4 simulations expand the
  four root actions with their exact `Q*[t, s, a]`, so the move is optimal (tested at every live
  state and elapsed time of 4x4). More simulations do not keep it exact: mctx's chance node
  value is the running mean of the outcomes visited so far (the deterministic chance selection
  `argmax p / (N + 1)` visits them in proportion only at some counts) and a decision node's value
  the mean over PUCT's choices below it, so the root's Q values become noisy, downward-biased
  estimates. Measured on 4x4 at 110 (state, time) pairs: 0 suboptimal moves at 4 simulations,
  24 at 8, 13 at 16, 7 at 64; success per episode (400 seeds x 5, `experiments/planners.py`)
  0.741 at 4, 0.504 at 8, 0.658 at 16 and 0.684 to 0.697 at 32 to 128 against the optimum 0.744
  (8x8: 0.920, then 0.756 to 0.829 against 0.913). muzero and gumbel_muzero sample one outcome per root edge, so
  even with exact leaves their move is noisy (73 and 75 of 110 suboptimal at 4 simulations).
* Greedy policy `[S]` (what `lakejax.train` scores exactly): the real move last chosen at each
  state (0 = left where the agent never was); for `leaf_value="learned"`, `argmax prior_logits`
  (ties to the lowest index).

mctx details that this module handles (see google-deepmind/mctx issues 37, 79, 88): the
stochastic search evaluates both recurrent functions on every expansion and passes the
decision function `action + 0` and the chance function `action - num_actions` whatever the node
type, so each function receives out-of-range indices in the branch mctx then discards; both
clip their index (lakejax's NaN-reward path for out-of-range actions never fires) and skip their
rollout when their index is out of range (the branch is discarded), so a rollout runs once per
expansion. (mctx also calls the decision function once at the root with action 0 to shape a
dummy afterstate; with rollout leaves that call rolls out too, and `model_steps` counts it.) The recurrent function gets one key per simulation for the whole batch (batch size 1
here, so that is one key per expansion). mctx has no rollout phase (the rollouts above are inside
the recurrent function) and no tree reuse: every move builds a fresh tree.

Randomness: `update(state, key)` splits `key` in two: the real step (slip, next start, the
move's tie-break) draws from the first half, the search from the second, so a simulation never shares a random word with
the real environment (tested the way MCTS with Policy's honesty is).

Cost: `model_steps` counts simulated env steps: each expansion's sampled step (none for a
decision node of the stochastic search) plus every rollout step (the root's rollout included);
exact expectations (optimal and learned leaves) count 0. The tree arrays are
`[1, num_simulations + 1, A]` (`A + 3` for the stochastic search) per seed and are rebuilt per
move.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from lakejax import env as env_lib
from lakejax import rng
from lakejax import solve
from lakejax.agents import base

SEARCHES = ("stochastic_muzero", "gumbel_muzero", "muzero")
LEAF_VALUES = ("rollout", "optimal", "learned")
PUCT_SEARCHES = ("stochastic_muzero", "muzero")

# Sweepable hyperparameters, and which configurations read them.
_PUCT_PARAMS = ("pb_c_init", "pb_c_base", "dirichlet_fraction", "dirichlet_alpha",
                "expand_root_first")
_GUMBEL_PARAMS = ("gumbel_scale",)
_LEARNED_PARAMS = ("prior_step_size", "value_step_size")
# mctx's defaults where it has one; Dirichlet noise off for pure planning.
DEFAULTS = {"pb_c_init": 1.25, "pb_c_base": 19652.0, "dirichlet_fraction": 0.0,
            "dirichlet_alpha": 0.3, "expand_root_first": True, "gumbel_scale": 1.0,
            "prior_step_size": 0.1, "value_step_size": 0.1}


def params_read(search: str, leaf_value: str) -> tuple[str, ...]:
  """The `MctxPlannerParams` fields a configuration reads; the others are None in its state.

  `run_experiment` refuses a sweep over a None field (lakejax's mechanism for ignored leaves).
  """
  names = _PUCT_PARAMS if search in PUCT_SEARCHES else _GUMBEL_PARAMS
  if leaf_value == "learned":
    names = names + _LEARNED_PARAMS
  return names


@chex.dataclass(frozen=True)
class MctxPlannerParams:
  """Sweepable hyperparameters (pytree leaves). A field the configuration does not read is None
  (see `params_read`), so a sweep over it is refused.

  Attributes:
    pb_c_init: `[] float32`, PUCT's c_1 (PUCT searches).
    pb_c_base: `[] float32`, PUCT's c_2 (PUCT searches).
    dirichlet_fraction: `[] float32`, root Dirichlet noise weight (PUCT searches).
    dirichlet_alpha: `[] float32`, its concentration (PUCT searches).
    expand_root_first: `[] bool`, the root rule (PUCT searches).
    gumbel_scale: `[] float32`, Gumbel noise scale (`gumbel_muzero`).
    prior_step_size: `[] float32`, the learned prior's SGD step (`leaf_value="learned"`).
    value_step_size: `[] float32`, the learned value's step (`leaf_value="learned"`).
  """

  pb_c_init: jax.Array | None = None
  pb_c_base: jax.Array | None = None
  dirichlet_fraction: jax.Array | None = None
  dirichlet_alpha: jax.Array | None = None
  expand_root_first: jax.Array | None = None
  gumbel_scale: jax.Array | None = None
  prior_step_size: jax.Array | None = None
  value_step_size: jax.Array | None = None


class NodeState(NamedTuple):
  """A decision node's embedding (unbatched; mctx stores `[B, N]` of each).

  pos: `[] int32`; time: `[] int32`, elapsed steps; done: `[] bool`, the episode is over at or
  above this node; steps: `[] int32`, model steps spent creating this node (0 in the branch mctx
  discards).
  """

  pos: jax.Array
  time: jax.Array
  done: jax.Array
  steps: jax.Array


class AfterState(NamedTuple):
  """A chance node's embedding (stochastic search): the state, its time and the action taken."""

  pos: jax.Array
  time: jax.Array
  action: jax.Array
  done: jax.Array
  steps: jax.Array


@chex.dataclass(frozen=True)
class MctxPlannerState:
  """Attributes:
    last_action: `[S] int32`, the real move last chosen at each state (0 where never).
    prior_logits: `[S, A] float32`, the learned prior (`leaf_value="learned"`; else a `[1, A]`
      placeholder of zeros, read by nothing: zero-size leaves break sharding over devices).
    value: `[S] float32`, the learned value (`leaf_value="learned"`; else a `[1]` placeholder).
    optimal_values: `[T + 1, S]`, `optimal_success(env).values` (`leaf_value="optimal"`; else a
      `[1, S]` placeholder).
    model_steps: `[] int32`, simulated env steps so far (see the module docstring); wraps past
      2^31 - 1.
    env_state: the real environment's state.
    stats: episode bookkeeping.
    params: `MctxPlannerParams`, None where this configuration does not read a field.
    env: the environment.
  """

  last_action: jax.Array
  prior_logits: jax.Array
  value: jax.Array
  optimal_values: jax.Array
  model_steps: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: MctxPlannerParams
  env: env_lib.FrozenLake


# ----------------------------------------------------------------------------------------------
# Argument checks (Python only, before anything compiles).


def _is_real(x) -> bool:
  if isinstance(x, (bool, np.bool_, str, bytes)):
    return False
  try:
    arr = np.asarray(x)
  except (TypeError, ValueError):
    return False
  return arr.ndim == 0 and arr.dtype.kind in "iuf" and bool(np.isfinite(arr))


def _check_real(name, x, low, high, low_open=False):
  if isinstance(x, jax.core.Tracer):
    return
  lo = "(" if low_open else "["
  hi = "inf)" if high is None else f"{high}]"
  message = f"{name} must be a finite real number in {lo}{low}, {hi}, got {x!r}"
  if not _is_real(x):
    raise ValueError(message)
  v = float(x)
  if v < low or (low_open and v == low) or (high is not None and v > high):
    raise ValueError(message)


def _check_int(name, x, low, allow_none=False):
  if allow_none and x is None:
    return
  if not isinstance(x, (int, np.integer)) or isinstance(x, bool) or x < low:
    raise ValueError(f"{name} must be an int >= {low}{' or None' if allow_none else ''}, "
                     f"got {x!r}")


def _check_bool(name, x):
  if isinstance(x, (bool, np.bool_, jax.core.Tracer)):
    return
  if isinstance(x, (np.ndarray, jax.Array)) and x.shape == () and x.dtype == bool:
    return
  raise ValueError(f"{name} must be a bool, got {x!r}")


_RANGES = {  # name: (low, high, low_open)
    "pb_c_init": (0.0, None, False),
    "pb_c_base": (0.0, None, True),
    "dirichlet_fraction": (0.0, 1.0, False),
    "dirichlet_alpha": (0.0, None, True),
    "gumbel_scale": (0.0, None, False),
    "prior_step_size": (0.0, None, False),
    "value_step_size": (0.0, 1.0, True),
}


# ----------------------------------------------------------------------------------------------
# The model as mctx's recurrent functions (unbatched; vmapped over mctx's batch of 1).


def _rollout(key, pos, time, active, env):
  """Uniform random rollout from `(pos, time)` to termination or the time limit.

  Step `k` uses the two words of `fold_in(key, k)` (slip, then the action from the top two
  bits). Returns `(return, steps)`; `(0, 0)` when not `active`.
  """
  key = rng.raw_key(key)

  def cond(c):
    return c[3]

  def body(c):
    state, ret, k, _ = c
    bits = rng.fold_in(key, k)
    action = (bits[1] >> jnp.uint32(30)).astype(jnp.int32)
    _, state, reward, terminated, truncated = env_lib.step_from_bits(bits[0], state, action, env)
    return state, ret + reward, k + 1, ~(terminated | truncated)

  start = env_lib.EnvState(pos=pos, time=time)
  _, ret, steps, _ = jax.lax.while_loop(
      cond, body, (start, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32), active))
  return ret, steps


class _Model(NamedTuple):
  """What the recurrent functions read, per seed and per move (all arrays)."""

  env: env_lib.FrozenLake
  chance: solve.ChanceModel
  prior_logits: jax.Array  # [S, A] or a [1, A] placeholder
  value: jax.Array  # [S] or a [1] placeholder
  optimal_values: jax.Array  # [T + 1, S] or a [1, S] placeholder


def _make_fns(leaf_value: str):
  """The unbatched recurrent functions and the root's value for one leaf choice."""
  num_actions = env_lib.NUM_ACTIONS
  num_outcomes = solve.NUM_OUTCOMES

  def state_value(key, m: _Model, pos, time, done, active):
    """`(value, steps)` of a new decision node."""
    if leaf_value == "optimal":
      t = jnp.minimum(time, m.env.max_episode_steps)
      return jnp.where(done, 0.0, m.optimal_values[t, pos]).astype(jnp.float32), jnp.int32(0)
    if leaf_value == "learned":
      return jnp.where(done, 0.0, m.value[pos]), jnp.int32(0)
    return _rollout(key, pos, time, active & ~done, m.env)

  def prior(m: _Model, pos):
    if leaf_value == "learned":
      return m.prior_logits[pos]
    return jnp.zeros((num_actions,), jnp.float32)

  def outcome_flags(m: _Model, pos, time, action, done):
    """`(next_state [C], prob [C], reward [C], live [C])` of the afterstate; `live`: the
    episode goes on after the outcome."""
    ns = m.chance.next_state[pos, action]
    live = ~m.chance.terminal[pos, action] & (time + 1 < m.env.max_episode_steps) & ~done
    reward = jnp.where(done, 0.0, m.chance.reward[pos, action])
    return ns, m.chance.prob[pos, action], reward, live

  def sample_step_fn(params, key, action, node: NodeState, m: _Model):
    """muzero / gumbel_muzero: one outcome of the env's own step, fixed for the edge."""
    del params
    action = jnp.clip(action, 0, num_actions - 1)
    raw = rng.raw_key(key)
    slip = rng.fold_in(raw, 0)[0]
    _, nxt, reward, terminated, truncated = env_lib.step_from_bits(
        slip, env_lib.EnvState(pos=node.pos, time=node.time), action, m.env)
    done = node.done | terminated | truncated
    value, steps = state_value(rng.fold_in(raw, 1), m, nxt.pos, nxt.time, done, True)
    out = (jnp.where(node.done, 0.0, reward).astype(jnp.float32),
           jnp.where(done, 0.0, 1.0).astype(jnp.float32), prior(m, nxt.pos), value)
    return out, NodeState(pos=nxt.pos, time=nxt.time, done=done,
                          steps=steps + (~node.done).astype(jnp.int32))

  def decision_fn(params, key, action, node: NodeState, m: _Model):
    """Stochastic search, decision node -> afterstate `(s, a, t)`."""
    del params
    used = (action >= 0) & (action < num_actions)  # else mctx discards this branch
    action = jnp.clip(action, 0, num_actions - 1)
    ns, prob, reward, live = outcome_flags(m, node.pos, node.time, action, node.done)
    logits = jnp.where(prob > 0, jnp.log(jnp.where(prob > 0, prob, 1.0)),
                       jnp.finfo(jnp.float32).min).astype(jnp.float32)
    steps = jnp.int32(0)
    if leaf_value == "rollout":
      raw = rng.raw_key(key)
      u = env_lib.uniform_from_bits(rng.fold_in(raw, 2)[0])
      cum = jnp.cumsum(prob.astype(jnp.float32))
      c = jnp.minimum(jnp.sum(u >= cum), num_outcomes - 1)
      c = jnp.where(prob[c] > 0, c, jnp.argmax(prob))  # float round-off at the top of cum
      active = used & ~node.done
      ret, rsteps = _rollout(rng.fold_in(raw, 3), ns[c], node.time + 1, active & live[c], m.env)
      value = reward[c] + jnp.where(live[c], ret, 0.0)
      steps = rsteps + active.astype(jnp.int32)
    else:
      v_next = (m.optimal_values[jnp.minimum(node.time + 1, m.env.max_episode_steps), ns]
                if leaf_value == "optimal" else m.value[ns])
      value = jnp.sum(prob * (reward + jnp.where(live, v_next, 0.0)))
    value = jnp.where(node.done, 0.0, value).astype(jnp.float32)
    after = AfterState(pos=node.pos, time=node.time, action=action, done=node.done,
                       steps=jnp.where(used, steps, 0))
    return (logits, value), after

  def chance_fn(params, key, outcome, after: AfterState, m: _Model):
    """Stochastic search, afterstate -> the outcome's decision node."""
    del params
    used = (outcome >= 0) & (outcome < num_outcomes)  # else mctx discards this branch
    c = jnp.clip(outcome, 0, num_outcomes - 1)
    ns, _, reward, live = outcome_flags(m, after.pos, after.time, after.action, after.done)
    done = ~live[c]
    value, steps = state_value(key, m, ns[c], after.time + 1, done, used)
    node = NodeState(pos=ns[c], time=after.time + 1, done=done,
                     steps=jnp.where(used, steps + (~after.done).astype(jnp.int32), 0))
    out = (prior(m, ns[c]), value, reward[c].astype(jnp.float32),
           jnp.where(done, 0.0, 1.0).astype(jnp.float32))
    return out, node

  return state_value, prior, sample_step_fn, decision_fn, chance_fn


def _root_rule_qtransform(mctx, pb_c_init, pb_c_base, enabled):
  """mctx's `qtransform_by_parent_and_siblings`, with unvisited root actions scored above any
  visited one when `enabled` (see the module docstring)."""

  def qtransform(tree, node_index):
    q = mctx.qtransform_by_parent_and_siblings(tree, node_index)
    visits = tree.children_visits[node_index]
    node_visit = tree.node_visits[node_index].astype(jnp.float32)
    pb_c = pb_c_init + jnp.log((node_visit + pb_c_base + 1.0) / pb_c_base)
    bonus = 2.0 + jnp.sqrt(node_visit) * pb_c
    first = enabled & (node_index == tree.ROOT_INDEX) & (visits == 0)
    return jnp.where(first, bonus, q)

  return qtransform


# ----------------------------------------------------------------------------------------------
# The agent.


def mctx_planner(search: str = "stochastic_muzero", leaf_value: str = "rollout",
                 num_simulations: int = 32, max_depth: int | None = None, *,
                 max_num_considered_actions: int = 16, pb_c_init=None, pb_c_base=None,
                 dirichlet_fraction=None, dirichlet_alpha=None, expand_root_first=None,
                 gumbel_scale=None, prior_step_size=None, value_step_size=None) -> base.Agent:
  """An mctx search before every real move (see the module docstring for exactly what it does).

  Args:
    search: `"stochastic_muzero"` (chance nodes over the exact slip outcomes), `"muzero"` or
      `"gumbel_muzero"` (one sampled outcome per edge).
    leaf_value: `"rollout"`, `"optimal"` (exact `V*[t, s]`, an oracle) or `"learned"` (tables
      trained from the search's outputs).
    num_simulations: simulations per real move, a static int >= 1.
    max_depth: mctx's maximum tree depth, a static int >= 1, or None (mctx: `num_simulations`).
      The stochastic search counts decision and chance levels separately.
    max_num_considered_actions: Gumbel's root actions considered, a static int >= 1 (only
      `"gumbel_muzero"`; above 4 it means 4).
    pb_c_init, pb_c_base: PUCT constants (PUCT searches; mctx's 1.25 and 19652), >= 0 and > 0.
    dirichlet_fraction, dirichlet_alpha: root Dirichlet noise (PUCT searches); fraction in
      [0, 1], default 0 (off: pure planning), alpha > 0 (0.3).
    expand_root_first: the root rule (PUCT searches), a bool, default True.
    gumbel_scale: Gumbel noise scale, >= 0 (`"gumbel_muzero"`; mctx's 1.0, and 0 for evaluation
      on perfect-information games).
    prior_step_size, value_step_size: the learned tables' step sizes (`leaf_value="learned"`),
      >= 0 and in (0, 1]; default 0.1 each.

  A knob the configuration does not read must be left None (ValueError otherwise); in the
  state's `MctxPlannerParams` it is None (`params_read(search, leaf_value)` lists the others),
  so `run_experiment` refuses a sweep over it. The sweepable knobs may be traced.

  Returns:
    An `Agent` named "mctx_planner"; its state is a `MctxPlannerState`.
  """
  if not isinstance(search, str) or search not in SEARCHES:
    raise ValueError(f"search must be one of {list(SEARCHES)}, got {search!r}")
  if not isinstance(leaf_value, str) or leaf_value not in LEAF_VALUES:
    raise ValueError(f"leaf_value must be one of {list(LEAF_VALUES)}, got {leaf_value!r}")
  _check_int("num_simulations", num_simulations, 1)
  _check_int("max_depth", max_depth, 1, allow_none=True)
  _check_int("max_num_considered_actions", max_num_considered_actions, 1)
  given = {"pb_c_init": pb_c_init, "pb_c_base": pb_c_base,
           "dirichlet_fraction": dirichlet_fraction, "dirichlet_alpha": dirichlet_alpha,
           "expand_root_first": expand_root_first, "gumbel_scale": gumbel_scale,
           "prior_step_size": prior_step_size, "value_step_size": value_step_size}
  names = params_read(search, leaf_value)
  for name, v in given.items():
    if v is None:
      continue
    if name not in names:
      raise ValueError(f"{name} is not read by search={search!r}, leaf_value={leaf_value!r} "
                       f"(it reads {list(names)}); leave it None")
    if name == "expand_root_first":
      _check_bool(name, v)
    else:
      _check_real(name, v, *_RANGES[name])
  if search != "gumbel_muzero" and max_num_considered_actions != 16:
    raise ValueError(f"max_num_considered_actions is read by search='gumbel_muzero' only, "
                     f"got {max_num_considered_actions!r} with search={search!r}")
  values = {n: DEFAULTS[n] if given[n] is None else given[n] for n in names}
  return _make(search, leaf_value, int(num_simulations), max_depth,
               int(max_num_considered_actions), values)


def _make(search, leaf_value, num_simulations, max_depth, max_num_considered_actions, values):
  """The agent for validated arguments."""
  try:
    import mctx  # pylint: disable=g-import-not-at-top
  except ImportError as e:  # pragma: no cover
    raise ImportError("lakejax.agents.mctx_planner needs mctx: pip install 'lakejax[planners]'"
                      ) from e
  state_value, prior, sample_step_fn, decision_fn, chance_fn = _make_fns(leaf_value)
  batch1 = lambda x: jax.tree.map(lambda y: y[None], x)

  def make_params():
    return MctxPlannerParams(**{n: jnp.asarray(v, bool if n == "expand_root_first" else jnp.float32)
                                for n, v in values.items()})

  def init(key: jax.Array, env: env_lib.FrozenLake) -> MctxPlannerState:
    _, env_state = env_lib.reset(key, env)
    num_states, num_actions = env.num_states, env.num_actions
    learned = leaf_value == "learned"
    optimal = (solve.optimal_success(env).values if leaf_value == "optimal"
               else jnp.zeros((1, num_states), jnp.result_type(float)))
    return MctxPlannerState(
        last_action=jnp.zeros((num_states,), jnp.int32),
        prior_logits=jnp.zeros((num_states if learned else 1, num_actions), jnp.float32),
        value=jnp.zeros((num_states if learned else 1,), jnp.float32),
        optimal_values=optimal,
        model_steps=jnp.zeros((), jnp.int32),
        env_state=env_state,
        stats=base.init_stats(),
        params=make_params(),
        env=env,
    )

  def run_search(state: MctxPlannerState, key: jax.Array, tie_bits: jax.Array):
    """One search from `state.env_state` (unbatched): `(action [], action_weights [A],
    root_value [], model_steps [])`. `tie_bits`: `[] uint32`, the word that breaks exact ties of
    the PUCT searches' move uniformly."""
    env, p = state.env, state.params
    m = _Model(env=env, chance=solve.chance_model(env), prior_logits=state.prior_logits,
               value=state.value, optimal_values=state.optimal_values)
    root_key, search_key = jax.random.split(key)
    pos, time = state.env_state.pos, state.env_state.time
    root_value, root_steps = state_value(root_key, m, pos, time, jnp.asarray(False), True)
    root = mctx.RootFnOutput(
        prior_logits=prior(m, pos)[None], value=root_value[None],
        embedding=batch1(NodeState(pos=pos, time=time, done=jnp.asarray(False),
                                   steps=root_steps)))

    if search == "stochastic_muzero":
      def decision(params, k, action, node):
        (logits, value), after = jax.vmap(
            lambda a, n: decision_fn(params, k, a, n, m))(action, node)
        return mctx.DecisionRecurrentFnOutput(chance_logits=logits,
                                              afterstate_value=value), after

      def chance(params, k, outcome, after):
        (logits, value, reward, discount), node = jax.vmap(
            lambda o, a: chance_fn(params, k, o, a, m))(outcome, after)
        return mctx.ChanceRecurrentFnOutput(action_logits=logits, value=value, reward=reward,
                                            discount=discount), node

      out = mctx.stochastic_muzero_policy(
          params=None, rng_key=search_key, root=root, decision_recurrent_fn=decision,
          chance_recurrent_fn=chance, num_simulations=num_simulations, max_depth=max_depth,
          qtransform=_root_rule_qtransform(mctx, p.pb_c_init, p.pb_c_base, p.expand_root_first),
          dirichlet_fraction=p.dirichlet_fraction, dirichlet_alpha=p.dirichlet_alpha,
          pb_c_init=p.pb_c_init, pb_c_base=p.pb_c_base)
      emb = out.search_tree.embeddings
      steps = emb.state_embedding.steps.sum() + emb.afterstate_embedding.steps.sum()
    else:
      def recurrent(params, k, action, node):
        (reward, discount, logits, value), nxt = jax.vmap(
            lambda a, n: sample_step_fn(params, k, a, n, m))(action, node)
        return mctx.RecurrentFnOutput(reward=reward, discount=discount, prior_logits=logits,
                                      value=value), nxt

      if search == "muzero":
        out = mctx.muzero_policy(
            params=None, rng_key=search_key, root=root, recurrent_fn=recurrent,
            num_simulations=num_simulations, max_depth=max_depth,
            qtransform=_root_rule_qtransform(mctx, p.pb_c_init, p.pb_c_base,
                                             p.expand_root_first),
            dirichlet_fraction=p.dirichlet_fraction, dirichlet_alpha=p.dirichlet_alpha,
            pb_c_init=p.pb_c_init, pb_c_base=p.pb_c_base)
      else:
        out = mctx.gumbel_muzero_policy(
            params=None, rng_key=search_key, root=root, recurrent_fn=recurrent,
            num_simulations=num_simulations, max_depth=max_depth,
            max_num_considered_actions=max_num_considered_actions, gumbel_scale=p.gumbel_scale)
      steps = out.search_tree.embeddings.steps.sum()

    tree = out.search_tree
    if search == "gumbel_muzero":
      action = out.action[0]
    else:
      visits = tree.children_visits[0, tree.ROOT_INDEX]
      q = (tree.children_rewards[0, tree.ROOT_INDEX]
           + tree.children_discounts[0, tree.ROOT_INDEX] * tree.children_values[0, tree.ROOT_INDEX])
      score = jnp.where(visits == visits.max(), q, -jnp.inf)
      best = score == score.max()
      action = env_lib.choose_index(tie_bits, best)
    return (action.astype(jnp.int32), out.action_weights[0], tree.node_values[0, tree.ROOT_INDEX],
            steps.astype(jnp.int32))

  def update(state: MctxPlannerState, key: jax.Array) -> MctxPlannerState:
    # Two independent halves: the real env never shares a bit with the search.
    real_key, plan_key = jax.random.split(key)
    real_bits = jax.random.bits(real_key, (3,), jnp.uint32)  # slip, next start, move tie
    action, weights, root_value, steps = run_search(state, plan_key, real_bits[2])
    s = state.env_state.pos
    changes = {}
    if leaf_value == "learned":
      p = state.params
      logits = state.prior_logits[s]
      logits = logits + p.prior_step_size * (weights - jax.nn.softmax(logits))
      v = state.value[s] + p.value_step_size * (root_value - state.value[s])
      changes = dict(prior_logits=state.prior_logits.at[s].set(logits),
                     value=state.value.at[s].set(v))
    step = base.real_step(state.env, state.env_state, state.stats, action, real_bits[:2])
    return state.replace(last_action=state.last_action.at[s].set(action),
                         model_steps=state.model_steps + steps, env_state=step.next_env_state,
                         stats=step.stats, **changes)

  def greedy_policy(state: MctxPlannerState) -> jax.Array:
    if leaf_value == "learned":
      return jnp.argmax(state.prior_logits, axis=-1).astype(jnp.int32)
    return state.last_action

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy, name="mctx_planner",
                    model_steps=lambda state: state.model_steps)
