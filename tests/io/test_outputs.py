"""The output policy, the lock and atomic writes (`avp_cli.io.outputs`), through the real commands.

Every refusal is checked for its exit code (2), its exact message and that no file changed (sha256 of every
file before and after)."""

from __future__ import annotations

import errno
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.commands import RUN, assert_refused, real_run_trials
from helpers.tiny_run import digest, listing, rows, tree_digests, without_timing
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.errors import UserError
from avp_cli.io import outputs
from avp_cli.io.outputs import Output, OutputLock, atomic_output, check_outputs, lock_path, sidecar_paths
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.run.runner import run_trials

cli = CliRunner()
ENOSPC = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def run(*args: str):
    return cli.invoke(app, ["run-trials", "tiny.yaml", "--no-progress", "--workers", "1", "--trials", "2", *args])


LIK = "data/likelihoods/tiny.npz"
INPUT = "an input of this command; give another file name"
LINK = "outputs are never written through a link (remove the link or give another file name)"


# ------------------------------------------------------------------------------------------ inputs, links


@pytest.mark.parametrize(
    "make, args, message",
    [
        (None, ["--likelihoods", LIK, "--out", LIK, "--force"], f"--out {LIK} is the likelihood file {LIK}, {INPUT}"),
        (None, ["--out", "tiny.yaml", "--force"], f"--out tiny.yaml is the config tiny.yaml, {INPUT}"),
        (None, ["--steps", LIK, "--force"], f"--steps {LIK} is the likelihood file {LIK}, {INPUT}"),
        (
            lambda w: (w / "link.csv").symlink_to(LIK),
            ["--out", "link.csv", "--force"],
            f"--out link.csv is a symbolic link to {LIK}; {LINK}",
        ),
        (
            lambda w: os.link(w / "tiny.yaml", w / "hard.csv"),
            ["--out", "hard.csv", "--force"],
            f"--out hard.csv is the config tiny.yaml, {INPUT}",
        ),
        (
            None,
            ["--steps", "results/tiny.csv.provenance.json"],
            "--steps results/tiny.csv.provenance.json is the run's provenance record; give another file name",
        ),
    ],
    ids=["out=likelihoods", "out=config", "steps=likelihoods", "symlink", "hard link", "steps=sidecar"],
)
def test_run_trials_never_writes_an_input_or_another_output(tiny_dir, make, args, message):
    if make is not None:
        make(tiny_dir)
    assert_refused(tiny_dir, [*RUN, *args], message)


def _device(tmp: Path) -> Path:
    """A character device that may safely be targeted: a /dev/null twin in `tmp` as root (who could replace
    a node), else /dev/null itself (whose directory others cannot write)."""
    if os.geteuid() != 0:
        return Path("/dev/null")
    node = tmp / "null"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("no permission to create a device node")
    return node


@pytest.mark.parametrize("kind", ["device", "fifo", "symlink to fifo", "dangling symlink"])
def test_run_trials_refuses_special_files_and_keeps_them(tiny_dir, kind):
    if kind == "device":
        target = _device(tiny_dir)
        path, what = str(target), "a character device"
    else:
        os.mkfifo(tiny_dir / "fifo")
        path, what = "fifo", "a FIFO"
        if kind != "fifo":
            (tiny_dir / "link").symlink_to(tiny_dir / ("fifo" if kind == "symlink to fifo" else "missing"))
            path = "link"
    message = f"--out {path} is {what}, not a regular file; give a CSV file name"
    if kind == "symlink to fifo":
        message = f"--out link is a symbolic link to {tiny_dir / 'fifo'}; {LINK}"
    if kind == "dangling symlink":
        message = f"--out link is a symbolic link to {tiny_dir / 'missing'}, which does not exist; give a file name"
    modes = {p: os.lstat(p).st_mode for p in (path, "fifo") if os.path.lexists(p)}
    assert_refused(tiny_dir, [*RUN, "--out", path, "--force"], message)
    assert {p: os.lstat(p).st_mode for p in modes} == modes  # still the same kind of file


def test_policy_refuses_dev_null():
    with pytest.raises(UserError, match="^--out /dev/null is a character device, not a regular file; give a file"):
        check_outputs([Output(Path("/dev/null"), "the results file", "--out", replace=True)])
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


# ------------------------------------------------------------------------------------------ files beside results


def _assert_refused_over_notes(tiny_dir, name: str, message: str) -> None:
    """With the user's notes at results/NAME, `avp run-trials` of the tiny config is refused with `message` and
    changes no file."""
    (tiny_dir / "results").mkdir()
    (tiny_dir / "results" / name).write_text("my notes\n")
    assert_refused(tiny_dir, RUN, message)


def test_sidecars_never_replace_an_unrelated_file(tiny_dir):
    message = (
        "results/tiny.csv.config.yaml already exists (the run's resolved config); add --force to "
        "overwrite it, or give another --out"
    )
    _assert_refused_over_notes(tiny_dir, "tiny.csv.config.yaml", message)


def test_outputs_of_one_stem_have_their_own_sidecars(tiny_dir):
    """Sidecars are named after the whole file name: r.csv and r.txt in one directory do not share them, and a
    config named r.config.yaml (the stem-named sidecar of r.csv) is not touched."""
    shutil.copy(tiny_dir / "tiny.yaml", tiny_dir / "r.config.yaml")
    config = digest(tiny_dir / "r.config.yaml")
    base = ["run-trials", "r.config.yaml", "--likelihoods", LIK, "--no-progress", "--workers", "1", "--trials", "2"]
    for out in ("r.csv", "r.txt"):
        res = cli.invoke(app, [*base, "--out", out])
        assert res.exit_code == 0, res.output
    assert digest(tiny_dir / "r.config.yaml") == config
    import json

    for out in ("r.csv", "r.txt"):
        cfg_yaml, prov = sidecar_paths(tiny_dir / out)
        assert cfg_yaml.is_file() and json.loads(prov.read_text())["results"] == out
    assert {"r.csv.config.yaml", "r.txt.config.yaml", "r.csv.provenance.json", "r.txt.provenance.json"} <= listing(
        tiny_dir
    )


# ------------------------------------------------------------------------------------------ writability


@pytest.mark.parametrize(
    "out, message",
    [
        ("tiny.yaml/r.csv", "--out tiny.yaml/r.csv: tiny.yaml is not a directory"),
        (
            "x" * 300 + ".csv",
            f"--out {'x' * 300}.csv: the name {'x' * 40}… is too long (304 bytes; this file system allows 255)",
        ),
        (
            "y" * 245 + ".csv",
            f"the run's resolved config {'y' * 245}.csv.config.yaml: the name {'y' * 40}… is too "
            "long (261 bytes; this file system allows 255)",
        ),
    ],
    ids=["parent is a file", "name too long", "sidecar name too long"],
)
def test_unwritable_outputs_are_refused_before_any_trial(tiny_dir, out, message):
    assert_refused(tiny_dir, [*RUN, "--out", out], message)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_a_read_only_directory_is_refused(tiny_dir):
    (tiny_dir / "ro").mkdir()
    os.chmod(tiny_dir / "ro", 0o555)
    try:
        assert_refused(
            tiny_dir, [*RUN, "--out", "ro/r.csv"], "--out ro/r.csv: cannot create files in ro (permission denied)"
        )
    finally:
        os.chmod(tiny_dir / "ro", 0o755)


def test_too_little_free_space_is_refused_before_any_trial(tiny_dir, monkeypatch):
    real = shutil.disk_usage
    monkeypatch.setattr(outputs.shutil, "disk_usage", lambda p: real(p)._replace(free=5000))
    need = outputs.MIN_FREE_BYTES + 2 * (2 * 4) * 200  # 2 trials × 4 (strategy, threshold), 200 bytes a row
    assert_refused(
        tiny_dir,
        RUN,
        f"--out results/tiny.csv: only 5,000 bytes free on the file system of {tiny_dir}; "
        f"writing needs at least {need:,} bytes",
    )


def test_outputs_get_the_umask_permissions(tiny_dir):
    old = os.umask(0o027)
    try:
        res = run("--steps", "results/steps.csv")
        assert res.exit_code == 0, res.output
        written = ["tiny.csv", "steps.csv", "tiny.csv.config.yaml", "tiny.csv.provenance.json"]
        assert {n: stat.S_IMODE(os.stat(tiny_dir / "results" / n).st_mode) for n in written} == dict.fromkeys(
            written, 0o640
        )
        os.chmod(tiny_dir / "results" / "tiny.csv", 0o604)  # a replaced file keeps its own permissions
        assert run("--force").exit_code == 0
        assert stat.S_IMODE(os.stat(tiny_dir / "results" / "tiny.csv").st_mode) == 0o604
    finally:
        os.umask(old)


def test_atomic_output_leaves_the_file_or_nothing(tmp_path):
    path = tmp_path / "f.txt"
    path.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_output(path, "w") as f:
        f.write("new\n")
        raise RuntimeError
    assert path.read_text() == "old\n" and listing(tmp_path) == {"f.txt"}
    link = tmp_path / "link.txt"
    link.symlink_to(path)
    with pytest.raises(OSError) as exc:  # never through a link: the target and the link stay as they were
        outputs.write_atomic(link, "new\n")
    assert exc.value.errno == errno.ELOOP and exc.value.filename == str(link)
    assert exc.value.strerror == f"it is a symbolic link to {path} (outputs are never written through a link)"
    assert link.is_symlink() and path.read_text() == "old\n" and listing(tmp_path) == {"f.txt", "link.txt"}


# ------------------------------------------------------------------------------------------ train-likelihoods


@pytest.fixture
def train_work(tiny_dir, monkeypatch):
    """`tiny_dir` where training is replaced by loading the trained file (the policy is what is tested)."""
    from avp_cli.sensors.synthetic import training

    table = LikelihoodTable.load(tiny_dir / LIK)
    calls = []
    monkeypatch.setattr(
        training, "train_likelihoods", lambda cfg, progress=False, sensor=None: calls.append(1) or table
    )
    return tiny_dir, calls


@pytest.mark.parametrize("extra", [[], ["--force"], ["--if-needed"]])
def test_train_never_writes_its_config(train_work, extra):
    tiny_dir, calls = train_work
    assert_refused(
        tiny_dir,
        ["train-likelihoods", "tiny.yaml", "--out", "tiny.yaml", *extra],
        f"--out tiny.yaml is the config tiny.yaml, {INPUT}",
    )
    assert calls == []


def test_train_refuses_an_existing_out_without_force(train_work):
    tiny_dir, calls = train_work
    (tiny_dir / "old.npz").write_bytes(b"an older file\n")
    assert_refused(
        tiny_dir,
        ["train-likelihoods", "tiny.yaml", "--out", "old.npz"],
        "old.npz already exists; add --force to overwrite it, or --if-needed to keep it when it is up to date",
    )
    res = cli.invoke(app, ["train-likelihoods", "tiny.yaml", "--out", "old.npz", "--force"])
    assert res.exit_code == 0, res.output
    assert LikelihoodTable.load(tiny_dir / "old.npz").metadata == LikelihoodTable.load(tiny_dir / LIK).metadata
    assert calls == [1]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--out", "tiny.yaml/x.npz"], "--out tiny.yaml/x.npz: tiny.yaml is not a directory"),
        (["--out", "data"], "--out data is a directory; give a .npz file name"),
        (
            ["--out", "x.npz", "--plot", "tiny.yaml"],
            "--plot tiny.yaml is a file; give a directory (it is created if missing)",
        ),
        (["--out", "x.npz", "--plot", "tiny.yaml/plots"], "--plot tiny.yaml/plots: tiny.yaml is not a directory"),
    ],
)
def test_train_checks_its_outputs_before_training(train_work, args, message):
    tiny_dir, calls = train_work
    assert_refused(tiny_dir, ["train-likelihoods", "tiny.yaml", *args], message)
    assert calls == []


def test_train_disk_full_on_save_keeps_the_old_file(train_work, monkeypatch):
    tiny_dir, _ = train_work
    before = digest(tiny_dir / LIK)

    def full(self, path):
        raise ENOSPC

    monkeypatch.setattr(LikelihoodTable, "save", full)
    res = cli.invoke(app, ["train-likelihoods", "tiny.yaml", "--force"])
    assert res.exit_code == 2
    assert res.stderr.startswith(f"error: cannot write {LIK}: No space left on device; the ")
    assert res.stderr.endswith(" s of training were not saved and the existing file is unchanged\n")
    assert digest(tiny_dir / LIK) == before and not (tiny_dir / "data" / "likelihoods" / ".tiny.npz.lock").exists()


# ------------------------------------------------------------------------------------------ report --out


def test_report_out_never_writes_its_inputs(tiny_dir):
    assert run().exit_code == 0
    (tiny_dir / "rep").mkdir()
    shutil.copy(tiny_dir / "results" / "tiny.csv", tiny_dir / "rep" / "table1.csv")
    assert_refused(
        tiny_dir,
        ["report", "rep/table1.csv", "--out", "rep"],
        f"the file written into --out rep/table1.csv is a results file rep/table1.csv, {INPUT}",
    )
    assert_refused(
        tiny_dir,
        ["report", "results/tiny.csv", "--out", "tiny.yaml"],
        "--out tiny.yaml is a file; give a directory (it is created if missing)",
    )


# ------------------------------------------------------------------------------------------ the lock


def _in_use(path: str, pid: int, option: str = "--out") -> str:
    return f"{path} is in use by another avp run (PID {pid}); wait for it to finish, or give another {option}"


@pytest.mark.parametrize("extra", [[], ["--force"], ["--resume"]])
def test_a_locked_output_is_refused_naming_the_holder(tiny_dir, extra):
    (tiny_dir / "results").mkdir()
    with OutputLock([(Path("results/tiny.csv"), "--out")]):
        assert lock_path(Path("results/tiny.csv")).read_text() == f"{os.getpid()}\n"
        assert_refused(tiny_dir, [*RUN, *extra], _in_use("results/tiny.csv", os.getpid()))
    assert listing(tiny_dir / "results") == set()  # the lock file goes with its lock
    with OutputLock([(Path("s.csv"), "--steps")]):
        assert_refused(tiny_dir, [*RUN, "--steps", "s.csv"], _in_use("s.csv", os.getpid(), "--steps"))


def test_a_stale_lock_does_not_block(tiny_dir):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tiny_dir / "results").mkdir()
    (tiny_dir / "results" / ".tiny.csv.lock").write_text(f"{dead.pid}\n")  # left by a killed run
    res = run()
    assert res.exit_code == 0, res.output
    assert listing(tiny_dir / "results") == {"tiny.csv", "tiny.csv.config.yaml", "tiny.csv.provenance.json"}


def test_an_unrelated_file_named_like_the_lock_is_kept(tiny_dir):
    lock = lock_path(Path("results/tiny.csv"))
    message = f"{lock} exists and is not an avp lock file; remove it or give another --out"
    _assert_refused_over_notes(tiny_dir, ".tiny.csv.lock", message)


def test_outputs_are_checked_again_under_the_lock(tiny_dir):
    """A file created between `prepare` and `execute` (by a run that has finished since) is not replaced."""
    from avp_cli.run import runner

    plan = runner.prepare(load_config("tiny.yaml"), Path(LIK), trials=2, workers=1)
    (tiny_dir / "results").mkdir()
    (tiny_dir / "results" / "tiny.csv").write_text("another run's rows\n")
    with pytest.raises(UserError, match="already exists; add --resume to finish that run or --force"):
        runner.execute(plan)
    assert (tiny_dir / "results" / "tiny.csv").read_text() == "another run's rows\n"


def test_a_resume_scans_again_under_the_lock_if_the_files_changed(tiny_dir):
    from avp_cli.run import runner

    assert run().exit_code == 0
    plan = runner.prepare(load_config("tiny.yaml"), Path(LIK), trials=2, workers=1, resume=True)
    assert plan.reuse.all()
    out = tiny_dir / "results" / "tiny.csv"
    out.write_text(out.read_text().replace(plan.config_hash, "0123456789abcdef"))  # another run, since
    before = tree_digests(tiny_dir)
    with pytest.raises(UserError, match="it was written with another config or likelihood file"):
        runner.execute(plan)
    assert tree_digests(tiny_dir) == before


def test_a_second_run_on_the_same_out_is_refused_at_once(tiny_trained, tmp_path):
    """Two real `avp run-trials` processes on one --out: the second (with --force, or --resume) is refused
    while the first runs, naming its PID; the first then completes with all its rows."""
    cfg_path, lik = tiny_trained
    out = tmp_path / "r.csv"
    base = real_run_trials(tiny_trained, "--workers", "1", "--no-progress", "--trials", "6", "--out", str(out))
    first = subprocess.Popen(base, stderr=subprocess.PIPE, text=True)
    lock = lock_path(out)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (lock.exists() and lock.read_text() == f"{first.pid}\n"):
        time.sleep(0.002)
    first.send_signal(signal.SIGSTOP)  # hold it inside its run while the second ones start
    try:
        assert lock.exists(), "the first run finished before it could be held"
        seconds = [
            subprocess.Popen([*base, extra], stderr=subprocess.PIPE, text=True) for extra in ("--force", "--resume")
        ]
        for second in seconds:
            _, err = second.communicate(timeout=60)
            assert second.returncode == 2
            assert err == f"error: {_in_use(str(out), first.pid)}\n"
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=60)
    assert first.returncode == 0, err
    ref = tmp_path / "ref.csv"
    run_trials(load_config(cfg_path), lik, trials=6, workers=1, out=ref)
    assert len(rows(out)) == 6 * 4 and without_timing(out) == without_timing(ref)
    assert not lock.exists()


def test_a_lock_removes_the_folders_it_made_when_nothing_was_written(tmp_path):
    (tmp_path / "kept").mkdir()
    with outputs.OutputLock([(tmp_path / "a" / "b" / "x.csv", "--out"), (tmp_path / "kept" / "y.csv", "--steps")]):
        assert (tmp_path / "a" / "b").is_dir()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"]  # a/ and a/b/ made and removed; kept/ stays
    with outputs.OutputLock([(tmp_path / "c" / "x.csv", "--out")]):
        (tmp_path / "c" / "x.csv").write_text("row\n")
    assert (tmp_path / "c" / "x.csv").read_text() == "row\n"  # a folder holding an output stays
