"""What a study is: arms (agent, env, budget, tags) and the comparisons to report, checked whole.

An `Arm` is one agent on one env (or a batch of maps) with its own `Budget`, optionally sweeping
the agent's hyperparameters (one compile for every value; the values share seed keys). Its `tags`
say what it is (`{"map": "4x4", "planner": "muzero", "simulations": 32}`), so an analysis selects
and groups arms by them (`StudyResult.select`, `.group`) instead of parsing names. A `Study` is the
arms plus the comparisons to report and which standard figures to draw.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, Mapping, Sequence

from lakejax import env as env_lib
from lakejax import layout as layout_lib
from lakejax.agents.base import Agent

__all__ = (
    "Arm",
    "Budget",
    "Decide",
    "ENV_IDS",
    "FIGURES",
    "FINAL_FRACTION",
    "METRICS",
    "Study",
    "Until",
    "check_study",
    "sweep_size",
    "value_label",
)

FINAL_FRACTION = 0.1  # "final" = the last 10% of a run's windows
# Map name -> gymnasium id with that map's registered time limit (4x4: 100 steps, 8x8: 200).
ENV_IDS = {spec["map_name"]: env_id for env_id, spec in env_lib.ENV_IDS.items()}
# The standard figures, by key (`Study.figures` keeps a subset; the value is the file stem).
FIGURES = {
    "learning_curves": "learning_curves",
    "average_reward": "average_reward",
    "steps_per_episode": "steps_per_episode",
    "compute_curves": "success_vs_env_steps",
    "regret_curves": "cumulative_regret",
    "greedy_curves": "greedy_curves",
    "final_success_distribution": "final_success_distribution",
    "policy_maps": "policy_maps",
    "execution_time": "execution_time",
}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_TAG_TYPES = (str, int, float, bool)


# The control-variate twins of the sampled success rates (`summary.TWINS`): unbounded scores,
# whose sequences are the asymptotic ones (`method="clt"` of `lakejax.stats.sequential`).
TWIN_METRICS = ("final_success_cv", "success_all_episodes_cv")
# Per-seed scores a precision target can be on (`summary.final_scores`): in [0, 1], or twins.
METRICS = ("final_success", "success_all_episodes", "greedy_success", "final_regret",
           "mean_regret") + TWIN_METRICS
# Confidence sequences an `Until` may name (None: the metric's own, `sequence_method`).
UNTIL_METHODS = (None, "betting", "eb", "clt")


def sequence_method(metric: str, method: str | None = None) -> str:
  """The confidence sequence a stopping rule on `metric` uses: `"clt"` for a twin (not bounded
  in [0, 1]), else `method` (default `"betting"`)."""
  if metric in TWIN_METRICS:
    return "clt"
  return "betting" if method is None else method


@dataclasses.dataclass(frozen=True)
class Until:
  """Seeds sized by a precision target: run an arm in batches until its answer is known.

  After every batch of seeds the arm's per-seed `metric` (a score in [0, 1]) gets a time-uniform
  confidence sequence (`lakejax.stats.sequential`, valid at whatever batch the run stops). The
  arm stops when both hold: its half-width is at most `halfwidth` (no condition when None), and
  every `Decide` it is in has stopped (its difference sequence excludes 0, "decided", or is within
  +-delta, "target_met"); at `max_seeds` at the latest. An arm with neither a `halfwidth` nor a
  `Decide` runs to `max_seeds`. A seed's results do not depend on the batches: the arm's keys
  are the first seeds of `split(key, max_seeds)`, and each batch is its own checkpoint file, so
  extending an arm runs only its new seeds and a run stopped at n seeds equals, bit for bit, a
  run launched with those n keys.

  Attributes:
    halfwidth: the target half-width of the metric's confidence sequence, or None (the arm then
      runs until its `Decide`s stop, or to `max_seeds`).
    metric: `final_success` (the last 10% of episodes), `success_all_episodes` (every episode
      of the run: for short runs of an agent that succeeds from its first episodes, the same
      question of the whole budget with a tenth of the sampling variance), `greedy_success`,
      with regret `final_regret` or `mean_regret` (the run's cumulative regret per episode), or
      the control-variate twin `final_success_cv` or `success_all_episodes_cv` (the same mean
      as its raw score, from the exact decision gaps; each batch's `beta` is fitted on the
      earlier batches, `lakejax.stats.twins.predictable_twin`).
    max_seeds: the most seeds the arm may run (fixes its keys).
    batch: seeds added per look (static: one compile serves every batch).
    level: the sequence's time-uniform coverage.
    method: `"betting"`, `"eb"` or `"clt"` (see `lakejax.stats.sequential.confidence_sequence`);
      None: `"clt"` for a twin, else `"betting"` (`sequence_method`). A twin takes only `"clt"`.
  """

  halfwidth: float | None = None
  metric: str = "final_success"
  max_seeds: int = 4096
  batch: int = 128
  level: float = 0.95
  method: str | None = None


@dataclasses.dataclass(frozen=True)
class Decide:
  """Add seeds to two `Until` arms (in step, one batch each per look) until the confidence
  sequence of the difference of their means excludes 0 ("decided") or is at most `halfwidth`
  wide on each side ("target_met"), or either arm reaches its `max_seeds`.

  Attributes:
    x, y: arm names (both with `Until` budgets of one batch size).
    metric: as in `Until`.
    halfwidth: delta, or None (decide the sign only).
    paired: the arms share seed keys (common random numbers): the sequence of per-seed
      differences, usually narrower; else a union bound over the two arms' sequences.
  """

  x: str
  y: str
  metric: str = "final_success"
  halfwidth: float | None = None
  paired: bool = False


@dataclasses.dataclass(frozen=True)
class Race:
  """Best-arm elimination over `Until` arms seeded in step: the seeds go to the contenders.

  After every look, over the seeds every arm still in the race has run, the arm of the highest
  mean is the leader, and each other arm still in the race gets the paired difference sequence
  of the leader minus it (the arms share seed keys); an arm whose sequence lies above 0 is
  *decided worse* and stops taking seeds. Every difference sequence runs at level `1 - (1 -
  level) / (K (K - 1) / 2)` for K arms (Bonferroni over every pair that could be compared, as
  the leader may change), so that every "decided worse" holds together with probability at
  least `level`, at whatever looks the race stopped. The race ends when at most `keep` arms
  remain, or when every remaining arm has its `max_seeds`. An arm may be in several races (on
  several metrics): it takes seeds until every race it is in is over for it.

  Attributes:
    arms: names of the `Until` arms (at least 2, one batch size and one key path: paired seeds).
    metric: as in `Until` (a twin is scored by predictable twins and the `"clt"` sequence).
    keep: the race ends once at most this many arms are not decided worse (>= 1).
  """

  arms: tuple[str, ...]
  metric: str = "final_success"
  keep: int = 1


@dataclasses.dataclass(frozen=True)
class Budget:
  """How much one arm runs.

  Attributes:
    num_seeds: independent runs (per sweep value, per map), or an `Until` target.
    num_episodes: episodes per run.
    log_every: episodes per window of the learning curves.
    eval_every: episodes between exact evaluations of the greedy policy (default: at most 100).
    chunk_episodes: episodes between checkpoint saves (default: about 10 chunks).
  """

  num_seeds: "int | Until"
  num_episodes: int
  log_every: int = 100
  eval_every: int | None = None
  chunk_episodes: int | None = None


@dataclasses.dataclass(frozen=True)
class Arm:
  """One agent on one env (or a batch of maps) with its budget.

  Attributes:
    name: file-safe id (letters, digits, `_.-`): the checkpoint's and the curves' name. Never
      parsed: what the arm is goes in `tags`.
    agent: the agent (hyperparameters baked in, or swept).
    env: an unbatched `FrozenLake`, or one batched over maps (`tiles: [maps, nrow, ncol]`, one
      shape and time limit): every (map, seed) pair is then one run.
    budget: its `Budget`.
    label: display name in figures and the report (default: `name`).
    tags: `{tag: str | int | float | bool}`, what the arm is (map, algorithm, simulations, ...);
      recorded in its summary block and used by `StudyResult.select` / `.group`.
    sweep: `{param: [P] values}` over the agent's params (`run_experiment(sweep=...)`); each
      value's series carries the arm's tags plus `{param: value}`.
    reference: with a sweep, `{param: value}` of the grid the best value is compared with.
    key_path: the arm's seed keys are `split(fold_in(...fold_in(root, key_path[0])...), seeds)`
      from the study's root key (default: `(position of the arm,)`); for a batch of maps, map m
      gets `split(fold_in(that key, m), seeds)`. Arms with one key path share seed keys (common
      random numbers).
    keys: explicit keys instead (`[seeds, 2]`, or `[maps, seeds, 2]` for a batch of maps).
    regret: record the exact regret of every episode (`run_experiment(regret=True)`; the agent
      must give `episode_policy`); the summary then has cumulative and final regret.
  """

  name: str
  agent: Agent
  env: env_lib.FrozenLake
  budget: Budget
  label: str | None = None
  tags: Mapping[str, Any] = dataclasses.field(default_factory=dict)
  sweep: Mapping[str, Sequence[float]] | None = None
  reference: Mapping[str, float] | None = None
  key_path: tuple[int, ...] | None = None
  keys: Any = None
  regret: bool = False

  @property
  def display(self) -> str:
    return self.label or self.name

  @property
  def num_maps(self) -> int | None:
    return None if self.env.tiles.ndim == 2 else int(self.env.tiles.shape[0])


@dataclasses.dataclass(frozen=True)
class Study:
  """Arms plus what to report.

  Attributes:
    name: the study's name (the report's title unless `title` is given).
    arms: the arms, run in this order.
    decide: `Decide`s: pairs of `Until` arms seeded until their difference is known.
    races: `Race`s: groups of `Until` arms seeded until all but the best are decided worse.
    comparisons: pairs of arm names `(x, y)` compared on final and exact greedy success
      (difference of means x - y and P(X > Y), each with a 95% CI), reported in this order;
      None: every pair of unswept arms.
    seed: the root PRNG seed of `key_path`.
    title: the report's title.
    intro: markdown placed under the title.
    figures: the standard figures to draw, as keys of `FIGURES` (a list keeps them under their
      standard stems; a dict maps key -> file stem); None: all of them. `policy_maps` is drawn
      only when the unswept arms share one map.
    smooth_windows: trailing mean, in windows, of the learning curves and of the plateau rule.
  """

  name: str
  arms: tuple[Arm, ...]
  comparisons: tuple[tuple[str, str], ...] | None = None
  decide: tuple[Decide, ...] = ()
  races: tuple[Race, ...] = ()
  seed: int = 0
  title: str | None = None
  intro: str = ""
  figures: Sequence[str] | Mapping[str, str] | None = None
  smooth_windows: int = 10

  def figure_stems(self) -> dict[str, str]:
    """Standard figure key -> file stem, for the figures this study keeps."""
    if self.figures is None:
      return dict(FIGURES)
    if isinstance(self.figures, Mapping):
      return dict(self.figures)
    return {k: FIGURES[k] for k in self.figures}


def sweep_size(sweep) -> int:
  return len(next(iter(sweep.values()))) if sweep else 1


def value_label(sweep: Mapping[str, Sequence[float]], p: int) -> str:
  return ", ".join(f"{k} = {float(v[p]):g}" for k, v in sweep.items())


def check_study(study: Study) -> None:
  """`ValueError` naming the arm and field for what a study itself gets wrong (names, tags,
  sweeps, references, key paths, comparisons, figures). What a run checks (agent, env, budget)
  is checked by `lakejax.driver.prepare_run`, once per arm, before anything compiles."""
  if not isinstance(study, Study):
    raise ValueError(f"study must be a lakejax.study.Study, got {type(study).__name__}")
  if not study.arms:
    raise ValueError("study.arms must hold at least one Arm")
  names = [a.name for a in study.arms]
  for arm in study.arms:
    if not isinstance(arm, Arm):
      raise ValueError(f"study.arms must hold Arms, got {type(arm).__name__}")
    if not isinstance(arm.name, str) or not _NAME.match(arm.name):
      raise ValueError(f"arm name {arm.name!r} must be letters, digits and _.- (it names files)")
    _check_arm(arm)
  duplicated = sorted({n for n in names if names.count(n) > 1})
  if duplicated:
    raise ValueError(f"arm names must be unique, repeated: {duplicated}")
  for pair in study.comparisons or ():
    if len(pair) != 2 or not set(pair) <= set(names) or pair[0] == pair[1]:
      raise ValueError(f"comparison {pair!r} must name two different arms of {names}")
  if not layout_lib.is_int(study.smooth_windows) or study.smooth_windows < 1:
    raise ValueError(f"smooth_windows must be an int >= 1, got {study.smooth_windows!r}")
  until = {a.name: a.budget.num_seeds for a in study.arms if isinstance(a.budget.num_seeds, Until)}
  for d in study.decide:
    if not isinstance(d, Decide) or d.x not in until or d.y not in until or d.x == d.y:
      raise ValueError(f"decide {d!r} must name two different arms with Until budgets "
                       f"({sorted(until)})")
    if until[d.x].batch != until[d.y].batch:
      raise ValueError(f"decide {d.x!r} vs {d.y!r}: their Until budgets must share one batch size")
    if d.metric not in METRICS or (d.halfwidth is not None and not 0 < d.halfwidth < 1):
      raise ValueError(f"decide {d.x!r} vs {d.y!r}: metric must be one of {list(METRICS)} and "
                       f"halfwidth in (0, 1) or None")
  _check_races(study, until)
  keys = study.figures if not isinstance(study.figures, Mapping) else list(study.figures)
  unknown = sorted(set(keys or ()) - set(FIGURES))
  if unknown:
    raise ValueError(f"figures {unknown} are not standard figures; choose from {sorted(FIGURES)}")


def _check_races(study: Study, until: Mapping[str, Until]) -> None:
  """Each `Race`: at least two distinct `Until` arms of one batch size and one key path, a
  metric of `METRICS`, `keep` in [1, arms); no two races of the same arms and metric (an arm
  may be in several races, e.g. on two metrics: it runs until every one is over for it)."""
  paths = {a.name: a.key_path for a in study.arms}
  seen = {}
  for r in study.races:
    names = tuple(getattr(r, "arms", ()) or ())
    where = f"race {list(names)!r}"
    if not isinstance(r, Race) or len(names) < 2 or len(set(names)) != len(names) or not set(
        names) <= set(until):
      raise ValueError(f"{where} must name at least two different arms with Until budgets "
                       f"({sorted(until)})")
    if len({until[n].batch for n in names}) != 1:
      raise ValueError(f"{where}: its Until budgets must share one batch size")
    if len({paths[n] for n in names}) != 1 or paths[names[0]] is None:
      raise ValueError(f"{where}: its arms must share one key_path (paired seeds)")
    if r.metric not in METRICS:
      raise ValueError(f"{where}: metric must be one of {list(METRICS)}, got {r.metric!r}")
    if not layout_lib.is_int(r.keep) or not 1 <= r.keep < len(names):
      raise ValueError(f"{where}: keep must be an int in [1, {len(names) - 1}], got {r.keep!r}")
    key = (tuple(sorted(names)), r.metric)
    if key in seen:
      raise ValueError(f"{where}: the same arms race twice on {r.metric!r}")
    seen[key] = names


def _check_until(arm: Arm) -> None:
  u = arm.budget.num_seeds
  where = f"arm {arm.name!r}: budget.num_seeds (Until)"
  if u.halfwidth is not None and not (isinstance(u.halfwidth, (int, float))
                                      and 0 < u.halfwidth < 1):
    raise ValueError(f"{where}: halfwidth must be a number in (0, 1) or None, got {u.halfwidth!r}")
  if u.metric not in METRICS or (u.metric.endswith("_regret") and not arm.regret):
    raise ValueError(f"{where}: metric must be one of {list(METRICS)} (the regrets need "
                     f"regret=True), got {u.metric!r}")
  for field in ("max_seeds", "batch"):
    if not layout_lib.is_int(getattr(u, field)) or getattr(u, field) < 1:
      raise ValueError(f"{where}: {field} must be an int >= 1, got {getattr(u, field)!r}")
  if u.batch > u.max_seeds:
    raise ValueError(f"{where}: batch ({u.batch}) must be at most max_seeds ({u.max_seeds})")
  if not 0 < u.level < 1:
    raise ValueError(f"{where}: level must be in (0, 1), got {u.level!r}")
  if u.method not in UNTIL_METHODS:
    raise ValueError(f"{where}: method must be one of {list(UNTIL_METHODS)}, got {u.method!r}")
  if u.metric in TWIN_METRICS and u.method not in (None, "clt"):
    raise ValueError(f"{where}: metric {u.metric!r} is not bounded in [0, 1], so method must "
                     f"be 'clt' or None, got {u.method!r}")
  if arm.sweep or arm.num_maps is not None or arm.keys is not None:
    raise ValueError(f"{where}: a precision target needs an unswept arm on one env with "
                     "keys from its key_path")


def _check_arm(arm: Arm) -> None:
  if not isinstance(arm.env, env_lib.FrozenLake) or arm.env.tiles.ndim not in (2, 3):
    raise ValueError(f"arm {arm.name!r}: env must be a FrozenLake, or one batched over maps")
  if not isinstance(arm.budget, Budget):
    raise ValueError(f"arm {arm.name!r}: budget must be a Budget, got {type(arm.budget).__name__}")
  if isinstance(arm.budget.num_seeds, Until):
    _check_until(arm)
  elif not layout_lib.is_int(arm.budget.num_seeds) or arm.budget.num_seeds < 1:
    raise ValueError(f"arm {arm.name!r}: budget.num_seeds must be an int >= 1, got "
                     f"{arm.budget.num_seeds!r}")
  if not isinstance(arm.tags, Mapping) or not all(
      isinstance(k, str) and isinstance(v, _TAG_TYPES) for k, v in arm.tags.items()):
    raise ValueError(f"arm {arm.name!r}: tags must map str to str, int, float or bool, got "
                     f"{arm.tags!r}")
  clash = sorted(set(arm.tags) & set(arm.sweep or {}))
  if clash:
    raise ValueError(f"arm {arm.name!r}: tags {clash} are swept params; a series gets them")
  if arm.num_maps is not None and arm.sweep:
    raise ValueError(f"arm {arm.name!r}: a batch of maps cannot also sweep; make one arm per value")
  if arm.reference is not None:
    if not arm.sweep or set(arm.reference) != set(arm.sweep):
      raise ValueError(f"arm {arm.name!r}: reference must name the swept params "
                       f"{sorted(arm.sweep or {})}")
    if not any(all(math.isclose(float(arm.sweep[k][p]), float(v)) for k, v in arm.reference.items())
               for p in range(sweep_size(arm.sweep))):
      raise ValueError(f"arm {arm.name!r}: reference {dict(arm.reference)} is not a value of "
                       "the sweep")
  if arm.key_path is not None and (
      not isinstance(arm.key_path, tuple)
      or not all(layout_lib.is_int(i) and i >= 0 for i in arm.key_path)):
    raise ValueError(f"arm {arm.name!r}: key_path must be a tuple of ints >= 0, "
                     f"got {arm.key_path!r}")
