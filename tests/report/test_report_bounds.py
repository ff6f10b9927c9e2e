"""`avp report` checks every cell against the bounds of the records schema (`avp_cli.run.records`): a value that
`avp run-trials` cannot have written is refused naming the file, line, column and value (exit 2, nothing
written), never averaged into a table."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import DATA
from helpers.report_data import (
    HASH,
    MAX_VIEWS,
    assert_bad_cell_refused,
    assert_refused,
    edit_cell,
    make_run,
    small_table,
)

from avp_cli import report as rep
from avp_cli.errors import UserError
from avp_cli.run import records


@pytest.mark.parametrize(
    ("column", "value", "allowed"),
    [
        ("views", "1e23", "a whole number from 1 to 1000 (views of a trial)"),
        ("views", "100000000000000000000000", "a whole number from 1 to 1000 (views of a trial)"),
        ("views", "0", "a whole number from 1 to 1000 (views of a trial)"),
        ("trial", "-1", "a whole number from 0 to 999999 (a trial index)"),
        ("trial", "9223372036854775808", "a whole number from 0 to 999999 (a trial index)"),
        ("translational_error_m", "nan", "a finite number ≥ 0 (a distance, metres)"),
        ("translational_error_m", "inf", "a finite number ≥ 0 (a distance, metres)"),
        ("translational_error_m", "-0.1", "a finite number ≥ 0 (a distance, metres)"),
        ("angular_error_deg", "1e308", "a finite number from 0 to 180 (a wrapped angle difference, degrees)"),
        ("angular_error_deg", "180.5", "a finite number from 0 to 180 (a wrapped angle difference, degrees)"),
        ("angular_error_deg", "", "a finite number from 0 to 180 (a wrapped angle difference, degrees)"),
        ("est_class_probability", "7", "a finite number from 0 to 1 (a probability)"),
        ("est_std_x", "-0.2", "a finite number ≥ 0 (a standard deviation)"),
        ("est_std_theta_deg", "-inf", "a finite number ≥ 0 (a standard deviation)"),
        ("est_x", "inf", "a finite number"),
        ("step_ms_median", "-1", "a finite number ≥ 0 (a wall time, milliseconds)"),
    ],
)
def test_cli_refuses_a_value_outside_the_schemas_bounds(tmp_path, column, value, allowed):
    results, _ = make_run(tmp_path / "run", trials=2)
    line = edit_cell(results, 3, column, value)
    expected = f"{results}: line {line}: {column}: must be {allowed}, found {value!r}"
    assert_refused(tmp_path, [str(results)], expected, (results,))


@pytest.mark.parametrize("value", ["yes", "1", "true", "TRUE", "0"])
def test_cli_refuses_a_boolean_that_avp_does_not_write(tmp_path, value):
    results, _ = make_run(tmp_path / "run", trials=2)
    line = edit_cell(results, 2, "class_correct", value)
    expected = f"{results}: line {line}: class_correct: must be True or False, found {value!r}"
    assert_refused(tmp_path, [str(results)], expected, (results,))


def test_cli_refuses_more_views_than_the_configs_max_views(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=2)
    line = edit_cell(results, 1, "views", str(MAX_VIEWS + 1))
    expected = (
        f"{results}: line {line}: views: must be a whole number from 1 to {MAX_VIEWS} (views of a trial; the "
        f"config's trials.max_views in {results}.config.yaml), found '{MAX_VIEWS + 1}'"
    )
    assert_refused(tmp_path, [str(results)], expected, (results,))


def test_max_views_is_checked_only_where_the_config_records_it(tmp_path):
    """Without the resolved config (or for another config's rows) only the schema's bound applies."""
    results, _ = make_run(tmp_path / "run", trials=2, with_config=False)
    edit_cell(results, 1, "views", str(MAX_VIEWS + 1))
    assert rep.load_results([results])["views"].max() == MAX_VIEWS + 1


def test_cli_refuses_two_config_hashes_in_one_config(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=2)
    line = edit_cell(results, 5, "config_hash", "ffffeeeeddddcccc")
    expected = (
        f"{results}: line {line}: config_hash: must be the one hash of config octagon ({HASH}, as on line 2 of "
        f"{results}), found 'ffffeeeeddddcccc'; the rows of one config must come from one run"
    )
    assert_refused(tmp_path, [str(results)], expected, (results,))


def test_two_files_of_one_config_with_two_hashes_are_refused(tmp_path):
    small_table().to_csv(tmp_path / "a.csv", index=False)
    small_table().assign(trial=lambda d: d["trial"] + 10, config_hash="1111").to_csv(tmp_path / "b.csv", index=False)
    expected = rf"b\.csv: line 2: config_hash: must be the one hash of config octagon \({HASH},"
    with pytest.raises(UserError, match=expected):
        rep.load_results([tmp_path / "a.csv", tmp_path / "b.csv"])
    small_table().assign(config="other", config_hash="1111").to_csv(tmp_path / "c.csv", index=False)
    assert len(rep.load_results([tmp_path / "a.csv", tmp_path / "c.csv"])) == 16  # another config: its own hash


def test_the_bounds_are_the_records_schemas():
    """Every numeric column of a results file has its bound in `avp_cli.run.records`, and the writer's values
    (a real row of the recorded 50-trial run) are within them."""

    recorded = DATA / "octagon_50_trials.csv"
    df = rep.load_results([recorded])
    assert len(df) == 200 and df["views"].dtype == np.int64 and df["trial"].dtype == np.int64
    for column in ("views", "trial", "angular_error_deg", "est_class_probability", "translational_error_m"):
        assert records.RESULT_BOUNDS[column].allows(df[column].to_numpy(dtype=float)).all()
    assert records.dim_bound("est_std_x").low == 0 and records.dim_bound("est_x").low == -np.inf
    b = records.RESULT_BOUNDS["views"]
    assert list(b.allows(np.array([1, 1000, 1001, 0, 1.5, np.nan, 1e23]))) == [True, True] + [False] * 5


def test_steps_cells_are_checked_too(tmp_path):
    problem = "must be a whole number from 0 to 359 (a viewpoint index)"
    assert_bad_cell_refused(tmp_path, True, 2, "viewpoint", "360", problem)
