"""Resume of `avp run-trials`: after a kill (torn lines wherever the cut falls), an interrupt or a full disk the
same command with --resume gives the files of an uninterrupted run; files of other runs or with hand-edited
cells are refused (exact messages, exit 2, every byte kept)."""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from helpers.commands import interrupt_at, real_run_trials
from helpers.tiny_run import (
    digest,
    rows,
    tiny_config_dict,
    tree_digests,
    without_timing,
)
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.run import runner as rn
from avp_cli.run.engines import base as engine_base

cli = CliRunner()


def run(*args: str):
    return cli.invoke(app, ["run-trials", "tiny.yaml", "--no-progress", *args])


# ---------------------------------------------------------------------------------------------- resume


def _copy_reference(tiny_reference, tiny_dir: Path) -> tuple[Path, Path]:
    ref_out, ref_steps, _ = tiny_reference
    out, steps = tiny_dir / "results" / "tiny.csv", tiny_dir / "results" / "tiny_steps.csv"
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
def test_resume_after_a_kill_equals_an_uninterrupted_run(tiny_reference, tiny_dir, with_steps):
    ref_out, ref_steps, _ = tiny_reference
    out, steps = _copy_reference(tiny_reference, tiny_dir)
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


def test_resume_with_missing_steps_redoes_those_trials(tiny_reference, tiny_dir):
    ref_out, ref_steps, _ = tiny_reference
    out, steps = _copy_reference(tiny_reference, tiny_dir)
    _simulate_kill(steps, {0, 5}, partial_trial=1)
    res = run("--workers", "1", "--out", str(out), "--steps", str(steps), "--resume")
    assert res.exit_code == 0, res.output
    assert "2 trials kept" in res.stderr
    assert without_timing(steps) == without_timing(ref_steps)
    assert without_timing(out) == without_timing(ref_out)


def test_resume_can_extend_the_trials(tiny_reference, tiny_dir):
    ref_out, _, _ = tiny_reference
    out = tiny_dir / "results" / "tiny.csv"
    assert run("--trials", "4", "--workers", "1").exit_code == 0
    res = run("--trials", "6", "--workers", "2", "--resume")
    assert res.exit_code == 0, res.output
    assert "4 trials kept" in res.stderr
    assert without_timing(out) == without_timing(ref_out)


def test_resume_of_nothing_starts_a_run(tiny_reference, tiny_dir):
    res = run("--workers", "1", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(tiny_dir / "results" / "tiny.csv") == without_timing(tiny_reference[0])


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
            "cannot resume {out}: its columns differ from this run's results columns (missing step_ms_max; extra "
            "step_ms_p99); use another --out, or --force to overwrite it",
        ),
        (
            lambda p: p.write_text(p.read_text().replace(",config_hash", "", 1)),
            "cannot resume {out}: its columns differ from this run's results columns (missing config_hash); use "
            "another --out, or --force to overwrite it",
        ),
    ],
    ids=["config_hash", "config", "renamed column", "missing column"],
)
def test_resume_refuses_other_files(tiny_reference, tiny_dir, edit, message):
    out, _ = _copy_reference(tiny_reference, tiny_dir)
    edit(out)
    before = {p: p.read_bytes() for p in (tiny_dir / "results").iterdir()}
    res = run("--workers", "1", "--resume")
    assert res.exit_code == 2
    h = rows(tiny_reference[0])[0]["config_hash"]
    assert res.stderr == "error: " + message.format(out=Path("results/tiny.csv"), h=h) + "\n"
    assert {p: p.read_bytes() for p in (tiny_dir / "results").iterdir()} == before


def test_resume_refuses_rows_this_run_would_not_produce(tiny_reference, tiny_dir):
    _copy_reference(tiny_reference, tiny_dir)
    res = run("--workers", "1", "--resume", "--strategy", "random")
    assert res.exit_code == 2
    assert res.stderr.startswith(
        f"error: cannot resume {Path('results/tiny.csv')}: it has results rows this "
        "run would not produce, e.g. gmm planned/merged_upper_bound at threshold 17.5°"
    )
    res = run("--workers", "1", "--resume", "--trials", "3")
    assert "e.g. trial 3 (this run has trials 0..2)" in res.stderr and res.exit_code == 2


def test_resume_redoes_a_trial_torn_inside_its_last_field(tiny_reference, tiny_dir):
    """A kill that cut a trial's last row inside its last field leaves a line with every field: it is still
    torn (no newline), so that trial is redone, not kept with a truncated value."""
    ref_out, _, _ = tiny_reference
    out, _ = _copy_reference(tiny_reference, tiny_dir)
    header, *body = out.read_text().splitlines(keepends=True)
    trial_col = next(csv.reader([header])).index("trial")
    of = lambda t: [line for line in body if next(csv.reader([line]))[trial_col] == str(t)]  # noqa: E731
    torn = of(2)[-1][:-4]  # the newline and the last 3 digits of step_ms_max
    assert len(next(csv.reader([torn]))) == len(next(csv.reader([header])))  # the field count still matches
    out.write_text(header + "".join(of(0) + of(1) + of(3) + of(2)[:-1]) + torn)
    res = run("--workers", "1", "--resume")
    assert res.exit_code == 0, res.output
    assert "3 trials kept from the earlier run" in res.stderr  # trials 0, 1, 3; not 2
    assert without_timing(out) == without_timing(ref_out)
    assert torn not in out.read_text()


def test_resume_redoes_a_trial_whose_last_step_is_torn(tiny_reference, tiny_dir):
    """The same in the steps file, whose last field is the posterior (quoted JSON with commas)."""
    ref_out, ref_steps, _ = tiny_reference
    out, steps = _copy_reference(tiny_reference, tiny_dir)
    text = steps.read_text()
    assert text.endswith(']"\n')
    steps.write_text(text[:-6])  # cut inside the posterior of trial 5's last step
    res = run("--workers", "1", "--steps", str(steps), "--resume")
    assert res.exit_code == 0, res.output
    assert "5 trials kept from the earlier run" in res.stderr
    assert without_timing(steps) == without_timing(ref_steps) and without_timing(out) == without_timing(ref_out)


def _edit_cell(path: Path, line: int, column: str, value: str) -> None:
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    table[line - 1][table[0].index(column)] = value
    with open(path, "w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(table)


@pytest.mark.parametrize(
    "which, line, column, value, message",
    [
        ("out", 5, "views", "7.5", "column views must be a whole number ≥ 1 (got '7.5')"),
        ("out", 25, "views", "7.5", "column views must be a whole number ≥ 1 (got '7.5')"),
        ("out", 3, "trial", "x", "column trial must be a whole number ≥ 0 (got 'x')"),
        ("out", 4, "class_correct", "yes", "column class_correct must be True or False (got 'yes')"),
        ("out", 6, "est_theta_deg", "", "column est_theta_deg must be a number (got '')"),
        ("out", 7, "views", "9", "column views is 9 but viewpoint_sequence has 3 viewpoints"),
        ("steps", 8, "step", "x", "column step must be a whole number ≥ 1 (got 'x')"),
        ("steps", 9, "posterior", "oops", "column posterior must be JSON in [] (got 'oops')"),
    ],
    ids=[
        "views 7.5",
        "last line views 7.5",
        "trial x",
        "bool",
        "empty float",
        "views vs sequence",
        "step x",
        "posterior",
    ],
)
def test_resume_refuses_hand_edited_cells(tiny_reference, tiny_dir, which, line, column, value, message):
    out, steps = _copy_reference(tiny_reference, tiny_dir)
    path = out if which == "out" else steps
    if column == "views" and value == "9":
        _edit_cell(path, line, "viewpoint_sequence", "0-1-2")
    _edit_cell(path, line, column, value)
    before = tree_digests(tiny_dir / "results")
    res = run("--workers", "1", "--steps", str(steps), "--resume")
    assert res.exit_code == 2
    option = "--out" if which == "out" else "--steps"
    shown = Path("results/tiny.csv") if which == "out" else steps
    assert res.stderr == (
        f"error: cannot resume {shown}: line {line}: {message}; use another {option}, or --force to overwrite it\n"
    )
    assert tree_digests(tiny_dir / "results") == before


def test_resume_refuses_a_steps_file_of_another_run(tiny_reference, tiny_dir):
    """The steps file is part of the run: a --steps file of another config, or with trials this run would not
    produce, is refused byte for byte, whether or not --out exists (it used to be truncated)."""
    _, ref_steps, _ = tiny_reference
    steps = tiny_dir / "theirs.csv"
    shutil.copy(ref_steps, steps)
    before = digest(steps)
    d = tiny_config_dict()
    d["trials"]["max_views"] = 2  # another config, same likelihoods
    (tiny_dir / "other.yaml").write_text(yaml.safe_dump(d))
    res = cli.invoke(
        app,
        [
            "run-trials",
            "other.yaml",
            "--likelihoods",
            "data/likelihoods/tiny.npz",
            "--no-progress",
            "--workers",
            "1",
            "--out",
            "new.csv",
            "--steps",
            str(steps),
            "--resume",
        ],
    )
    assert res.exit_code == 2
    theirs = rows(steps)[0]["config_hash"]
    assert res.stderr.startswith(
        f"error: cannot resume {steps}: it was written with another config or likelihood "
        f"file (config_hash {theirs}, this run's "
    )
    assert res.stderr.endswith("); use another --steps, or --force to overwrite it\n")
    res = run("--workers", "1", "--trials", "2", "--out", "new.csv", "--steps", str(steps), "--resume")
    assert res.exit_code == 2
    assert res.stderr.startswith(
        f"error: cannot resume {steps}: it has steps rows this run would not produce, e.g. "
        "trial 2 (this run has trials 0..1)"
    )
    assert digest(steps) == before and not (tiny_dir / "new.csv").exists()


class _FillsUp:
    """A file on a disk that fills up: write number `fail_at` writes half its text, then fails (ENOSPC)."""

    def __init__(self, f, fail_at: int):
        self.f, self.left = f, fail_at

    def write(self, text: str) -> int:
        self.left -= 1
        if self.left == 0:
            self.f.write(text[: len(text) // 2])
            self.f.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self.f.write(text)

    def flush(self) -> None:
        self.f.flush()

    def close(self) -> None:
        self.f.close()


RESUME = (
    "finish with: avp run-trials tiny.yaml --trials 6 --strategy random --strategy planned --estimator gmm "
    "--planner merged_upper_bound --threshold 17.5 --threshold 27.5 --out results/tiny.csv --resume"
)


def _sort_on_a_full_disk(path, keys):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize(
    "name, failing, finished",
    [
        ("_open_append", lambda real: lambda path: _FillsUp(real(path), fail_at=4), 3),
        ("sort_csv", lambda real: _sort_on_a_full_disk, 6),
    ],
    ids=["during the trials", "while sorting"],
)
def test_a_full_disk_keeps_the_finished_trials(tiny_reference, tiny_dir, monkeypatch, name, failing, finished):
    """A write that fails after the checks (disk full): exit 2, a message naming the file and the command that
    finishes the run; the finished trials are in the file, and that command completes it."""
    real = getattr(rn, name)
    monkeypatch.setattr(rn, name, failing(real))
    res = run("--workers", "1")
    assert res.exit_code == 2
    assert res.stderr == (
        f"error: cannot write {Path('results/tiny.csv')}: No space left on device; {finished} of "
        f"6 trials are finished in {Path('results/tiny.csv')}; once it can be written, {RESUME}\n"
    )
    out = tiny_dir / "results" / "tiny.csv"
    assert {r["trial"] for r in rows(out)[: 4 * finished]} == {str(t) for t in range(finished)}
    assert out.read_text().endswith("\n") == (finished == 6)  # a write cut short leaves a torn line
    prov = json.loads(rn.sidecar_paths(out)[1].read_text())
    assert prov["complete"] is False and prov["trials_finished"] == finished
    monkeypatch.setattr(rn, name, real)
    res = run("--workers", "1", "--resume")
    assert res.exit_code == 0, res.output
    assert f"{finished} trials kept" in res.stderr and without_timing(out) == without_timing(tiny_reference[0])


def test_interrupt_keeps_finished_trials_and_says_how_to_resume(tiny_reference, tiny_dir, monkeypatch):
    real = interrupt_at(monkeypatch, 3)
    res = run("--workers", "1", "--steps", "results/steps.csv")
    assert res.exit_code == 130
    assert res.stderr.strip().splitlines()[-1] == (
        "interrupted after 3 of 6 trials; finish with: avp run-trials tiny.yaml --trials 6 --strategy random "
        "--strategy planned --estimator gmm --planner merged_upper_bound --threshold 17.5 --threshold 27.5 "
        "--out results/tiny.csv --steps results/steps.csv --resume"
    )
    out = tiny_dir / "results" / "tiny.csv"
    assert sorted({int(r["trial"]) for r in rows(out)}) == [0, 1, 2] and len(rows(out)) == 12
    prov = json.loads(rn.sidecar_paths(out)[1].read_text())
    assert prov["complete"] is False and prov["interrupted"] is True and prov["trials_finished"] == 3
    monkeypatch.setattr(engine_base, "run_trial_thresholds", real)
    res = run("--workers", "2", "--steps", "results/steps.csv", "--resume")
    assert res.exit_code == 0, res.output
    assert without_timing(out) == without_timing(tiny_reference[0])
    assert without_timing(tiny_dir / "results" / "steps.csv") == without_timing(tiny_reference[1])


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_real_kill_of_a_parallel_run_then_resume(tiny_trained, tmp_path, sig):
    """A real `avp run-trials --workers 2` process stopped by a signal, then resumed."""
    out, full = tmp_path / "killed.csv", tmp_path / "full.csv"
    base = real_run_trials(tiny_trained, "--trials", "120", "--workers", "2", "--no-progress")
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
