"""Statistics over seeds and over maps: confidence intervals, rliable's aggregates, curves.

* `lakejax.stats.intervals`: `Interval` (the one interval schema) and intervals over seeds:
  means, IQM, medians, differences, probability of improvement, effect size, exact binomial.
* `lakejax.stats.aggregates`: scores over many maps, rliable-style (normalised scores,
  performance profiles, IQM / mean / median / optimality gap, probability of improvement).
* `lakejax.stats.curves`: learning curves (smoothing, tails, episodes to a threshold,
  cumulative regret, the modal greedy policy).
* `lakejax.stats.sequential`: seeds sized by the question: confidence sequences valid at a
  data-dependent stopping time, and the stopping rules of a study that adds seeds in batches.
* `lakejax.stats.twins`: control-variate twins of success scores from the exact decision gaps
  of a known model (`control_variate`, `fitted_beta`, `predictable_twin`, `variance_ratio`).
* `lakejax.stats.planning`: the seeds a half-width or a difference needs, from a pilot
  (`seeds_for_halfwidth`, `seeds_for_difference`).

Every public name is re-exported here: `from lakejax import stats; stats.mean_ci(...)`.
"""

from lakejax.stats.aggregates import RESAMPLE
from lakejax.stats.aggregates import ScoreAggregates
from lakejax.stats.aggregates import aggregate_probability_of_improvement
from lakejax.stats.aggregates import aggregate_scores
from lakejax.stats.aggregates import normalized_scores
from lakejax.stats.aggregates import optimality_gap
from lakejax.stats.aggregates import performance_profile
from lakejax.stats.curves import ThresholdResult
from lakejax.stats.curves import cumulative_regret
from lakejax.stats.curves import episodes_to_threshold
from lakejax.stats.curves import modal_policy
from lakejax.stats.curves import smooth
from lakejax.stats.curves import tail_mean
from lakejax.stats.intervals import DEFAULT_NUM_RESAMPLES
from lakejax.stats.intervals import DEFAULT_SEED
from lakejax.stats.intervals import METHODS
from lakejax.stats.intervals import Interval
from lakejax.stats.intervals import binomial_ci
from lakejax.stats.intervals import bootstrap_ci
from lakejax.stats.intervals import cohens_d
from lakejax.stats.intervals import difference_ci
from lakejax.stats.intervals import format_difference
from lakejax.stats.intervals import format_interval
from lakejax.stats.intervals import iqm
from lakejax.stats.intervals import iqm_ci
from lakejax.stats.intervals import mean_ci
from lakejax.stats.intervals import median_ci
from lakejax.stats.intervals import probability_of_improvement
from lakejax.stats.planning import seeds_for_difference
from lakejax.stats.planning import seeds_for_halfwidth
from lakejax.stats.sequential import BET_BOUND_FRACTION
from lakejax.stats.sequential import BET_TRUNCATION
from lakejax.stats.sequential import BETS
from lakejax.stats.sequential import BOUNDED_METHODS
from lakejax.stats.sequential import CLT_OPTIMIZE_AT
from lakejax.stats.sequential import DEFAULT_GRID_SIZE
from lakejax.stats.sequential import SEQUENCE_METHODS
from lakejax.stats.sequential import STOP_REASONS
from lakejax.stats.sequential import Decision
from lakejax.stats.sequential import StopResult
from lakejax.stats.sequential import clt_margin
from lakejax.stats.sequential import confidence_sequence
from lakejax.stats.sequential import difference_sequence
from lakejax.stats.sequential import first_stop
from lakejax.stats.sequential import fixed_n_sequence
from lakejax.stats.sequential import stop_when
from lakejax.stats.sequential import stop_when_difference
from lakejax.stats.twins import control_variate
from lakejax.stats.twins import fitted_beta
from lakejax.stats.twins import gap_score
from lakejax.stats.twins import predictable_twin
from lakejax.stats.twins import twin
from lakejax.stats.twins import variance_ratio

__all__ = (
    "BETS",
    "BET_BOUND_FRACTION",
    "BET_TRUNCATION",
    "BOUNDED_METHODS",
    "CLT_OPTIMIZE_AT",
    "DEFAULT_GRID_SIZE",
    "DEFAULT_NUM_RESAMPLES",
    "DEFAULT_SEED",
    "Decision",
    "Interval",
    "METHODS",
    "RESAMPLE",
    "SEQUENCE_METHODS",
    "STOP_REASONS",
    "ScoreAggregates",
    "StopResult",
    "ThresholdResult",
    "aggregate_probability_of_improvement",
    "aggregate_scores",
    "binomial_ci",
    "bootstrap_ci",
    "clt_margin",
    "cohens_d",
    "confidence_sequence",
    "control_variate",
    "cumulative_regret",
    "difference_ci",
    "difference_sequence",
    "episodes_to_threshold",
    "first_stop",
    "fitted_beta",
    "fixed_n_sequence",
    "format_difference",
    "format_interval",
    "gap_score",
    "iqm",
    "iqm_ci",
    "mean_ci",
    "median_ci",
    "modal_policy",
    "normalized_scores",
    "optimality_gap",
    "performance_profile",
    "predictable_twin",
    "probability_of_improvement",
    "seeds_for_difference",
    "seeds_for_halfwidth",
    "smooth",
    "stop_when",
    "stop_when_difference",
    "tail_mean",
    "twin",
    "variance_ratio",
)
