"""`avp_cli.run.engines`: the in-process and process-pool engines yield the same rows, the one process pool's
workers (run-trials', bench --compare's, the image build's) ignore Ctrl-C and run one BLAS thread, they do not
outlive a killed run or a failed task, and they are the only processes the package makes."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.commands import real_run_trials
from helpers.processes import children

import avp_cli
from avp_cli.config.load import load_config
from avp_cli.run.engines import InProcessEngine, ProcessPoolEngine, TrialJob, local_engine, map_tasks, process_pool
from avp_cli.run.engines.base import MAX_CHUNK, chunk_size
from avp_cli.run.records import TIMING_COLUMNS, result_columns


def _job(tiny_trained, steps: bool = False) -> TrialJob:
    cfg_path, lik = tiny_trained
    cfg = load_config(cfg_path)
    combos = (
        ("gmm", "random", "random", 20.0),
        ("gmm", "planned", "merged_upper_bound", 20.0),
        ("gmm", "planned", "merged_upper_bound", 35.0),
    )
    return TrialJob(cfg.model_dump(mode="json"), str(lik), "0" * 16, combos, steps)


def _reproducible(text: str, columns: list[str]) -> list[list[str]]:
    keep = [i for i, c in enumerate(columns) if c not in TIMING_COLUMNS]
    return [[f[i] for i in keep] for f in (line.split(",") for line in text.splitlines())]


@pytest.mark.parametrize("chunk", [None, 2, 3])
def test_pool_and_in_process_yield_every_trial_once_with_the_same_rows(tiny_trained, chunk):
    job = _job(tiny_trained)
    columns = result_columns(load_config(tiny_trained[0]))
    trials = [4, 0, 3, 1, 2]
    here = {r.trial: _reproducible(r.results, columns) for r in InProcessEngine(job).run(trials)}
    pool = ProcessPoolEngine(job, workers=2, window=2, chunk=chunk)
    try:
        got = list(pool.run(trials))
    finally:
        pool.close()
    assert sorted(r.trial for r in got) == sorted(trials)
    assert {r.trial: _reproducible(r.results, columns) for r in got} == here
    assert all(len(rows) == len(job.combos) for rows in here.values())
    assert isinstance(local_engine(job, 1), InProcessEngine)


def test_chunks_are_about_eight_per_worker_of_one_to_32_trials():
    assert chunk_size(1000, 2) == MAX_CHUNK == 32 and chunk_size(6, 2) == 1 and chunk_size(0, 2) == 1
    assert chunk_size(160, 2) == 10 and chunk_size(160, 0) == 20


_GIVEN = None


def _given(value) -> None:
    global _GIVEN
    _GIVEN = value


def _worker_state(_) -> tuple:
    from threadpoolctl import threadpool_info

    return _GIVEN, signal.getsignal(signal.SIGINT) == signal.SIG_IGN, {p["num_threads"] for p in threadpool_info()}


def test_process_pool_workers_run_their_initializer_ignore_ctrl_c_and_one_blas_thread():
    # Ctrl-C handled here whatever the shell gave this process (a background job starts with it ignored)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with process_pool(2, _given, ("set up",)) as pool:
            states = list(pool.map(_worker_state, range(4)))
        after = signal.getsignal(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert states == [("set up", True, {1})] * 4
    assert _GIVEN is None and after is signal.default_int_handler  # this process untouched


_SET_AT_RUN_TIME: int | None = None


def _worker_origin(item: int) -> tuple:
    """(item, the parent's run-time mark as this worker sees it, its initializer's value, Ctrl-C ignored)."""
    return item, _SET_AT_RUN_TIME, _GIVEN, signal.getsignal(signal.SIGINT) == signal.SIG_IGN


@pytest.mark.parametrize("spawn", [False, True])
def test_map_tasks_gives_the_results_in_item_order_and_spawns_fresh_interpreters(spawn, monkeypatch):
    """Forked workers inherit what the parent set at run time; spawned ones (the image build's) start afresh."""
    monkeypatch.setattr(sys.modules[__name__], "_SET_AT_RUN_TIME", os.getpid())
    got = list(map_tasks(_worker_origin, range(7), workers=2, initializer=_given, initargs=("set",), spawn=spawn))
    mark = None if spawn else os.getpid()
    assert got == [(i, mark, "set", True) for i in range(7)]


def _pid_or_fail(item: int) -> int:
    if item == 3:
        raise ValueError("item 3 fails")
    return os.getpid()


def test_map_tasks_ends_its_workers_when_a_task_fails():
    results = map_tasks(_pid_or_fail, range(50), workers=2, initializer=_given, initargs=(None,))
    pids = {next(results) for _ in range(3)}
    with pytest.raises(ValueError, match="^item 3 fails$"):
        next(results)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in pids):
        time.sleep(0.05)
    assert not [p for p in pids if Path(f"/proc/{p}").exists() and _state(p) != "Z"]


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "gone"


def test_the_package_makes_processes_in_one_place():
    """One construction of a process pool (or process) in avp_cli: `process_pool` of the local engine."""
    made = {"ProcessPoolExecutor", "Pool", "Process", "get_context", "set_start_method", "fork", "spawnv"}
    root = Path(avp_cli.__file__).parent
    sites = []
    for f in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Call):
                name = getattr(node.func, "attr", getattr(node.func, "id", None))
                if name in made:
                    sites.append((str(f.relative_to(root)), name))
    assert sites == [("run/engines/local.py", "ProcessPoolExecutor"), ("run/engines/local.py", "get_context")]


def _alive(pid: int, started: str) -> bool:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[19] == started and fields[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_pool_workers_exit_when_the_run_is_killed(tiny_trained, tmp_path):
    """`kill -9` of a real `avp run-trials --workers 2`: its workers are gone within seconds (no orphans)."""
    out = tmp_path / "killed.csv"
    proc = subprocess.Popen(
        real_run_trials(tiny_trained, "--trials", "100000", "--workers", "2", "--no-progress", "--out", str(out)),
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    workers: dict[int, str] = {}
    while time.monotonic() < deadline and len(workers) < 2:
        workers = children(proc.pid)
        time.sleep(0.05)
    assert len(workers) >= 2, "the workers did not start"
    while time.monotonic() < deadline and (not out.exists() or out.read_text().count("\n") < 10):
        time.sleep(0.05)  # trials are running in the workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p, s) for p, s in workers.items()):
        time.sleep(0.05)
    orphans = [p for p, s in workers.items() if _alive(p, s)]
    for p in orphans:  # do not leave them running if the test fails
        os.kill(p, signal.SIGKILL)
    assert orphans == []
