"""Benchmarks of trials on a Dask cluster (local:N on 127.0.0.1) against the local process pool.

    python benchmarks/bench_cluster.py table1 [--trials 1000] [--rounds 3]   # --workers 2 vs --scheduler local:2
    python benchmarks/bench_cluster.py throughput [--trials 200] [--rounds 3] # in process, local:1, local:2
    python benchmarks/bench_cluster.py overhead [--tasks 2000]   # no-op tasks on local:1 and local:2: ms/task
    python benchmarks/bench_cluster.py sweep [--trials 200] [--scheduler local:2]  # the 24-point octagon sweep
    python benchmarks/bench_cluster.py warmup [--cold]           # numba kernels on local:2: cached, or compiled

`--backend numba|numpy` (default numba) is passed to every run. Wall times are of whole `avp` commands
(cluster start and shutdown included) unless said otherwise; pairs are run one after the other,
alternating, so compare them as the median of the per-pair ratios; CPU seconds (all processes of a
command) are printed beside, and the load average before and after, for a shared machine. Not a test: the
figures go in docs/cluster.md. Needs `make likelihoods` (data/likelihoods/octagon.npz).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONFIG = "configs/octagon.yaml"
AVP = str(Path(sys.executable).with_name("avp"))
TIMING = {"step_ms_median", "step_ms_max", "step_ms"}


CPU: list[float] = []  # CPU seconds (user + system) of each `timed` command and all its processes
WARM: list[float] = []  # wall seconds of the workers' numba warm-up in each `timed` command (0 without one)
BACKEND: list[str] = []  # ["--backend", NAME] of every run


def load() -> str:
    return "load average " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def timed(args: list[str]) -> float:
    """Wall seconds of `avp args`; its CPU seconds (worker processes included) are appended to `CPU`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([AVP, *args, *BACKEND], capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"avp {' '.join(args)} failed:\n{res.stderr}")
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    note = [line for line in res.stderr.splitlines() if line.startswith("note: numba kernels on ")]
    WARM.append(sum(float(line.rsplit("; ", 1)[1].split()[0]) for line in note))
    return wall


def reproducible(path: Path) -> str:
    table = list(csv.reader(path.open(newline="")))
    keep = [i for i, c in enumerate(table[0]) if c not in TIMING]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([[r[i] for i in keep] for r in table])
    return buf.getvalue()


def run_wall(path: Path) -> float:
    """The run's own wall time (trials and sort, no start-up or cluster start) from its provenance."""
    return json.loads(path.with_name(path.name + ".provenance.json").read_text())["wall_s"]


def _median(values: list[float]) -> float:
    v = sorted(values)
    return v[len(v) // 2] if len(v) % 2 else (v[len(v) // 2 - 1] + v[len(v) // 2]) / 2


def table1(trials: int, rounds: int, tmp: Path) -> None:
    """`--workers 2` and `--scheduler local:2`: `rounds` pairs, each pair in the other order than the last."""
    base = ["run-trials", CONFIG, "--trials", str(trials), "--no-progress", "--force"]
    pool, dask = tmp / "pool.csv", tmp / "dask.csv"
    walls: dict[str, list[float]] = {"pool": [], "dask": []}
    runs: dict[str, list[float]] = {"pool": [], "dask": []}
    cpu: dict[str, list[float]] = {"pool": [], "dask": []}
    modes = (("pool", ["--workers", "2"], pool), ("dask", ["--scheduler", "local:2"], dask))
    for k in range(rounds):
        for name, opts, out in modes if k % 2 == 0 else modes[::-1]:  # who goes first alternates
            walls[name].append(timed([*base, *opts, "--out", str(out)]))
            runs[name].append(run_wall(out))
            cpu[name].append(CPU[-1])
    same = reproducible(pool) == reproducible(dask)
    print(f"Table I run, {trials} trials × 4 methods/thresholds, {rounds} alternating pairs (median, all)")
    for name, label in (("pool", "--workers 2        "), ("dask", "--scheduler local:2")):
        print(
            f"  {label}: {_median(walls[name]):7.1f} s wall {[round(w, 1) for w in walls[name]]}, trials "
            f"{_median(runs[name]):.1f} s, CPU {_median(cpu[name]):.1f} s "
            f"{[round(c, 1) for c in cpu[name]]}"
        )
    for what, d in (("wall", walls), ("trials' own wall", runs), ("CPU", cpu)):
        ratios = [b / a for b, a in zip(d["dask"], d["pool"], strict=True)]
        each = ", ".join(f"{100 * (r - 1):+.1f} %" for r in ratios)
        print(f"  local:2 over --workers 2, {what}: {100 * (_median(ratios) - 1):+.1f} % (median of the pairs: {each})")
    print(f"  rows identical (timing aside): {same}")


def throughput(trials: int, rounds: int, tmp: Path) -> None:
    """In process, local:1 and local:2, alternating for `rounds` rounds: trials per second of the runs."""
    from avp_cli.run.engines.dask import chunk_size

    base = ["run-trials", CONFIG, "--trials", str(trials), "--no-progress", "--force"]
    modes = {
        "in process (--workers 1)": ["--workers", "1"],
        "local:1": ["--scheduler", "local:1"],
        "local:2": ["--scheduler", "local:2"],
    }
    rates: dict[str, list[float]] = {m: [] for m in modes}
    cpu: dict[str, list[float]] = {m: [] for m in modes}
    warm: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(rounds):
        for m, opts in modes.items():
            out = tmp / "t.csv"
            timed([*base, *opts, "--out", str(out)])
            rates[m].append(trials / (run_wall(out) - WARM[-1]))
            cpu[m].append(CPU[-1])
            warm[m].append(WARM[-1])
    print(
        f"{trials} Table I trials (4 methods/thresholds each), {rounds} alternating rounds; trials/s of the run "
        f"itself (from its provenance: no start-up, no cluster start) without the workers' numba warm-up"
    )
    for m, r in rates.items():
        print(
            f"  {m:25s}: {_median(r):6.2f} trials/s {[round(x, 2) for x in r]}; warm-up {_median(warm[m]):.1f} s; "
            f"CPU of the command {_median(cpu[m]):.1f} s ({1e3 * _median(cpu[m]) / trials:.0f} ms per trial)"
        )
    med = {m: _median(r) for m, r in rates.items()}
    tasks = -(-trials // chunk_size(trials, 1))
    per_task = (1 / med["local:1"] - 1 / med["in process (--workers 1)"]) * trials / tasks
    print(
        f"  local:2 / local:1: {med['local:2'] / med['local:1']:.2f}×; local:1 vs in process: "
        f"{1e3 * per_task:+.0f} ms per task ({tasks} tasks of {chunk_size(trials, 1)} trials)"
    )


def _noop(x):
    return x


def overhead(tasks: int) -> None:
    from avp_cli.run.engines.dask import session

    for n in (1, 2):
        with session(f"local:{n}") as s:
            s.client.gather(s.client.map(_noop, range(10), pure=False))  # warm
            t0 = time.perf_counter()
            futures = s.client.map(_noop, range(tasks), pure=False)
            s.client.gather(futures)
            dt = time.perf_counter() - t0
            print(
                f"local:{n}: {tasks} no-op tasks in {dt:.2f} s: {1e3 * dt / tasks:.2f} ms per task "
                f"({tasks / dt:.0f} tasks/s through one scheduler)"
            )


def sweep(trials: int, tmp: Path, scheduler: str | None) -> None:
    out = tmp / "sweep.csv"
    args = [
        "sweep",
        CONFIG,
        "--set",
        "planner.revisit_penalty=0,0.5,1,2",
        "--set",
        "trials.stop.angular_std_deg=10,17.5,27.5",
        "--set",
        "trials.strategies=random,planned",
        "--trials",
        str(trials),
        "--no-progress",
        "--out",
        str(out),
        "--force",
    ]
    args += ["--scheduler", scheduler] if scheduler else ["--workers", "2"]
    wall = timed(args)
    rows = sum(1 for _ in out.open()) - 1
    runs = json.loads(out.with_name(out.name + ".provenance.json").read_text())["runs"]
    own = [run_wall(Path(r["results"])) for r in runs]
    print(
        f"24-point sweep (4 penalties × 3 thresholds × 2 strategies, {trials} trials each, {' '.join(BACKEND)}, "
        f"{scheduler or '--workers 2'}): {wall:.1f} s wall (the {len(runs)} runs' own: "
        f"{', '.join(f'{w:.1f}' for w in own)} s), CPU {CPU[-1]:.1f} s, {rows} rows"
    )
    report = subprocess.run(
        [AVP, "report", str(out), "--out", str(tmp / "report"), "--force"], capture_output=True, text=True
    )
    print(report.stdout.split("\n## Table I")[0])


def warmup(tmp: Path, cold: bool) -> None:
    """The numba kernels on a local:2 cluster's workers: from numba's cache, or (`cold`) from an empty cache
    (a compile, as on a new worker machine)."""
    from avp_cli.run.engines.dask import session

    if cold:
        os.environ["NUMBA_CACHE_DIR"] = str(tmp / "numba")  # the worker processes read it when they import numba
    t0 = time.perf_counter()
    with session("local:2") as s:
        started = time.perf_counter() - t0
        said = s.warm_up()
    label = "an empty NUMBA_CACHE_DIR" if cold else "numba's cache (as installed)"
    print(f"{label}: cluster up and its workers checked in {started:.1f} s; {said}; {load()}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=("table1", "throughput", "overhead", "sweep", "warmup"))
    p.add_argument("--trials", type=int, default=None)
    p.add_argument("--tasks", type=int, default=2000)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--backend", choices=("numba", "numpy"), default="numba")
    p.add_argument("--scheduler", default=None, help="for sweep: run it on this cluster")
    p.add_argument("--cold", action="store_true", help="for warmup: an empty numba cache (a compile)")
    p.add_argument("--keep", type=Path, default=None, help="keep the outputs in this directory")
    a = p.parse_args()
    BACKEND[:] = ["--backend", a.backend]
    print(f"{a.what}: {load()}", flush=True)
    with tempfile.TemporaryDirectory() as t:
        tmp = a.keep or Path(t)
        tmp.mkdir(parents=True, exist_ok=True)
        if a.what == "table1":
            table1(a.trials or 1000, a.rounds, tmp)
        elif a.what == "throughput":
            throughput(a.trials or 200, a.rounds, tmp)
        elif a.what == "overhead":
            overhead(a.tasks)
        elif a.what == "warmup":
            warmup(tmp, a.cold)
        else:
            sweep(a.trials or 200, tmp, a.scheduler)
    print(f"done: {load()}")


if __name__ == "__main__":
    main()
