"""Statistics, tables and figures from the CSVs that `avp run-trials` writes.

Everything here reads CSV (and, if present, the resolved config YAML next to a results file); it knows
nothing of the filter's internals: imports `io`, `config` (overrides of a sweep point) and `run` (the records
schema) only. The functions are pure apart from the loaders and the writers:

    paths = [Path("results/octagon.csv")]
    df = load_results(paths)
    guess = constant_guess(df, load_configs(paths))
    print(render(report_tables(df, guess=guess), notes={"table1": guess.notes}))

A *method* is the triple (estimator, strategy, planner); a *group* is (config, method, threshold).

| module | holds |
|---|---|
| `load` | reading the results CSVs, checked against the schema (and bounds) of `avp_cli.run.records` |
| `steps` | reading a steps CSV and checking that it belongs to the results |
| `stats` | confidence intervals, the Wilcoxon test, Table I, accuracy and paired tables |
| `baseline` | the constant guess: the error of always answering the prior mean |
| `render` | markdown (one column spec per table), CSV and JSON; writing the table files |
| `trial` | one trial of a steps file and the marginals of its posteriors |
| `figures` | the PNG figures |
| `sweep` | the figure of a sweep (means with CI against each swept value) |
| `trends` | the figures of views and errors against the threshold, for results with many thresholds |

The rows of a sweep (`avp sweep`: a column per swept key before `config`) are grouped by point: `config`
names the point, `base_config` the config, and the sweep table (`sweep_table`) and figure come first.
"""

from avp_cli.report.baseline import GUESS_COLUMNS, ConstantGuess, constant_guess, guess_errors, prior_guess
from avp_cli.report.figures import (
    FIGURE_FILES,
    TRIAL_FIGURE_FILES,
    figure_errors,
    figure_posteriors,
    figure_viewpoints,
    figure_views,
    write_figures,
)
from avp_cli.report.load import (
    BASE,
    GROUP,
    METHOD,
    RANDOM,
    config_path,
    load_configs,
    load_results,
    method_label,
    point_configs,
    swept_keys,
)
from avp_cli.report.render import (
    COLUMNS,
    TABLE_FILES,
    TITLES,
    markdown_rows,
    markdown_table,
    merged_table,
    render,
    write_tables,
)
from avp_cli.report.stats import (
    FLIP_DEG,
    PAPER_TABLE1,
    accuracy_table,
    iter_groups,
    mean_ci,
    paired_comparison,
    report_tables,
    sweep_table,
    table1,
    wilcoxon_p,
    wrapped_deg,
)
from avp_cli.report.steps import load_steps
from avp_cli.report.sweep import figure_sweep
from avp_cli.report.trial import TrialSteps, angular_marginal, select_trial, xy_marginal
from avp_cli.run.records import OPTIONAL_DEFAULTS, RESULTS_COLUMNS, STEPS_COLUMNS

__all__ = [
    "BASE",
    "COLUMNS",
    "FIGURE_FILES",
    "FLIP_DEG",
    "GROUP",
    "GUESS_COLUMNS",
    "METHOD",
    "OPTIONAL_DEFAULTS",
    "PAPER_TABLE1",
    "RANDOM",
    "RESULTS_COLUMNS",
    "STEPS_COLUMNS",
    "TABLE_FILES",
    "TITLES",
    "TRIAL_FIGURE_FILES",
    "ConstantGuess",
    "TrialSteps",
    "accuracy_table",
    "angular_marginal",
    "config_path",
    "constant_guess",
    "figure_errors",
    "figure_posteriors",
    "figure_sweep",
    "figure_viewpoints",
    "figure_views",
    "guess_errors",
    "iter_groups",
    "load_configs",
    "load_results",
    "load_steps",
    "markdown_rows",
    "markdown_table",
    "mean_ci",
    "merged_table",
    "method_label",
    "paired_comparison",
    "point_configs",
    "prior_guess",
    "render",
    "report_tables",
    "select_trial",
    "sweep_table",
    "swept_keys",
    "table1",
    "wilcoxon_p",
    "wrapped_deg",
    "write_figures",
    "write_tables",
    "xy_marginal",
]
