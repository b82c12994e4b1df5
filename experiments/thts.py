"""The THTS family at equal model calls: how close does each backup get to the optimum?

Every preset of `agents.thts` (UCT, MaxUCT, DP-UCT, UCT*, LRTDP, BRTDP, BTS, DENTS, Power-UCT),
MCTS with Policy and an mctx arm (`stochastic_muzero` with rollout leaves) run real episodes on
4x4, 8x8 and a batch of random 8x8 maps at several simulations per move. Each planner's knob
(UCB1's `c`, the Boltzmann temperature, the power mean's `p`; MCTS with Policy's `c`) is tuned
first on separate random maps, every planner with the same tuning budget (one sweep, one compile
each, at the smallest simulation count), and the best value by mean success is used on the
study's maps. The score is the success over all of a run's episodes (`success_all_episodes`):
the planners plan from their first move, and over 10 episodes a seed the final 10% would be a
single episode, ten times the sampling variance; the regret is the exact optimum minus it.
Seeds are sized by precision: each arm runs in batches until the paired confidence sequence of
its score's difference from MCTS with Policy at the same count and map excludes 0
(`study.Decide`), or to `seeds`. Ablations: DP-UCT without solved labels, and with labels but
outcomes sampled by `P` instead of among the unsolved ones.

One currency of compute: a model call is one read of the model's row at `(s, a)` (see
`agents.thts`); every arm's `model_steps` counts it, MCTS with Policy's and mctx's included.

Examples:
  python -m experiments.thts            # the default: 4x4, 8 and 32 sims
  python -m experiments.thts --quick    # a smoke run
  python -m experiments.thts --maps 4x4 8x8 random8x8 --simulations 8 32 128 512   # the full grid
"""

from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np

import lakejax
from lakejax import agents
from lakejax import maps as maps_lib
from lakejax import plots
from lakejax import study
from lakejax.agents import thts as thts_lib

POLICY = "mcts_with_policy"
SCORE = "success_all_episodes"  # the score of every arm (see the module docstring)
MCTX = "mctx"
MAPS = ("4x4", "8x8", "random8x8")
PLANNERS = tuple(thts_lib.PRESETS) + (POLICY, MCTX)
ABLATIONS = {"dp_uct_no_labels": dict(labels=False, outcome_selection="sample"),
             "dp_uct_sampled_outcomes": dict(outcome_selection="sample")}
# The knob each planner is tuned over: (params leaf, grid).
KNOBS = {"uct": ("c", (0.5, 1.4, 4.0)), "max_uct": ("c", (0.5, 1.4, 4.0)),
         "dp_uct": ("c", (0.5, 1.4, 4.0)), "uct_star": ("c", (0.5, 1.4, 4.0)),
         "bts": ("temperature", (0.03, 0.1, 0.3)), "dents": ("temperature", (0.03, 0.1, 0.3)),
         "power_uct": ("p", (1.5, 2.0, 4.0)), POLICY: ("c", (0.5, 1.4, 4.0))}


@dataclasses.dataclass(frozen=True)
class THTSConfig(study.Launch):
  """The THTS presets, MCTS with Policy and mctx at equal simulations and model calls."""

  out: str = "results/thts"
  maps: tuple[str, ...] = ("4x4",)
  """maps: 4x4 (100 steps), 8x8 (200 steps), random8x8 (a batch of random 8x8 maps, 200 steps)"""
  simulations: tuple[int, ...] = (8, 32)
  """simulations (trials) per real move; the question's range is 8 to 512"""
  planners: tuple[str, ...] = PLANNERS
  """planners: the THTS presets, mcts_with_policy, mctx"""
  ablations: bool = True
  """run DP-UCT without labels and with outcomes sampled by P"""
  num_random_maps: int = 10
  """random 8x8 maps of the study"""
  tuning_maps: int = 2
  """separate random 8x8 maps the knobs are tuned on (0: no tuning, the presets' defaults)"""
  tuning_seeds: int = 4
  """seeds per tuning value and map"""
  tuning_episodes: int = 4
  """episodes per tuning seed"""
  seeds: int = 64
  """the most seeds of an arm (its Until budget's max_seeds)"""
  batch: int = 16
  """seeds added per look until the arm's difference from MCTS with Policy is decided"""
  episodes: int = 10
  """episodes per seed"""
  log_every: int = 5
  """episodes per window"""
  seed: int = 0
  """root PRNG seed"""

  def __post_init__(self):
    self.check_positive_ints("num_random_maps", "tuning_seeds", "tuning_episodes", "seeds",
                             "batch", "episodes", "log_every")
    self.check_choices("maps", MAPS)
    self.check_choices("planners", PLANNERS)
    self.check_counts("simulations")
    self.check_multiple("log_every", "episodes")
    if not isinstance(self.tuning_maps, int) or self.tuning_maps < 0:
      raise ValueError(f"tuning_maps must be an int >= 0, got {self.tuning_maps!r}")
    if self.batch > self.seeds:
      raise ValueError(f"batch must be an int in [1, seeds = {self.seeds}], got {self.batch!r}")
    if POLICY not in self.planners:
      raise ValueError(f"planners must include {POLICY!r} (every arm is decided against it), "
                       f"got {self.planners!r}")


PRESETS = {"quick": dict(maps=("4x4",), simulations=(4,), planners=("uct", "dp_uct", "lrtdp",
                                                                    POLICY),
                         num_random_maps=2, tuning_maps=1, tuning_seeds=2, tuning_episodes=1,
                         seeds=4, batch=2, episodes=2, log_every=1)}


def random_maps(seed: int, num: int, steps: int = 200):
  """`num` random valid 8x8 maps as one batched env (`tiles [num, 8, 8]`)."""
  key = jax.random.fold_in(jax.random.PRNGKey(seed), 0)
  tiles, valid = jax.vmap(lambda k: lakejax.random_map(k, 8))(jax.random.split(key, num))
  if not np.asarray(valid).all():
    raise ValueError(f"num_random_maps: {int((~np.asarray(valid)).sum())} random maps found no "
                     "path from start to goal; try another seed")
  base = lakejax.make("FrozenLake-v1", desc=maps_lib.tiles_to_desc(np.asarray(tiles[0])),
                      max_episode_steps=steps)
  return jax.vmap(lambda t: base.replace(tiles=t))(tiles)


def make_planner(planner: str, sims: int, knob=None, **overrides):
  kwargs = {} if knob is None else {KNOBS[planner][0]: knob}
  if planner == POLICY:
    return agents.mcts_with_policy(num_simulations=sims, **kwargs)
  if planner == MCTX:
    return agents.mctx_planner("stochastic_muzero", "rollout", num_simulations=sims)
  return thts_lib.PRESETS[planner](num_simulations=sims, **kwargs, **overrides)


def tune(config: THTSConfig) -> dict:
  """`{planner: best knob value}` by mean success on the tuning maps (a seed other than
  the study's random maps), each a sweep of one compile at the smallest simulation count."""
  if not config.tuning_maps:
    return {}
  envs = random_maps(config.seed + 1, config.tuning_maps)
  keys = jax.random.split(jax.random.PRNGKey(config.seed + 2), config.tuning_seeds)
  sims = min(config.simulations)
  picks = {}
  for planner in config.planners:
    if planner not in KNOBS:
      continue
    leaf, grid = KNOBS[planner]
    agent = make_planner(planner, sims)
    scores = np.zeros(len(grid))
    for m in range(config.tuning_maps):  # a sweep runs on one map at a time
      env = jax.tree.map(lambda x, m=m: x[m], envs)
      result, _ = lakejax.run_experiment(
          agent, env, keys, config.tuning_episodes, log_every=config.tuning_episodes,
          sweep={leaf: list(grid)}, progress=False)
      success = np.asarray(result.success, np.float64)  # [P, seeds, windows]
      scores += success.reshape(len(grid), -1).mean(axis=1)
    picks[planner] = float(grid[int(np.argmax(scores))])
  return picks


def make_study(config: THTSConfig) -> study.Study:
  picks = tune(config)
  arms, decide = [], []
  budget = study.Budget(study.Until(metric=SCORE, max_seeds=config.seeds, batch=config.batch),
                        config.episodes, config.log_every)
  for index, map_name in enumerate(config.maps):
    if map_name == "random8x8":
      env = random_maps(config.seed, config.num_random_maps)
    else:
      env = lakejax.make(study.ENV_IDS[map_name])
    for sims in sorted(config.simulations):
      planners = [POLICY] + [p for p in config.planners if p != POLICY]
      made = []
      for planner in planners:
        made.append(study.Arm(
            f"{map_name}_{planner}_{sims}", make_planner(planner, sims, picks.get(planner)), env,
            budget, label=f"{map_name} {planner}, {sims} sims", key_path=(index,),
            tags={"map": map_name, "simulations": sims, "planner": planner,
                  "family": "comparison"}))
      if config.ablations and "dp_uct" in config.planners:
        for ablation, overrides in ABLATIONS.items():
          made.append(study.Arm(
              f"{map_name}_{ablation}_{sims}",
              make_planner("dp_uct", sims, picks.get("dp_uct"), **overrides), env, budget,
              label=f"{map_name} {ablation}, {sims} sims", key_path=(index,),
              tags={"map": map_name, "simulations": sims, "planner": ablation,
                    "family": "ablation"}))
      arms += made
      decide += [study.Decide(made[0].name, a.name, metric=SCORE, paired=True)
                 for a in made[1:]]
  tuned = ", ".join(f"{p} {KNOBS[p][0]} = {v:g}" for p, v in picks.items()) or "none (defaults)"
  return study.Study(
      "thts", tuple(arms), comparisons=tuple((d.x, d.y) for d in decide), decide=tuple(decide),
      seed=config.seed, title="The THTS family at equal model calls on FrozenLake",
      intro=(f"Maps {list(config.maps)}, simulations per move {sorted(config.simulations)}. "
             f"Knobs tuned on {config.tuning_maps} separate random 8x8 maps ({config.tuning_seeds}"
             f" seeds x {config.tuning_episodes} episodes per value and map, at "
             f"{min(config.simulations)} simulations): {tuned}. Seeds added {config.batch} at a "
             f"time (up to {config.seeds}, {config.episodes} episodes each) until each arm's "
             "paired difference from MCTS with Policy in success over all episodes is decided. "
             "A model call is one read of the model at (s, a)."),
      figures=())


def _optimum(arm) -> float:
  return float(np.mean(np.asarray(arm.optimum, np.float64)))


def analyse(done: study.StudyResult, config: THTSConfig) -> study.Extra:
  """Per map: success over all episodes, exact greedy success, regret to the optimum and model
  calls per real step for every arm; the planner closest to the optimum at the largest count,
  and the figures."""
  del config
  summary, lines, drawn = {}, [], {}
  answer = []
  for map_name, arms in done.group("map").items():
    optimum = _optimum(arms[0])
    rows = done.group("planner", arms)
    drawn[map_name] = (rows, optimum)
    out = summary[map_name] = {"optimal_success": optimum, "arms": []}
    table = []
    for a in arms:
      f = a.block[SCORE]
      calls = a.block.get("model_steps_per_env_step")
      row = {"arm": a.arm.name, "planner": a.tags["planner"], "simulations": a.tags["simulations"],
             "success": f, "greedy_success": a.block["greedy_success"],
             "regret": optimum - f["estimate"],
             "model_calls_per_real_step": calls, "seeds": a.block["num_seeds"],
             "wall_us_per_real_step": a.block.get("wall_us_per_env_step")}
      out["arms"].append(row)
      table.append([row["planner"], row["simulations"], row["seeds"], study.format_interval(f),
                    study.format_interval(row["greedy_success"]), f"{row['regret']:.3f}",
                    "-" if calls is None else f"{calls:.0f}",
                    "-" if row["wall_us_per_real_step"] is None
                    else f"{row['wall_us_per_real_step']:.0f}"])
    top = max(a.tags["simulations"] for a in arms)
    at_top = [r for r in out["arms"] if r["simulations"] == top]
    best = max(at_top, key=lambda r: r["success"]["estimate"])
    policy = next((r for r in at_top if r["planner"] == POLICY), None)
    out["closest_at_largest_count"] = {"planner": best["planner"], "simulations": top,
                                       "regret": best["regret"]}
    f = best["success"]
    # A sampled success rate may land above the exact optimum; say when the gap is within noise.
    holds = f.get("low") is not None and f.get("high") is not None and (
        f["low"] <= optimum <= f["high"])
    answer.append(
        f"on {map_name} at {top} simulations per move {best['planner']} had the highest success "
        f"over all episodes, {study.format_interval(f)} against the optimum {optimum:.3f}"
        + (" (the interval holds the optimum: the gap is within sampling noise)" if holds else "")
        + f", at {best['model_calls_per_real_step'] or 0:.0f} model calls per real step"
        + ("" if policy is None else
           f", against MCTS with Policy's {study.format_interval(policy['success'])}"))
    lines += ["", f"## {map_name} (exact optimum {optimum:.4f})", "",
              "Success: the success rate over all of a run's episodes, mean and 95% CI over "
              "seeds; exact greedy success: the final tables' greedy policy, by DP; regret = "
              "optimum - success; model calls per real step as `agents.thts` defines them.", ""]
    lines += study.table(["planner", "simulations", "seeds", "success [95% CI]",
                          "exact greedy success", "regret", "model calls / step",
                          "wall us / step"], table)
  sentence = "Answer: " + "; ".join(answer) + "."
  lines = ["", sentence] + lines

  def figures(out_dir):
    for map_name, (rows, optimum) in drawn.items():
      along = lambda key, x=None: {p: study.band(r, key, "simulations", x) for p, r in rows.items()}
      path = lambda stem: os.path.join(out_dir, f"{stem}_{map_name}")
      plots.score_vs_param({"success over all episodes": along(SCORE),
                            "exact greedy success": along("greedy_success")},
                           path("success_vs_simulations"),
                           xlabel="simulations per real move (log scale)", xscale="log",
                           optimum=optimum, title=f"{map_name}: success against simulations")
      calls = lambda a: max(a.block.get("model_steps_per_env_step") or 0.0, 1.0)
      plots.score_vs_param({"success over all episodes": along(SCORE, calls)},
                           path("success_vs_model_calls"),
                           xlabel="model calls per real step (log scale)", xscale="log",
                           optimum=optimum, ticks_at_values=False,
                           title=f"{map_name}: success against model calls")

  return study.Extra(summary={"thts": summary, "answer": sentence},
                     report="\n".join(lines) + "\n", figures=figures)


def main(argv=None):
  lakejax.use_cpu_devices()
  return study.main(THTSConfig, make_study, analyse=analyse, presets=PRESETS, argv=argv)


if __name__ == "__main__":
  main()
