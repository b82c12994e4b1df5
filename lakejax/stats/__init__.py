"""Statistics over seeds and over maps: confidence intervals, rliable's aggregates, curves.

* `lakejax.stats.intervals`: `Interval` (the one interval schema) and intervals over seeds:
  means, IQM, medians, differences, probability of improvement, effect size, exact binomial.
* `lakejax.stats.aggregates`: scores over many maps, rliable-style (normalised scores,
  performance profiles, IQM / mean / median / optimality gap, probability of improvement).
* `lakejax.stats.curves`: learning curves (smoothing, tails, episodes to a threshold,
  cumulative regret, the modal greedy policy).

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

__all__ = (
    "DEFAULT_NUM_RESAMPLES",
    "DEFAULT_SEED",
    "Interval",
    "METHODS",
    "RESAMPLE",
    "ScoreAggregates",
    "ThresholdResult",
    "aggregate_probability_of_improvement",
    "aggregate_scores",
    "binomial_ci",
    "bootstrap_ci",
    "cohens_d",
    "cumulative_regret",
    "difference_ci",
    "episodes_to_threshold",
    "format_difference",
    "format_interval",
    "iqm",
    "iqm_ci",
    "mean_ci",
    "median_ci",
    "modal_policy",
    "normalized_scores",
    "optimality_gap",
    "performance_profile",
    "probability_of_improvement",
    "smooth",
    "tail_mean",
)
