"""The real `avp` entry point and its standard output: a stdout that cannot be written (``> /dev/full``) ends any
command with exit code 2 and one line on stderr, no traceback; a writable one gets exactly what the command
prints."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT
from typer.testing import CliRunner

from avp_cli.cli.main import app

AVP = Path(sys.executable).with_name("avp")  # the console script of the editable install
RESULTS = ROOT / "tests" / "data" / "octagon_50_trials.csv"
FULL = Path("/dev/full")


def _avp(args: list[str], stdout, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(AVP), *args], stdout=stdout, stderr=subprocess.PIPE, text=True, cwd=cwd, timeout=120)


@pytest.mark.skipif(not FULL.exists(), reason="needs /dev/full (Linux)")
@pytest.mark.parametrize("args", [["--version"], ["--help"], ["report", str(RESULTS)], ["report", "--help"]])
def test_a_full_stdout_ends_the_command_with_exit_2_and_one_line(args, tmp_path):
    with FULL.open("w") as full:
        res = _avp(args, full, tmp_path)
    assert res.returncode == 2
    assert res.stderr == "error: cannot write to the standard output (No space left on device)\n"
    assert list(tmp_path.iterdir()) == []


def test_a_writable_stdout_gets_what_the_command_prints(tmp_path):
    out = tmp_path / "out.md"
    with out.open("w") as f:
        res = _avp(["report", str(RESULTS)], f, tmp_path)
    assert res.returncode == 0 and res.stderr == ""
    expected = CliRunner().invoke(app, ["report", str(RESULTS)])
    assert expected.exit_code == 0 and out.read_text() == expected.stdout
