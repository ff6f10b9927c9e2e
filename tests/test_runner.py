"""`avp run-trials` and `avp_cli.runner` (issue 4 §2): paired seeding, worker-count independence, resume after
a kill, stale/missing likelihoods, bad input (exact messages, exit 2, nothing written), the steps file and the
provenance record."""

from __future__ import annotations

import copy
import csv
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from avp_cli import runner as rn
from avp_cli.cli import app
from avp_cli.config import load_config
from avp_cli.records import TIMING_COLUMNS, result_columns, step_columns
from avp_cli.report import RESULTS_COLUMNS, STEPS_COLUMNS, load_results, load_steps
from avp_cli.training import train_likelihoods

ROOT = Path(__file__).resolve().parents[1]
cli = CliRunner()


def tiny_config_dict() -> dict:
    """Two classes, 4 viewpoints, at most 3 views, few training samples: a trial takes a few ms."""
    d = copy.deepcopy(yaml.safe_load((ROOT / "configs" / "two_objects.yaml").read_text()))
    d["name"] = "tiny"
    d["viewpoints"]["ring"]["count"] = 4
    d["likelihood"].update(samples=1500, max_components=2)
    d["filter"]["max_components"] = 6
    d["trials"].update(count=6, max_views=3)
    return d


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    """(config path, likelihood path) of the tiny config, trained once per session."""
    base = tmp_path_factory.mktemp("tiny")
    cfg_path = base / "tiny.yaml"
    cfg_path.write_text(yaml.safe_dump(tiny_config_dict()))
    lik = base / "tiny.npz"
    train_likelihoods(load_config(cfg_path)).save(lik)
    return cfg_path, lik


@pytest.fixture
def work(tmp_path, trained, monkeypatch):
    """A working directory with tiny.yaml and data/likelihoods/tiny.npz (the default paths)."""
    cfg_path, lik = trained
    shutil.copy(cfg_path, tmp_path / "tiny.yaml")
    (tmp_path / "data" / "likelihoods").mkdir(parents=True)
    shutil.copy(lik, tmp_path / "data" / "likelihoods" / "tiny.npz")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def run(*args: str):
    return cli.invoke(app, ["run-trials", "tiny.yaml", "--no-progress", *args])


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def without_timing(path: Path) -> str:
    """The CSV text with the timing columns removed (everything else must be reproducible)."""
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    keep = [i for i, c in enumerate(table[0]) if c not in TIMING_COLUMNS]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([[r[i] for i in keep] for r in table])
    return buf.getvalue()


def listing(directory: Path) -> set[str]:
    return {str(p.relative_to(directory)) for p in directory.rglob("*")}


@pytest.fixture(scope="session")
def reference(tmp_path_factory, trained):
    """An uninterrupted run of trials 0..5 (both strategies, both thresholds) with a steps file, 2 workers."""
    cfg_path, lik = trained
    out = tmp_path_factory.mktemp("ref") / "ref.csv"
    steps = out.with_name("ref_steps.csv")
    summary = rn.run_trials(load_config(cfg_path), lik, config_path=cfg_path, workers=2, out=out, steps_out=steps)
    return out, steps, summary


# ---------------------------------------------------------------------------------------------- the results


def test_paired_seeding(reference):
    out, _, _ = reference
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


def test_rows_sorted_by_strategy_threshold_trial(reference):
    out, steps, summary = reference
    rs = rows(out)
    assert summary.rows == len(rs) == 6 * 4 and summary.complete
    keys = [
        (r["strategy"], r["estimator"], r["planner"], float(r["stop_angular_std_deg"]), int(r["trial"])) for r in rs
    ]
    assert keys == sorted(keys)
    assert keys[0] == ("planned", "gmm", "merged_upper_bound", 17.5, 0)
    assert keys[-1] == ("random", "gmm", "random", 27.5, 5)
    sk = [(r["estimator"], r["strategy"], r["planner"], float(r["stop_angular_std_deg"]), int(r["trial"]),
           int(r["step"])) for r in rows(steps)]  # fmt: skip
    assert sk == sorted(sk)


def test_one_and_two_workers_give_identical_files(reference, trained, tmp_path):
    ref_out, ref_steps, _ = reference
    cfg_path, lik = trained
    out, steps = tmp_path / "w1.csv", tmp_path / "w1_steps.csv"
    rn.run_trials(load_config(cfg_path), lik, workers=1, out=out, steps_out=steps)
    assert without_timing(out) == without_timing(ref_out)
    assert without_timing(steps) == without_timing(ref_steps)
    # the timing columns are real measurements, not copies
    assert [r["step_ms_median"] for r in rows(out)] != [r["step_ms_median"] for r in rows(ref_out)]


def test_results_columns_and_report_reads_them(reference, trained):
    out, steps, _ = reference
    cfg = load_config(trained[0])
    header = next(csv.reader(open(out)))
    assert header == result_columns(cfg)
    assert set(RESULTS_COLUMNS) <= set(header) and "config_hash" in header
    df = load_results([out])
    assert len(df) == 24 and df["config_hash"].nunique() == 1
    assert len(load_steps(steps, df)) == df["views"].sum()


def test_steps_file_columns_and_one_row_per_view(reference, trained):
    out, steps, summary = reference
    cfg = load_config(trained[0])
    header = next(csv.reader(open(steps)))
    assert header == step_columns(cfg)
    assert set(STEPS_COLUMNS) <= set(header)
    for c in ("entropy", "step_ms", "std_x", "std_y", "std_theta_deg"):
        assert c in header
    srows = rows(steps)
    assert summary.step_rows == len(srows)
    for r in rows(out):
        mine = [s for s in srows if (s["strategy"], s["stop_angular_std_deg"], s["trial"])
                == (r["strategy"], r["stop_angular_std_deg"], r["trial"])]  # fmt: skip
        assert [int(s["step"]) for s in mine] == list(range(1, int(r["views"]) + 1))
        assert "-".join(s["viewpoint"] for s in mine) == r["viewpoint_sequence"]
        probs = json.loads(mine[-1]["class_probabilities"])
        assert set(probs) == {"octagon", "hexagon"}
        assert max(probs.values()) == pytest.approx(float(r["est_class_probability"]))


def test_provenance_and_resolved_config(reference, trained):
    out, steps, _ = reference
    config_yaml, prov_path = rn.sidecar_paths(out)
    assert config_yaml.name == "ref.config.yaml" and prov_path.name == "ref.provenance.json"
    prov = json.loads(prov_path.read_text())
    for key in ("avp_version", "git_commit", "python", "libraries", "seed", "config_hash", "likelihood_file",
                "likelihood_sha256", "trials", "methods", "thresholds_deg", "workers", "started", "ended",
                "complete", "results", "steps", "source_sha256"):  # fmt: skip
        assert key in prov, key
    assert set(prov["libraries"]) >= {"numpy", "scipy", "scikit-learn", "pandas"}
    assert prov["complete"] is True and prov["interrupted"] is False
    assert prov["seed"] == 2008 and prov["trials"] == 6 and prov["workers"] == 2
    assert prov["thresholds_deg"] == [17.5, 27.5]
    assert [m["strategy"] for m in prov["methods"]] == ["random", "planned"]
    assert prov["likelihood_sha256"] == rn.file_sha256(trained[1])
    assert prov["config_hash"][: rn.HASH_CHARS] == rows(out)[0]["config_hash"]
    assert prov["started"] <= prov["ended"]
    resolved = load_config(config_yaml)  # a runnable config: the run as it was made
    assert resolved.model_dump() == load_config(trained[0]).model_dump()


def test_run_hash_ignores_row_selection_only(trained):
    cfg = load_config(trained[0])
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


def test_sort_csv_streams_quoted_fields(tmp_path):
    path = tmp_path / "x.csv"
    lines = ["k,n,v\n", 'b,2,"x,1"\n', 'a,10,"{""a"": 1}"\n', "a,2,plain\n", 'b,1,"q\n']
    path.write_text("".join(lines[:4]) + 'b,1,"y,2"\n')
    assert rn.sort_csv(path, (("k", str), ("n", int))) == 4
    assert path.read_text() == 'k,n,v\na,2,plain\na,10,"{""a"": 1}"\nb,1,"y,2"\nb,2,"x,1"\n'
    assert listing(tmp_path) == {"x.csv"}  # the temp file was moved, not left behind


# ---------------------------------------------------------------------------------------------- the command


def test_cli_default_paths_and_summary(work):
    res = run("--trials", "2", "--strategy", "random", "--threshold", "20", "--workers", "1")
    assert res.exit_code == 0, res.output
    out = work / "results" / "tiny.csv"
    assert (
        res.stderr.strip()
        .splitlines()[-1]
        .startswith(f"wrote 2 rows (2 trials × 1 strategy/threshold) to {out.relative_to(work)} in ")
    )
    assert res.stdout == ""
    assert {r["stop_angular_std_deg"] for r in rows(out)} == {"20.0"}
    assert (work / "results" / "tiny.config.yaml").is_file() and (work / "results" / "tiny.provenance.json").is_file()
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
        (["--strategy", "greedy"], "unknown strategy 'greedy' (known: random, planned)"),
        (["--strategy", "random", "--strategy", "Planned"], "unknown strategy 'Planned' (known: random, planned)"),
        (["--estimator", "kalman"], "unknown estimator 'kalman' (known: gmm, particles)"),
        (["--resume", "--force"], "--resume keeps the finished trials and --force overwrites them; give one of them"),
        (["--out", "data"], "--out data is a directory; give a CSV file name"),
        (["--steps", "results/tiny.csv"], "--steps results/tiny.csv is the results file; give another file name"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(work, args, message):
    before = listing(work)
    res = run(*args)
    assert res.exit_code == 2, res.output
    assert res.stderr == f"error: {message}\n"
    assert listing(work) == before


def test_missing_likelihood_file_says_how_to_train(work):
    os.remove(work / "data" / "likelihoods" / "tiny.npz")
    before = listing(work)
    res = run()
    assert res.exit_code == 2
    assert res.stderr == (
        f"error: likelihood file {Path('data/likelihoods/tiny.npz')} does not exist; "
        "run: avp train-likelihoods tiny.yaml\n"
    )
    res = run("--likelihoods", "other.npz")
    assert res.stderr == (
        "error: likelihood file other.npz does not exist; run: avp train-likelihoods tiny.yaml --out other.npz\n"
    )
    assert listing(work) == before


def test_stale_likelihood_file_is_refused(work):
    d = tiny_config_dict()
    d["likelihood"]["samples"] += 1  # the trained file no longer matches
    (work / "tiny.yaml").write_text(yaml.safe_dump(d))
    before = listing(work)
    res = run()
    assert res.exit_code == 2
    assert res.stderr.startswith(f"error: likelihood file {Path('data/likelihoods/tiny.npz')} is stale: it was "
                                 "trained for another config (its config hash ")  # fmt: skip
    assert res.stderr.endswith("; retrain it with: avp train-likelihoods tiny.yaml\n")
    assert listing(work) == before


def test_planner_without_its_estimator_is_refused(work):
    before = listing(work)
    res = run("--estimator", "gmm", "--planner", "parzen")
    assert res.exit_code == 2
    assert res.stderr == (
        "error: planner 'parzen' is not available for estimator gmm (known: expected_entropy, huber_lower_bound, "
        "huber_upper_bound, lookahead_expected_entropy, merged_upper_bound, mutual_information)\n"
    )
    assert listing(work) == before


def test_estimators_and_planners_make_the_methods(work):
    res = run("--estimator", "gmm", "--estimator", "particles", "--particles", "50", "--planner",
              "merged_upper_bound", "--planner", "parzen", "--strategy", "random", "--strategy", "planned",
              "--threshold", "30", "--trials", "2", "--workers", "1")
    assert res.exit_code == 0, res.stderr
    rows = list(csv.DictReader((work / "results" / "tiny.csv").open()))
    methods = sorted({(r["estimator"], r["strategy"], r["planner"]) for r in rows})
    assert methods == [
        ("gmm", "planned", "merged_upper_bound"), ("gmm", "random", "random"),
        ("particles", "planned", "merged_upper_bound"), ("particles", "planned", "parzen"),
        ("particles", "random", "random"),
    ]
    assert len(rows) == 2 * len(methods)


# ---------------------------------------------------------------------------------------------- resume


def _copy_reference(reference, work: Path) -> tuple[Path, Path]:
    ref_out, ref_steps, _ = reference
    out, steps = work / "results" / "tiny.csv", work / "results" / "tiny_steps.csv"
    out.parent.mkdir(exist_ok=True)
    shutil.copy(ref_out, out)
    shutil.copy(ref_steps, steps)
    for src, dst in zip(rn.sidecar_paths(ref_out), rn.sidecar_paths(out), strict=True):
        shutil.copy(src, dst)
    return out, steps


def _simulate_kill(path: Path, keep_trials: set[int], partial_trial: int, cut: int = 17) -> None:
    """Rewrite `path` as a killed run leaves it: the rows of `keep_trials` in finishing order (not sorted), some
    rows of `partial_trial`, and a last line cut `cut` characters short (no newline)."""
    header, *body = path.read_text().splitlines(keepends=True)
    trial_col = next(csv.reader([header])).index("trial")
    by_trial = lambda t: [line for line in body if next(csv.reader([line]))[trial_col] == str(t)]  # noqa: E731
    text = header
    for t in sorted(keep_trials, reverse=True):
        text += "".join(by_trial(t))
    partial = by_trial(partial_trial)
    text += "".join(partial[:2]) + partial[2][:-cut]
    path.write_text(text)


@pytest.mark.parametrize("with_steps", [False, True])
def test_resume_after_a_kill_equals_an_uninterrupted_run(reference, work, with_steps):
    ref_out, ref_steps, _ = reference
    out, steps = _copy_reference(reference, work)
    _simulate_kill(out, {0, 1, 3}, partial_trial=2)
    _simulate_kill(steps, {0, 1, 2, 3}, partial_trial=4)  # steps of trial 2 are complete, its results are not
    kept = {(r["strategy"], r["stop_angular_std_deg"], r["trial"]): r["step_ms_median"] for r in rows(out)}
    res = run("--workers", "2", "--out", str(out), *(["--steps", str(steps)] if with_steps else []), "--resume")
    assert res.exit_code == 0, res.output
    assert "3 trials kept from the earlier run" in res.stderr
    assert without_timing(out) == without_timing(ref_out)
    if with_steps:
        assert without_timing(steps) == without_timing(ref_steps)
    # the complete trials were kept, not redone (their timings are those of the file)
    for r in rows(out):
        key = (r["strategy"], r["stop_angular_std_deg"], r["trial"])
        if r["trial"] in {"0", "1", "3"}:
            assert r["step_ms_median"] == kept[key]
    prov = json.loads(rn.sidecar_paths(out)[1].read_text())
    assert prov["complete"] and prov["trials_reused"] == 3 and prov["trials_run"] == 3
    assert len(prov["previous_runs"]) == 1 and prov["previous_runs"][0]["complete"] is True


def test_resume_with_missing_steps_redoes_those_trials(reference, work):
    ref_out, ref_steps, _ = reference
    out, steps = _copy_reference(reference, work)
    _simulate_kill(steps, {0, 5}, partial_trial=1)
    res = run("--workers", "1", "--out", str(out), "--steps", str(steps), "--resume")
    assert res.exit_code == 0, res.output
    assert "2 trials kept" in res.stderr
    assert without_timing(steps) == without_timing(ref_steps)
    assert without_timing(out) == without_timing(ref_out)


def test_resume_can_extend_the_trials(reference, work):
    ref_out, _, _ = reference
    out = work / "results" / "tiny.csv"
    assert run("--trials", "4", "--workers", "1").exit_code == 0
    res = run("--trials", "6", "--workers", "2", "--resume")
    assert res.exit_code == 0, res.output
    assert "4 trials kept" in res.stderr
    assert without_timing(out) == without_timing(ref_out)


def test_resume_of_nothing_starts_a_run(reference, work):
    res = run("--workers", "1", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(work / "results" / "tiny.csv") == without_timing(reference[0])


def _edit_csv(path: Path, column: str, value: str) -> None:
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    i = table[0].index(column)
    for r in table[1:]:
        r[i] = value
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(table)


@pytest.mark.parametrize(
    "edit, message",
    [
        (
            lambda p: _edit_csv(p, "config_hash", "0123456789abcdef"),
            "cannot resume {out}: it was written with another config or likelihood file (config_hash "
            "0123456789abcdef, this run's {h}); use another --out, or --force to overwrite it",
        ),
        (
            lambda p: _edit_csv(p, "config", "octagon"),
            "cannot resume {out}: it holds results of config 'octagon', this run is of 'tiny'; use another "
            "--out, or --force to overwrite it",
        ),
        (
            lambda p: p.write_text(p.read_text().replace("step_ms_max", "step_ms_p99", 1)),
            "cannot resume {out}: its columns differ from this run's (missing step_ms_max; extra step_ms_p99); "
            "use another --out, or --force to overwrite it",
        ),
        (
            lambda p: p.write_text(p.read_text().replace(",config_hash", "", 1)),
            "cannot resume {out}: its columns differ from this run's (missing config_hash); use another "
            "--out, or --force to overwrite it",
        ),
    ],
    ids=["config_hash", "config", "renamed column", "missing column"],
)
def test_resume_refuses_other_files(reference, work, edit, message):
    out, _ = _copy_reference(reference, work)
    edit(out)
    before = {p: p.read_bytes() for p in (work / "results").iterdir()}
    res = run("--workers", "1", "--resume")
    assert res.exit_code == 2
    h = rows(reference[0])[0]["config_hash"]
    assert res.stderr == "error: " + message.format(out=Path("results/tiny.csv"), h=h) + "\n"
    assert {p: p.read_bytes() for p in (work / "results").iterdir()} == before


def test_resume_refuses_rows_this_run_would_not_produce(reference, work):
    _copy_reference(reference, work)
    res = run("--workers", "1", "--resume", "--strategy", "random")
    assert res.exit_code == 2
    assert res.stderr.startswith(f"error: cannot resume {Path('results/tiny.csv')}: it has rows this run would "
                                 "not produce, e.g. gmm planned/merged_upper_bound at threshold 17.5°")  # fmt: skip
    res = run("--workers", "1", "--resume", "--trials", "3")
    assert "e.g. trial 3 (this run has trials 0..2)" in res.stderr and res.exit_code == 2


def test_interrupt_keeps_finished_trials_and_says_how_to_resume(reference, work, monkeypatch):
    real = rn.run_trial_thresholds

    def interrupted_at_trial_3(setup, trial, *args, **kwargs):
        if trial == 3:
            raise KeyboardInterrupt
        return real(setup, trial, *args, **kwargs)

    monkeypatch.setattr(rn, "run_trial_thresholds", interrupted_at_trial_3)
    res = run("--workers", "1", "--steps", "results/steps.csv")
    assert res.exit_code == 130
    assert res.stderr.strip().splitlines()[-1] == (
        "interrupted after 3 of 6 trials; finish with: avp run-trials tiny.yaml --trials 6 --strategy random "
        "--strategy planned --estimator gmm --planner merged_upper_bound --threshold 17.5 --threshold 27.5 "
        "--out results/tiny.csv --steps results/steps.csv --resume"
    )
    out = work / "results" / "tiny.csv"
    assert sorted({int(r["trial"]) for r in rows(out)}) == [0, 1, 2] and len(rows(out)) == 12
    prov = json.loads(rn.sidecar_paths(out)[1].read_text())
    assert prov["complete"] is False and prov["interrupted"] is True and prov["trials_finished"] == 3
    monkeypatch.setattr(rn, "run_trial_thresholds", real)
    res = run("--workers", "2", "--steps", "results/steps.csv", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(out) == without_timing(reference[0])
    assert without_timing(work / "results" / "steps.csv") == without_timing(reference[1])


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_real_kill_of_a_parallel_run_then_resume(trained, tmp_path, sig):
    """A real `avp run-trials --workers 2` process stopped by a signal, then resumed."""
    cfg_path, lik = trained
    avp = Path(sys.executable).with_name("avp")
    out, full = tmp_path / "killed.csv", tmp_path / "full.csv"
    base = [str(avp), "run-trials", str(cfg_path), "--likelihoods", str(lik), "--trials", "120", "--workers", "2",
            "--no-progress"]  # fmt: skip
    proc = subprocess.Popen([*base, "--out", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline and (not out.exists() or len(out.read_text().splitlines()) < 20):
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted after " in err and f"--out {out} --resume" in err
    n = len({r["trial"] for r in rows(out)})
    assert 0 < n < 120
    assert subprocess.run([*base, "--out", str(out), "--resume"], capture_output=True).returncode == 0
    assert subprocess.run([*base, "--out", str(full)], capture_output=True).returncode == 0
    assert without_timing(out) == without_timing(full)
