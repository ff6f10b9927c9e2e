"""`avp report` reading its inputs: every bad file or cell is a message naming the file, line and column,
exit code 2, nothing printed on stdout and nothing written; the inputs are left as they were."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from helpers.report_data import HASH, assert_bad_cell_refused, assert_refused, digest, edit_cell, make_run, small_table
from typer.testing import CliRunner

from avp_cli import report as rep
from avp_cli.cli.main import app
from avp_cli.errors import UserError

runner = CliRunner()


# --------------------------------------------------------------------------------------------- library


def test_the_report_reads_the_writers_schema():
    from avp_cli.run import records

    assert rep.RESULTS_COLUMNS is records.RESULTS_COLUMNS and rep.STEPS_COLUMNS is records.STEPS_COLUMNS
    assert rep.OPTIONAL_DEFAULTS is records.OPTIONAL_DEFAULTS


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"results file .*nope\.csv does not exist"):
        rep.load_results([tmp_path / "nope.csv"])


def test_empty_csv_and_header_only(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(UserError, match=r"empty\.csv is empty"):
        rep.load_results([tmp_path / "empty.csv"])
    (tmp_path / "header.csv").write_text(",".join(rep.RESULTS_COLUMNS) + "\n")
    with pytest.raises(UserError, match="has a header but no rows"):
        rep.load_results([tmp_path / "header.csv"])


def test_missing_columns_are_named_exactly(tmp_path):
    df = small_table().drop(columns=["views", "angular_error_deg"])
    df.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(UserError) as err:
        rep.load_results([tmp_path / "r.csv"])
    message = str(err.value)
    assert "lacks the required columns views, angular_error_deg;" in message
    listed = message.split("required columns ")[1].split(";")[0].split(", ")
    assert listed == ["views", "angular_error_deg"]


def test_optional_method_columns_default(tmp_path):
    small_table().drop(columns=["estimator", "planner"]).to_csv(tmp_path / "r.csv", index=False)
    df = rep.load_results([tmp_path / "r.csv"])
    assert set(df["estimator"]) == {"gmm"}
    assert set(df["planner"]) == {"random", "planned"}


def _small_table_with(path: Path, row: int, column: str, value: str) -> Path:
    """`small_table` written to `path` with one cell replaced."""
    df = small_table()
    df[column] = df[column].astype(object)
    df.loc[row, column] = value
    df.to_csv(path, index=False)
    return path


def test_non_numeric_and_bad_bool(tmp_path):
    with pytest.raises(UserError, match=r"r\.csv: line 4: views: must be a number, found 'many'$"):
        rep.load_results([_small_table_with(tmp_path / "r.csv", 2, "views", "many")])
    with pytest.raises(UserError, match=r"b\.csv: line 2: class_correct: must be True or False, found 'maybe'$"):
        rep.load_results([_small_table_with(tmp_path / "b.csv", 0, "class_correct", "maybe")])


def test_line_numbers_count_physical_lines(tmp_path):
    """A quoted cell spanning two lines and a blank line shift the physical line of the rows after them."""
    df = small_table()
    df["viewpoint_sequence"] = df["viewpoint_sequence"].astype(object)
    df.loc[0, "viewpoint_sequence"] = "1-2\n3"
    df["views"] = df["views"].astype(object)
    df.loc[3, "views"] = "7.5"
    text = df.to_csv(index=False)
    lines = text.split("\n")
    (tmp_path / "r.csv").write_text("\n".join(lines[:4] + [""] + lines[4:]))
    # header 1, row 0 on lines 2–3, rows 1 and 2 on 4 and 6 (blank line 5), row 3 on line 7
    expected = r"r\.csv: line 7: views: must be a whole number from 1 to 1000 \(views of a trial\), found '7\.5'$"
    with pytest.raises(UserError, match=expected):
        rep.load_results([tmp_path / "r.csv"])


def test_duplicate_trials_across_files(tmp_path):
    small_table().to_csv(tmp_path / "a.csv", index=False)
    small_table().to_csv(tmp_path / "b.csv", index=False)
    expected = r"trial 0 of config octagon, gmm random, threshold 17.5° appears more than once"
    with pytest.raises(UserError, match=expected):
        rep.load_results([tmp_path / "a.csv", tmp_path / "b.csv"])


def test_several_files_are_grouped_by_config(tmp_path):
    small_table().to_csv(tmp_path / "a.csv", index=False)
    small_table().assign(config="two_objects").to_csv(tmp_path / "b.csv", index=False)
    df = rep.load_results([tmp_path / "a.csv", tmp_path / "b.csv"])
    t = rep.table1(df)
    assert list(t["config"]) == ["octagon", "octagon", "two_objects", "two_objects"]
    assert len(rep.paired_comparison(df)) == 2


def test_steps_of_another_config_or_other_trials(tmp_path):
    results, steps = make_run(tmp_path, trials=3)
    df = rep.load_results([results])
    s = pd.read_csv(steps, dtype={"config_hash": str})
    s.assign(config="other").to_csv(tmp_path / "s1.csv", index=False)
    expected = "steps file .*s1.csv is of config other but the results are of octagon"
    with pytest.raises(UserError, match=expected):
        rep.load_steps(tmp_path / "s1.csv", df)
    s.assign(trial=s["trial"] + 10).to_csv(tmp_path / "s2.csv", index=False)
    with pytest.raises(UserError, match=r"trial\(s\) that are not in the results, e.g. trial 10"):
        rep.load_steps(tmp_path / "s2.csv", df)
    s.drop(columns=["posterior"]).to_csv(tmp_path / "s3.csv", index=False)
    with pytest.raises(UserError, match="lacks the required column posterior;"):
        rep.load_steps(tmp_path / "s3.csv", df)


def test_steps_match_their_results_by_config_hash(tmp_path):
    results, steps = make_run(tmp_path, trials=3)
    df = rep.load_results([results])
    assert set(df["config_hash"]) == {HASH}  # read as text: the leading zeros are kept
    assert len(rep.load_steps(steps, df)) == df["views"].sum()


def test_select_trial_default_and_missing(tmp_path):
    results, steps = make_run(tmp_path, trials=3)
    df = rep.load_results([results])
    s = rep.load_steps(steps, df)
    ts = rep.select_trial(df, s)
    assert ts.key["strategy"] == "planned" and ts.key["trial"] == 0
    assert ts.key["stop_angular_std_deg"] == 17.5
    assert list(ts.steps["step"]) == list(range(1, len(ts.steps) + 1))
    assert len(ts.steps) == ts.result["views"]
    assert rep.select_trial(df, s, 2).key["trial"] == 2
    with pytest.raises(UserError, match="trial 7 is not in the steps file; it has trials 0, 1, 2"):
        rep.select_trial(df, s, 7)


# --------------------------------------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("missing", "does not exist"),
        ("empty", "is empty"),
        ("columns", "lacks the required column stopped_by;"),
        ("steps_config", "is of config other"),
        ("trial", "trial 99 is not in the steps file"),
        ("trial_without_steps", "--trial chooses the trial of Figures 4 and 5 and needs --steps"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, setup, message):
    results, steps = make_run(tmp_path / "run", trials=2)
    args = [str(results), "--steps", str(steps)]
    if setup == "missing":
        args[0] = str(tmp_path / "missing.csv")
    elif setup == "empty":
        (tmp_path / "empty.csv").write_text("")
        args[0] = str(tmp_path / "empty.csv")
    elif setup == "columns":
        pd.read_csv(results, dtype=str).drop(columns=["stopped_by"]).to_csv(results, index=False)
    elif setup == "steps_config":
        pd.read_csv(steps, dtype=str).assign(config="other").to_csv(steps, index=False)
    elif setup == "trial":
        args += ["--trial", "99"]
    elif setup == "trial_without_steps":
        args = [str(results), "--trial", "1"]
    assert_refused(tmp_path, args, message, (results, steps))


@pytest.mark.parametrize(
    "in_steps, row, column, value, problem",
    [
        (False, 3, "views", "7.5", "must be a whole number from 1 to 1000 (views of a trial)"),
        (False, 5, "trial", "x", "must be a number"),
        # a NaN threshold would otherwise be a phantom group of its own in every table
        *[
            (False, 2, "stop_angular_std_deg", v, "must be a finite number > 0 (a stop threshold, degrees)")
            for v in ["nan", "", "inf", "-17.5", "0"]
        ],
        # trial 1.5 would otherwise be read as trial 1 and reported as a duplicate of it (or counted twice)
        (False, 4, "trial", "1.5", "must be a whole number from 0 to 999999 (a trial index)"),
        (True, 1, "step", "2.5", "must be a whole number from 1 to 1000 (a step of a trial)"),
    ],
)
def test_cli_refuses_a_bad_cell_naming_file_line_and_column(tmp_path, in_steps, row, column, value, problem):
    assert_bad_cell_refused(tmp_path, in_steps, row, column, value, problem)


def test_cli_refuses_a_bad_boolean(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=2)
    line = edit_cell(results, 0, "class_correct", "")
    assert_refused(
        tmp_path, [str(results)], f"{results}: line {line}: class_correct: must be True or False, found ''", (results,)
    )


@pytest.mark.parametrize("cut", [3, 60])
def test_cli_reports_a_torn_last_line_as_torn(tmp_path, cut):
    """Cut 3 bytes (inside the last field: the field count still matches) or 60 (fewer fields)."""
    results, _ = make_run(tmp_path / "run", trials=2)
    data = results.read_bytes()
    lines = data.count(b"\n")
    results.write_bytes(data[:-cut])
    message = assert_refused(tmp_path, [str(results)], f"{results}: line {lines}: the last line is torn", (results,))
    assert "class_correct" not in message and "--resume" in message


def test_cli_reports_a_row_with_a_wrong_field_count(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=2)
    lines = results.read_text().split("\n")
    lines[3] = lines[3].rsplit(",", 2)[0]  # a middle row short of two fields
    results.write_text("\n".join(lines))
    fields = len(rep.RESULTS_COLUMNS) + 3  # with config_hash, estimator and planner
    assert_refused(
        tmp_path, [str(results)], f"{results}: line 4: has {fields - 2} fields, the header has {fields}", (results,)
    )


def test_cli_reports_undecodable_bytes(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=2)
    lines = results.read_bytes().split(b"\n")
    lines[2] = lines[2].replace(b"octagon", b"oct\xffgon", 1)
    results.write_bytes(b"\n".join(lines))
    assert_refused(tmp_path, [str(results)], f"{results}: line 3: not UTF-8 text (byte 0xff)", (results,))


def test_cli_reports_a_directory_as_results_or_steps(tmp_path):
    results, steps = make_run(tmp_path / "run", trials=2)
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    assert_refused(tmp_path, [str(folder)], f"results file {folder} is a directory, not a CSV", ())
    assert_refused(
        tmp_path, [str(results), "--steps", str(folder)], f"steps file {folder} is a directory, not a CSV", (results,)
    )


def test_cli_refuses_steps_of_another_run(tmp_path):
    """Same config name, methods and trials, but another config_hash: another config, seed or likelihood file."""
    results, steps = make_run(tmp_path / "run", trials=2)
    line = edit_cell(steps, 4, "config_hash", "ffffeeeeddddcccc")
    expected = (
        f"{steps}: line {line}: config_hash: must be that of the results of config octagon ({HASH}), found "
        "'ffffeeeeddddcccc'; these steps are from another run"
    )
    assert_refused(tmp_path, [str(results), "--steps", str(steps)], expected, (results, steps))


def test_cli_refuses_steps_of_an_older_run(tmp_path):
    results, steps = make_run(tmp_path / "run", trials=2)
    pd.read_csv(steps, dtype=str).drop(columns=["config_hash"]).to_csv(steps, index=False)
    expected = f"steps file {steps} has no config_hash column: it is from an older run of avp"
    assert_refused(tmp_path, [str(results), "--steps", str(steps)], expected, (results, steps))


def test_cli_refuses_steps_for_results_of_an_older_run(tmp_path):
    results, steps = make_run(tmp_path / "run", trials=2)
    pd.read_csv(results, dtype=str).drop(columns=["config_hash"]).to_csv(results, index=False)
    expected = f"results file {results} has no config_hash column: it is from an older run of avp"
    assert_refused(tmp_path, [str(results), "--steps", str(steps)], expected, (results, steps))
    res = runner.invoke(app, ["report", str(results)])  # without --steps an older results file is fine
    assert res.exit_code == 0 and "## Table I" in res.stdout


@pytest.mark.parametrize(("results_name", "steps_name"), [("table1.csv", "steps.csv"), ("r.csv", "paired.csv")])
def test_cli_refuses_an_out_directory_that_would_replace_an_input(tmp_path, results_name, steps_name):
    results, steps = make_run(tmp_path, trials=2)
    results = results.rename(tmp_path / results_name)
    steps = steps.rename(tmp_path / steps_name)
    before = digest(results, steps)
    res = runner.invoke(app, ["report", str(results), "--steps", str(steps), "--out", str(tmp_path)])
    assert res.exit_code == 2 and res.stdout == ""
    hit = results if results_name == "table1.csv" else steps
    assert res.stderr == (
        f"error: the file written into --out {hit} is {'a results file' if hit == results else 'the steps file'} "
        f"{hit}, an input of this command; give another file name\n"
    )
    assert digest(results, steps) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([results_name, steps_name, "results.csv.config.yaml"])


def test_cli_names_the_line_of_a_broken_posterior(tmp_path):
    results, steps = make_run(tmp_path / "run", trials=2)
    s = pd.read_csv(steps, dtype=str)
    drawn = (s["strategy"] == "planned") & (s["trial"] == "0") & (s["stop_angular_std_deg"] == "17.5")
    line = edit_cell(steps, int(s.index[drawn & (s["step"] == "2")][0]), "posterior", '[{"object": "octagon"')
    assert_refused(
        tmp_path,
        [str(results), "--steps", str(steps)],
        f"{steps}: line {line}: class_probabilities or posterior is not JSON",
        (results, steps),
    )


def test_cli_shows_a_huge_cell_shortened(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=2)
    line = edit_cell(results, 1, "views", "9" * 100 + "x" * 100_000)
    message = assert_refused(
        tmp_path, [str(results)], f"{results}: line {line}: views: must be a number, found '999", (results,)
    )
    assert len(message) < 400 and "..." in message  # elided in the middle
