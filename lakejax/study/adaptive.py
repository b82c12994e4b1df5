"""Seeds sized by the question: `Until` arms run in batches, `Decide` pairs seeded in step.

Every look adds one batch of seeds to each arm still running, then asks its stopping rules
(`lakejax.stats.sequential`: time-uniform confidence sequences, valid at whatever look the run
stops). A batch is one `run_experiment` over the next keys of `split(arm key, max_seeds)` with its
own checkpoint file `OUT/checkpoints/<arm>/seeds_<lo>-<hi>.npz`: a rerun loads the batches on disk,
resumes a partial one and reaches the same decisions, so an interrupted extension finishes the
same, and a stopped arm's results equal a run launched with its seeds, bit for bit.

A twin metric (`spec.TWIN_METRICS`) is scored by `twins_lib.predictable_twin`: the `beta`
of each batch is fitted on the arm's earlier batches only (1 for the first), so that the scores
stay a martingale difference sequence around the mean and the asymptotic sequence (`"clt"`)
stays valid at the stopping time.
"""

from __future__ import annotations

import os

import jax
import numpy as np

from lakejax import driver
from lakejax.runner import Timing
from lakejax.runner import TrainResult
from lakejax.stats import sequential
from lakejax.stats import twins as twins_lib
from lakejax.study import races as races_lib
from lakejax.study import summary as summary_lib
from lakejax.study.spec import TWIN_METRICS
from lakejax.study.spec import Study
from lakejax.study.spec import Until
from lakejax.study.spec import sequence_method

__all__ = ("run_until_arms",)

VALID_CS = "at the stopping time (time-uniform confidence sequence)"
VALID_CLT = ("at the stopping time, asymptotically (time-uniform CLT confidence sequence; "
             "benchmarks.sequential_precision measures its miscoverage)")
VALID_FIXED = "only at a number of seeds fixed in advance (shown for reference)"


def _concat(parts: list[TrainResult]) -> TrainResult:
  """`TrainResult`s of consecutive seed batches as one, along the seed axis."""
  if len(parts) == 1:
    return parts[0]
  return jax.tree.map(lambda *x: np.concatenate(x, axis=0), *parts)


def _rule(u: Until) -> dict:
  return {"halfwidth": u.halfwidth, "metric": u.metric, "batch": u.batch,
          "max_seeds": u.max_seeds, "level": u.level,
          "method": sequence_method(u.metric, u.method)}


def scores_of(result: TrainResult, metric: str, optimum, batch_sizes) -> np.ndarray:
  """`[seeds]` per-seed scores of an arm's seeds so far, as its stopping rules see them: a
  twin's `beta` per batch from the earlier batches (`predictable_twin`), else the raw score."""
  if metric in TWIN_METRICS:
    y, c = summary_lib.twin_parts(result, metric, optimum)
    return twins_lib.predictable_twin(y, c, batch_sizes)[0]
  return summary_lib.final_scores(result, metric)


def _cs_block(cs, n: int) -> dict:
  valid = VALID_CLT if cs.method == "clt" else VALID_CS
  return {**cs._replace(estimate=float(cs.estimate), low=float(cs.low),
                        high=float(cs.high)).to_dict(), "n": n, "valid": valid}


def run_until_arms(study: Study, arms, keys: dict, prepare, optima: dict):
  """Runs the study's `Until` arms look by look until each stops.

  Args:
    study: the `Study` (its `decide` pairs).
    arms: the `Until` arms, in the study's order.
    keys: arm name -> `[max_seeds, 2]` seed keys.
    prepare: `(arm, keys, checkpoint_path) -> driver.PreparedRun` (the study's options,
      `resume` among them: a batch on disk is loaded, a partial one resumed).
    optima: arm name -> exact optimum `V*` (the twins' gap scores are measured from it).

  Returns:
    `(results, decisions, races)`: arm name -> `(TrainResult, Timing, stopping block)`, one
    block per `Decide` and one per `Race`, in order.
  """
  state = {a.name: {"arm": a, "parts": [], "timings": [], "sizes": [], "n": 0, "reason": None}
           for a in arms}
  pairs = {i: None for i in range(len(study.decide))}  # index -> its stopping Decision
  races = [races_lib.RaceState(r) for r in study.races]
  races_of = {n: [r for r in races if n in r.race.arms] for n in state}
  until_of = lambda name: state[name]["arm"].budget.num_seeds
  while any(s["reason"] is None for s in state.values()):
    for s in state.values():
      if s["reason"] is not None:
        continue
      u, arm = s["arm"].budget.num_seeds, s["arm"]
      lo, hi = s["n"], min(s["n"] + u.batch, u.max_seeds)
      path = os.path.join(arm.name, f"seeds_{lo}-{hi}.npz")
      result, timing = driver.run_prepared(prepare(arm, keys[arm.name][lo:hi], path))
      s["parts"].append(result)
      s["timings"].append(timing)
      s["sizes"].append(hi - lo)
      s["n"] = hi
    so_far = {name: _concat(s["parts"]) for name, s in state.items()}
    scores = lambda name, metric: scores_of(so_far[name], metric, optima[name],
                                            state[name]["sizes"])
    for i, d in enumerate(study.decide):
      if pairs[i] is None:
        ux, uy = state[d.x]["arm"].budget.num_seeds, state[d.y]["arm"].budget.num_seeds
        m = min(state[d.x]["n"], state[d.y]["n"])
        pairs[i] = _pair_decision(d, scores, m, min(ux.max_seeds, uy.max_seeds), ux)
        if not pairs[i].stop:
          pairs[i] = None
    for r in races:
      u = until_of(r.race.arms[0])
      races_lib.look(r, {n: state[n]["n"] for n in r.race.arms}, scores,
                     {n: until_of(n).max_seeds for n in r.race.arms}, u.level, u.method)
    for name, s in state.items():
      if s["reason"] is not None:
        continue
      u = s["arm"].budget.num_seeds
      own = None if u.halfwidth is None else sequential.stop_when(
          scores(name, u.metric), halfwidth=u.halfwidth, batch=u.batch, max_seeds=u.max_seeds,
          level=u.level, method=sequence_method(u.metric, u.method))
      mine = [i for i, d in enumerate(study.decide) if name in (d.x, d.y)]
      in_races = races_of[name]
      # An arm of a race runs until it is decided worse or the race is done, in every race.
      races_over = all(r.done or name in r.out for r in in_races)
      if s["n"] >= u.max_seeds:
        s["reason"] = "max_seeds"
      elif races_over and (own is None or own.stop) and (
          own is not None or mine or in_races) and all(pairs[i] is not None for i in mine):
        s["reason"] = own.reason if own is not None and not mine and not in_races else (
            "decided" if all(pairs[i].reason == "decided" for i in mine) else "target_met")
  results = {}
  for name, s in state.items():
    u = s["arm"].budget.num_seeds
    result = _concat(s["parts"])
    timing = Timing(compile_s=_arm_compile_s(s["sizes"], s["timings"]),
                    run_s=sum(t.run_s for t in s["timings"]))
    x = scores_of(result, u.metric, optima[name], s["sizes"])
    cs = sequential.confidence_sequence(x, level=u.level,
                                        method=sequence_method(u.metric, u.method))
    last = cs._replace(estimate=cs.estimate[-1], low=cs.low[-1], high=cs.high[-1])
    per_seed = timing.run_s / max(1, s["n"])
    results[name] = (result, timing, {
        "rule": _rule(u), "reason": s["reason"], "num_seeds": s["n"], "batches": len(s["parts"]),
        "halfwidth_reached": float(last.high - last.low) / 2,
        "confidence_sequence": _cs_block(last, s["n"]),
        "fixed_n_interval": {**summary_lib.interval(x), "valid": VALID_FIXED},
        "seeds_not_run": u.max_seeds - s["n"],
        "time_saved_s_estimate": per_seed * (u.max_seeds - s["n"])})
  decisions = []
  for i, d in enumerate(study.decide):
    m = min(state[d.x]["n"], state[d.y]["n"])
    ux = state[d.x]["arm"].budget.num_seeds
    final = _pair_decision(d, scores, m, m, ux)
    decisions.append({
        "x": d.x, "y": d.y, "metric": d.metric, "halfwidth": d.halfwidth, "paired": d.paired,
        "reason": pairs[i].reason if pairs[i] is not None else "max_seeds", "num_seeds": m,
        "difference_sequence": _cs_block(final.interval, m),
        "bootstrap_difference": {**summary_lib.compare(
            scores(d.x, d.metric)[:m], scores(d.y, d.metric)[:m])["difference"],
                                 "valid": VALID_FIXED}})
  labels = {name: s["arm"].display for name, s in state.items()}
  race_blocks = [races_lib.summary(r, scores, {n: state[n]["n"] for n in r.race.arms},
                                   until_of(r.race.arms[0]).level,
                                   until_of(r.race.arms[0]).method, labels) for r in races]
  return results, decisions, race_blocks


def _arm_compile_s(sizes: list[int], timings: list[Timing]) -> float | None:
  """An arm's compile time: batches of one size share one program, so each distinct batch size
  counts once, with the first time recorded for it; None where no batch of a size records one
  (checkpoints that predate the record)."""
  per_size = {}
  for size, t in zip(sizes, timings):
    if per_size.get(size) is None:
      per_size[size] = t.compile_s
  if any(v is None for v in per_size.values()):
    return None
  return float(sum(per_size.values()))


def _pair_decision(d, scores, m: int, max_seeds: int, u: Until):
  return sequential.stop_when_difference(
      scores(d.x, d.metric)[:m], scores(d.y, d.metric)[:m], halfwidth=d.halfwidth, null=0.0,
      batch=u.batch, max_seeds=max_seeds, level=u.level,
      method=sequence_method(d.metric, u.method), paired=d.paired)
