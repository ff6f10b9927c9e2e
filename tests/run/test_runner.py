"""`avp run-trials` and `avp_cli.run.runner`: paired seeding, worker-count independence, stale/missing likelihoods,
bad input and sizes (exact messages, exit 2, nothing written), the steps file and the provenance record.

Resume, interrupts and failed writes are tested in test_resume.py, the output policy and the lock in
test_outputs.py, the CSV utilities in test_csvfiles.py, the engines (and orphaned workers) in test_engines.py."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest
import yaml
from helpers.tiny_run import listing, rows, tiny_config_dict, without_timing
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.io.provenance import file_sha256
from avp_cli.report import RESULTS_COLUMNS, STEPS_COLUMNS, load_results, load_steps
from avp_cli.run import runner as rn
from avp_cli.run.records import result_columns, step_columns

cli = CliRunner()


def run(*args: str):
    return cli.invoke(app, ["run-trials", "tiny.yaml", "--no-progress", *args])


# ---------------------------------------------------------------------------------------------- the results


def test_paired_seeding(tiny_reference):
    out, _, _ = tiny_reference
    by_trial: dict[int, list[dict]] = {}
    for r in rows(out):
        by_trial.setdefault(int(r["trial"]), []).append(r)
    assert sorted(by_trial) == list(range(6))
    truth = ("true_object", "true_x", "true_y", "true_theta_deg")
    firsts = []
    for trial, rs in by_trial.items():
        assert {(r["strategy"], float(r["stop_angular_std_deg"])) for r in rs} == {
            (s, t) for s in ("random", "planned") for t in (17.5, 27.5)
        }
        # the same truth and starting viewpoint under every strategy and threshold
        assert len({tuple(r[c] for c in truth) for r in rs}) == 1, trial
        assert len({r["viewpoint_sequence"].split("-")[0] for r in rs}) == 1, trial
        firsts.append((tuple(rs[0][c] for c in truth), rs[0]["viewpoint_sequence"].split("-")[0]))
    # ... and different trials differ
    assert len({f[0][1:] for f in firsts}) == 6
    assert len({f[0][0] for f in firsts}) == 2 and len({f[1] for f in firsts}) > 1


def test_rows_sorted_by_strategy_threshold_trial(tiny_reference):
    out, steps, summary = tiny_reference
    rs = rows(out)
    assert summary.rows == len(rs) == 6 * 4 and summary.complete
    keys = [
        (r["strategy"], r["estimator"], r["planner"], float(r["stop_angular_std_deg"]), int(r["trial"])) for r in rs
    ]
    assert keys == sorted(keys)
    assert keys[0] == ("planned", "gmm", "merged_upper_bound", 17.5, 0)
    assert keys[-1] == ("random", "gmm", "random", 27.5, 5)
    sk = [
        (r["estimator"], r["strategy"], r["planner"], float(r["stop_angular_std_deg"]), int(r["trial"]), int(r["step"]))
        for r in rows(steps)
    ]
    assert sk == sorted(sk)


def test_one_and_two_workers_give_identical_files(tiny_reference, tiny_trained, tmp_path):
    ref_out, ref_steps, _ = tiny_reference
    cfg_path, lik = tiny_trained
    out, steps = tmp_path / "w1.csv", tmp_path / "w1_steps.csv"
    rn.run_trials(load_config(cfg_path), lik, workers=1, out=out, steps_out=steps)
    assert without_timing(out) == without_timing(ref_out)
    assert without_timing(steps) == without_timing(ref_steps)
    # the timing columns are real measurements, not copies
    assert [r["step_ms_median"] for r in rows(out)] != [r["step_ms_median"] for r in rows(ref_out)]


def test_the_numpy_backend_gives_the_rows_of_the_numba_one(tiny_reference, tiny_trained, tmp_path):
    """The reference run is on numba (the default); the same run on numpy: the same discrete columns, floats
    within 1e-9, and each provenance record names its backend."""
    ref_out, _, _ = tiny_reference
    cfg_path, lik = tiny_trained
    out = tmp_path / "numpy.csv"
    res = cli.invoke(
        app,
        [
            "run-trials",
            str(cfg_path),
            "--likelihoods",
            str(lik),
            "--no-progress",
            "--workers",
            "1",
            "--trials",
            "6",
            "--backend",
            "numpy",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.stderr
    got, ref = rows(out), rows(ref_out)
    assert len(got) == len(ref) == 24
    for g, r in zip(got, ref, strict=True):
        for c in ("views", "viewpoint_sequence", "est_object", "stopped_by", "trial", "strategy"):
            assert g[c] == r[c], c
        for c in ("est_x", "est_y", "est_theta_deg", "est_std_theta_deg", "translational_error_m"):
            assert float(g[c]) == pytest.approx(float(r[c]), abs=1e-9, rel=0), c
    assert json.loads(out.with_name("numpy.csv.provenance.json").read_text())["backend"] == "numpy"
    assert json.loads(ref_out.with_name(ref_out.name + ".provenance.json").read_text())["backend"] == "numba"


def test_results_columns_and_report_reads_them(tiny_reference, tiny_trained):
    out, steps, _ = tiny_reference
    cfg = load_config(tiny_trained[0])
    header = next(csv.reader(open(out)))
    assert header == result_columns(cfg)
    assert set(RESULTS_COLUMNS) <= set(header) and "config_hash" in header
    df = load_results([out])
    assert len(df) == 24 and df["config_hash"].nunique() == 1
    assert len(load_steps(steps, df)) == df["views"].sum()


def test_steps_file_columns_and_one_row_per_view(tiny_reference, tiny_trained):
    out, steps, summary = tiny_reference
    cfg = load_config(tiny_trained[0])
    header = next(csv.reader(open(steps)))
    assert header == step_columns(cfg)
    assert set(STEPS_COLUMNS) <= set(header)
    for c in ("entropy", "step_ms", "std_x", "std_y", "std_theta_deg"):
        assert c in header
    srows = rows(steps)
    assert summary.step_rows == len(srows)
    for r in rows(out):
        mine = [
            s
            for s in srows
            if (s["strategy"], s["stop_angular_std_deg"], s["trial"])
            == (r["strategy"], r["stop_angular_std_deg"], r["trial"])
        ]
        assert [int(s["step"]) for s in mine] == list(range(1, int(r["views"]) + 1))
        assert "-".join(s["viewpoint"] for s in mine) == r["viewpoint_sequence"]
        probs = json.loads(mine[-1]["class_probabilities"])
        assert set(probs) == {"octagon", "hexagon"}
        assert max(probs.values()) == pytest.approx(float(r["est_class_probability"]))


def test_provenance_and_resolved_config(tiny_reference, tiny_trained):
    out, steps, _ = tiny_reference
    config_yaml, prov_path = rn.sidecar_paths(out)
    assert config_yaml.name == "ref.csv.config.yaml" and prov_path.name == "ref.csv.provenance.json"
    prov = json.loads(prov_path.read_text())
    for key in (
        "avp_version",
        "git_commit",
        "python",
        "libraries",
        "seed",
        "config_hash",
        "likelihood_file",
        "likelihood_sha256",
        "trials",
        "methods",
        "thresholds_deg",
        "workers",
        "started",
        "ended",
        "complete",
        "results",
        "steps",
        "source_sha256",
    ):
        assert key in prov, key
    assert set(prov["libraries"]) >= {"numpy", "scipy", "scikit-learn", "pandas"}
    assert prov["complete"] is True and prov["interrupted"] is False
    assert prov["seed"] == 2008 and prov["trials"] == 6 and prov["workers"] == 2
    assert prov["thresholds_deg"] == [17.5, 27.5]
    assert [m["strategy"] for m in prov["methods"]] == ["random", "planned"]
    assert prov["likelihood_sha256"] == file_sha256(tiny_trained[1])
    assert prov["config_hash"][: rn.HASH_CHARS] == rows(out)[0]["config_hash"]
    assert prov["started"] <= prov["ended"]
    resolved = load_config(config_yaml)  # a runnable config: the run as it was made
    assert resolved.model_dump() == load_config(tiny_trained[0]).model_dump()


def test_run_hash_ignores_row_selection_only(tiny_trained):
    cfg = load_config(tiny_trained[0])
    h = rn.run_hash(cfg, "a" * 64)
    same = rn.effective_config(cfg, 99, ["planned"], [5.0], ["particles"], ["parzen"])
    assert rn.run_hash(same, "a" * 64) == h
    assert rn.run_hash(cfg, "b" * 64) != h
    d = cfg.model_dump(mode="json")
    d["filter"]["max_components"] += 1
    assert rn.run_hash(type(cfg).model_validate(d), "a" * 64) != h
    d = cfg.model_dump(mode="json")
    d["trials"]["max_views"] += 1
    assert rn.run_hash(type(cfg).model_validate(d), "a" * 64) != h


# ---------------------------------------------------------------------------------------------- the command


def test_cli_default_paths_and_summary(tiny_dir):
    res = run("--trials", "2", "--strategy", "random", "--threshold", "20", "--workers", "1")
    assert res.exit_code == 0, res.output
    out = tiny_dir / "results" / "tiny.csv"
    assert (
        res.stderr.strip()
        .splitlines()[-1]
        .startswith(f"wrote 2 rows (2 trials × 1 strategy/threshold) to {out.relative_to(tiny_dir)} in ")
    )
    assert res.stdout == ""
    assert {r["stop_angular_std_deg"] for r in rows(out)} == {"20.0"}
    assert listing(tiny_dir / "results") == {"tiny.csv", "tiny.csv.config.yaml", "tiny.csv.provenance.json"}  # no lock
    # an existing output is refused without --resume/--force, and left alone
    before = out.read_bytes()
    res = run("--trials", "2", "--strategy", "random", "--threshold", "20")
    assert res.exit_code == 2
    assert (
        res.stderr
        == f"error: {Path('results/tiny.csv')} already exists; add --resume to finish that run or --force to "
        "overwrite it\n"
    )
    assert out.read_bytes() == before
    res = run("--trials", "3", "--strategy", "random", "--threshold", "20", "--force", "--workers", "1")
    assert res.exit_code == 0 and len(rows(out)) == 3


@pytest.mark.parametrize(
    "args, message",
    [
        (["--trials", "0"], "--trials must be at least 1 (got 0)"),
        (["--workers", "0"], "--workers must be at least 1 (got 0)"),
        (["--threshold", "-5"], "--threshold must be a positive angle in degrees (got -5)"),
        (["--threshold", "0"], "--threshold must be a positive angle in degrees (got 0)"),
        (["--threshold", "nan"], "--threshold must be a positive angle in degrees (got nan)"),
        (["--strategy", "greedy"], "unknown strategy 'greedy' (known: random, planned, oracle)"),
        (
            ["--strategy", "random", "--strategy", "Planned"],
            "unknown strategy 'Planned' (known: random, planned, oracle)",
        ),
        (["--estimator", "kalman"], "unknown estimator 'kalman' (known: gmm, particles)"),
        (["--resume", "--force"], "--resume keeps the finished trials and --force overwrites them; give one of them"),
        (["--out", "data"], "--out data is a directory; give a CSV file name"),
        (["--steps", "results/tiny.csv"], "--steps results/tiny.csv is the results file; give another file name"),
        (
            ["--trials", "1000000000000"],
            "--trials must be at most 1000000 (got 1000000000000); split a larger study into runs",
        ),
        (
            ["--workers", "1000000"],
            f"--workers must be at most {rn.max_workers()} (4 per core; this machine has "
            f"{os.cpu_count()}; got 1000000)",
        ),
        (
            ["--particles", "1e10"],
            "--particles 10000000000: estimator.count: Input should be less than or equal to 100000 (got 10000000000)",
        ),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tiny_dir, args, message):
    before = listing(tiny_dir)
    res = run(*args)
    assert res.exit_code == 2, res.output
    assert res.stderr == f"error: {message}\n"
    assert listing(tiny_dir) == before


def test_counts_are_whole_numbers_with_a_bound(tiny_dir):
    before = listing(tiny_dir)
    res = run("--trials", "1e12")
    assert res.exit_code == 2
    assert res.stderr == "error: --trials must be at most 1000000 (got 1000000000000); split a larger study into runs\n"
    res = run("--workers", "2.5")
    assert res.exit_code == 2 and "Invalid value for '--workers': must be a whole number (got '2.5')" in res.stderr
    assert listing(tiny_dir) == before


def test_missing_likelihood_file_says_how_to_train(tiny_dir):
    # a missing default file is trained first (tests/cli/test_cli_defaults.py); one given explicitly stays an error
    os.remove(tiny_dir / "data" / "likelihoods" / "tiny.npz")
    before = listing(tiny_dir)
    res = run("--likelihoods", "other.npz")
    assert res.exit_code == 2
    assert res.stderr == (
        "error: likelihood file other.npz does not exist; run: avp train-likelihoods tiny.yaml --out other.npz\n"
    )
    assert listing(tiny_dir) == before


def test_stale_likelihood_file_is_refused(tiny_dir):
    d = tiny_config_dict()
    d["likelihood"]["samples"] += 1  # the trained file no longer matches
    (tiny_dir / "tiny.yaml").write_text(yaml.safe_dump(d))
    before = listing(tiny_dir)
    res = run()
    assert res.exit_code == 2
    assert res.stderr.startswith(
        f"error: likelihood file {Path('data/likelihoods/tiny.npz')} is stale: it was "
        "trained for another config (its config hash "
    )
    assert res.stderr.endswith("; retrain it with: avp train-likelihoods tiny.yaml\n")
    assert listing(tiny_dir) == before


def test_planner_without_its_estimator_is_refused(tiny_dir):
    before = listing(tiny_dir)
    res = run("--estimator", "gmm", "--planner", "parzen")
    assert res.exit_code == 2
    assert res.stderr == (
        "error: planner 'parzen' is not available for estimator gmm (known: expected_entropy, huber_lower_bound, "
        "huber_upper_bound, lookahead_expected_entropy, merged_upper_bound, mutual_information, "
        "sparse_expected_entropy, stop_expected_entropy)\n"
    )
    assert listing(tiny_dir) == before


def test_estimators_and_planners_make_the_methods(tiny_dir):
    res = run(
        "--estimator",
        "gmm",
        "--estimator",
        "particles",
        "--particles",
        "50",
        "--planner",
        "merged_upper_bound",
        "--planner",
        "parzen",
        "--strategy",
        "random",
        "--strategy",
        "planned",
        "--threshold",
        "30",
        "--trials",
        "2",
        "--workers",
        "1",
    )
    assert res.exit_code == 0, res.stderr
    rows = list(csv.DictReader((tiny_dir / "results" / "tiny.csv").open()))
    methods = sorted({(r["estimator"], r["strategy"], r["planner"]) for r in rows})
    assert methods == [
        ("gmm", "planned", "merged_upper_bound"),
        ("gmm", "random", "random"),
        ("particles", "planned", "merged_upper_bound"),
        ("particles", "planned", "parzen"),
        ("particles", "random", "random"),
    ]
    assert len(rows) == 2 * len(methods)


def test_a_coarse_to_fine_search_is_refused_for_the_lookahead(tiny_dir):
    """The lookahead chooses by itself: it cannot take another search, and says so before writing."""
    data = yaml.safe_load((tiny_dir / "tiny.yaml").read_text())
    data.setdefault("planner", {})["search"] = "coarse_to_fine"
    (tiny_dir / "tiny.yaml").write_text(yaml.safe_dump(data))
    before = listing(tiny_dir)
    res = run("--strategy", "planned", "--planner", "expected_entropy", "--planner", "lookahead_expected_entropy")
    assert res.exit_code == 2, res.output
    assert res.stderr == (
        "error: tiny.yaml: planner.search coarse_to_fine applies to the greedy criteria over the "
        "likelihood table, not to --planner lookahead_expected_entropy (use planner.search: "
        "exhaustive)\n"
    )
    assert listing(tiny_dir) == before
