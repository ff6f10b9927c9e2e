"""A results file is only ever continued by the run that wrote it: `sweep --resume` refuses a `run-trials`
file, records beside it that are not a sweep's, and rows of another config; `run-trials --resume` refuses a
sweep's; a kept row whose derived `class_correct` disagrees with its classes is refused. Each refusal: exit 2,
the exact message, every byte of the file and of the files beside it kept, nothing created.

Also: points of a sweep that share a run get the most trials any of them asks for."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
from helpers.commands import SWEEP, assert_refused
from helpers.tiny_run import rows, without_timing
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.io.outputs import sidecar_paths
from avp_cli.run import sweep as sw

cli = CliRunner()
AGAIN = "use another --out, or --force to overwrite it"


def _copy_run(tiny_reference, work: Path, name: str) -> Path:
    """The reference `run-trials` results file and the files beside it, copied to `work/name`."""
    out = work / name
    shutil.copy(tiny_reference[0], out)
    for src, dst in zip(sidecar_paths(tiny_reference[0]), sidecar_paths(out), strict=True):
        shutil.copy(src, dst)
    return out


# ------------------------------------------------------------------------------------------------ sweep --resume


def test_sweep_resume_refuses_a_run_trials_results_file(tiny_reference, tiny_dir):
    _copy_run(tiny_reference, tiny_dir, "ref.csv")
    assert_refused(
        tiny_dir,
        [*SWEEP, "--out", "ref.csv", "--resume"],
        f"cannot resume ref.csv: it is a results file of `avp run-trials`, not of a sweep; a results "
        f"file is only continued by the run that wrote it; {AGAIN}",
    )


def test_sweep_resume_refuses_the_records_of_a_run_trials_file(tiny_reference, tiny_dir):
    """The results file gone, the resolved config and provenance beside it are still a run's: kept too."""
    _copy_run(tiny_reference, tiny_dir, "ref.csv").unlink()
    assert_refused(
        tiny_dir,
        [*SWEEP, "--out", "ref.csv", "--resume"],
        "cannot resume ref.csv: the records beside it (ref.csv.config.yaml, ref.csv.provenance.json) "
        f"were written by `avp run-trials`, not by a sweep; a results file is only continued by the run "
        f"that wrote it; {AGAIN}",
    )


def test_sweep_resume_refuses_a_run_trials_steps_file(tiny_reference, tiny_dir):
    shutil.copy(tiny_reference[1], tiny_dir / "st.csv")
    assert_refused(
        tiny_dir,
        [*SWEEP, "--out", "new.csv", "--steps", "st.csv", "--resume"],
        "cannot resume st.csv: it is a steps file of `avp run-trials`, not of a sweep; a steps file is "
        "only continued by the run that wrote it; use another --steps, or --force to overwrite it",
    )


def test_a_sweep_resumes_its_own_file_and_refuses_it_once_edited(tiny_dir):
    out = tiny_dir / "sw.csv"
    assert cli.invoke(app, [*SWEEP, "--out", "sw.csv"]).exit_code == 0
    first = without_timing(out)
    res = cli.invoke(app, [*SWEEP, "--out", "sw.csv", "--resume"])
    assert res.exit_code == 0, res.output
    assert without_timing(out) == first
    theirs, text = rows(out)[0]["config_hash"], out.read_text()
    out.write_text(text.replace(theirs, "0123456789abcdef", 1))  # line 2: another config's row
    assert_refused(
        tiny_dir,
        [*SWEEP, "--out", "sw.csv", "--resume"],
        "cannot resume sw.csv: line 2: it was written with another config or likelihood file "
        f"(config_hash 0123456789abcdef, this sweep's {theirs}); {AGAIN}",
    )
    out.write_text(text)
    assert_refused(
        tiny_dir,
        [*SWEEP[:-1], "planner.revisit_penalty=0", "--out", "sw.csv", "--resume"],
        "cannot resume sw.csv: line 6: planner.revisit_penalty=1 is not a point of this sweep; resume "
        f"with the --set values of the first sweep or {AGAIN}",
    )


def test_run_trials_resume_refuses_a_sweeps_records(tiny_reference, tiny_dir):
    out = _copy_run(tiny_reference, tiny_dir, "ref.csv")
    config_yaml = sidecar_paths(out)[0]
    config_yaml.write_text("# --set planner.revisit_penalty=0,1\n" + config_yaml.read_text())
    assert_refused(
        tiny_dir,
        ["run-trials", "tiny.yaml", "--no-progress", "--workers", "1", "--out", "ref.csv", "--resume"],
        f"cannot resume ref.csv: the files beside it are a sweep's (finish it with `avp sweep … --resume`); {AGAIN}",
    )


# ------------------------------------------------------------------------------------------------ derived cells


def test_resume_refuses_a_hand_edited_class_correct(tiny_reference, tiny_dir):
    """`class_correct` is derived from true_object and est_object: flipping it in a kept row is refused, naming
    the file, the line and the column."""
    (tiny_dir / "results").mkdir()
    out = _copy_run(tiny_reference, tiny_dir, "results/tiny.csv")
    with open(out, newline="") as f:
        table = list(csv.reader(f))
    col = table[0].index
    line = 4
    row = table[line - 1]
    row[col("class_correct")] = str(row[col("class_correct")] != "True")
    with open(out, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(table)
    assert_refused(
        tiny_dir,
        ["run-trials", "tiny.yaml", "--no-progress", "--workers", "1", "--resume"],
        f"cannot resume {Path('results/tiny.csv')}: line {line}: column class_correct is "
        f"{row[col('class_correct')]} but true_object is {row[col('true_object')]!r} and est_object "
        f"{row[col('est_object')]!r}; {AGAIN}",
    )


# ------------------------------------------------------------------------------------------------ shared runs


@pytest.mark.parametrize("counts", ["3,2", "2,3"])
def test_points_sharing_a_run_get_the_most_trials_any_asks_for(tiny_dir, counts):
    """trials.count only selects rows: the points of one penalty share a run, which does 3 trials (the most
    of 2 and 3) whichever comes first, so each point gets all of its own."""
    plan = sw.plan_sweep(
        load_config("tiny.yaml"),
        [f"trials.count={counts}", "planner.revisit_penalty=0,1"],
        config_path="tiny.yaml",
        workers=1,
    )
    assert [p.selection.trials for p in plan.points] == [int(c) for c in counts.split(",") for _ in (0, 1)]
    assert len(plan.runs) == 2
    assert [r.options["trials"] for r in plan.runs] == [3, 3]
    assert [p.trials for p in plan.plans] == [3, 3]
