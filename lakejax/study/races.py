"""Best-arm elimination (`spec.Race`): the leader of a group of arms and the arms decided worse.

`Race` arms are `Until` arms seeded in step (one batch size, one key path), run look by look by
`lakejax.study.adaptive`. After every look `look` takes the arms still in the race, finds the
leader (highest mean over the seeds all of them have run, ties to the first in the race's
order) and compares it with each other arm by a paired difference sequence at the Bonferroni
level over every pair of the race; an arm whose sequence lies above 0 is decided worse and stops
taking seeds. `summary` gives the race's answer at its stop: the leader, the arms not decided
worse, each arm's paired difference from the leader over the seeds both ran, and for an arm not
decided worse the seeds per arm the measured difference would need (`seeds_needed`).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from lakejax.stats import sequential
from lakejax.study.spec import Race
from lakejax.study.spec import sequence_method

__all__ = ("RaceState", "look", "pair_level", "seeds_needed", "summary")

# The most seeds `seeds_needed` searches; beyond it the difference is reported as out of reach.
MAX_SEEDS_NEEDED = 1 << 24


class RaceState:
  """What a race knows between looks: the arms decided worse (name -> block) and whether it is
  done."""

  def __init__(self, race: Race):
    self.race = race
    self.out: dict[str, dict] = {}
    self.done = False

  def alive(self) -> list[str]:
    return [n for n in self.race.arms if n not in self.out]


def pair_level(race: Race, level: float) -> float:
  """The level of each paired difference sequence: `level`'s error split over every pair."""
  k = len(race.arms)
  return 1.0 - (1.0 - level) / (k * (k - 1) / 2)


def _leader(names: list[str], scores: dict[str, np.ndarray]) -> str:
  means = [float(scores[n].mean()) for n in names]
  return names[int(np.argmax(means))]  # ties: the first in the race's order


def _difference(race: Race, x, y, level: float, method: str):
  """The paired difference sequence of x - y at the race's pair level (last row)."""
  seq = sequential.difference_sequence(x, y, level=pair_level(race, level), method=method,
                                       paired=True)
  return {"estimate": float(seq.estimate[-1]), "low": float(seq.low[-1]),
          "high": float(seq.high[-1]), "level": seq.level, "method": seq.method,
          "n": int(len(x))}


def look(state: RaceState, seeds: dict[str, int], scores: Callable[[str, str], np.ndarray],
         max_seeds: dict[str, int], level: float, method: str | None) -> None:
  """One look at the race after a batch: the arms decided worse leave it; it is done when at
  most `keep` arms remain or every remaining arm has its `max_seeds`.

  Args:
    state: the race's state (updated in place).
    seeds: arm name -> seeds it has run.
    scores: `(arm name, metric) -> [seeds]` per-seed scores as the stopping rules see them.
    max_seeds: arm name -> its `Until.max_seeds`.
    level, method: the arms' `Until.level` and `Until.method`.
  """
  if state.done:
    return
  race = state.race
  method = sequence_method(race.metric, method)
  alive = state.alive()
  m = min(seeds[n] for n in alive)
  sc = {n: scores(n, race.metric)[:m] for n in alive}
  leader = _leader(alive, sc)
  for n in alive:
    if n == leader:
      continue
    d = _difference(race, sc[leader], sc[n], level, method)
    if d["low"] > 0.0:
      state.out[n] = {"at_seeds": m, "leader": leader, "leader_minus_arm": d}
  alive = state.alive()
  state.done = len(alive) <= race.keep or all(seeds[n] >= max_seeds[n] for n in alive)


def seeds_needed(differences: np.ndarray, level: float) -> int | None:
  """Seeds per arm at which a paired difference of this mean and spread would be decided: the
  smallest n with `sd * clt_margin(n) < |mean|` (the asymptotic sequence's half-width at the
  race's pair level; an estimate for the bounded sequences too, which are at least as wide).
  None where the measured mean difference is 0 or more than `MAX_SEEDS_NEEDED` would be needed."""
  d = np.asarray(differences, np.float64)
  mean, sd = abs(float(d.mean())), float(d.std(ddof=1)) if d.shape[0] > 1 else 0.0
  if mean == 0.0:
    return None
  if sd == 0.0:
    return 2
  alpha = 1.0 - level
  lo, hi = 2, 2
  while sd * float(sequential.clt_margin(hi, alpha)) >= mean:
    if hi >= MAX_SEEDS_NEEDED:
      return None
    lo, hi = hi, hi * 2
  while lo < hi:  # the margin falls with n: bisect the first n below the mean
    mid = (lo + hi) // 2
    if sd * float(sequential.clt_margin(mid, alpha)) < mean:
      hi = mid
    else:
      lo = mid + 1
  return int(hi)


def summary(state: RaceState, scores: Callable[[str, str], np.ndarray], seeds: dict[str, int],
            level: float, method: str | None, labels: dict[str, str]) -> dict:
  """The race's block of `summary.json`: `arms`, `metric`, `keep`, `level` (of the whole race)
  and `pair_level`, `reason` (`decided`: at most `keep` left; `max_seeds`), `leader`,
  `not_decided_worse` (names, the leader first), and per arm in the race's order `rows`: `arm`,
  `label`, `num_seeds`, `score` (mean over its seeds), `status` (`leader`, `decided worse`,
  `not decided worse`), `decided_at` (seeds at the look that decided it, else None),
  `leader_minus_arm` (the paired difference sequence: for an arm decided worse, from the look
  that decided it, whose leader is `decided_against`; else from the final leader over the seeds
  both ran) and `seeds_needed` (for an arm not decided worse, `seeds_needed` of the measured
  differences, else None)."""
  race = state.race
  method = sequence_method(race.metric, method)
  alive = state.alive()
  m = min(seeds[n] for n in alive)
  full = {n: scores(n, race.metric) for n in race.arms}
  leader = _leader(alive, {n: full[n][:m] for n in alive})
  rows = []
  for n in race.arms:
    both = min(seeds[n], seeds[leader])
    row = {"arm": n, "label": labels[n], "num_seeds": seeds[n],
           "score": float(full[n].mean()), "decided_at": None, "leader_minus_arm": None,
           "seeds_needed": None}
    if n == leader:
      row["status"] = "leader"
    elif n in state.out:  # the difference from the leader of the look that decided it
      out = state.out[n]
      row.update(status="decided worse", decided_at=out["at_seeds"],
                 decided_against=out["leader"], leader_minus_arm=out["leader_minus_arm"])
    else:
      row["status"] = "not decided worse"
      row["leader_minus_arm"] = _difference(race, full[leader][:both], full[n][:both], level,
                                            method)
      row["seeds_needed"] = seeds_needed(full[leader][:both] - full[n][:both],
                                         pair_level(race, level))
    rows.append(row)
  kept = [leader] + [n for n in alive if n != leader]
  return {"arms": list(race.arms), "metric": race.metric, "keep": race.keep, "level": level,
          "pair_level": pair_level(race, level), "method": method,
          "reason": "decided" if len(alive) <= race.keep else "max_seeds", "leader": leader,
          "not_decided_worse": kept, "rows": rows,
          "valid": ("every 'decided worse' holds together with probability >= level, at the "
                    "stopping time" + (" (asymptotically)" if method == "clt" else ""))}

