"""Defaults that work on a fresh clone: `avp run-trials CONFIG` and `avp sweep CONFIG` train the missing default
likelihood file (data/likelihoods/NAME.npz) first, saying so on stderr; an explicitly given --likelihoods FILE
that is missing stays an error, and a refused run trains nothing. Each test runs in its own working directory
(tmp_path), so nothing is trained into the repository."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from helpers.tiny_run import rows, tree_digests, without_timing
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.models.likelihood import retrain_reason

cli = CliRunner()
DEFAULT = Path("data") / "likelihoods" / "tiny.npz"
NOTE = "note: data/likelihoods/tiny.npz does not exist: training it first, as `avp train-likelihoods tiny.yaml` does"


@pytest.fixture
def fresh(tmp_path, tiny_trained, monkeypatch) -> Path:
    """The working directory with tiny.yaml only: no data/likelihoods/tiny.npz."""
    shutil.copy(tiny_trained[0], tmp_path / "tiny.yaml")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_run_trials_trains_the_missing_default_file_first_with_a_progress_bar(fresh, tiny_trained):
    res = cli.invoke(app, ["run-trials", "tiny.yaml", "--trials", "2", "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert res.stderr.startswith(NOTE + "\n")
    assert "fitting likelihoods" in res.stderr and f"wrote {DEFAULT} in " in res.stderr  # the bar, the file
    assert res.stdout == ""  # the training summary went to stderr with the rest
    assert retrain_reason(load_config(fresh / "tiny.yaml"), DEFAULT) is None
    # the rows are those of the same run on the likelihoods `avp train-likelihoods` trained
    again = cli.invoke(
        app,
        [
            "run-trials",
            "tiny.yaml",
            "--trials",
            "2",
            "--workers",
            "1",
            "--no-progress",
            "--likelihoods",
            str(tiny_trained[1]),
            "--out",
            "given.csv",
        ],
    )
    assert again.exit_code == 0, again.output
    assert len(rows(fresh / "results" / "tiny.csv")) == 2 * 4
    assert without_timing(fresh / "results" / "tiny.csv") == without_timing(fresh / "given.csv")  # config_hash too
    # now it exists: no second training
    third = cli.invoke(
        app, ["run-trials", "tiny.yaml", "--trials", "1", "--workers", "1", "--no-progress", "--out", "third.csv"]
    )
    assert third.exit_code == 0 and "does not exist" not in third.stderr


@pytest.mark.parametrize(
    "command", [["run-trials", "tiny.yaml"], ["sweep", "tiny.yaml", "--set", "planner.revisit_penalty=0,2"]]
)
def test_a_missing_likelihoods_file_given_explicitly_stays_an_error(fresh, command):
    before = tree_digests(fresh)
    res = cli.invoke(app, [*command, "--trials", "2", "--workers", "1", "--likelihoods", "nope.npz"])
    assert res.exit_code == 2
    assert res.stderr == (
        "error: likelihood file nope.npz does not exist; run: avp train-likelihoods tiny.yaml --out nope.npz\n"
    )
    assert tree_digests(fresh) == before


@pytest.mark.parametrize(
    "command, message",
    [
        (["run-trials", "tiny.yaml", "--threshold", "-1"], "--threshold must be a positive angle in degrees (got -1)"),
        (
            ["sweep", "tiny.yaml", "--set", "planner.revisit_penalty=0,-1"],
            "--set planner.revisit_penalty=0,-1: planner.revisit_penalty: Input should be greater than or equal to 0 "
            "(got -1)",
        ),
    ],
)
def test_a_refused_run_trains_nothing(fresh, command, message):
    before = tree_digests(fresh)
    res = cli.invoke(app, [*command, "--workers", "1"])
    assert res.exit_code == 2
    assert res.stderr == f"error: {message}\n"
    assert tree_digests(fresh) == before and not (fresh / "data").exists()


def test_sweep_trains_the_missing_default_file_first(fresh, tiny_trained):
    args = ["sweep", "tiny.yaml", "--set", "planner.revisit_penalty=0,2", "--trials", "2", "--workers", "1"]
    res = cli.invoke(app, [*args, "--out", "sweep.csv"])
    assert res.exit_code == 0, res.output
    assert f"training its likelihoods into {DEFAULT}" in res.stderr and "fitting likelihoods" in res.stderr
    assert retrain_reason(load_config(fresh / "tiny.yaml"), DEFAULT) is None
    given = cli.invoke(app, [*args, "--no-progress", "--likelihoods", str(tiny_trained[1]), "--out", "given.csv"])
    assert given.exit_code == 0, given.output
    assert len(rows(fresh / "sweep.csv")) == 2 * 2 * 4
    assert without_timing(fresh / "sweep.csv") == without_timing(fresh / "given.csv")
