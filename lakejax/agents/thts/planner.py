"""`thts(...)`: a THTS planner from its ingredients, as an `Agent`.

The ingredients are values (`selection`, `outcomes`, `backups`, `leaves`, `trials`,
`recommend`); a slot may also be given by its name (`"ucb1"`, `"partial_bellman"`, ...), built
with the hyperparameter keywords (`c`, `temperature`, `epsilon`, `p`, `entropy_bonus`, `tau`).
Each ingredient's `tables` and the labels' are allocated, no other optional table.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from lakejax import _checks
from lakejax import env as env_lib
from lakejax import solve
from lakejax.agents import base
from lakejax.agents.thts import backups as backups_lib
from lakejax.agents.thts import leaves as leaves_lib
from lakejax.agents.thts import outcomes as outcomes_lib
from lakejax.agents.thts import recommend as recommend_lib
from lakejax.agents.thts import search
from lakejax.agents.thts import selection as selection_lib
from lakejax.agents.thts import tables as tables_lib
from lakejax.agents.thts import trials as trials_lib

BACKUPS = ("mc", "max_mc", "partial_bellman", "full_bellman", "power_mean")
ACTION_SELECTIONS = ("ucb1", "greedy", "boltzmann")
OUTCOME_SELECTIONS = ("sample", "unsolved", "gap")
TRIAL_LENGTHS = ("horizon", "first_new")
LEAF_VALUES = ("rollout", "zero", "one")
# The sweepable hyperparameters an ingredient may read (its `leaves`), beside `persistent`.
LEAVES = ("c", "temperature", "epsilon", "p")


@chex.dataclass(frozen=True)
class THTSParams:
  """Sweepable hyperparameters (pytree leaves); None where no ingredient reads the field.

  Attributes:
    c: `[] float`, UCB1's exploration weight, >= 0 (`ucb1`).
    temperature: `[] float`, Boltzmann temperature, > 0 (`boltzmann`).
    epsilon: `[] float`, Boltzmann exploration mixture, >= 0 (`boltzmann`).
    p: `[] float`, the power mean's exponent, >= 1 (`power_mean`).
    persistent: `[] bool`, keep the tables across moves and episodes.
  """

  c: jax.Array | None
  temperature: jax.Array | None
  epsilon: jax.Array | None
  p: jax.Array | None
  persistent: jax.Array


@chex.dataclass(frozen=True)
class THTSState:
  """Attributes:
    tables: the `Tables` (while a `partial_update` plans, those of the search in progress).
    model_steps: `[] int32`, model calls so far (see `lakejax.agents.thts`); wraps past 2^31 - 1.
    trials: `[] int32`, trials run so far (a trial from a solved root is skipped and not counted).
    plan: the `search.PlanState` of the planning in progress while `planning`, else the last
      move's.
    planning: `[] bool`, a `partial_update` has started planning the next move.
    env_state, stats, params, env: as every agent.
  """

  tables: tables_lib.Tables
  model_steps: jax.Array
  trials: jax.Array
  plan: search.PlanState
  planning: jax.Array
  env_state: env_lib.EnvState
  stats: base.EpisodeStats
  params: THTSParams
  env: env_lib.FrozenLake


def _named(kind, value, choices, make, field):
  if isinstance(value, kind):
    return value
  if isinstance(value, str):
    _checks.check_choice(field, value, choices)
    return make(value)
  raise ValueError(f"{field} must be a {kind.__name__} or one of {list(choices)}, got {value!r}")


def _resolve(slots, fields, hyper):
  """Ingredients from values or names; `hyper`: the hyperparameter keywords (None: unset)."""
  read = set()

  def get(name, default):
    read.add(name)
    return default if hyper[name] is None else hyper[name]

  def make_select(name):
    if name == "ucb1":
      return selection_lib.ucb1(get("c", 1.4))
    if name == "boltzmann":
      read.add("entropy_bonus")
      return selection_lib.boltzmann(get("temperature", 0.1), get("epsilon", 1.0),
                                     hyper["entropy_bonus"])
    return selection_lib.greedy()

  outcome = slots["outcome"]
  gap = outcome == "gap" or "bounds" in getattr(outcome, "needs", ())
  backup_make = {"mc": backups_lib.mc, "max_mc": backups_lib.max_mc,
                 "partial_bellman": backups_lib.partial_bellman,
                 "full_bellman": lambda: backups_lib.full_bellman(bounds=gap),
                 "power_mean": lambda: backups_lib.power_mean(get("p", 2.0))}
  select = _named(selection_lib.ActionSelection, slots["select"], ACTION_SELECTIONS, make_select,
                  fields["select"])
  out = dict(
      select=select,
      backup=_named(backups_lib.Backup, slots["backup"], BACKUPS, lambda n: backup_make[n](),
                    fields["backup"]),
      outcome=_named(outcomes_lib.OutcomeSelection, outcome, OUTCOME_SELECTIONS, lambda n: {
          "sample": outcomes_lib.sample, "unsolved": outcomes_lib.unsolved,
          "gap": lambda: outcomes_lib.gap(hyper["tau"])}[n](), fields["outcome"]),
      trial=_named(trials_lib.TrialLength, slots["trial"], TRIAL_LENGTHS, lambda n: {
          "horizon": trials_lib.to_horizon, "first_new": trials_lib.first_new}[n](),
                   fields["trial"]),
      leaf=_named(leaves_lib.Leaf, slots["leaf"], LEAF_VALUES, lambda n: {
          "rollout": leaves_lib.rollout, "zero": leaves_lib.zero, "one": leaves_lib.one}[n](),
                  fields["leaf"]))
  for name, value in hyper.items():
    if name in read or name == "tau" or value is None or value is False:
      continue
    reader = "only the power_mean backup reads it" if name == "p" else (
        "only boltzmann selection reads it" if name != "c" else
        f"{getattr(select, 'name', select)} selection does not read it")
    if name == "entropy_bonus":
      raise ValueError(f"entropy_bonus must be False: {reader}, got {value!r}")
    raise ValueError(f"{name} must be None: {reader}, got {value!r}")
  return out


def _check_compatible(ing, labels):
  """One-line `ValueError`s for combinations that cannot work."""
  backup, outcome, leaf, rec = ing["backup"], ing["outcome"], ing["leaf"], ing["recommend"]
  if "labels" in outcome.needs and not labels:
    raise ValueError(f"outcome {outcome.name} cannot go with labels=False: it reads the solved "
                     "labels")
  for slot, ingredient in (("outcome", outcome), ("recommend", rec)):
    if "bounds" in ingredient.needs and not backup.bounds:
      raise ValueError(f"{slot} {ingredient.name} cannot go with backup {backup.name}: it reads "
                       "the lower bound that full_bellman(bounds=True) keeps")
  if outcome.stop_fn is not None and labels:
    raise ValueError(f"outcome {outcome.name} cannot go with labels=True: its trials stop on the "
                     "bounds' gap, not on solved nodes")
  if backup.bounds and leaf.constant != 1.0:
    raise ValueError(f"leaf {leaf.name} cannot go with backup {backup.name}: the upper bound "
                     "starts from the leaf value 1")
  if backup.reads_all_rows and leaf.rollout:
    raise ValueError(f"leaf {leaf.name} cannot go with backup {backup.name}: it reads every "
                     "landing's value, which a rollout does not give")


def _params(ing, persistent):
  leaves = {}
  for slot, ingredient in ing.items():
    for name, value in getattr(ingredient, "leaves", {}).items():
      if name not in LEAVES:
        raise ValueError(f"{slot} {ingredient.name} reads the leaf {name!r}, which is not a "
                         f"THTSParams field {list(LEAVES)}")
      if name in leaves and leaves[name] is not value:
        raise ValueError(f"{slot} {ingredient.name} reads the leaf {name!r} that another "
                         "ingredient sets to another value")
      leaves[name] = value
  return lambda: THTSParams(
      **{name: None if name not in leaves else jnp.asarray(leaves[name], jnp.float32)
         for name in LEAVES}, persistent=jnp.asarray(persistent, bool))


def thts(*, backup="mc", select=None, outcome=None, trial=None, leaf=None, labels: bool = False,
         recommend=None, num_simulations: int = 100, persistent=True, name: str = "thts",
         c=None, temperature=None, epsilon=None, p=None, entropy_bonus: bool = False,
         tau: float = 10.0, action_selection=None, outcome_selection=None, trial_length=None,
         leaf_value=None) -> base.Agent:
  """A THTS planner from its ingredients (see `lakejax.agents.thts` for what each does).

  The defaults are UCT as MCTS with Policy runs it: `mc()`, `ucb1(1.4)`, `sample()`,
  `first_new()`, `rollout()`, no labels.

  Args:
    backup: a `backups.Backup` or one of `BACKUPS`.
    select: a `selection.ActionSelection` or one of `ACTION_SELECTIONS` (alias:
      `action_selection`).
    outcome: an `outcomes.OutcomeSelection` or one of `OUTCOME_SELECTIONS` (alias:
      `outcome_selection`).
    trial: a `trials.TrialLength`, `"horizon"` or `"first_new"` (alias: `trial_length`).
    leaf: a `leaves.Leaf`, `"rollout"`, `"zero"` or `"one"` (alias: `leaf_value`).
    labels: solved labels (trials skip solved nodes; a solved root skips its trials).
    recommend: a `recommend.Recommend`, the real move; None: the backup's own.
    num_simulations: trials per real move, a static int >= 1.
    persistent: keep the tables across moves and episodes (True) or reset them before every
      move; a bool, may be traced.
    name: the agent's name.
    c, temperature, epsilon, p, entropy_bonus, tau: hyperparameters of ingredients given by
      name (`ucb1`'s c, default 1.4; `boltzmann`'s temperature 0.1, epsilon 1.0 and
      entropy_bonus; `power_mean`'s p, 2.0; `gap`'s tau, 10.0); set for no named ingredient
      that reads it, one is refused.

  Returns:
    An `Agent` whose state is a `THTSState`, with `partial_update`. Hyperparameters no ingredient
    reads are None in its params, so a sweep over them is refused. Invalid ingredients, and
    combinations that cannot work, raise a one-line `ValueError` before anything compiles.
  """
  slots, fields = {}, {}
  for slot, value, alias, alias_value, default in (
      ("select", select, "action_selection", action_selection, "ucb1"),
      ("outcome", outcome, "outcome_selection", outcome_selection, "sample"),
      ("trial", trial, "trial_length", trial_length, "first_new"),
      ("leaf", leaf, "leaf_value", leaf_value, "rollout")):
    if value is not None and alias_value is not None:
      raise ValueError(f"{alias} must be None when {slot} is given, got {alias_value!r}")
    slots[slot] = default if value is None and alias_value is None else (
        value if value is not None else alias_value)
    fields[slot] = alias if alias_value is not None else slot
  slots["backup"], fields["backup"] = backup, "backup"
  _checks.check_bool("labels", labels, static=True)
  num_simulations = _checks.check_int("num_simulations", num_simulations, 1)
  _checks.check_bool("persistent", persistent)
  ing = _resolve(slots, fields, dict(c=c, temperature=temperature, epsilon=epsilon, p=p,
                                     entropy_bonus=entropy_bonus, tau=tau))
  ing["recommend"] = _named(recommend_lib.Recommend, recommend or ing["backup"].recommend, (),
                            None, "recommend")
  _check_compatible(ing, labels)
  names = {t for ingredient in ing.values() for t in getattr(ingredient, "tables", ())}
  if labels:
    names |= {"solved", "solved_sa"}
  planner = search.Planner(labels=labels, num_simulations=num_simulations,
                           table_names=tuple(n for n in tables_lib.OPTIONAL if n in names),
                           **ing)
  return _agent(planner, _params(ing, persistent), name)


def _agent(planner: search.Planner, make_params, name: str) -> base.Agent:
  """The agent of one validated planner."""
  num_simulations = planner.num_simulations

  def fresh(env, dtype):
    return tables_lib.fresh(env, planner.table_names, planner.leaf.constant, dtype)

  def start(state: THTSState, plan_key, keep):
    """The tables (reset unless `keep`) and plan a move's search starts from."""
    ctx = search.context(state.env, state.env_state, plan_key)
    # A loop of at most one iteration, not a `where`: under `vmap` its body runs only when some
    # search resets, so a call where none does makes no pass over the tables.
    _, tables = jax.lax.while_loop(
        lambda carry: carry[0],
        lambda carry: (jnp.zeros((), bool), fresh(state.env, state.tables.v.dtype)),
        (~jnp.asarray(keep, bool), state.tables))
    return tables, search.init_plan(tables, ctx, planner), ctx

  def init(key: jax.Array, env: env_lib.FrozenLake) -> THTSState:
    _, env_state = env_lib.reset(key, env)
    tables = fresh(env, solve.chance_model(env).prob.dtype)
    ctx = search.context(env, env_state, key)
    return THTSState(tables=tables, model_steps=jnp.zeros((), jnp.int32),
                     trials=jnp.zeros((), jnp.int32),
                     plan=search.init_plan(tables, ctx, planner), planning=jnp.zeros((), bool),
                     env_state=env_state, stats=base.init_stats(), params=make_params(),
                     env=env)

  def split(key: jax.Array):
    real_key, plan_key = jax.random.split(key)
    return jax.random.bits(real_key, (3,), jnp.uint32), plan_key  # slip, next start, root tie

  def real_move(state: THTSState, tables, p: search.PlanState, real_bits) -> THTSState:
    root = state.env_state
    t = jnp.minimum(root.time, root.time.dtype.type(tables.q.shape[0] - 1))
    action = planner.recommend.act_fn(tables, t, root.pos, real_bits[2])
    step = base.real_step(state.env, root, state.stats, action, real_bits[:2])
    return state.replace(tables=tables, model_steps=state.model_steps + p.calls,
                         trials=state.trials + p.trials, plan=p, planning=jnp.zeros((), bool),
                         env_state=step.next_env_state, stats=step.stats)

  def update(state: THTSState, key: jax.Array) -> THTSState:
    real_bits, plan_key = split(key)
    tables, p, ctx = start(state, plan_key, state.params.persistent)
    tables, p = jax.lax.while_loop(
        lambda carry: carry[1].sim < num_simulations,
        lambda carry: search.plan_chunk(*carry, state.params, ctx, planner,
                                        search.STEPS_PER_UPDATE_CHUNK), (tables, p))
    return real_move(state, tables, p, real_bits)

  def partial_update(state: THTSState, key: jax.Array) -> THTSState:
    """One chunk of the planning (started from the tables if not yet started), and the real
    move once the planning is done. Called with the same key until the real move, it is
    exactly `update`: the same steps on the same bits."""
    real_bits, plan_key = split(key)
    # One pass over the tables: those of the planning in progress, else the move's start.
    tables, p, ctx = start(state, plan_key, state.planning | state.params.persistent)
    p = jax.tree.map(lambda carried, new: jnp.where(state.planning, carried, new), state.plan, p)
    tables, p = search.plan_chunk(tables, p, state.params, ctx, planner)
    moved = real_move(state, tables, p, real_bits)
    waiting = state.replace(tables=tables, plan=p, planning=jnp.ones((), bool))
    return jax.tree.map(lambda m, w: jnp.where(p.sim >= num_simulations, m, w), moved, waiting)

  def greedy_policy(state: THTSState) -> jax.Array:
    return jnp.argmax(state.tables.n_sa.sum(axis=0), axis=-1).astype(jnp.int32)

  return base.Agent(init=init, update=update, greedy_policy=greedy_policy, name=name,
                    partial_update=partial_update, model_steps=lambda state: state.model_steps)
