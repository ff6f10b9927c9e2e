"""`avp sweep`, `avp_cli.sweep` and `avp_cli.overrides`: --set parsing, bad --set (exact messages, exit 2,
nothing written), the rows of each point equal to its own `avp run-trials`, likelihoods trained only for a
changed training key, resume of the whole sweep, and the sweep's report."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
import yaml
from tiny_run import digest, listing, rows, trained_tiny, tree_digests, without_timing
from typer.testing import CliRunner

from avp_cli import overrides as ov
from avp_cli import sweep as sw
from avp_cli import sweep_report
from avp_cli.cli import app
from avp_cli.config import load_config
from avp_cli.errors import UserError
from avp_cli.likelihood import LikelihoodTable
from avp_cli.records import TIMING_COLUMNS

cli = CliRunner()


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    return trained_tiny(tmp_path_factory)


@pytest.fixture
def work(tmp_path, trained, monkeypatch):
    """A working directory with tiny.yaml and data/likelihoods/tiny.npz (the default paths)."""
    cfg_path, lik = trained
    shutil.copy(cfg_path, tmp_path / "tiny.yaml")
    (tmp_path / "data" / "likelihoods").mkdir(parents=True)
    shutil.copy(lik, tmp_path / "data" / "likelihoods" / "tiny.npz")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def sweep(*args: str):
    return cli.invoke(app, ["sweep", "tiny.yaml", "--no-progress", *args])


@pytest.fixture
def base(trained) -> dict:
    return load_config(trained[0]).model_dump(mode="json")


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
        "sensors[1].detection_probability", ("sensors", 1, "detection_probability"), (0.7, 0.8), False)
    faces = ov.parse_set("objects[0].faces.3=[green],[red, point]", base)
    assert faces.key == "objects[0].faces.3" and faces.path == ("objects", 0, "faces", "3")
    assert faces.values == (["green"], ["red", "point"]) and faces.is_list


def test_a_scalar_for_a_list_key_is_a_one_element_list(base, trained):
    settings = ov.parse_sets(["trials.strategies=random,planned", "planner.revisit_penalty=0,2.5"], base)
    assert settings[0].is_list and not settings[1].is_list
    cfg = sw.validate_point(base, settings, ("planned", 2.5), str(trained[0]))
    assert cfg.trials.strategies == ["planned"] and cfg.planner.revisit_penalty == 2.5
    cfg = sw.validate_point(base, settings, ("random", 0), str(trained[0]))
    assert cfg.trials.strategies == ["random"] and cfg.planner.revisit_penalty == 0.0
    assert settings[1].column(0) == "0" and settings[1].column(2.5) == "2.5" and settings[0].column("x") == "x"


def test_points_are_the_cartesian_product_and_row_keys_share_runs(work):
    sets = ["planner.revisit_penalty=0,1,2", "trials.stop.angular_std_deg=17.5,27.5",
            "trials.strategies=random,planned"]
    plan = sw.plan_sweep(load_config("tiny.yaml"), sets, config_path="tiny.yaml", trials=2)
    assert [p.values for p in plan.points][:5] == [(0, 17.5, "random"), (0, 17.5, "planned"), (0, 27.5, "random"),
                                                   (0, 27.5, "planned"), (1, 17.5, "random")]
    assert len(plan.points) == 12
    assert len(plan.runs) == 3  # one per penalty: thresholds and strategies only select rows
    assert all(r.options["thresholds"] == [17.5, 27.5] and r.options["strategies"] == ["random", "planned"]
               for r in plan.runs)
    assert [r.points for r in plan.runs] == [tuple(range(4 * k, 4 * k + 4)) for k in range(3)]
    assert plan.columns[:4] == ("planner.revisit_penalty", "trials.stop.angular_std_deg", "trials.strategies",
                                "config")
    assert listing(work) == {"tiny.yaml", "data", "data/likelihoods", "data/likelihoods/tiny.npz"}


# ---------------------------------------------------------------------------------------------- bad --set


@pytest.mark.parametrize("args, message", [
    (["--set", "planr.revisit_penalty=1"],
     "--set planr.revisit_penalty=1: unknown key 'planr' in the config (allowed: config_version, name, seed, state, "
     "sensors, camera, viewpoints, objects, likelihood, prior, filter, planner, trials, estimator)"),
    (["--set", "planner.revisit_penalty=0,-1"],
     "--set planner.revisit_penalty=0,-1: planner.revisit_penalty: Input should be greater than or equal to 0 "
     "(got -1)"),
    (["--set", "planner.revisit_penalty=0", "--set", "planner.revisit_penalty=true"],
     "--set planner.revisit_penalty=true: planner.revisit_penalty is already set by --set planner.revisit_penalty=0"),
    (["--set", "planner.revisit_penalty=yes"],
     "--set planner.revisit_penalty=yes: planner.revisit_penalty: a number is required, not true/false (got True)"),
    (["--set", "sensors[2].detection_probability=0.5"],
     "--set sensors[2].detection_probability=0.5: sensors has 2 entries (indices 0 to 1), not [2]"),
    (["--set", "sensors.detection_probability=0.5"],
     "--set sensors.detection_probability=0.5: sensors is a list: give an entry as sensors[i]"),
    (["--set", "seed.x=1"], "--set seed.x=1: seed is 2008, not a mapping or a list"),
    (["--set", "planner.revisit_penalty"],
     "--set planner.revisit_penalty: give KEY=VALUE[,VALUE…], e.g. planner.revisit_penalty=0,0.5,1"),
    (["--set", "planner.revisit_penalty=1,1.0"], "--set planner.revisit_penalty=1,1.0: the value 1.0 is given twice"),
    (["--set", "trials.strategies=random,plan"],
     "--set trials.strategies=random,plan: trials.strategies[0]: 'plan' is not allowed; input should be 'random' or "
     "'planned'"),
    (["--set", "trials.stop.angular_std_deg=10,20", "--threshold", "5"],
     "--set trials.stop.angular_std_deg=10,20 and --threshold both choose trials.stop.angular_std_deg; give one of "
     "them"),
    (["--set", "sensors[0].detection_probability=0.5,1.5"],
     "--set sensors[0].detection_probability=0.5,1.5: sensors[0].detection_probability: Input should be less than "
     "or equal to 1 (got 1.5)"),
    (["--set", "objects[0].prism.sides=3"],
     "tiny.yaml with --set objects[0].prism.sides=3: objects[0].faces.3: face index 3 is out of range for a prism "
     "with 3 sides (allowed 0..2)"),
])
def test_bad_set_exits_2_names_it_and_writes_nothing(work, args, message):
    before = tree_digests(work)
    res = sweep(*args)
    assert res.exit_code == 2, res.output
    assert res.stderr.splitlines()[0] == f"error: {message}"
    assert tree_digests(work) == before


def test_a_sweep_needs_a_set(work):
    assert sweep().exit_code == 2  # a required option of the command
    with pytest.raises(UserError) as exc:
        sw.plan_sweep(load_config("tiny.yaml"), [], config_path="tiny.yaml")
    assert str(exc.value) == "give at least one --set KEY=V1,V2,… (e.g. --set planner.revisit_penalty=0,1,2)"


def test_an_existing_sweep_is_refused_without_resume_or_force(work):
    assert sweep("--set", "planner.revisit_penalty=0,1", "--trials", "2", "--workers", "1").exit_code == 0
    before = tree_digests(work)
    res = sweep("--set", "planner.revisit_penalty=0,1", "--trials", "2", "--workers", "1")
    assert res.exit_code == 2
    assert res.stderr.strip() == ("error: results/tiny_sweep.csv already exists; add --resume to finish that sweep or "
                                  "--force to overwrite it")
    assert tree_digests(work) == before


# ---------------------------------------------------------------------------------------------- the rows


def _strip(path: Path, drop: int) -> list[list[str]]:
    """The rows without the first `drop` (swept) columns and the timing columns."""
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    keep = [i for i, c in enumerate(table[0]) if i >= drop and c not in TIMING_COLUMNS]
    return [[r[i] for i in keep] for r in table]


def test_each_points_rows_equal_its_own_run(work):
    """A sweep over a penalty × thresholds (one run per penalty) gives, for each point, the rows of
    `avp run-trials` on the config with that value at that threshold."""
    res = sweep("--set", "planner.revisit_penalty=0,2", "--set", "trials.stop.angular_std_deg=17.5,27.5",
                "--trials", "3", "--workers", "1")
    assert res.exit_code == 0, res.output
    assert "wrote 24 rows (4 points, 2 runs) to results/tiny_sweep.csv" in res.stderr
    out = work / "results" / "tiny_sweep.csv"
    got = _strip(out, 2)
    swept = [(r["planner.revisit_penalty"], r["trials.stop.angular_std_deg"]) for r in rows(out)]
    assert list(dict.fromkeys(swept)) == [("0", "17.5"), ("0", "27.5"), ("2", "17.5"), ("2", "27.5")]
    d = yaml.safe_load(Path("tiny.yaml").read_text())
    expected = [got[0]]
    for penalty in (0.0, 2.0):
        d["planner"]["revisit_penalty"] = penalty
        Path("point.yaml").write_text(yaml.safe_dump(d))
        for t in ("17.5", "27.5"):
            own = work / f"own_{penalty}_{t}.csv"
            r = cli.invoke(app, ["run-trials", "point.yaml", "--likelihoods", "data/likelihoods/tiny.npz",
                                 "--trials", "3", "--threshold", t, "--workers", "1", "--out", str(own),
                                 "--no-progress"])
            assert r.exit_code == 0, r.output
            expected += _strip(own, 0)[1:]
    assert got == expected
    report = sweep_report.sweep_table(sweep_report.load_sweep(out))
    assert list(report.columns[:2]) == ["planner.revisit_penalty", "trials.stop.angular_std_deg"]
    assert len(report) == 8 and set(report["trials"]) == {3}
    views = [int(r["views"]) for r in rows(out) if r["planner.revisit_penalty"] == "2" and r["strategy"] == "planned"
             and r["trials.stop.angular_std_deg"] == "17.5"]
    row = report[(report["planner.revisit_penalty"] == 2) & (report["strategy"] == "planned")
                 & (report["stop_angular_std_deg"] == 17.5)].iloc[0]
    assert row["mean_views"] == pytest.approx(sum(views) / 3)


def test_a_training_key_gets_its_own_likelihood_file_once(work):
    base_digest = digest(work / "data" / "likelihoods" / "tiny.npz")
    args = ("--set", "likelihood.samples=1500,1600", "--set", "planner.revisit_penalty=0,1", "--trials", "1",
            "--workers", "1")
    res = sweep(*args)
    assert res.exit_code == 0, res.output
    assert "(4 points, 4 runs, 1 likelihood file trained)" in res.stderr
    d = yaml.safe_load(Path("tiny.yaml").read_text())
    d["likelihood"]["samples"] = 1600
    Path("point.yaml").write_text(yaml.safe_dump(d))
    want = load_config("point.yaml").likelihood_hash()
    own = work / "data" / "likelihoods" / f"tiny-{want[:12]}.npz"
    assert sorted(p.name for p in (work / "data" / "likelihoods").iterdir()) == sorted(["tiny.npz", own.name])
    assert LikelihoodTable.load(own).metadata["config_hash"] == want
    assert digest(work / "data" / "likelihoods" / "tiny.npz") == base_digest
    prov = json.loads((work / "results" / "tiny_sweep.csv.provenance.json").read_text())
    base_file, own_file = "data/likelihoods/tiny.npz", str(own.relative_to(work))
    assert [r["likelihood_file"] for r in prov["runs"]] == [base_file, base_file, own_file, own_file]
    assert [p["run"] for p in prov["points"]] == [1, 2, 3, 4] and prov["complete"] is True
    run4 = json.loads((work / "results" / "tiny_sweep.csv.runs" / "run-004.csv.provenance.json").read_text())
    assert run4["likelihood_config_hash"] == want and run4["likelihood_file"] == own_file
    trained_once = digest(own)
    res = sweep(*args, "--force")
    assert res.exit_code == 0, res.output
    assert "likelihood files trained" not in res.stderr and digest(own) == trained_once


def test_a_killed_sweep_resumes_to_the_uninterrupted_file(work):
    args = ("--set", "planner.revisit_penalty=0,1", "--set", "trials.strategies=random,planned", "--trials", "5",
            "--workers", "1")
    assert sweep(*args, "--out", "full.csv").exit_code == 0
    assert sweep(*args, "--out", "killed.csv").exit_code == 0
    # a kill during run 2: its file holds some trials unsorted and a torn line; OUT is not written yet
    run2 = work / "killed.csv.runs" / "run-002.csv"
    header, *body = run2.read_text().splitlines(keepends=True)
    trial = next(csv.reader([header])).index("trial")
    of = {t: [line for line in body if next(csv.reader([line]))[trial] == str(t)] for t in range(5)}
    run2.write_text(header + "".join(of[3] + of[0]) + of[1][0][:-20])
    (work / "killed.csv").unlink()
    res = sweep(*args, "--out", "killed.csv")
    assert res.exit_code == 2 and "killed.csv.config.yaml already exists" in res.stderr
    res = sweep(*args, "--out", "killed.csv", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(work / "killed.csv") == without_timing(work / "full.csv")
    run2_prov = json.loads((work / "killed.csv.runs" / "run-002.csv.provenance.json").read_text())
    assert run2_prov["trials_reused"] == 2 and run2_prov["trials_run"] == 3 and run2_prov["complete"]


def test_report_files(work):
    res = sweep("--set", "planner.revisit_penalty=0,1", "--trials", "2", "--workers", "1", "--report", "rep")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (work / "rep").iterdir()) == sorted(sweep_report.REPORT_FILES)
    table = (work / "rep" / "sweep.md").read_text().splitlines()
    assert table[0].startswith("| planner.revisit_penalty | method | stop σθ (°) | trials | views |")
    assert len(table) == 2 + 2 * 2 * 2  # header, rule, 2 penalties × 2 strategies × 2 thresholds
    assert res.stdout == (work / "rep" / "sweep.md").read_text()


def test_confidence_interval_is_students_t():
    from scipy import stats

    x = [3.0, 4.0, 4.0, 5.0, 7.0, 2.0]
    mean, half = sweep_report.mean_ci(x)
    low, high = stats.t.interval(0.95, len(x) - 1, loc=sum(x) / len(x), scale=stats.sem(x))
    assert mean == pytest.approx(25 / 6) and (mean - half, mean + half) == pytest.approx((low, high))
    assert sweep_report.mean_ci([2.0])[1] != sweep_report.mean_ci([2.0])[1]  # nan below two values


def test_an_interrupted_sweep_says_how_to_finish_it(work, monkeypatch):
    from avp_cli.engines import base as engine_base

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
        "--strategy planned --workers 1 --out cut.csv --resume")
    assert not (work / "cut.csv").exists() and len(rows(work / "cut.csv.runs" / "run-002.csv")) == 2 * 2
    monkeypatch.setattr(engine_base, "run_trial_thresholds", real)
    res = sweep(*args, "--out", "cut.csv", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(work / "cut.csv") == without_timing(work / "full.csv")
