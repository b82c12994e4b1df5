"""The papers' planners as points of the THTS family, one line of ingredients each.

`**kwargs` passes `num_simulations`, `persistent`, `name`, `recommend` and any slot to override
(by value or by name, e.g. `dp_uct(labels=False, outcome_selection="sample")`).
"""

from __future__ import annotations

from lakejax.agents import base
from lakejax.agents.thts import planner
from lakejax.agents.thts.backups import full_bellman
from lakejax.agents.thts.backups import max_mc
from lakejax.agents.thts.backups import mc
from lakejax.agents.thts.backups import partial_bellman
from lakejax.agents.thts.backups import power_mean
from lakejax.agents.thts.leaves import one
from lakejax.agents.thts.leaves import rollout
from lakejax.agents.thts.leaves import zero
from lakejax.agents.thts.outcomes import gap
from lakejax.agents.thts.outcomes import sample
from lakejax.agents.thts.outcomes import unsolved
from lakejax.agents.thts.recommend import lower_bound
from lakejax.agents.thts.selection import boltzmann
from lakejax.agents.thts.selection import greedy
from lakejax.agents.thts.selection import ucb1
from lakejax.agents.thts.trials import first_new
from lakejax.agents.thts.trials import to_horizon

_ALIASES = {"action_selection": "select", "outcome_selection": "outcome",
            "trial_length": "trial", "leaf_value": "leaf"}


def _preset(name, kwargs, **slots) -> base.Agent:
  config = dict(slots, name=name)
  for key, value in kwargs.items():
    slot = _ALIASES.get(key, key)
    if slot != key and slot in kwargs:
      raise ValueError(f"{key} must not be given with {slot}, got both")
    config[slot] = value
  return planner.thts(**config)


def uct(c=1.4, **kwargs) -> base.Agent:
  """UCT (Kocsis and Szepesvari 2006) as MCTS with Policy runs it.

  Paper: UCB1 at every node, `Q + c sqrt(ln N / N_a)` with untried actions first, Monte Carlo
  backups of the sampled return, one new node per trial valued by a random rollout. It differs
  from MCTS with Policy in its tables (indexed by time and state, not state alone) and in where
  a trial stops (at a new decision node rather than after a new edge); on a one-step horizon the
  two coincide.
  """
  return _preset("uct", kwargs, backup=mc(), select=ucb1(c), outcome=sample(), trial=first_new(),
                 leaf=rollout())


def max_uct(c=1.4, **kwargs) -> base.Agent:
  """MaxUCT (Keller and Helmert, ICAPS 2013).

  Paper: UCT with Max-Monte-Carlo backups, the chance node's value the visit-weighted mean of its
  children's values and the decision node's value the maximum over its children; trials to the
  horizon (`zero()` leaves are unread: every node on a trial is expanded).
  """
  return _preset("max_uct", kwargs, backup=max_mc(), select=ucb1(c), outcome=sample(),
                 trial=to_horizon(), leaf=zero())


def dp_uct(c=1.4, **kwargs) -> base.Agent:
  """DP-UCT (Keller and Helmert, ICAPS 2013).

  Paper: UCT with Partial Bellman backups (a chance node's value the probability-weighted mean of
  its explicated children, renormalised; a decision node's the maximum), solved labels, outcomes
  sampled among the unsolved ones, trials to the horizon. Once the root is solved its value is
  the exact `V*[t, s]`.
  """
  return _preset("dp_uct", kwargs, backup=partial_bellman(), select=ucb1(c), outcome=unsolved(),
                 trial=to_horizon(), leaf=zero(), labels=True)


def uct_star(c=1.4, **kwargs) -> base.Agent:
  """UCT* (Keller and Helmert, ICAPS 2013).

  Paper: DP-UCT whose trials end once a previously unvisited decision node is expanded and
  initialised by the heuristic, so the tree grows like a heuristic search; the heuristic here is
  a random rollout.
  """
  return _preset("uct_star", kwargs, backup=partial_bellman(), select=ucb1(c), outcome=unsolved(),
                 trial=first_new(), leaf=rollout(), labels=True)


def lrtdp(**kwargs) -> base.Agent:
  """Labeled RTDP (Bonet and Geffner, ICAPS 2003).

  Paper: greedy trials in the current value function from an admissible heuristic (here 1, the
  upper bound of a success probability), a full Bellman backup at every visited state, states
  labelled solved when the greedy graph below them has converged; trials stop at solved states.
  On the acyclic `(t, s)` graph the label is exact: a node is solved when its greedy action's
  outcomes are.
  """
  return _preset("lrtdp", kwargs, backup=full_bellman(), select=greedy(), outcome=sample(),
                 trial=to_horizon(), leaf=one(), labels=True)


def brtdp(tau=10.0, **kwargs) -> base.Agent:
  """Bounded RTDP (McMahan, Likhachev and Gordon, ICML 2005).

  Paper: upper and lower bounds `U >= V* >= L` (from 1 and 0), greedy actions in `U`, the next
  state sampled with probability proportional to `P(s' | s, a) (U(s') - L(s'))`, the trial ended
  when that expected gap falls below the root's gap over `tau`, both bounds backed up along the
  trial. The real move is the paper's anytime policy, greedy in the pessimistic bound `L`
  (`recommend=lower_bound()`; `recommend=upper_bound()` acts on `U` as RTDP does).
  """
  return _preset("brtdp", kwargs, backup=full_bellman(bounds=True), select=greedy(),
                 outcome=gap(tau), trial=to_horizon(), leaf=one(), recommend=lower_bound())


def bts(temperature=0.1, epsilon=1.0, **kwargs) -> base.Agent:
  """Boltzmann Tree Search (Painter, Baioumy, Hawes and Lacerda, NeurIPS 2023).

  Paper: Bellman value backups (a chance node the visit-weighted mean of its children, a decision
  node the maximum) with a Boltzmann search policy `(1 - lam) softmax(Q / temperature) + lam /
  |A|`, `lam = min(1, epsilon / log(e + N))`.
  """
  return _preset("bts", kwargs, backup=max_mc(), select=boltzmann(temperature, epsilon),
                 outcome=sample(), trial=first_new(), leaf=rollout())


def dents(temperature=0.1, epsilon=1.0, **kwargs) -> base.Agent:
  """Decaying ENtropy Tree Search (Painter et al., NeurIPS 2023).

  Paper: BTS whose search policy adds an entropy bonus `beta(N) H_Q(s, a)` that decays with the
  visits (here `beta = temperature / log(e + N)`), `H_Q` the entropy of the search policy in the
  subtree; values are Bellman values, so the recommendation is unaffected by the entropy.
  """
  return _preset("dents", kwargs, backup=max_mc(),
                 select=boltzmann(temperature, epsilon, entropy_bonus=True), outcome=sample(),
                 trial=first_new(), leaf=rollout())


def power_uct(p=2.0, c=1.4, **kwargs) -> base.Agent:
  """Power-UCT (Dam, Klink, D'Eramo, Peters and Pajarinen, 2019).

  Paper: UCT whose decision-node value is the power mean `(sum_a N_a / N Q_a^p)^(1/p)` of its
  children (the mean at `p = 1`, the maximum as `p -> inf`), chance nodes the visit-weighted mean
  of their children.
  """
  return _preset("power_uct", kwargs, backup=power_mean(p), select=ucb1(c), outcome=sample(),
                 trial=first_new(), leaf=rollout())


PRESETS = {"uct": uct, "max_uct": max_uct, "dp_uct": dp_uct, "uct_star": uct_star,
           "lrtdp": lrtdp, "brtdp": brtdp, "bts": bts, "dents": dents, "power_uct": power_uct}
