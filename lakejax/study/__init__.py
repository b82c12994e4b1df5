"""Studies: arms with their budgets and tags, run, resumed and reported by one call.

A study is the methods section of an experiment. The package has one module per idea:

* `spec`: what a study is (`Budget`, `Until`, `Decide`, `Arm`, `Study`) and its checks;
* `running`: `run_study`, the output folder and its lock, seed keys, exact optima (and the
  random policy's exact regret);
* `adaptive`: `Until` arms run in batches until their answer is known, `Decide` pairs in step;
* `races`: best-arm elimination over `Race` groups of `Until` arms (the leader, the arms decided
  worse, the seeds an undecided arm would need);
* `results`: `StudyResult` (`select`, `series`, `group` by tags), `ArmResult`, `Series`, `Extra`;
* `summary`: the per-arm blocks of `summary.json`, comparisons, the best swept value, and the
  analysis pieces scripts share (`leader` against its runner-up, `threshold_episodes`,
  `cumulative_regret_curve`);
* `report`: `REPORT.md` and the formatting scripts use (`format_interval`, `format_difference`,
  `format_reached`);
* `figures`: the standard figures (`curve_figures` for any group of arms);
* `cli`: `Launch`, `cli`, `main` (a script's one-call entry).

`run_study(study, out)` writes into `out`, each file atomically:

* `summary.json`, in one schema. Every interval is `{"estimate", "low", "high", "level",
  "method", "n"}` (`method`: `"bootstrap"` percentile over seeds, `"clopper_pearson"` exact
  over the pooled episodes where every seed's success rate is 0 or 1, or `"normal"`). Keys:
  `format` (`running.SUMMARY_FORMAT`: the code that wrote it), `inputs_fingerprint` (what it was
  made from: the study, the config, the checkpoint files), `study`, `config` (the script's flags
  but where and how it ran), `versions`, `provenance` (`command`, `commit`), `arms` (name ->
  block), `comparisons`, `nothing_learned` (true when every arm's final success is below 10% of
  its exact optimum) with `nothing_learned_message` (the line the report opens with, else None),
  then the study's own analysis.
  An arm's block: `label`, `tags`, `num_seeds`, `num_episodes`, `log_every`, `wall_time_s`,
  `compile_time_s` (seconds to compile the arm's programs, as recorded in its checkpoints by the
  runs that did the work; None, "not recorded", for checkpoints that predate the record),
  `time_per_seed_s`, `optimal_success` (float64, `[maps]` for a batch of
  maps; `num_maps` then), `env_steps`, `env_steps_per_s`, `wall_us_per_env_step` (wall time per
  real env step in microseconds, all seeds, compile excluded), and either the series fields below
  (unswept) or `sweep` (`{param: [P] values}`), `values` (`[P]` series blocks) and, with a
  reference, `best` (per metric: `best`, `best_index`, `best_values`, `best_score`, `reference`,
  `reference_score`, `best_is_reference`, `difference`, `poi`, `paired_difference`). A series
  block: `num_seeds`, `num_episodes`, `final_episodes_per_seed`, the intervals `final_success`
  (last 10% of episodes), `average_reward`, `steps_per_episode`, `success_all_episodes`,
  `average_reward_all_episodes`, `steps_per_episode_all_episodes`, `greedy_success` (exact, last
  evaluation), `episodes_to_plateau` (`median` interval, `fraction_reached`, `definition`; a seed
  whose plateau is below 10% of the exact optimum never reaches it, so flat curves give `median`
  None and `fraction_reached` 0), `greedy_milestones` (`{"0.5": m, "0.9": m}`: the episodes at
  which a seed's exact greedy success first reaches 50% and 90% of its final exact greedy
  success, `m` the median over seeds as an interval plus `fraction_reached`; see `summary`),
  `env_steps`; the control-variate twins `final_success_cv` and `success_all_episodes_cv`
  (the twin's interval over seeds with `beta` fitted on them, plus `beta` and
  `variance_ratio`, the raw per-seed variance over the twin's, None where the twin's is 0;
  `lakejax.stats.twins`); with regret `cumulative_regret`, `final_regret`,
  `final_realized_regret`; for a planner `model_steps`, `model_steps_per_env_step`;
  `above_optimum` (a note or None). A comparison: `x`, `y`, and per metric (`final_success`,
  `greedy_success`, `final_success_cv`) `difference` (x - y) and `poi` (P(X > Y), ties half),
  intervals without `n`. An arm with an `Until` budget also has
  `stopping`: `rule`, `reason` (`target_met`, `decided`, `max_seeds`), `num_seeds`, `batches`,
  `halfwidth_reached`, `confidence_sequence` (valid at the stopping time; asymptotically, for a
  twin metric), `fixed_n_interval`
  (the bootstrap, for reference), `seeds_not_run`, `time_saved_s_estimate`; a study with
  `decide` has `decisions` (`x`, `y`, `metric`, `reason`, `num_seeds`, `difference_sequence`,
  `bootstrap_difference`); a study with `races` has `races` (`races.summary`: `leader`,
  `not_decided_worse`, per arm `status`, `leader_minus_arm`, `seeds_needed`).
* `curves.npz`: every arm's `<arm>/<field>` arrays (`[seeds, windows]`, `[seeds, evals]`); the
  exact regret is measured from the arm's `optimal_success` (rounded once to float32).
* the figures (PNG and PDF) and `REPORT.md`.

Interrupting is safe at any point: a rerun of the same study finishes what was left, its curves
bit for bit those of an uninterrupted run, and each arm's wall time is the total over every
process that worked on it (compile time: that of the runs that compiled). A resumed run says
once per arm what it found on disk. A finished study reruns in seconds and writes nothing; a
summary written by other code, or over other checkpoints, is rebuilt from them without running
a seed again. An arm
whose definition changed is refused with the checkpoint's name. One study runs per output
folder at a time (a lock that dies with its process, even under `kill -9`). With several
processes (`jax.distributed`), every process runs the arms and process 0 alone writes.
"""

from lakejax.study.cli import Launch
from lakejax.study.cli import cli
from lakejax.study.cli import launch_config
from lakejax.study.cli import main
from lakejax.study.cli import start_distributed
from lakejax.study.figures import band
from lakejax.study.figures import compute_x
from lakejax.study.figures import curve_figures
from lakejax.study.figures import curve_xscale
from lakejax.study.figures import standard_figures
from lakejax.study.report import build_report
from lakejax.study.report import format_difference
from lakejax.study.report import format_interval
from lakejax.study.report import format_reached
from lakejax.study.report import pivot
from lakejax.study.report import table
from lakejax.study.results import ArmResult
from lakejax.study.results import Extra
from lakejax.study.results import Series
from lakejax.study.results import StudyResult
from lakejax.study.running import CURVE_FIELDS
from lakejax.study.running import arm_keys
from lakejax.study.running import check_out
from lakejax.study.running import exact_optimum
from lakejax.study.running import folder_lock
from lakejax.study.running import random_policy_regret
from lakejax.study.running import run_study
from lakejax.study.running import save_curves
from lakejax.study.running import write_json
from lakejax.study.spec import ENV_IDS
from lakejax.study.spec import FIGURES
from lakejax.study.spec import FINAL_FRACTION
from lakejax.study.spec import Arm
from lakejax.study.spec import Budget
from lakejax.study.spec import Decide
from lakejax.study.spec import Race
from lakejax.study.spec import Study
from lakejax.study.spec import Until
from lakejax.study.spec import check_study
from lakejax.study.spec import sweep_size
from lakejax.study.spec import value_label
from lakejax.study.summary import Leader
from lakejax.study.summary import above_optimum_note
from lakejax.study.summary import best_value
from lakejax.study.summary import compare
from lakejax.study.summary import comparisons
from lakejax.study.summary import cumulative_regret_curve
from lakejax.study.summary import final_scores
from lakejax.study.summary import interval
from lakejax.study.summary import leader
from lakejax.study.summary import plateau_episodes
from lakejax.study.summary import provenance
from lakejax.study.summary import rate_interval
from lakejax.study.summary import series_block
from lakejax.study.summary import summarise_arm
from lakejax.study.summary import threshold_episodes
from lakejax.study.summary import versions

__all__ = (
    "Arm",
    "ArmResult",
    "Budget",
    "Decide",
    "CURVE_FIELDS",
    "ENV_IDS",
    "Extra",
    "FIGURES",
    "FINAL_FRACTION",
    "Launch",
    "Leader",
    "Race",
    "Series",
    "Study",
    "StudyResult",
    "Until",
    "above_optimum_note",
    "arm_keys",
    "best_value",
    "band",
    "build_report",
    "check_out",
    "check_study",
    "cli",
    "compare",
    "comparisons",
    "compute_x",
    "cumulative_regret_curve",
    "curve_figures",
    "curve_xscale",
    "exact_optimum",
    "final_scores",
    "folder_lock",
    "format_difference",
    "format_interval",
    "format_reached",
    "interval",
    "launch_config",
    "leader",
    "main",
    "pivot",
    "plateau_episodes",
    "provenance",
    "random_policy_regret",
    "rate_interval",
    "run_study",
    "save_curves",
    "series_block",
    "standard_figures",
    "start_distributed",
    "summarise_arm",
    "sweep_size",
    "table",
    "threshold_episodes",
    "value_label",
    "versions",
    "write_json",
)
