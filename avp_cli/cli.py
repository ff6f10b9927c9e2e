"""The `avp` command line: thin typer commands that parse, delegate and print.

Each command lives in `avp_cli/commands/<name>.py` and is registered here.
"""

import typer

from avp_cli.commands import bench, report, run_trials, train

app = typer.Typer(
    help="Active object detection experiments: train feature likelihoods, run planned and random "
    "viewpoint trials, and report the paper's Table I.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def main() -> None:
    """avp — fast parametric viewpoint estimation for active object detection."""


app.command("report")(report.report)
app.command("train-likelihoods")(train.train_likelihoods)
app.command("run-trials")(run_trials.run_trials)
app.command("bench")(bench.bench)
