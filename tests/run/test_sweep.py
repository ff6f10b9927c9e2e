"""`avp sweep`, `avp_cli.run.sweep` and `avp_cli.config.overrides`: --set parsing, bad --set (exact messages, exit 2,
nothing written), the rows of each point equal to its own `avp run-trials`, likelihoods tiny_trained only for a
changed training key, resume of the whole sweep, and the sweep's report."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pandas as pd
import pytest
import yaml
from helpers.commands import interrupt_at
from helpers.tiny_run import digest, listing, rows, tree_digests, without_timing
from typer.testing import CliRunner

from avp_cli import report as rep
from avp_cli.cli.main import app
from avp_cli.config import overrides as ov
from avp_cli.config.load import load_config
from avp_cli.errors import UserError
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.run import sweep as sw
from avp_cli.run.records import TIMING_COLUMNS

cli = CliRunner()


def sweep(*args: str):
    return cli.invoke(app, ["sweep", "tiny.yaml", "--no-progress", *args])


@pytest.fixture
def base(tiny_trained) -> dict:
    return load_config(tiny_trained[0]).model_dump(mode="json")


# ---------------------------------------------------------------------------------------------- --set parsing


def test_values_split_at_top_level_commas_and_read_as_numbers_booleans_lists_names():
    parts = ov.split_values("0,0.5,1e3,true,[1.0, 1.5],{x: 0, y: 1},planned,'a,b'")
    assert parts == ["0", "0.5", "1e3", "true", "[1.0, 1.5]", "{x: 0, y: 1}", "planned", "'a,b'"]
    values = [ov.parse_value(p) for p in parts]
    assert values == [0, 0.5, 1000.0, True, [1.0, 1.5], {"x": 0, "y": 1}, "planned", "a,b"]
    assert [type(v) for v in values[:4]] == [int, float, float, bool]
    with pytest.raises(ValueError, match="unclosed"):
        ov.split_values("[1,2")
    with pytest.raises(ValueError, match="empty"):
        ov.parse_value("  ")


def test_key_paths_into_lists_and_mappings(base):
    assert ov.parse_key("sensors[0].detection_probability") == ("sensors", 0, "detection_probability")
    assert ov.parse_key("sensors.0.detection_probability") == ("sensors", 0, "detection_probability")
    assert ov.parse_key("objects[1].faces.3") == ("objects", 1, "faces", 3)
    for bad in ("planner..criterion", "planner.", "a b", "x[y]"):
        with pytest.raises(ValueError, match="not a key path"):
            ov.parse_key(bad)
    s = ov.parse_set("sensors.1.detection_probability=0.7,0.8", base)
    assert (s.key, s.path, s.values, s.is_list) == (
        "sensors[1].detection_probability",
        ("sensors", 1, "detection_probability"),
        (0.7, 0.8),
        False,
    )
    faces = ov.parse_set("objects[0].faces.3=[green],[red, point]", base)
    assert faces.key == "objects[0].faces.3" and faces.path == ("objects", 0, "faces", "3")
    assert faces.values == (["green"], ["red", "point"]) and faces.is_list


def test_a_scalar_for_a_list_key_is_a_one_element_list(base, tiny_trained):
    settings = ov.parse_sets(["trials.strategies=random,planned", "planner.revisit_penalty=0,2.5"], base)
    assert settings[0].is_list and not settings[1].is_list
    cfg = sw.validate_point(base, settings, ("planned", 2.5), str(tiny_trained[0]))
    assert cfg.trials.strategies == ["planned"] and cfg.planner.revisit_penalty == 2.5
    cfg = sw.validate_point(base, settings, ("random", 0), str(tiny_trained[0]))
    assert cfg.trials.strategies == ["random"] and cfg.planner.revisit_penalty == 0.0
    assert settings[1].column(0) == "0" and settings[1].column(2.5) == "2.5" and settings[0].column("x") == "x"


def test_points_are_the_cartesian_product_and_row_keys_share_runs(tiny_dir):
    sets = [
        "planner.revisit_penalty=0,1,2",
        "trials.stop.angular_std_deg=17.5,27.5",
        "trials.strategies=random,planned",
    ]
    plan = sw.plan_sweep(load_config("tiny.yaml"), sets, config_path="tiny.yaml", trials=2)
    assert [p.values for p in plan.points][:5] == [
        (0, 17.5, "random"),
        (0, 17.5, "planned"),
        (0, 27.5, "random"),
        (0, 27.5, "planned"),
        (1, 17.5, "random"),
    ]
    assert len(plan.points) == 12
    assert len(plan.runs) == 3  # one per penalty: thresholds and strategies only select rows
    assert all(
        r.options["thresholds"] == [17.5, 27.5] and r.options["strategies"] == ["random", "planned"] for r in plan.runs
    )
    assert [r.points for r in plan.runs] == [tuple(range(4 * k, 4 * k + 4)) for k in range(3)]
    assert plan.columns[:4] == ("planner.revisit_penalty", "trials.stop.angular_std_deg", "trials.strategies", "config")
    assert listing(tiny_dir) == {"tiny.yaml", "data", "data/likelihoods", "data/likelihoods/tiny.npz"}


# ---------------------------------------------------------------------------------------------- bad --set


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--set", "planr.revisit_penalty=1"],
            "--set planr.revisit_penalty=1: unknown key 'planr' in the config (allowed: config_version, name, "
            "seed, state, "
            "sensors, camera, viewpoints, objects, likelihood, prior, filter, planner, trials, estimator)",
        ),
        (
            ["--set", "planner.revisit_penalty=0,-1"],
            "--set planner.revisit_penalty=0,-1: planner.revisit_penalty: Input should be greater than or equal to 0 "
            "(got -1)",
        ),
        (
            ["--set", "planner.revisit_penalty=0", "--set", "planner.revisit_penalty=true"],
            "--set planner.revisit_penalty=true: planner.revisit_penalty is already set by --set "
            "planner.revisit_penalty=0",
        ),
        (
            ["--set", "planner.revisit_penalty=yes"],
            "--set planner.revisit_penalty=yes: planner.revisit_penalty: a number is required, not true/false "
            "(got True)",
        ),
        (
            ["--set", "sensors[2].detection_probability=0.5"],
            "--set sensors[2].detection_probability=0.5: sensors has 2 entries (indices 0 to 1), not [2]",
        ),
        (
            ["--set", "sensors.detection_probability=0.5"],
            "--set sensors.detection_probability=0.5: sensors is a list: give an entry as sensors[i]",
        ),
        (["--set", "seed.x=1"], "--set seed.x=1: seed is 2008, not a mapping or a list"),
        (
            ["--set", "planner.revisit_penalty"],
            "--set planner.revisit_penalty: give KEY=VALUE[,VALUE…], e.g. planner.revisit_penalty=0,0.5,1",
        ),
        (
            ["--set", "planner.revisit_penalty=1,1.0"],
            "--set planner.revisit_penalty=1,1.0: the value 1.0 is given twice",
        ),
        (
            ["--set", "trials.strategies=random,plan"],
            "--set trials.strategies=random,plan: trials.strategies[0]: 'plan' is not allowed; input should be "
            "'random', 'planned' or 'oracle'",
        ),
        (
            ["--set", "trials.stop.angular_std_deg=10,20", "--threshold", "5"],
            "--set trials.stop.angular_std_deg=10,20 and --threshold both choose trials.stop.angular_std_deg; "
            "give one of "
            "them",
        ),
        (
            ["--set", "estimator.count=100,200", "--particles", "300"],
            "--set estimator.count=100,200 and --particles both choose estimator.count; give one of them",
        ),
        (
            ["--set", "sensors[0].detection_probability=0.5,1.5"],
            "--set sensors[0].detection_probability=0.5,1.5: sensors[0].detection_probability: Input should be "
            "less than "
            "or equal to 1 (got 1.5)",
        ),
        (
            ["--set", "objects[0].prism.sides=3"],
            "tiny.yaml with --set objects[0].prism.sides=3: objects[0].faces.3: face index 3 is out of range for "
            "a prism "
            "with 3 sides (allowed 0..2)",
        ),
    ],
)
def test_bad_set_exits_2_names_it_and_writes_nothing(tiny_dir, args, message):
    before = tree_digests(tiny_dir)
    res = sweep(*args)
    assert res.exit_code == 2, res.output
    assert res.stderr.splitlines()[0] == f"error: {message}"
    assert tree_digests(tiny_dir) == before


def test_a_sweep_needs_a_set(tiny_dir):
    assert sweep().exit_code == 2  # a required option of the command
    with pytest.raises(UserError) as exc:
        sw.plan_sweep(load_config("tiny.yaml"), [], config_path="tiny.yaml")
    assert str(exc.value) == "give at least one --set KEY=V1,V2,… (e.g. --set planner.revisit_penalty=0,1,2)"


def test_an_existing_sweep_is_refused_without_resume_or_force(tiny_dir):
    assert sweep("--set", "planner.revisit_penalty=0,1", "--trials", "2", "--workers", "1").exit_code == 0
    before = tree_digests(tiny_dir)
    res = sweep("--set", "planner.revisit_penalty=0,1", "--trials", "2", "--workers", "1")
    assert res.exit_code == 2
    assert res.stderr.strip() == (
        "error: results/tiny_sweep.csv already exists; add --resume to finish that sweep or --force to overwrite it"
    )
    assert tree_digests(tiny_dir) == before


# ---------------------------------------------------------------------------------------------- the rows


def _strip(path: Path, drop: int) -> list[list[str]]:
    """The rows without the first `drop` (swept) columns and the timing columns."""
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    keep = [i for i, c in enumerate(table[0]) if i >= drop and c not in TIMING_COLUMNS]
    return [[r[i] for i in keep] for r in table]


def _run_point(penalty: float, *args: str) -> None:
    """`avp run-trials` of tiny.yaml with planner.revisit_penalty = `penalty` (written as point.yaml), on the
    tiny config's likelihoods, in this process."""
    d = yaml.safe_load(Path("tiny.yaml").read_text())
    d["planner"]["revisit_penalty"] = penalty
    Path("point.yaml").write_text(yaml.safe_dump(d))
    common = ["--likelihoods", "data/likelihoods/tiny.npz", "--workers", "1", "--no-progress"]
    r = cli.invoke(app, ["run-trials", "point.yaml", *common, *args])
    assert r.exit_code == 0, r.output


def test_each_points_rows_equal_its_own_run(tiny_dir):
    """A sweep over a penalty × thresholds (one run per penalty) gives, for each point, the rows of
    `avp run-trials` on the config with that value at that threshold."""
    res = sweep(
        "--set",
        "planner.revisit_penalty=0,2",
        "--set",
        "trials.stop.angular_std_deg=17.5,27.5",
        "--trials",
        "3",
        "--workers",
        "1",
    )
    assert res.exit_code == 0, res.output
    assert "wrote 24 rows (4 points, 2 runs) to results/tiny_sweep.csv" in res.stderr
    out = tiny_dir / "results" / "tiny_sweep.csv"
    got = _strip(out, 2)
    swept = [(r["planner.revisit_penalty"], r["trials.stop.angular_std_deg"]) for r in rows(out)]
    assert list(dict.fromkeys(swept)) == [("0", "17.5"), ("0", "27.5"), ("2", "17.5"), ("2", "27.5")]
    expected = [got[0]]
    for penalty in (0.0, 2.0):
        for t in ("17.5", "27.5"):
            own = tiny_dir / f"own_{penalty}_{t}.csv"
            _run_point(penalty, "--trials", "3", "--threshold", t, "--out", str(own))
            expected += _strip(own, 0)[1:]
    assert got == expected
    table = rep.sweep_table(rep.load_results([out]))
    assert list(table.columns[:3]) == ["base_config", "planner.revisit_penalty", "trials.stop.angular_std_deg"]
    assert len(table) == 8 and set(table["trials"]) == {3}
    mine = [
        r
        for r in rows(out)
        if r["planner.revisit_penalty"] == "2"
        and r["strategy"] == "planned"
        and r["trials.stop.angular_std_deg"] == "17.5"
    ]
    row = table[
        (table["planner.revisit_penalty"] == "2")
        & (table["strategy"] == "planned")
        & (table["stop_angular_std_deg"] == 17.5)
    ].iloc[0]
    assert row["mean_views"] == pytest.approx(sum(float(r["views"]) for r in mine) / 3)
    # 3 trials a point are fewer than an interval needs (report.stats.MIN_CI_N): no bounds, not a wide guess
    assert math.isnan(row["angular_error_ci_low"]) and math.isnan(row["angular_error_ci_high"])


def test_a_training_key_gets_its_own_likelihood_file_once(tiny_dir):
    base_digest = digest(tiny_dir / "data" / "likelihoods" / "tiny.npz")
    args = (
        "--set",
        "likelihood.samples=1500,1600",
        "--set",
        "planner.revisit_penalty=0,1",
        "--trials",
        "1",
        "--workers",
        "1",
    )
    res = sweep(*args)
    assert res.exit_code == 0, res.output
    assert "(4 points, 4 runs, 1 likelihood file trained)" in res.stderr
    d = yaml.safe_load(Path("tiny.yaml").read_text())
    d["likelihood"]["samples"] = 1600
    Path("point.yaml").write_text(yaml.safe_dump(d))
    want = load_config("point.yaml").likelihood_hash()
    own = tiny_dir / "data" / "likelihoods" / f"tiny-{want[:12]}.npz"
    assert sorted(p.name for p in (tiny_dir / "data" / "likelihoods").iterdir()) == sorted(["tiny.npz", own.name])
    assert LikelihoodTable.load(own).metadata["config_hash"] == want
    assert digest(tiny_dir / "data" / "likelihoods" / "tiny.npz") == base_digest
    prov = json.loads((tiny_dir / "results" / "tiny_sweep.csv.provenance.json").read_text())
    base_file, own_file = "data/likelihoods/tiny.npz", str(own.relative_to(tiny_dir))
    assert [r["likelihood_file"] for r in prov["runs"]] == [base_file, base_file, own_file, own_file]
    assert [p["run"] for p in prov["points"]] == [1, 2, 3, 4] and prov["complete"] is True
    run4 = json.loads((tiny_dir / "results" / "tiny_sweep.csv.runs" / "run-004.csv.provenance.json").read_text())
    assert run4["likelihood_config_hash"] == want and run4["likelihood_file"] == own_file
    trained_once = digest(own)
    res = sweep(*args, "--force")
    assert res.exit_code == 0, res.output
    assert "likelihood files trained" not in res.stderr and digest(own) == trained_once


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_the_uninterrupted_file(tiny_dir):
    args = (
        "--set",
        "planner.revisit_penalty=0,1",
        "--set",
        "trials.strategies=random,planned",
        "--trials",
        "5",
        "--workers",
        "1",
    )
    assert sweep(*args, "--out", "full.csv").exit_code == 0
    assert sweep(*args, "--out", "killed.csv").exit_code == 0
    # a kill during run 2: its file holds some trials unsorted and a torn line; OUT is not written yet
    run2 = tiny_dir / "killed.csv.runs" / "run-002.csv"
    header, *body = run2.read_text().splitlines(keepends=True)
    trial = next(csv.reader([header])).index("trial")
    of = {t: [line for line in body if next(csv.reader([line]))[trial] == str(t)] for t in range(5)}
    run2.write_text(header + "".join(of[3] + of[0]) + of[1][0][:-20])
    (tiny_dir / "killed.csv").unlink()
    res = sweep(*args, "--out", "killed.csv")
    assert res.exit_code == 2 and "killed.csv.config.yaml already exists" in res.stderr
    res = sweep(*args, "--out", "killed.csv", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(tiny_dir / "killed.csv") == without_timing(tiny_dir / "full.csv")
    run2_prov = json.loads((tiny_dir / "killed.csv.runs" / "run-002.csv.provenance.json").read_text())
    assert run2_prov["trials_reused"] == 2 and run2_prov["trials_run"] == 3 and run2_prov["complete"]


def test_ctrl_c_during_a_sweep_exits_130_and_says_the_command_that_finishes_it(tiny_dir, monkeypatch):
    interrupt_at(monkeypatch, 1)
    res = sweep("--set", "planner.revisit_penalty=0,1", "--trials", "2", "--workers", "1", "--out", "s.csv")
    assert res.exit_code == 130
    assert res.stderr.strip().splitlines()[-1] == (
        "interrupted; finish the sweep with: avp sweep tiny.yaml --set planner.revisit_penalty=0,1 --trials 2 "
        "--workers 1 --out s.csv --resume"
    )


def test_report_of_a_sweep_groups_by_point_with_each_points_constant_guess(tiny_dir):
    res = sweep(
        "--set",
        "prior.mean.x=0,0.25",
        "--set",
        "trials.stop.angular_std_deg=17.5,27.5",
        "--trials",
        "4",
        "--workers",
        "1",
    )
    assert res.exit_code == 0, res.output
    out = tiny_dir / "results" / "tiny_sweep.csv"
    report = cli.invoke(app, ["report", str(out), "--out", "rep"])
    assert report.exit_code == 0, report.output
    assert report.stdout.startswith(res.stdout)  # the sweep prints the report's first table, the sweep table
    assert res.stdout.splitlines()[2].startswith("| prior.mean.x | trials.stop.angular_std_deg | method |")
    tables = [f for f in rep.TABLE_FILES if f != "headroom.csv"]  # written only for results with an oracle
    assert sorted(p.name for p in (tiny_dir / "rep").iterdir()) == sorted([*tables, *rep.FIGURE_FILES])
    table1 = pd.read_csv(tiny_dir / "rep" / "table1.csv")
    # a point per prior mean; the swept threshold is the threshold column's, so it does not name the point
    assert list(dict.fromkeys(table1["config"])) == ["tiny prior.mean.x=0", "tiny prior.mean.x=0.25"]
    assert len(table1) == 2 * 2 * 2 and set(table1["trials"]) == {4}
    results = pd.read_csv(out)
    for x0 in (0.0, 0.25):  # the constant guess of each point is its own prior mean (x0, 0), by hand
        mine = results[
            (results["prior.mean.x"] == x0)
            & (results["strategy"] == "random")
            & (results["stop_angular_std_deg"] == 17.5)
        ]
        by_hand = sum(math.hypot(x - x0, y) for x, y in zip(mine["true_x"], mine["true_y"], strict=True)) / 4
        row = table1[
            (table1["config"] == f"tiny prior.mean.x={x0:g}")
            & (table1["strategy"] == "random")
            & (table1["stop_angular_std_deg"] == 17.5)
        ].iloc[0]
        assert row["guess_translational_error_m"] == pytest.approx(by_hand)
    assert "constant guess (tiny prior.mean.x=0): always answering the prior mean (x = 0, y = 0" in report.stdout
    assert "constant guess (tiny prior.mean.x=0.25): always answering the prior mean (x = 0.25, y = 0" in report.stdout
    sweep_csv = pd.read_csv(tiny_dir / "rep" / "sweep.csv")
    assert list(sweep_csv.columns[:3]) == ["base_config", "prior.mean.x", "trials.stop.angular_std_deg"]
    assert len(sweep_csv) == 8 and list(sweep_csv["mean_views"]) == pytest.approx(
        list(results.groupby(["prior.mean.x", "stop_angular_std_deg", "strategy"], sort=False)["views"].mean())
    )


def test_a_run_beside_a_sweep_is_in_table1_not_in_the_sweep_table(tiny_dir):
    assert sweep("--set", "planner.revisit_penalty=0,1", "--trials", "2", "--workers", "1").exit_code == 0
    run = cli.invoke(app, ["run-trials", "tiny.yaml", "--trials", "2", "--workers", "1", "--no-progress"])
    assert run.exit_code == 0, run.output
    df = rep.load_results([tiny_dir / "results" / "tiny_sweep.csv", tiny_dir / "results" / "tiny.csv"])
    assert rep.swept_keys(df) == ["planner.revisit_penalty"]
    tables = rep.report_tables(df)
    assert list(tables) == ["sweep", "table1", "accuracy", "paired"]
    assert list(dict.fromkeys(tables["table1"]["config"])) == [
        "tiny",
        "tiny planner.revisit_penalty=0",
        "tiny planner.revisit_penalty=1",
    ]
    assert list(tables["sweep"]["planner.revisit_penalty"].drop_duplicates()) == ["0", "1"]
    assert len(tables["sweep"]) == 2 * 4 and set(tables["sweep"]["trials"]) == {2}


def test_sweep_takes_the_run_trials_options_with_their_help():
    from typer.main import get_command

    commands = get_command(app).commands
    params = {name: {p.name: p for p in commands[name].params} for name in ("run-trials", "sweep")}
    run_trials, swept = params["run-trials"], params["sweep"]
    assert set(run_trials) - set(swept) == set()  # every run-trials option, --steps too
    for name in set(run_trials) & set(swept) - {"out"}:
        assert (swept[name].opts, getattr(swept[name], "help", None)) == (
            run_trials[name].opts,
            getattr(run_trials[name], "help", None),
        ), name


def test_an_interrupted_sweep_says_how_to_finish_it(tiny_dir, monkeypatch):
    from avp_cli.run.engines import base as engine_base

    real = engine_base.run_trial_thresholds

    def interrupted_in_the_second_run(setup, trial, *args, **kwargs):
        if setup.config.planner.revisit_penalty == 1.0 and trial == 2:
            raise KeyboardInterrupt
        return real(setup, trial, *args, **kwargs)

    args = ("--set", "planner.revisit_penalty=0,1", "--trials", "4", "--workers", "1", "--strategy", "planned")
    assert sweep(*args, "--out", "full.csv").exit_code == 0
    monkeypatch.setattr(engine_base, "run_trial_thresholds", interrupted_in_the_second_run)
    res = sweep(*args, "--out", "cut.csv")
    assert res.exit_code == 130
    assert res.stderr.strip().splitlines()[-1] == (
        "interrupted; finish the sweep with: avp sweep tiny.yaml --set planner.revisit_penalty=0,1 --trials 4 "
        "--strategy planned --workers 1 --out cut.csv --resume"
    )
    assert not (tiny_dir / "cut.csv").exists() and len(rows(tiny_dir / "cut.csv.runs" / "run-002.csv")) == 2 * 2
    monkeypatch.setattr(engine_base, "run_trial_thresholds", real)
    res = sweep(*args, "--out", "cut.csv", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(tiny_dir / "cut.csv") == without_timing(tiny_dir / "full.csv")


def test_the_steps_of_each_point_equal_its_own_runs_steps(tiny_dir):
    """--steps writes one per-step CSV: each point's step rows, after its swept value, equal to the steps file
    of `avp run-trials --steps` on the config with that value."""
    res = sweep(
        "--set", "planner.revisit_penalty=0,2", "--trials", "2", "--workers", "1", "--steps", "results/steps.csv"
    )
    assert res.exit_code == 0, res.output
    assert "(and their steps to results/steps.csv)" in res.stderr
    got = _strip(tiny_dir / "results" / "steps.csv", 1)
    assert [r["planner.revisit_penalty"] for r in rows(tiny_dir / "results" / "steps.csv")][:1] == ["0"]
    expected = [got[0]]
    for penalty in (0.0, 2.0):
        _run_point(penalty, "--trials", "2", "--out", f"own_{penalty}.csv", "--steps", f"own_{penalty}.steps.csv")
        expected += _strip(tiny_dir / f"own_{penalty}.steps.csv", 0)[1:]
    assert len(got) > 3 and got == expected
    r = cli.invoke(app, ["report", "results/tiny_sweep.csv", "--steps", "results/steps.csv", "--out", "rep"])
    assert r.exit_code == 0, r.output  # the steps' sweep points are the results' points
    assert {"figure4.png", "figure5.png"} <= {p.name for p in (tiny_dir / "rep").iterdir()}


def test_a_steps_file_that_is_the_results_file_is_refused(tiny_dir):
    before = tree_digests(tiny_dir)
    res = sweep(
        "--set", "planner.revisit_penalty=0,2", "--trials", "2", "--out", "results/s.csv", "--steps", "results/s.csv"
    )
    assert res.exit_code == 2, res.output
    assert "results/s.csv" in res.stderr and "Traceback" not in res.output
    assert tree_digests(tiny_dir) == before
