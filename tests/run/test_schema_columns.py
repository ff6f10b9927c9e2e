"""The one column schema of `avp_cli.run.records`: the writer's cells have the types it states, and the resume
scan, the report loader and the zoo read the files by it; the studies' statistics are those of `report.stats`."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from helpers.report_data import small_table

from avp_cli.config.load import load_config
from avp_cli.errors import UserError
from avp_cli.report import load, stats
from avp_cli.run import records, resume
from avp_cli.run.records import SCHEMA, Outcome, StepRecord, column
from avp_cli.studies import compare, zoo

PYTHON_TYPES = {"int": int, "float": float, "bool": bool, "text": str, "json": str, "viewpoints": str}


def _outcome(cfg) -> Outcome:
    pose = np.array([0.1, -0.2, 3.0])
    detected = np.arange(len(cfg.feature_names)) % 2 == 0
    step = StepRecord(
        step=1,
        viewpoint=7,
        viewpoint_pose=np.array([1.0, 0.5, 0.2]),
        detected=detected,
        class_probabilities=np.array([1.0]),
        mean=pose,
        std=np.array([0.1, 0.1, 0.2]),
        entropy=-1.5,
        posterior=[(np.ones(1), pose[None], np.eye(3)[None])],
        seconds=0.002,
    )
    return Outcome(
        trial=3,
        estimator="gmm",
        strategy="planned",
        planner="merged_upper_bound",
        threshold_deg=17.5,
        true_object=0,
        true_pose=pose,
        est_object=0,
        est_class_probability=0.9,
        est_pose=pose + 0.05,
        est_std=np.array([0.2, 0.2, 0.3]),
        sequence=(7,),
        stopped_by="threshold",
        step_seconds=np.array([0.002]),
        steps=(step,),
        path_length_m=1.25,
    )


def test_every_column_of_both_files_has_its_kind_and_the_writers_cells_are_of_it():
    cfg = load_config("configs/octagon.yaml")
    result, steps = records.rows(cfg, _outcome(cfg), "abc")
    for row in (result, *steps):
        for name, value in row.items():
            col = column(name)
            assert col.kind in records.KINDS
            assert type(value) is PYTHON_TYPES[col.kind] or (col.kind == "float" and type(value) is int), name
            if col.kind in records.NUMBER_KINDS:
                assert col.bound is not None and col.bound.whole == (col.kind == "int")
                assert col.bound.allows(np.array([value])).all(), name
            if col.kind == "json":
                assert value[0] + value[-1] == col.brackets
    dims = {c for c in [*records.result_columns(cfg), *records.step_columns(cfg)] if c not in SCHEMA}
    assert dims == {f"{p}_{d}" for p in ("true", "est", "est_std", "mean", "std") for d in ("x", "y", "theta_deg")}
    assert set(SCHEMA) == {*records.result_columns(cfg), *records.step_columns(cfg)} - dims


def test_the_report_and_resume_read_the_same_kinds():
    """Text for the report is text for resume; the report's numbers are the ones resume parses as numbers."""
    for name in [*records.RESULTS_COLUMNS, *records.STEPS_COLUMNS, "config_hash", "estimator", "planner"]:
        parsed = resume.cell_parser(name)
        numeric = name in load.NUMERIC_RESULTS or name in load.NUMERIC_STEPS
        assert (parsed is str) == (column(name).kind == "text"), name
        assert numeric == (column(name).kind in records.NUMBER_KINDS), name
    assert load.cell_dtypes(["class_correct", "views", "config_hash", "est_x"]) == {
        "class_correct": str,
        "config_hash": str,
    }


def _zoo_file(tmp_path, **changes):
    path = tmp_path / "zoo_x.base.csv"
    small_table().assign(config="zoo_x.base", config_hash="0042424242424242", **changes).to_csv(path, index=False)
    return path


def test_the_zoo_reads_text_as_text_and_refuses_a_boolean_that_avp_did_not_write(tmp_path):
    df = zoo.load_zoo([_zoo_file(tmp_path)])
    assert set(df["config_hash"]) == {"0042424242424242"} and df["class_correct"].dtype == bool
    bad = small_table().assign(config="zoo_x.base")
    bad["class_correct"] = bad["class_correct"].astype(object)
    bad.loc[2, "class_correct"] = "yes"
    bad.to_csv(tmp_path / "bad.csv", index=False)
    with pytest.raises(UserError) as err:
        zoo.load_zoo([tmp_path / "bad.csv"])
    assert str(err.value) == f"{tmp_path / 'bad.csv'}: line 4: class_correct: must be True or False, found 'yes'"


def test_the_zoo_guess_is_the_resolved_configs_prior_mean(tmp_path):
    """With a resolved config beside the file the guess is its prior mean (the report's baseline), not the
    zoo's default (0, 0, 180°)."""
    path = _zoo_file(tmp_path, true_x=0.5, true_y=0.0, true_theta_deg=90.0)
    cfg = {
        "name": "zoo_x.base",
        "state": {"dims": [{"name": "x"}, {"name": "y"}, {"name": "theta", "kind": "angular"}]},
        "prior": {"mean": {"x": 0.5, "y": 0.0, "theta": 100.0}},
        "filter": {},
        "planner": {},
    }
    load.config_path(path).write_text(__import__("yaml").safe_dump(cfg))
    df = zoo.load_zoo([path])
    assert df.attrs["guess_notes"] == ()
    np.testing.assert_array_equal(df["guess_translational_error_m"], 0.0)
    np.testing.assert_allclose(df["guess_angular_error_deg"], 10.0)
    load.config_path(path).unlink()
    df = zoo.load_zoo([path])  # no resolved config: the zoo's prior mean, and a note saying so
    np.testing.assert_allclose(df["guess_translational_error_m"], 0.5)
    np.testing.assert_allclose(df["guess_angular_error_deg"], 90.0)
    assert df.attrs["guess_notes"] == (
        "no resolved config with a prior beside the results of config zoo_x.base: "
        "its constant guess is the zoo's prior mean (x = 0, y = 0, theta = 180°)",
    )


def test_the_studies_use_the_reports_statistics():
    assert zoo.ratio_ci is stats.ratio_ci and compare.worse_p is stats.wilcoxon_greater_p
    assert zoo.FLIP_DEG is stats.FLIP_DEG
    g = pd.DataFrame(
        {
            "true_x": [0.0, 0.0],
            "est_x": [0.3, 0.5],
            "est_std_x": [0.2, 0.2],
            "true_y": 0.0,
            "est_y": 0.0,
            "est_std_y": 1.0,
            "true_theta_deg": [359.0, 10.0],
            "est_theta_deg": [1.0, 50.0],
            "est_std_theta_deg": [1.0, 1.0],
        }
    )
    x, y, t = stats.within_2sigma(g)  # 359° vs 1°: 2° apart, within 2 × 1°
    assert list(x) == [True, False] and list(y) == [True, True] and list(t) == [True, False]
