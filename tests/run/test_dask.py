"""`avp run-trials --scheduler` and `avp sweep --scheduler` on Dask: the rows of the process pool, resume,
a worker killed mid-run, the client killed, an unreachable scheduler and a worker of other code refused
(exact messages, exit 2, nothing written), a port that answers but not as Dask refused within a bounded wait,
the job key naming everything a worker keeps a setup by, and no dask import without --scheduler.

Clusters are `distributed.LocalCluster`s on 127.0.0.1 (or a scheduler of one with a `dask worker` process on
127.0.0.1), started and shut down by the tests; every wait is bounded. The fast tests share one local:2
cluster (a `session` held for the module: the runs with --scheduler local:2 use it)."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers.processes import descendants
from helpers.tiny_run import rows, tree_digests, without_timing
from typer.testing import CliRunner

import avp_cli
from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.io import provenance
from avp_cli.run import runner as rn
from avp_cli.run.engines import dask as dask_engine
from avp_cli.run.engines.base import TrialJob, TrialRunner
from avp_cli.run.records import TIMING_COLUMNS, result_columns, step_columns

pytest.importorskip("distributed")

cli = CliRunner()
LONG = 60  # trials of the runs that are killed


@pytest.fixture(scope="module")
def cluster():
    """A local:2 cluster (two worker processes on 127.0.0.1) for the module, shut down at its end."""
    with dask_engine.session("local:2") as s:
        yield s


@pytest.fixture(scope="module")
def reference_long(tmp_path_factory, tiny_trained):
    cfg_path, lik = tiny_trained
    out = tmp_path_factory.mktemp("dask_ref_long") / "ref.csv"
    rn.run_trials(load_config(cfg_path), lik, config_path=cfg_path, trials=LONG, workers=2, out=out)
    return out


def run(*args: str):
    return cli.invoke(app, ["run-trials", "tiny.yaml", "--no-progress", *args])


# ---------------------------------------------------------------------------------------------- same rows


def test_rows_and_steps_identical_to_the_process_pool(cluster, tiny_reference, tiny_trained, tmp_path):
    cfg_path, lik = tiny_trained
    out = tmp_path / "dask.csv"
    summary = rn.run_trials(
        load_config(cfg_path),
        lik,
        config_path=cfg_path,
        scheduler="local:2",
        out=out,
        steps_out=tmp_path / "dask_steps.csv",
    )
    assert summary.complete and summary.trials_run == 6
    assert without_timing(out) == without_timing(tiny_reference[0])
    assert without_timing(tmp_path / "dask_steps.csv") == without_timing(tiny_reference[1])
    prov = json.loads(rn.sidecar_paths(out)[1].read_text())
    assert prov["scheduler"] == "local:2" and prov["workers"] == 2 and prov["complete"]


def test_resume_on_the_cluster_equals_an_uninterrupted_run(cluster, tiny_reference, tiny_dir):
    out = tiny_dir / "results" / "tiny.csv"
    out.parent.mkdir()
    shutil.copy(tiny_reference[0], out)
    for src, dst in zip(rn.sidecar_paths(tiny_reference[0]), rn.sidecar_paths(out), strict=True):
        shutil.copy(src, dst)
    header, *body = out.read_text().splitlines(keepends=True)
    keep = [line for line in body if line.split(",")[6] in ("1", "4")]  # the trial column
    out.write_text(header + "".join(keep[::-1]) + body[0][:-12])  # finished out of order, then a torn line
    res = run("--scheduler", "local:2", "--resume")
    assert res.exit_code == 0, res.output
    assert "2 trials kept from the earlier run" in res.stderr
    assert without_timing(out) == without_timing(tiny_reference[0])


@pytest.mark.slow
def test_a_sweep_on_the_cluster_equals_one_run_here(cluster, tiny_dir):
    args = ["sweep", "tiny.yaml", "--set", "planner.revisit_penalty=0,2", "--trials", "3", "--no-progress"]
    here = cli.invoke(app, [*args, "--workers", "1", "--out", "here.csv"])
    there = cli.invoke(app, [*args, "--scheduler", "local:2", "--out", "there.csv"])
    assert here.exit_code == 0 and there.exit_code == 0, there.output
    assert without_timing(tiny_dir / "here.csv") == without_timing(tiny_dir / "there.csv")
    assert len(rows(tiny_dir / "there.csv")) == 2 * 3 * 4


def _backend_of(key: str, job: TrialJob, data: bytes) -> str:
    """The backend of the trial runner a worker uses for `job` (the task's view)."""
    return dask_engine.worker_runner(key, job, data).setup.backend


def test_the_backend_travels_with_the_task_and_the_kernels_are_warm(cluster, tiny_trained):
    cfg_path, lik = tiny_trained
    sha = hashlib.sha256(lik.read_bytes()).hexdigest()
    numba = TrialJob(
        load_config(cfg_path).model_dump(mode="json"),
        str(lik),
        "0" * 16,
        (("gmm", "planned", "merged_upper_bound", 20.0),),
        False,
        "numba",
    )
    numpy = dataclasses.replace(numba, backend="numpy")
    data = cluster.likelihood_future(lik, sha)
    (worker, *_) = cluster.client.scheduler_info()["workers"]
    got = [
        cluster.client.submit(_backend_of, dask_engine.job_key(j, sha), j, data, workers=[worker], pure=False).result(
            timeout=120
        )
        for j in (numba, numpy, numba)
    ]
    assert got == ["numba", "numpy", "numba"]  # one worker keeps a runner per job and backend
    cluster.warmed.clear()
    said = cluster.warm_up()
    assert said.startswith("numba kernels on 2 workers: ") and said.endswith(" s wall"), said
    assert cluster.warmed == set(cluster.client.scheduler_info()["workers"]) and cluster.warm_up() is None


def _untimed(text: str, columns: list[str]) -> list[list[str]]:
    """CSV lines without a header, as rows without the timing columns."""
    keep = [i for i, c in enumerate(columns) if c not in TIMING_COLUMNS]
    return [[r[i] for i in keep] for r in csv.reader(io.StringIO(text))]


def _on_a_new_worker_thread(fn):
    """`fn()` in a thread of its own, as on a fresh worker thread (no runner kept yet); its BLAS limit (held
    for a worker thread's lifetime) released at the end."""
    out = {}

    def target():
        try:
            out["value"] = fn()
        finally:
            dask_engine.release_thread_limits()

    thread = threading.Thread(target=target)
    thread.start()
    thread.join(timeout=120)
    assert not thread.is_alive() and "value" in out
    return out["value"]


def test_the_job_key_tells_apart_every_part_of_a_job_and_a_worker_runs_each_job_as_asked(tiny_trained):
    cfg_path, lik = tiny_trained
    cfg = load_config(cfg_path)
    sha = hashlib.sha256(lik.read_bytes()).hexdigest()
    job = TrialJob(
        cfg.model_dump(mode="json"),
        str(lik),
        "0" * 16,
        (("gmm", "planned", "merged_upper_bound", 20.0),),
        False,
        "numba",
    )
    edited = cfg.model_dump(mode="json")
    edited["planner"]["revisit_penalty"] += 1.0
    with_steps = dataclasses.replace(job, record_steps=True)
    variants = [
        job,
        dataclasses.replace(job, config=edited),
        dataclasses.replace(job, config_hash="1" * 16),
        dataclasses.replace(job, combos=(("gmm", "random", "random", 20.0),)),
        with_steps,
        dataclasses.replace(job, backend="numpy"),
    ]
    keys = [dask_engine.job_key(j, sha) for j in variants] + [dask_engine.job_key(job, "f" * 64)]
    assert len(set(keys)) == len(keys) == 7
    assert dask_engine.job_key(dataclasses.replace(job, likelihoods="elsewhere.npz"), sha) == keys[0]  # bytes name it
    # one worker thread, the same job with and without steps: each gets the rows it asks for
    data = lik.read_bytes()
    got = _on_a_new_worker_thread(
        lambda: [
            dask_engine.run_chunk(dask_engine.job_key(j, sha), j, data, dask_engine.identity(), [2])[0]
            for j in (job, with_steps)
        ]
    )
    reference = TrialRunner(with_steps)(2)
    columns = step_columns(cfg)
    assert got[0].steps == "" and _untimed(reference.steps, columns)
    assert _untimed(got[1].steps, columns) == _untimed(reference.steps, columns)
    assert _untimed(got[1].results, result_columns(cfg)) == _untimed(reference.results, result_columns(cfg))


# ---------------------------------------------------------------------------------------------- refusals


def _closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_exits_2_naming_it_and_writes_nothing(tiny_dir, monkeypatch):
    monkeypatch.setattr(dask_engine, "CONNECT_TIMEOUT_S", 1.0)
    port = _closed_port()
    before = tree_digests(tiny_dir)
    res = run("--scheduler", f"tcp://127.0.0.1:{port}")
    assert res.exit_code == 2
    err = res.stderr.strip()
    assert err.startswith(
        f"error: --scheduler tcp://127.0.0.1:{port}: cannot reach the Dask scheduler (no connection within 1 s: "
    )
    assert err.endswith("); start it with `dask scheduler` and give its address (tcp://HOST:8786)")
    assert tree_digests(tiny_dir) == before


@contextlib.contextmanager
def _not_a_scheduler(reply: bytes) -> Iterator[int]:
    """A TCP server on 127.0.0.1 (a thread) that accepts every connection, sends it `reply` (b"": nothing)
    and keeps it open until the block ends; yields its port."""
    server = socket.create_server(("127.0.0.1", 0))
    server.settimeout(0.05)
    stop, kept = threading.Event(), []

    def serve():
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except TimeoutError:
                continue
            kept.append(conn)
            conn.sendall(reply)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1]
    finally:
        stop.set()
        thread.join(timeout=10)
        for conn in kept:
            conn.close()
        server.close()


def _bounded(fn, seconds: float):
    """`fn()` in a thread, which must finish within `seconds`."""
    out = {}
    thread = threading.Thread(target=lambda: out.update(value=fn()), daemon=True)
    thread.start()
    thread.join(timeout=seconds)
    assert not thread.is_alive(), f"still waiting after {seconds} s"
    return out["value"]


@pytest.mark.parametrize(
    "reply, problem",
    [
        (b"", "no answer within 0.5 s"),
        (b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n", "its answer is not Dask's protocol"),
    ],
    ids=["silent", "http"],
)
@pytest.mark.parametrize("scheme", ["tcp://", ""])
def test_a_port_that_is_not_a_dask_scheduler_is_refused_within_the_timeout(
    tiny_dir, monkeypatch, reply, problem, scheme
):
    monkeypatch.setattr(dask_engine, "ANSWER_TIMEOUT_S", 0.5, raising=False)
    before = tree_digests(tiny_dir)
    with _not_a_scheduler(reply) as port:
        address = f"{scheme}127.0.0.1:{port}"
        res = _bounded(lambda: run("--scheduler", address), 30)
    assert res.exit_code == 2
    assert res.stderr == (
        f"error: --scheduler {address}: what listens there is not a Dask scheduler ({problem}); "
        "give the address of one started with `dask scheduler` (tcp://HOST:8786)\n"
    )
    assert tree_digests(tiny_dir) == before


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--scheduler", "local:0"],
            "--scheduler local:0: local:N needs a whole number N ≥ 1 of worker processes (e.g. local:2)",
        ),
        (
            ["--scheduler", "10.0.0.5"],
            "--scheduler 10.0.0.5: give a Dask scheduler address such as tcp://10.0.0.5:8786, "
            "or local:N to start N worker processes on this machine",
        ),
        (
            ["--scheduler", "local:2", "--workers", "2"],
            "--workers sizes the local process pool and --scheduler runs on a "
            "Dask cluster; give one of them (local:N starts N worker "
            "processes here)",
        ),
        (
            ["--scheduler", "local:1000"],
            f"--scheduler local:1000: at most local:{rn.max_workers()} (4 worker processes "
            f"per core; this machine has {os.cpu_count()})",
        ),
    ],
)
def test_bad_scheduler_options_exit_2_and_write_nothing(tiny_dir, args, message):
    before = tree_digests(tiny_dir)
    res = run(*args)
    assert res.exit_code == 2
    assert res.stderr.strip() == f"error: {message}"
    assert tree_digests(tiny_dir) == before


def test_worker_identity_differences_are_named():
    mine = dask_engine.identity()
    assert dask_engine.identity_problem(dict(mine), mine) is None
    other = {**mine, "source": "f" * 64, "version": "0.0.9"}
    assert dask_engine.identity_problem(other, mine) == (
        f"runs avp 0.0.9 with source sha256 ffffffffffff, not avp {mine['version']} with source sha256 "
        f"{mine['source'][:12]} as this client"
    )
    numpy = {**mine, "libraries": {**mine["libraries"], "numpy": "1.0.0"}}
    assert dask_engine.identity_problem(numpy, mine) == (
        f"has numpy 1.0.0, not {mine['libraries']['numpy']} as this client"
    )


def test_no_dask_import_without_scheduler(tiny_trained, tmp_path):
    cfg_path, lik = tiny_trained
    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from avp_cli.cli.main import app\n"
        f"r = CliRunner().invoke(app, ['run-trials', {str(cfg_path)!r}, '--likelihoods', {str(lik)!r}, '--trials', "
        f"'1', '--workers', '1', '--no-progress', '--out', {str(tmp_path / 'x.csv')!r}])\n"
        "assert r.exit_code == 0, r.output\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


# ---------------------------------------------------------------------------------------------- faults


@pytest.mark.slow
def test_a_worker_killed_mid_run_leaves_the_file_of_an_uninterrupted_run(
    cluster, reference_long, tiny_trained, tmp_path
):
    cfg_path, lik = tiny_trained
    client = cluster.client
    pids = client.run(os.getpid)  # {worker address: its process id}
    out = tmp_path / "killed_worker.csv"
    killed: dict = {}

    def kill_a_busy_worker():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            lines = len(out.read_text().splitlines()) - 1 if out.exists() else 0
            if lines >= 3 * 4:  # a few trials written
                busy = [w for w, keys in client.processing().items() if keys]
                if busy:
                    killed.update(rows=lines, pid=pids[busy[0]])
                    os.kill(pids[busy[0]], signal.SIGKILL)
            time.sleep(0.05)

    watcher = threading.Thread(target=kill_a_busy_worker, daemon=True)
    watcher.start()
    summary = rn.run_trials(load_config(cfg_path), lik, config_path=cfg_path, trials=LONG, scheduler="local:2", out=out)
    watcher.join(timeout=10)
    assert killed and killed["rows"] < LONG * 4, "the worker was not killed during the run"
    assert summary.complete and summary.trials_run == LONG
    assert without_timing(out) == without_timing(reference_long)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it
    assert killed["pid"] not in client.run(os.getpid).values()


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_resume_after_the_client_is_killed(cluster, reference_long, tiny_dir):
    """`kill -9` of `avp run-trials --scheduler local:2`: its cluster goes with it, --resume finishes the run."""
    avp = Path(sys.executable).with_name("avp")
    args = ["tiny.yaml", "--trials", str(LONG), "--no-progress"]
    proc = subprocess.Popen([str(avp), "run-trials", *args, "--scheduler", "local:2"], stderr=subprocess.DEVNULL)
    out = tiny_dir / "results" / "tiny.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not out.exists() or len(out.read_text().splitlines()) < 1 + 3 * 4):
        time.sleep(0.05)
    children = descendants(proc.pid)
    proc.kill()
    proc.wait(timeout=30)
    done = {r["trial"] for r in rows(out)}
    assert 0 < len(done) < LONG
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(map(_alive, children)):
        time.sleep(0.1)
    assert len(children) >= 2 and not [p for p in children if _alive(p)], "the cluster outlived its client"
    res = run(*args[1:], "--scheduler", "local:2", "--resume")
    assert res.exit_code == 0, res.output
    assert "trials kept from the earlier run" in res.stderr
    assert without_timing(out) == without_timing(reference_long)


@pytest.mark.slow
def test_a_worker_of_other_source_code_is_refused(tiny_dir, monkeypatch):
    """A real `dask worker` process running a copy of avp_cli with one changed file."""
    from distributed import Client, LocalCluster

    src = tiny_dir / "other" / "avp_cli"
    shutil.copytree(Path(avp_cli.__file__).parent, src, ignore=shutil.ignore_patterns("__pycache__"))
    with open(src / "records.py", "a") as f:
        f.write("# another version of the code\n")
    with monkeypatch.context() as m:
        m.setattr(provenance, "_SOURCE", src)
        other = provenance.source_sha256()
    mine = dask_engine.identity()
    assert other != mine["source"]
    before = {k: v for k, v in tree_digests(tiny_dir).items() if not k.startswith("other/")}
    with LocalCluster(n_workers=0, host="127.0.0.1", scheduler_port=0, dashboard_address="127.0.0.1:0") as lc:
        worker = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_worker",
                lc.scheduler_address,
                "--nthreads",
                "1",
                "--no-nanny",
                "--host",
                "127.0.0.1",
                "--no-dashboard",
            ],
            env={**os.environ, "PYTHONPATH": str(src.parent)},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            with Client(lc, set_as_default=False) as c:
                c.wait_for_workers(1, timeout=120)
                (address,) = c.scheduler_info()["workers"]
            res = run("--scheduler", lc.scheduler_address)
        finally:
            worker.terminate()
            worker.wait(timeout=30)
    assert res.exit_code == 2
    assert res.stderr.strip() == (
        f"error: --scheduler {lc.scheduler_address}: refused: worker {address} runs avp {avp_cli.__version__} with "
        f"source sha256 {other[:12]}, not avp {mine['version']} with source sha256 {mine['source'][:12]} as this "
        f"client; {dask_engine.INSTALL_HINT}"
    )
    assert {k: v for k, v in tree_digests(tiny_dir).items() if not k.startswith("other/")} == before
