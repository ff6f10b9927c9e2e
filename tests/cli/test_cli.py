"""The top-level commands through their real entry point: help, bench, and retraining only when needed."""

from __future__ import annotations

import json
import math

import pytest
import yaml
from helpers import ROOT
from typer.testing import CliRunner

from avp_cli.cli.main import app


def test_help_lists_every_command():
    res = CliRunner().invoke(app, ["--help"])
    assert res.exit_code == 0
    for name in ("train-likelihoods", "run-trials", "report", "bench"):
        assert name in res.stdout


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = yaml.safe_load((ROOT / "configs" / "octagon.yaml").read_text())
    d["likelihood"].update(samples=2000, max_components=2)
    d["trials"]["max_views"] = 3
    work = tmp_path_factory.mktemp("cli")
    cfg = work / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(d))
    lik = work / "tiny.npz"
    res = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(lik)])
    assert res.exit_code == 0, res.stderr
    return cfg, lik, d


def test_train_if_needed_skips_an_up_to_date_file_and_retrains_a_stale_one(tiny, tmp_path):
    cfg, lik, d = tiny
    before = lik.read_bytes()
    res = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(lik), "--if-needed"])
    assert res.exit_code == 0
    assert "is up to date" in res.stderr and lik.read_bytes() == before
    d2 = dict(d, seed=d["seed"] + 1)
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump(d2))
    copy = tmp_path / "copy.npz"
    copy.write_bytes(before)
    res = CliRunner().invoke(app, ["train-likelihoods", str(other), "--out", str(copy), "--if-needed"])
    assert res.exit_code == 0
    assert "is stale: retraining" in res.stderr and copy.read_bytes() != before


def test_bench_json_has_the_phase_medians(tiny):
    cfg, lik, _ = tiny
    res = CliRunner().invoke(app, ["bench", str(cfg), "--likelihoods", str(lik), "--steps", "5", "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["steps"] == 5 and out["backend"] == "numba" and out["reduce_ms"] is None
    phases = ("update_ms", "estimate_ms", "plan_ms", "step_ms", "step_ms_p90", "random_step_ms", "random_step_ms_p90")
    for run in (out, out["numpy"]):  # the numpy reference timed in the same run
        assert all(math.isfinite(run[k]) and run[k] > 0 for k in phases), run
        # a step's time is the sum of its phases' (per step, then the median): arithmetic, not a race of timings
        assert run["step_ms"] >= run["plan_ms"] and run["random_step_ms"] >= max(run["update_ms"], run["estimate_ms"])
    reduce_ms = out["numpy"]["reduce_ms"]
    assert out["numpy"]["backend"] == "numpy" and math.isfinite(reduce_ms) and reduce_ms > 0
    assert out["speedup"]["step"] == out["numpy"]["step_ms"] / out["step_ms"]


def test_bench_refuses_an_unknown_backend(tiny):
    cfg, lik, _ = tiny
    res = CliRunner().invoke(app, ["bench", str(cfg), "--likelihoods", str(lik), "--backend", "cuda"])
    assert res.exit_code == 2
    assert "Invalid value for '--backend': must be one of numba, numpy (got 'cuda')" in res.stderr


def test_bench_compare_json_rows(tiny):
    cfg, lik, _ = tiny
    args = [
        "bench",
        str(cfg),
        "--likelihoods",
        str(lik),
        "--compare",
        "--steps",
        "4",
        "--trials",
        "1",
        "--particles",
        "60",
        "--workers",
        "1",
        "--json",
    ]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.stderr
    rows = json.loads(res.stdout)["rows"]
    assert [(r["estimator"], r["planner"], r["particles"]) for r in rows] == [
        ("gmm", "merged_upper_bound", None),
        ("gmm", "mutual_information", None),
        ("particles", "parzen", 60),
        ("particles", "mutual_information", 60),
    ]
    assert rows[0]["ratio_to_gmm"] == 1.0


def test_bench_refuses_a_missing_likelihood_file(tiny, tmp_path):
    cfg, _, _ = tiny
    missing = tmp_path / "none.npz"
    res = CliRunner().invoke(app, ["bench", str(cfg), "--likelihoods", str(missing)])
    assert res.exit_code == 2
    assert res.stderr == (
        f"error: likelihood file {missing} does not exist; run: avp train-likelihoods {cfg} --out {missing}\n"
    )


def test_version_names_the_package_and_the_commit_of_the_checkout():
    import avp_cli
    from avp_cli.io.provenance import git_commit

    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0
    commit, _ = git_commit()
    assert res.stdout.startswith(f"avp {avp_cli.__version__}")
    if commit is not None:
        assert f"(git {commit[:12]}" in res.stdout
