"""What a confidence sequence costs against a fixed-n interval, measured on Bernoulli seeds.

    python -m benchmarks.sequential_precision                 # docs/studies_precision.md
    python -m benchmarks.sequential_precision --reps 50       # quicker, noisier
    python -m benchmarks.sequential_precision --part bounds   # part 4 alone

Every simulated study draws per-seed successes at the exact 4x4 optimum (`optimal_success`,
0.744). Part 1: mean interval width at n = 100, 400, 1600 seeds for the fixed-n normal and
percentile-bootstrap intervals (`stats.mean_ci`) and for the confidence sequences
(`sequential.confidence_sequence`, betting and EB, with bets spread over all t or tuned for n),
and the ratio to the normal width. Part 2: seeds to stop for a +-0.02 and a +-0.05 half-width
target (batches of 16, `sequential.first_stop`), with the coverage at the stop, against the
fixed-n plan (`stats.seeds_for_halfwidth` at the exact standard deviation) and against the
naive rule that peeks at the fixed-n normal interval. Part 3: coverage when the rule also stops
as soon as the interval excludes the true value (the classic peeking inflation). Betting rows
cap their studies so that seeds x studies x grid stays under 4e9 (the studies column says how
many); about 10 minutes on one loaded CPU core. Part 4: near 0 and 1, the betting CS with its
bets up to 0.9 of the bound at m (`bets="bounded"`, the default) against the flat cap 1/2
(`bets="flat"`), the bootstrap and the exact Clopper-Pearson interval, at means 0.002 to 0.98 on
Bernoulli seeds and on a continuous per-seed score, and the coverage when the rule stops as soon
as the interval excludes the truth at means 0.002, 0.02 and 0.98. Part 5 (`--part twins`): the
control-variate twins (`lakejax.stats.twins`) of real runs on 4x4 (a fixed epsilon-greedy
policy, MCTS with Policy and Q-learning, `--twin-seeds` seeds each): the variance ratio, then
studies resampled from those seeds (so the truth is their mean success, exactly; their control
variates centred so that every twin has that mean) in batches of 16 with
each batch's `beta` fitted on the earlier ones, scored by the asymptotic sequence (`"clt"`): how
often it ever misses the truth at a look, the coverage when the rule stops as soon as it excludes
the truth, and its width at 256 seeds against the betting sequence of the raw scores.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import scipy.stats

import lakejax
from lakejax import stats
from lakejax.stats import sequential

_MAX_WORK = 4e9  # Seeds x studies x grid points per betting row: minutes of CPU at most.


def _bernoulli(rng, p, shape):
  return (rng.random(shape) < p).astype(np.float64)


def _mean_se(v):
  v = np.asarray(v, np.float64)
  return float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size))


def widths(p, reps, rng):
  print(f"## Mean width of 95% intervals, Bernoulli({p:.4f}), {reps} studies per n")
  print("| n | method | mean width (+- SE) | ratio to normal |")
  print("|---|---|---|---|")
  for n in (100, 400, 1600):
    x = _bernoulli(rng, p, (n, reps))
    rows = [("fixed-n normal", stats.mean_ci(x, method="normal")),
            ("fixed-n bootstrap", stats.mean_ci(x, method="bootstrap"))]
    for method in ("betting", "eb"):
      for tuned in (None, n):
        cs = sequential.confidence_sequence(x, method=method, optimize_at=tuned)
        label = f"CS {method}" + (f", optimize_at={n}" if tuned else "")
        last = stats.Interval(cs.estimate[-1], cs.low[-1], cs.high[-1], cs.level, cs.method)
        rows.append((label, last))
    normal = float(np.mean(rows[0][1].high - rows[0][1].low))
    for label, iv in rows:
      m, se = _mean_se(np.asarray(iv.high) - np.asarray(iv.low))
      print(f"| {n} | {label} | {m:.4f} +- {se:.4f} | {m / normal:.3f} |")
  print()


def seeds_to_stop(p, reps, rng, batch=16):
  print(f"## Seeds to stop at a half-width target, Bernoulli({p:.4f}), batches of {batch}")
  print("| target | rule | studies | mean seeds (+- SE) | x fixed-n plan | coverage at stop |")
  print("|---|---|---|---|---|---|")
  sd = math.sqrt(p * (1 - p))
  for h in (0.05, 0.02):
    # The fixed-n plan at the exact sd (a pilot of 1000 seeds with exactly p successes).
    pilot = np.r_[np.ones(round(1000 * p)), np.zeros(1000 - round(1000 * p))]
    n0 = stats.seeds_for_halfwidth(pilot, h)
    budget_spread = int(8 * n0)  # Bets spread over all t need about 5x n0 at these targets.
    budget_tuned = int(3 * n0)
    rules = [("naive: peek at fixed-n normal", None, None, budget_tuned)]
    for method in ("betting", "eb"):
      # EB is cheap: give every EB rule the large budget, so none is cut short.
      tuned_budget = budget_tuned if method == "betting" else budget_spread
      rules.append((f"CS {method}", method, None, budget_spread))
      rules.append((f"CS {method}, optimize_at={n0}", method, n0, tuned_budget))
      rules.append((f"CS {method}, optimize_at={round(1.5 * n0)}", method, round(1.5 * n0),
                    tuned_budget))
    print(f"| +-{h} | fixed-n plan (seeds_for_halfwidth, sd {sd:.3f}) | - | {n0} | 1.00 | "
          f"0.95 nominal |")
    for label, method, tuned, budget in rules:
      # Betting costs seeds x studies x grid; cap its studies to keep the run to minutes.
      cost = budget * (sequential.DEFAULT_GRID_SIZE + 1 if method == "betting" else 1)
      r = min(reps, max(20, int(_MAX_WORK // cost)))
      x = _bernoulli(rng, p, (budget, r))
      t0 = time.time()
      if method is None:
        seq = sequential.fixed_n_sequence(x)
      else:
        seq = sequential.confidence_sequence(x, method=method, optimize_at=tuned)
      stop = sequential.first_stop(seq, halfwidth=h, batch=batch)
      hit_budget = int((stop.reason == sequential.STOP_REASONS.index("max_seeds")).sum())
      m, se = _mean_se(stop.n)
      cov = float(((stop.interval.low <= p) & (p <= stop.interval.high)).mean())
      cov_se = math.sqrt(max(cov * (1 - cov), 0.95 * 0.05) / r)
      note = f" ({hit_budget} hit the budget {budget})" if hit_budget else ""
      print(f"| +-{h} | {label}{note} | {r} | {m:.0f} +- {se:.0f} | {m / n0:.2f} | "
            f"{cov:.3f} +- {cov_se:.3f} |  <!-- {time.time() - t0:.0f} s -->")
  print()


def peeking(p, reps, rng):
  print(f"## Coverage when the rule also stops as soon as the interval excludes the truth {p:.4f}")
  print("| rule | batch | budget | studies | coverage at stop (+- SE) | mean seeds |")
  print("|---|---|---|---|---|---|")
  budget = 2048
  for h, batch in ((0.02, 8), (0.05, 32)):
    for label, method in (("naive: fixed-n normal", None), ("CS eb", "eb"),
                          ("CS betting", "betting")):
      r = reps * 5 if method != "betting" else min(reps * 5, int(_MAX_WORK // (budget * 2001)))
      x = _bernoulli(rng, p, (budget, r))
      seq = (sequential.fixed_n_sequence(x) if method is None
             else sequential.confidence_sequence(x, method=method))
      stop = sequential.first_stop(seq, halfwidth=h, null=p, batch=batch)
      cov = float(((stop.interval.low <= p) & (p <= stop.interval.high)).mean())
      print(f"| {label}, +-{h} or excludes {p:.3f} | {batch} | {budget} | {r} | {cov:.3f} +- "
            f"{math.sqrt(max(cov * (1 - cov), 0.95 * 0.05) / r):.3f} | {stop.n.mean():.0f} |")
  print()


BOUNDS_MEANS = (0.002, 0.02, 0.2, 0.5, 0.744, 0.98)


def _rates(rng, p, shape, episodes=100, concentration=4.0):
  """Per-seed success rate over `episodes` final episodes, each seed's own probability drawn
  from Beta(concentration p, concentration (1 - p)): continuous scores in [0, 1] of mean p."""
  q = rng.beta(concentration * p, concentration * (1.0 - p), shape)
  return rng.binomial(episodes, q) / episodes


def _clopper_pearson_width(p, n, level=0.95):
  """Expected width of the exact Clopper-Pearson interval over Binomial(n, p) success counts."""
  k = np.arange(n + 1)
  a = (1.0 - level) / 2.0
  low = np.where(k == 0, 0.0, scipy.stats.beta.ppf(a, np.maximum(k, 1), n - k + 1))
  high = np.where(k == n, 1.0, scipy.stats.beta.ppf(1.0 - a, k + 1, np.maximum(n - k, 1)))
  return float(np.sum(scipy.stats.binom.pmf(k, n, p) * (high - low)))


def near_bounds(reps, rng, ns=(32, 96, 400)):
  print(f"## Mean width of 95% intervals near 0 and 1, {reps} studies per row")
  print("Clopper-Pearson: the exact Bernoulli interval at the same n and mean (its expected width"
        " over the binomial counts), the reference on both kinds of scores.")
  print()
  print("| scores | mean | n | CS, bets up to 0.9 x bound | CS, flat cap 1/2 | bounded / flat |"
        " bootstrap | Clopper-Pearson | bounded / CP |")
  print("|---|---|---|---|---|---|---|---|---|")
  for label, draw in (("Bernoulli", _bernoulli), ("rate of 100 episodes", _rates)):
    for p in BOUNDS_MEANS:
      for n in ns:
        x = draw(rng, p, (n, reps))
        w = {}
        for bets in sequential.BETS:
          cs = sequential.confidence_sequence(x, bets=bets)
          w[bets] = np.asarray(cs.high[-1]) - np.asarray(cs.low[-1])
        boot = stats.mean_ci(x, method="bootstrap")
        bw, _ = _mean_se(np.asarray(boot.high) - np.asarray(boot.low))
        (mb, sb), (mf, sf) = _mean_se(w["bounded"]), _mean_se(w["flat"])
        cp = _clopper_pearson_width(p, n)
        print(f"| {label} | {p} | {n} | {mb:.4f} +- {sb:.4f} | {mf:.4f} +- {sf:.4f} | "
              f"{mb / mf:.2f} | {bw:.4f} | {cp:.4f} | {mb / cp:.2f} |", flush=True)
  print()


def coverage_near_bounds(reps, rng, budget=512, batch=8, halfwidth=0.01):
  print(f"## Coverage near 0 and 1 when the rule stops as soon as the interval excludes the truth"
        f" (or is +-{halfwidth} narrow), batches of {batch}, budget {budget}")
  print("| mean | CS | studies | coverage at stop (+- SE) | ever missed in the budget |"
        " mean seeds |")
  print("|---|---|---|---|---|---|")
  for p in (0.002, 0.02, 0.98):
    x = _bernoulli(rng, p, (budget, reps))
    for label, kw in (("betting, bounded bets", dict(bets="bounded")),
                      ("betting, flat cap 1/2", dict(bets="flat")), ("EB", dict(method="eb"))):
      cs = sequential.confidence_sequence(x, **kw)
      stop = sequential.first_stop(cs, halfwidth=halfwidth, null=p, batch=batch)
      cov = float(((stop.interval.low <= p) & (p <= stop.interval.high)).mean())
      missed = float(((np.asarray(cs.low) > p) | (np.asarray(cs.high) < p)).any(axis=0).mean())
      se = math.sqrt(max(cov * (1 - cov), 0.95 * 0.05) / reps)
      print(f"| {p} | {label} | {reps} | {cov:.3f} +- {se:.3f} | {missed:.3f} | "
            f"{stop.n.mean():.0f} |", flush=True)
  print()


def _twin_runs(num_seeds: int):
  """`{label: (y [seeds], c [seeds])}`: raw success over all episodes and its control variate
  of three kinds of runs on 4x4."""
  import jax

  from lakejax import agents

  env = lakejax.make("FrozenLake-v1")
  optimum = lakejax.optimal_success(env)
  v_star = float(optimum.success)
  eps = agents.fixed_policy(0.9 * jax.nn.one_hot(optimum.policy[0], 4) + 0.1 / 4)
  runs = {"epsilon-greedy 0.1 (fixed), 10 episodes": (eps, 10, 10),
          "MCTS with Policy, 16 simulations, 10 episodes": (
              agents.mcts_with_policy(num_simulations=16), 10, 10),
          "Q-learning, 500 episodes": (agents.q_learning(num_episodes=500), 500, 50)}
  keys = jax.random.split(jax.random.PRNGKey(11), num_seeds)
  out = {}
  for label, (agent, episodes, log_every) in runs.items():
    t0 = time.time()
    r = lakejax.train(agent, env, keys, episodes, log_every=log_every)
    y = np.asarray(r.success, np.float64).mean(1)
    out[label] = (y, stats.control_variate(y, np.asarray(r.decision_gap).mean(1), v_star))
    print(f"<!-- {label}: {num_seeds} seeds in {time.time() - t0:.0f} s -->", flush=True)
  return out


def twins(reps, rng, num_seeds, budget=512, batch=16):
  print(f"## Control-variate twins of real runs: the asymptotic sequence at the stopping time, "
        f"{reps} studies resampled from {num_seeds} seeds, batches of {batch}, budget {budget}")
  print("| run | variance ratio (fitted beta) | studies | ever missed at a look | coverage at "
        "stop (stops on excluding the truth) | width at 256, twin CLT | width at 256, raw "
        "betting | ratio |")
  print("|---|---|---|---|---|---|---|---|")
  for label, (y, c) in _twin_runs(num_seeds).items():
    ratio = stats.variance_ratio(y, stats.twin(y, c))
    # The resampled population's own truth: its mean success, which every twin of it has as its
    # mean only once its control variate is centred (c has mean 0 in expectation, not exactly
    # over a finite set of seeds; left as it is, the twins' truth would be off by mean(c)).
    c = c - c.mean()
    truth = float(y.mean())
    idx = rng.integers(0, y.shape[0], (budget, reps))
    scores = np.stack([stats.predictable_twin(y[idx[:, r]], c[idx[:, r]],
                                              [batch] * (budget // batch))[0]
                       for r in range(reps)], axis=1)
    cs = sequential.confidence_sequence(scores, method="clt")
    looks = np.arange(batch - 1, budget, batch)
    low, high = np.asarray(cs.low), np.asarray(cs.high)
    missed = float(((low[looks] > truth) | (high[looks] < truth)).any(axis=0).mean())
    stop = sequential.first_stop(cs, null=truth, batch=batch)
    cov = float(((stop.interval.low <= truth) & (truth <= stop.interval.high)).mean())
    raw = sequential.confidence_sequence(y[idx[:256]], grid_size=500)
    w_twin, _ = _mean_se(high[255] - low[255])
    w_raw, _ = _mean_se(np.asarray(raw.high[-1]) - np.asarray(raw.low[-1]))
    ratio_text = "inf" if ratio is None else f"{ratio:.2f}"
    print(f"| {label} | {ratio_text} | {reps} | {missed:.3f} | {cov:.3f} | {w_twin:.4f} | "
          f"{w_raw:.4f} | {w_raw / w_twin:.2f} |", flush=True)
  print()


PARTS = ("all", "fixed_n", "stopping", "peeking", "bounds", "twins")


def main(argv=None):
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("--reps", type=int, default=400, help="simulated studies per row")
  parser.add_argument("--seed", type=int, default=0)
  parser.add_argument("--part", choices=PARTS, default="all",
                      help="run one part (bounds: part 4, with reps capped at 200)")
  parser.add_argument("--twin-seeds", type=int, default=1024,
                      help="seeds of each real run that part 5's studies resample")
  args = parser.parse_args(argv)
  lakejax.use_cpu_devices(1)
  p = float(lakejax.optimal_success(lakejax.make("FrozenLake-v1")).success)
  rng = np.random.default_rng(args.seed)
  if args.part in ("all", "fixed_n"):
    widths(p, args.reps, rng)
  if args.part in ("all", "stopping"):
    seeds_to_stop(p, args.reps, rng)
  if args.part in ("all", "peeking"):
    peeking(p, args.reps, rng)
  if args.part in ("all", "bounds"):
    t0 = time.time()
    near_bounds(min(args.reps, 200), rng)
    coverage_near_bounds(min(args.reps, 200) * 2, rng)
    print(f"<!-- part 4: {time.time() - t0:.0f} s -->")
  if args.part in ("all", "twins"):
    t0 = time.time()
    twins(args.reps, rng, args.twin_seeds)
    print(f"<!-- part 5: {time.time() - t0:.0f} s -->")


if __name__ == "__main__":
  main()
