"""Trial-based heuristic tree search (THTS, Keller and Helmert, ICAPS 2013) on the exact model.

One search loop (`search`) whose ingredients are values, small records of pure functions with
fixed signatures, as PROST's THTS names them: the action selection (`selection`: `ucb1(c)`,
`greedy()`, `boltzmann(temperature, epsilon, entropy_bonus=False)`), the outcome selection
(`outcomes`: `sample()`, `unsolved()`, `gap(tau)`), the backup with its solved labels (`backups`:
`mc()`, `max_mc()`, `partial_bellman()`, `full_bellman(bounds=False)`, `power_mean(p)`), the leaf
value (`leaves`: `rollout()`, `zero()`, `one()`), the trial length (`trials`: `to_horizon()`,
`first_new()`) and the real move (`recommend`: `most_visited()`, `greedy_tried()`,
`upper_bound()`, `lower_bound()`). `thts(...)` composes them into an `Agent`, and the presets
(`presets`) name the papers' planners, one line each:

    dp_uct = thts(backup=partial_bellman(), select=ucb1(c), outcome=unsolved(),
                  trial=to_horizon(), leaf=zero(), labels=True)

A new ingredient is one more record of the same type, written anywhere (see `docs/agents.md`).

The tree. Decision nodes are `(t, s)`, the elapsed time and the state; chance nodes `(t, s, a)`;
outcomes `c` are the three slip outcomes of `solve.chance_model` (landing, probability, reward,
terminal flag). All statistics live in tables indexed by time and state (`tables`): a
transposition table that is exact for the finite horizon, since the optimal value depends on
`(t, s)` only. Time strictly increases along a trial, so the nodes of one trial are distinct.
`V[T, .] = 0` and terminal states have value 0 (the episode is over; their reward was collected
on landing), and both are solved from the start.

One trial from the root `(t0, s0)`, repeated `num_simulations` times before every real move:

* Descent. At a decision node that is terminal, at the time limit, solved (with labels) or, with
  `first_new()`, never visited before (and not the trial's root), the descent stops. Otherwise
  the action selection picks `a` among the node's unsolved actions (all of them without labels),
  one model call reads row `(s, a)` of the model, and the outcome selection picks `c`. BRTDP's
  descent also stops when the chosen action's expected bound gap is below the root's gap divided
  by `tau` (McMahan et al. 2005).
* Leaf value of a new node: a uniformly random rollout to the end of the episode (one model call
  per step, as MCTS with Policy), 0, or the optimistic bound 1. Unvisited decision nodes hold that
  constant in `V` (0 with rollouts), which Bellman reads of not-yet-visited landings use.
* Backup, from the deepest edge up, with `G` the sampled return-to-go (rewards plus leaf value):
  - `mc()`: `Q(t,s,a)` and `V(t,s)` are running means of `G` (UCT);
  - `max_mc()`: `Q = sum_c N_c (r_c + V(t+1, s'_c)) / N(t,s,a)`, `V = max` over tried actions
    (MaxUCT);
  - `partial_bellman()`: `Q = sum_{c explicated} P_c (r_c + V(t+1, s'_c)) / sum_{c explicated}
    P_c`, the explicated outcomes (visited at least once) weighted by their exact probabilities,
    renormalised; `V = max` over tried actions (DP-UCT, UCT*);
  - `full_bellman()`: every action's `Q` from all outcomes and `V` of unvisited landings the leaf
    constant; `V = max_a Q` (RTDP; with `bounds=True` a lower bound from 0 alongside, BRTDP);
  - `power_mean(p)`: `Q` as max_mc, `V = (sum_a N_a / N Q_a^p)^(1/p)` over tried actions
    (Power-UCT, Dam et al. 2019).
* Solved labels (`labels=True`): a chance node is solved when every outcome of positive
  probability lands on a solved decision node; a decision node when all its actions are solved
  (with `full_bellman`: when its greedy action is solved, Bonet and Geffner's label on an
  acyclic graph, exact because every other action's `Q` is an upper bound). Its value is then
  exact.

Action selection: `ucb1(c)` (untried actions first, uniformly among them; then `Q + c sqrt(ln N /
N_a)`, ties uniform; `lakejax.agents.uct`), `greedy()` (argmax `Q`, ties uniform; RTDP) or
`boltzmann(...)` (BTS and DENTS, Painter et al. 2023: `pi = (1 - lam) softmax((Q + beta H_Q) /
temperature) + lam / |A|` over the node's actions with `lam = min(1, epsilon / log(e + N))`; DENTS
adds the decaying entropy bonus `beta = temperature / log(e + N)` with `H_Q` the visit-weighted
entropy of the search policy in the subtree, BTS has `beta = 0`). Outcome selection: `sample()`
(by `P`), `unsolved()` (by `P` renormalised over outcomes whose landing is unsolved) or `gap(tau)`
(by `P (U - L)` of the landing, BRTDP).

Real move (`recommend`), by default the backup's: for `mc()` the most visited root action (as
MCTS with Policy), for `full_bellman` the root's argmax `Q` over all actions (greedy in the upper
bound), otherwise the argmax `Q` over tried actions; ties uniformly at random. The `brtdp` preset
acts greedily in the lower bound, the paper's anytime policy. Greedy policy `[S]`: the most
visited action per state summed over time, ties to the lowest index.

One currency of compute: a model call is one read of the model's row at `(s, a)` (its outcomes'
landings, probabilities and rewards), whether a sample is drawn from it or a Bellman update reads
it whole. A trial edge costs one (the backup reuses the row the descent read), a rollout step one,
a `full_bellman` backup `A - 1` more per node (the other actions' rows), and BRTDP's stop test
one. `THTSState.model_steps` counts them. MCTS with Policy's `model_steps` counts one per sampled
step (tree and rollout), which is one model call each in this currency; mctx_planner counts the
same calls (one per sampled expansion, one per afterstate expansion of the stochastic search, one
per rollout step).

Randomness: each `update` splits its key in two, the real step (slip, next start, root tie-break)
from the first half and the planning from the second; planning step `g` of a move (descent and
rollout steps, counted over its trials) uses the two words of `fold_in(plan_key, g)`: word 0 the
outcome, word 1 the action. The simulations never see the real environment's bits.
`partial_update` runs the move's planning one chunk of steps per call, with the same results bit
for bit as `update`.
"""

from lakejax.agents.thts import backups
from lakejax.agents.thts import leaves
from lakejax.agents.thts import outcomes
from lakejax.agents.thts import recommend
from lakejax.agents.thts import search
from lakejax.agents.thts import selection
from lakejax.agents.thts import tables
from lakejax.agents.thts import trials
from lakejax.agents.thts.backups import Backup
from lakejax.agents.thts.backups import full_bellman
from lakejax.agents.thts.backups import max_mc
from lakejax.agents.thts.backups import mc
from lakejax.agents.thts.backups import partial_bellman
from lakejax.agents.thts.backups import power_mean
from lakejax.agents.thts.leaves import Leaf
from lakejax.agents.thts.leaves import one
from lakejax.agents.thts.leaves import rollout
from lakejax.agents.thts.leaves import zero
from lakejax.agents.thts.outcomes import OutcomeSelection
from lakejax.agents.thts.outcomes import gap
from lakejax.agents.thts.outcomes import sample
from lakejax.agents.thts.outcomes import unsolved
from lakejax.agents.thts.planner import ACTION_SELECTIONS
from lakejax.agents.thts.planner import BACKUPS
from lakejax.agents.thts.planner import LEAF_VALUES
from lakejax.agents.thts.planner import OUTCOME_SELECTIONS
from lakejax.agents.thts.planner import TRIAL_LENGTHS
from lakejax.agents.thts.planner import THTSParams
from lakejax.agents.thts.planner import THTSState
from lakejax.agents.thts.planner import thts
from lakejax.agents.thts.presets import PRESETS
from lakejax.agents.thts.presets import brtdp
from lakejax.agents.thts.presets import bts
from lakejax.agents.thts.presets import dents
from lakejax.agents.thts.presets import dp_uct
from lakejax.agents.thts.presets import lrtdp
from lakejax.agents.thts.presets import max_uct
from lakejax.agents.thts.presets import power_uct
from lakejax.agents.thts.presets import uct
from lakejax.agents.thts.presets import uct_star
from lakejax.agents.thts.recommend import Recommend
from lakejax.agents.thts.recommend import greedy_tried
from lakejax.agents.thts.recommend import lower_bound
from lakejax.agents.thts.recommend import most_visited
from lakejax.agents.thts.recommend import upper_bound
from lakejax.agents.thts.selection import ActionSelection
from lakejax.agents.thts.selection import boltzmann
from lakejax.agents.thts.selection import greedy
from lakejax.agents.thts.selection import ucb1
from lakejax.agents.thts.tables import Tables
from lakejax.agents.thts.trials import TrialLength
from lakejax.agents.thts.trials import first_new
from lakejax.agents.thts.trials import to_horizon

__all__ = (
    "ACTION_SELECTIONS",
    "BACKUPS",
    "LEAF_VALUES",
    "OUTCOME_SELECTIONS",
    "PRESETS",
    "TRIAL_LENGTHS",
    "ActionSelection",
    "Backup",
    "Leaf",
    "OutcomeSelection",
    "Recommend",
    "THTSParams",
    "THTSState",
    "Tables",
    "TrialLength",
    "backups",
    "boltzmann",
    "brtdp",
    "bts",
    "dents",
    "dp_uct",
    "first_new",
    "full_bellman",
    "gap",
    "greedy",
    "greedy_tried",
    "leaves",
    "lower_bound",
    "lrtdp",
    "max_mc",
    "max_uct",
    "mc",
    "most_visited",
    "one",
    "outcomes",
    "partial_bellman",
    "power_mean",
    "power_uct",
    "recommend",
    "rollout",
    "sample",
    "search",
    "selection",
    "tables",
    "thts",
    "to_horizon",
    "trials",
    "ucb1",
    "uct",
    "uct_star",
    "unsolved",
    "upper_bound",
    "zero",
)
