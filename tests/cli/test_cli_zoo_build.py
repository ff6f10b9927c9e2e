"""One command line: `avp zoo plan|run|table|diagnose` and `avp build CONFIG`, and their older entry points
(`python -m avp_cli.zoo`, `python -m avp_cli.sensors.image.build`) as the same commands."""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from helpers import ROOT
from helpers.image import copied_jam_tin
from typer.testing import CliRunner

from avp_cli.cli.main import app

PY = sys.executable


def snapshot(root: Path) -> list:
    return sorted((str(p.relative_to(root)), p.stat().st_size) for p in root.rglob("*"))


@pytest.mark.parametrize(
    ("args", "shown"),
    [
        (["zoo", "--help"], ["plan", "run", "table", "diagnose"]),
        (["zoo", "run", "--help"], ["--out", "--trials", "--movement-cost", "--workers", "--lookahead", "--progress"]),
        (["zoo", "plan", "--help"], ["--out", "--avp", "--lookahead-candidates"]),
        (["zoo", "table", "--help"], ["--csv"]),
        (["zoo", "diagnose", "--help"], ["--table", "--figure", "--save", "--load"]),
        (["build", "--help"], ["CONFIG", "--figures", "--retrain"]),
    ],
)
def test_the_help_of_each_command_names_its_options(args, shown):
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert all(s in res.stdout for s in shown), res.stdout


def test_the_older_entry_points_are_the_same_commands():
    """`python -m avp_cli.zoo` runs the `avp zoo` app, whose library names stay importable from it; the image
    build's module entry point has the options of `avp build`."""
    import avp_cli.zoo as old
    from avp_cli.cli.commands import zoo as commands
    from avp_cli.studies import zoo as study

    assert old.app is commands.app and old.zoo_table is study.zoo_table and old.plan_commands is study.plan_commands
    res = subprocess.run([PY, "-m", "avp_cli.zoo", "run", "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "--movement-cost" in res.stdout
    res = subprocess.run(
        [PY, "-m", "avp_cli.sensors.image.build", "--help"], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0 and "--figures" in res.stdout and "--retrain" in res.stdout


def test_build_refuses_a_bad_config_naming_it_like_its_module_entry_point(tmp_path, monkeypatch, capsys):
    """A copied image config whose label is missing: `avp build` prints the message of `python -m
    avp_cli.sensors.image.build`, exits 2 and writes nothing; so does a config that does not exist."""
    from avp_cli.sensors.image.build import main

    cfg, message = copied_jam_tin(tmp_path)
    want = f"error: {message}\n"
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    res = CliRunner().invoke(app, ["build", str(cfg), "--figures", str(tmp_path / "figures")])
    assert (res.exit_code, res.stderr) == (2, want)
    assert main([str(cfg), "--figures", str(tmp_path / "figures")]) == 2
    assert capsys.readouterr().err == want
    res = CliRunner().invoke(app, ["build", "nope.yaml"])
    assert (res.exit_code, res.stderr) == (2, "error: nope.yaml: no such config file\n")
    assert snapshot(tmp_path) == before


def test_zoo_run_refuses_a_bad_config_or_option_before_writing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    good = ROOT / "configs" / "zoo" / "square.yaml"
    res = CliRunner().invoke(app, ["zoo", "run", str(good), "nope.yaml", "--out", "zoo"])
    assert (res.exit_code, res.stderr) == (2, "error: nope.yaml: no such config file\n")
    res = CliRunner().invoke(app, ["zoo", "run", str(good), "--out", "zoo", "--movement-cost", "-1"])
    assert (res.exit_code, res.stderr) == (2, "error: --movement-cost must be ≥ 0, --trials and --workers ≥ 1\n")
    assert list(tmp_path.iterdir()) == []


def _tiny_zoo_config(folder: Path) -> Path:
    """configs/zoo/square.yaml with few likelihood samples, two components and at most 3 views."""
    d = yaml.safe_load((ROOT / "configs" / "zoo" / "square.yaml").read_text())
    d["name"] = "zoo_tiny"
    d["likelihood"].update(samples=3000, max_components=2)
    d["trials"]["max_views"] = 3
    path = folder / "tiny.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def _rows(csv: Path) -> pd.DataFrame:
    """The rows of a results CSV without the timing columns."""
    df = pd.read_csv(csv)
    return df.drop(columns=[c for c in df.columns if "_ms" in c or c.startswith("wall")])


def test_zoo_run_writes_the_files_and_rows_of_the_plans_commands(tmp_path, monkeypatch):
    """`avp zoo run` trains the config once and runs every variant in-process: the same files (paths, resolved
    configs) and the same rows (timings aside) as the `avp …` commands `avp zoo plan` prints, run one by one;
    run again, it keeps every finished trial."""
    monkeypatch.chdir(tmp_path)
    cfg = _tiny_zoo_config(tmp_path)
    opts = ["--trials", "2", "--workers", "1", "--lookahead", "zoo_tiny", "--lookahead-trials", "1"]
    res = CliRunner().invoke(app, ["zoo", "run", str(cfg), "--out", "new", "--no-progress", *opts])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "data" / "likelihoods" / "zoo_tiny.npz").is_file()
    assert res.stderr.endswith("s wall\n") and "zoo: 5 runs (0 already finished) into new in" in res.stderr
    res = CliRunner().invoke(app, ["zoo", "plan", str(cfg), "--out", "old", *opts])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert len(lines) == 6
    for line in lines:
        args = shlex.split(line)
        assert args[0] == "avp"
        done = CliRunner().invoke(app, args[1:])
        assert done.exit_code == 0, (line, done.output)
    new, old = tmp_path / "new", tmp_path / "old"
    files = sorted(p.relative_to(new) for p in new.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(old) for p in old.rglob("*") if p.is_file())
    csvs = [f for f in files if f.suffix == ".csv"]
    assert len(csvs) == 5
    for f in csvs:
        pd.testing.assert_frame_equal(_rows(new / f), _rows(old / f), check_exact=True)
        assert (new / f"{f}.config.yaml").read_text() == (old / f"{f}.config.yaml").read_text()
    for f in (f for f in files if f.parts[0] == "configs"):
        assert (new / f).read_text() == (old / f).read_text()
    assert _rows(new / "zoo_tiny.base.csv")["strategy"].tolist().count("random") == 2 * 2  # trials × thresholds

    before = {f: (new / f).read_bytes() for f in csvs}
    res = CliRunner().invoke(app, ["zoo", "run", str(cfg), "--out", "new", "--no-progress", *opts])
    assert res.exit_code == 0, res.output
    assert "zoo: 5 runs (5 already finished) into new in" in res.stderr
    assert {f: (new / f).read_bytes() for f in csvs} == before
