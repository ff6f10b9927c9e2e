"""Command lines of the tiny config shared by the output, resume and engine tests, and the check that a refused
command changes no file."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from typer.testing import CliRunner

from avp_cli.cli.main import app
from helpers.tiny_run import digest, tree_digests

#: `avp run-trials` of the tiny config in its working directory: 2 trials in this process
RUN = ["run-trials", "tiny.yaml", "--no-progress", "--workers", "1", "--trials", "2"]
#: `avp sweep` of the tiny config: 1 trial at each of two revisit penalties, in this process
SWEEP = [
    "sweep",
    "tiny.yaml",
    "--no-progress",
    "--workers",
    "1",
    "--trials",
    "1",
    "--set",
    "planner.revisit_penalty=0,1",
]


def assert_refused(work: Path, args: list[str], message: str, outside: Path | None = None) -> None:
    """`avp args` exits 2 with `error: message` on stderr, and no file under `work` (nor `outside`) changes or
    appears (no OUT.runs/, no lock file left)."""
    before = tree_digests(work), None if outside is None else digest(outside)
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert res.stderr == f"error: {message}\n"
    assert (tree_digests(work), None if outside is None else digest(outside)) == before


def real_run_trials(tiny_trained: tuple[Path, Path], *args: str) -> list[str]:
    """The command line of a real `avp run-trials` process (this environment's avp) of the trained tiny config."""
    cfg_path, lik = tiny_trained
    return [str(Path(sys.executable).with_name("avp")), "run-trials", str(cfg_path), "--likelihoods", str(lik), *args]


def interrupt_at(monkeypatch, trial: int) -> Callable:
    """Make the engines' trial function raise KeyboardInterrupt (a Ctrl-C) when it starts trial `trial`;
    returns the real function (to put back with `monkeypatch.setattr`)."""
    from avp_cli.run.engines import base

    real = base.run_trial_thresholds

    def interrupted(setup, t, *args, **kwargs):
        if t == trial:
            raise KeyboardInterrupt
        return real(setup, t, *args, **kwargs)

    monkeypatch.setattr(base, "run_trial_thresholds", interrupted)
    return real
