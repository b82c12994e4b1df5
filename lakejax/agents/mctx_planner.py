"""mctx's planners (DeepMind's `mctx`) on lakejax's exact model, one search before every real move.

`mctx_planner(search, leaf_value, num_simulations, max_depth, ...)` returns an `Agent` whose
`update(state, key)` runs one mctx search of `num_simulations` simulations from the real state
and its elapsed time, then takes one real step. The search has batch size 1 inside the per-seed
function (the runner vmaps over seeds), so mctx's tree arrays are `[1, num_simulations + 1, A]`
per seed (`A + 3` wide for the stochastic search), rebuilt for every move: no tree reuse.

The model (`lakejax.agents._mctx_model`). A decision node is `(pos, time, done, steps)`; `done`
is set once the path lands on a hole or a goal or reaches `max_episode_steps`. The edge that ends
the episode has discount 0, and every edge below a done node reward 0 and discount 0. Rewards are
the env's, undiscounted (discount 1 on every other edge): under the default reward schedule
`(1, 0, 0)` a node's value is a success probability.

`search`:

* `"stochastic_muzero"` (`mctx.stochastic_muzero_policy`): a chance node is the afterstate
  `(s, a, t)`, and its three outcomes are the slip outcomes of `lakejax.chance_model(env)` with
  their exact probabilities as chance logits (`log p`; the most negative float32 for p = 0, never
  selected). The tree plans over every outcome; mctx picks a chance node's outcome by the
  deterministic rule `argmax p / (N + 1)`.
* `"muzero"` (`mctx.muzero_policy`) and `"gumbel_muzero"` (`mctx.gumbel_muzero_policy`): no chance
  nodes. Expanding an edge `(s, a)` samples one outcome with the env's own step
  (`env.step_from_bits`), and that outcome is the edge's child for every later simulation: each
  edge's slip is drawn once per tree (only a re-expansion at `max_depth` draws it again).

`leaf_value`, the value of a new node (and of the root):

* `"rollout"`: the undiscounted return of one uniformly random rollout from the node's state and
  time to termination or the time limit (sampled). A chance node: one outcome sampled from its
  probabilities, plus a rollout from there.
* `"optimal"`: the exact `V*[t, s]` of `lakejax.optimal_success(env).values` (a chance node:
  `sum_c p_c (r_c + V*[t + 1, s'_c])` over the live outcomes), computed once in `init` as a
  `[T + 1, S]` table. An oracle for checking the plumbing, exact only under the default reward
  schedule.
* `"learned"`: tables in the state, `prior_logits [S, A]` (the prior at state `s`) and
  `value [S]` (a new node's value; a chance node: `sum_c p_c (r_c + value[s'_c])`), indexed by the
  state alone, not by time. Both start at 0 and take one SGD step after every real move, towards
  the search's outputs at the root state `s`: `prior_logits[s] += prior_step_size * (w -
  softmax(prior_logits[s]))` with `w` mctx's `action_weights` (the root visit distribution of the
  PUCT searches; `softmax(logits + completed Q)` for Gumbel), and `value[s] += value_step_size *
  (v - value[s])` with `v` the root's search value.

The other leaves' prior is uniform (logits 0).

Root rule (`expand_root_first`, PUCT searches): an unvisited root action scores `2 + sqrt(N) *
pb_c`, above anything a visited one can score (normalised Q <= 1, prior term <= `sqrt(N) * pb_c`),
so the first 4 simulations expand each root action once, in index order; then PUCT takes over. It
wraps mctx's `qtransform_by_parent_and_siblings` at the root only.

The real move. PUCT searches: the most visited root action, ties broken by the larger root Q,
then uniformly with a word of the real step's half of the key (a search that learned nothing
walks at random instead of always moving left). Gumbel: mctx's `action`. With `leaf_value=
"optimal"`, the stochastic search, the root rule and 4 simulations, each root action is valued by
its exact `Q*[t, s, a]` and the move is the DP's optimal move. More simulations do not keep it
exact: mctx's chance-node value is the running mean of the outcomes visited so far and a decision
node's the mean over PUCT's choices below it, so the root's Q values become noisy, biased
estimates. muzero and gumbel_muzero value each root edge by one sampled outcome, so their moves
are sampled even with exact leaves. docs/agents.md gives the measured cost of both.

Greedy policy `[S] int32` (what `lakejax.train` scores exactly): the real move last chosen at each
state (0 where the agent never was); for `leaf_value="learned"`, `argmax prior_logits` (ties to
the lowest index).

Randomness: `update(state, key)` splits `key` in two. The real step (slip, next start, the move's
tie-break) draws from the first half, the search from the second, so the search never sees a
random word of the real environment. The recurrent function gets one key per simulation.

Cost: `model_steps` (`[] int32`) counts model calls, lakejax's one currency of compute (see
`agents.thts`): a call is one read of the model's row at `(s, a)`, whether a step is sampled from
it or an expectation taken over it. `muzero` and `gumbel_muzero` make one per expansion (its
sampled step); the stochastic search one per afterstate expansion (the row whose outcomes and
probabilities the chance node holds) and none per outcome expansion below it (the same row),
including the call mctx makes to the decision function at the root to shape a dummy afterstate.
Every rollout step is one more, the root's included; exact leaf values (optimal and learned)
read tables, not the model, and cost none.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import solve
from lakejax.agents import _mctx_model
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


@chex.dataclass(frozen=True)
class MctxPlannerState:
  """Attributes:
    last_action: `[S] int32`, the real move last chosen at each state (0 where never).
    prior_logits: `[S, A] float32`, the learned prior (`leaf_value="learned"`; else a `[1, A]`
      placeholder of zeros, read by nothing: zero-size leaves break sharding over devices).
    value: `[S] float32`, the learned value (`leaf_value="learned"`; else a `[1]` placeholder).
    optimal_values: `[T + 1, S]`, `optimal_success(env).values` (`leaf_value="optimal"`; else a
      `[1, S]` placeholder).
    model_steps: `[] int32`, model calls so far (see the module docstring); wraps past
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


# The allowed range of each real hyperparameter: name -> (low, high (None: no end), low_open).
_RANGES = {
    "pb_c_init": (0, None, False),
    "pb_c_base": (0, None, True),
    "dirichlet_fraction": (0, 1, False),
    "dirichlet_alpha": (0, None, True),
    "gumbel_scale": (0, None, False),
    "prior_step_size": (0, None, False),
    "value_step_size": (0, 1, True),
}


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
  _checks.check_choice("search", search, SEARCHES)
  _checks.check_choice("leaf_value", leaf_value, LEAF_VALUES)
  _checks.check_int("num_simulations", num_simulations, 1)
  _checks.check_int("max_depth", max_depth, 1, allow_none=True)
  _checks.check_int("max_num_considered_actions", max_num_considered_actions, 1)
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
      _checks.check_bool(name, v)
    else:
      low, high, low_open = _RANGES[name]
      _checks.check_real(name, v, low, high, low_open=low_open)
  if search != "gumbel_muzero" and max_num_considered_actions != 16:
    raise ValueError(f"max_num_considered_actions is read by search='gumbel_muzero' only, "
                     f"got {max_num_considered_actions!r} with search={search!r}")
  values = {n: DEFAULTS[n] if given[n] is None else given[n] for n in names}
  return _make(search, leaf_value, int(num_simulations), max_depth,
               int(max_num_considered_actions), values)


def _make(search, leaf_value, num_simulations, max_depth, max_num_considered_actions, values):
  """The agent for validated arguments."""
  try:
    import mctx  # optional: the planners extra
  except ImportError as e:  # pragma: no cover
    raise ImportError("lakejax.agents.mctx_planner needs mctx: pip install 'lakejax[planners]'"
                      ) from e
  model = _mctx_model.make_model(leaf_value)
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
    m = _mctx_model.ModelArrays(env=env, chance=solve.chance_model(env),
                                prior_logits=state.prior_logits, value=state.value,
                                optimal_values=state.optimal_values)
    root_key, search_key = jax.random.split(key)
    pos, time = state.env_state.pos, state.env_state.time
    root_value, root_steps = model.state_value(root_key, m, pos, time, jnp.asarray(False), True)
    root = mctx.RootFnOutput(
        prior_logits=model.prior(m, pos)[None], value=root_value[None],
        embedding=batch1(_mctx_model.NodeState(pos=pos, time=time, done=jnp.asarray(False),
                                               steps=root_steps)))

    if search == "stochastic_muzero":
      def decision(params, k, action, node):
        (logits, value), after = jax.vmap(
            lambda a, n: model.decision(params, k, a, n, m))(action, node)
        return mctx.DecisionRecurrentFnOutput(chance_logits=logits,
                                              afterstate_value=value), after

      def chance(params, k, outcome, after):
        (logits, value, reward, discount), node = jax.vmap(
            lambda o, a: model.chance(params, k, o, a, m))(outcome, after)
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
            lambda a, n: model.sample_step(params, k, a, n, m))(action, node)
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
