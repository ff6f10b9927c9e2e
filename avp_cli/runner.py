"""Many trials in parallel, CSV out (issue 4 §2): the library behind `avp run-trials`.

    plan = prepare(load_config("configs/octagon.yaml"), Path("data/likelihoods/octagon.npz"), workers=2)
    summary = execute(plan, progress=True)          # or run_trials(...) for both steps

* The work unit is one trial index: a worker runs every method × threshold of that trial, so the rows of a
  trial are written together. Each worker builds its `TrialSetup` once (from the resolved config and the
  likelihood *path*); ``workers=1`` runs in-process. At most ``4 × workers`` trials are in flight.
* Rows are appended to the CSV as trials finish (header first, flushed after each trial; the steps rows of a
  trial before its result rows). At the end both files are rewritten sorted — results by (strategy,
  estimator, planner, threshold, trial), steps by (estimator, strategy, planner, threshold, trial, step) —
  by sorting (key, byte offset) pairs, never the whole table, and replaced atomically.
* Every value is a pure function of (resolved config, likelihood file, trial index), so the sorted files are
  byte-identical for any worker count apart from `TIMING_COLUMNS`.
* ``resume``: the rows of trials with every expected (method, threshold) row present are kept (and, with a
  steps file, every one of their steps); a truncated last line and the rows of partial trials are dropped
  and those trials redone. The final files equal those of an uninterrupted run (timing aside).
* Next to the results CSV: ``<stem>.config.yaml`` (the resolved config as run) and
  ``<stem>.provenance.json``.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import threading
import time
from array import array
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from avp_cli.config import Config, validated
from avp_cli.errors import UserError
from avp_cli.likelihood import LikelihoodTable, load_trained
from avp_cli.methods import ESTIMATORS, STRATEGIES, Method
from avp_cli.methods import expand as trial_methods
from avp_cli.records import RESULT_SORT, STEP_SORT, csv_values, result_columns, result_row, step_columns, step_rows
from avp_cli.trials import TrialSetup, run_trial_thresholds

#: Config keys that only select which rows a run produces; they are left out of `config_hash`, so a
#: resumed run may add trials, strategies, thresholds or estimators to a file.
ROW_SELECTING_KEYS = (
    ("trials", "count"),
    ("trials", "strategies"),
    ("trials", "stop", "angular_std_deg"),
    ("estimator", "kind"),
    ("planner", "criterion"),
)
HASH_CHARS = 16  # hex digits of the run hash stored in every row (the provenance has all 64)
IN_FLIGHT_PER_WORKER = 4


# ------------------------------------------------------------------------------------------ hashes, config


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def run_hash(cfg: Config, likelihood_sha256: str) -> str:
    """sha256 hex of the resolved config without `ROW_SELECTING_KEYS`, plus the likelihood file's sha256.

    Two runs with the same hash produce the same row for the same (trial, method, threshold)."""
    d = cfg.model_dump(mode="json")
    for *parents, key in ROW_SELECTING_KEYS:
        node = d
        for p in parents:
            node = node[p]
        node.pop(key, None)
    text = json.dumps(d, sort_keys=True, separators=(",", ":")) + "\n" + likelihood_sha256
    return hashlib.sha256(text.encode()).hexdigest()


def effective_config(
    cfg: Config, trials: int, strategies: Sequence[str], thresholds: Sequence[float], estimators: Sequence[str],
    planners: Sequence[str],
) -> Config:
    """The config as run: the command-line selections written into `trials.*`, `estimator.kind` and
    `planner.criterion` (the first of several; the rows carry each)."""
    d = cfg.model_dump(mode="json")
    d["trials"]["count"] = int(trials)
    d["trials"]["strategies"] = list(strategies)
    d["trials"]["stop"]["angular_std_deg"] = [float(t) for t in thresholds]
    d["estimator"]["kind"] = estimators[0]
    d["planner"]["criterion"] = planners[0]
    return validated(d, "the config with the command-line options")


def sidecar_paths(out: Path) -> tuple[Path, Path]:
    """(`<stem>.config.yaml`, `<stem>.provenance.json`) next to a results CSV."""
    return out.with_name(f"{out.stem}.config.yaml"), out.with_name(f"{out.stem}.provenance.json")


# ------------------------------------------------------------------------------------------ the plan


@dataclass(frozen=True)
class RunPlan:
    """A validated run: everything `execute` needs; building it writes nothing."""

    config: Config  # the effective config (`effective_config`)
    config_path: str  # for messages and provenance
    likelihoods: Path
    likelihood_sha256: str
    run_hash: str  # full sha256; rows carry its first HASH_CHARS digits
    methods: tuple[Method, ...]  # (estimator, strategy, planner); random has planner "random"
    thresholds: tuple[float, ...]
    trials: int
    workers: int
    out: Path
    steps_out: Path | None
    resume: bool
    force: bool
    reuse: np.ndarray = field(repr=False)  # (trials,) bool: trials whose rows are kept from the files
    previous_provenance: list = field(default_factory=list, repr=False)
    notes: tuple[str, ...] = ()  # warnings for the user (e.g. kept rows from other code)

    @property
    def config_hash(self) -> str:
        return self.run_hash[:HASH_CHARS]

    @property
    def combos(self) -> list[tuple[str, str, str, float]]:
        """(estimator, strategy, planner, threshold) of every row of one trial, in run order."""
        return [(m.estimator, m.strategy, m.planner, t) for m in self.methods for t in self.thresholds]


@dataclass(frozen=True)
class RunSummary:
    out: Path
    steps_out: Path | None
    rows: int  # result rows now in the file
    step_rows: int
    trials: int
    trials_run: int  # run by this call
    trials_reused: int  # kept from an earlier, interrupted run
    wall_s: float
    complete: bool


class Interrupted(Exception):
    """Ctrl-C or SIGTERM stopped the run; the files hold the finished trials (resume to finish)."""

    def __init__(self, summary: RunSummary):
        super().__init__(f"interrupted after {summary.trials_run + summary.trials_reused} of {summary.trials}")
        self.summary = summary


class WorkerDied(Exception):
    """A worker process died (killed, out of memory); the files hold the finished trials."""

    def __init__(self, summary: RunSummary, cause: BaseException):
        super().__init__(str(cause))
        self.summary = summary


def _dedupe(values):
    return list(dict.fromkeys(values))


def prepare(
    cfg: Config,
    likelihoods: Path,
    *,
    config_path: str | Path = "CONFIG",
    trials: int | None = None,
    strategies: Sequence[str] | None = None,
    thresholds: Sequence[float] | None = None,
    estimators: Sequence[str] | None = None,
    planners: Sequence[str] | None = None,
    workers: int | None = None,
    out: Path | None = None,
    steps_out: Path | None = None,
    resume: bool = False,
    force: bool = False,
) -> RunPlan:
    """Validate a run (options, likelihood file, existing outputs) without writing anything.

    Raises `UserError` with one message saying what to do."""
    config_path = str(config_path)
    if resume and force:
        raise UserError("--resume keeps the finished trials and --force overwrites them; give one of them")
    trials = cfg.trials.count if trials is None else trials
    if trials < 1:
        raise UserError(f"--trials must be at least 1 (got {trials})")
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise UserError(f"--workers must be at least 1 (got {workers})")
    strategies = _dedupe(cfg.trials.strategies if not strategies else strategies)
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown:
        raise UserError(f"unknown strategy {unknown[0]!r} (known: {', '.join(STRATEGIES)})")
    thresholds = _dedupe(float(t) for t in (cfg.trials.stop.angular_std_deg if not thresholds else thresholds))
    bad = [t for t in thresholds if not (np.isfinite(t) and t > 0)]
    if bad:
        raise UserError(f"--threshold must be a positive angle in degrees (got {bad[0]:g})")
    estimators = _dedupe([cfg.estimator.kind] if not estimators else estimators)
    unknown = [e for e in estimators if e not in ESTIMATORS]
    if unknown:
        raise UserError(f"unknown estimator {unknown[0]!r} (known: {', '.join(ESTIMATORS)})")
    planners = _dedupe([cfg.planner.criterion] if not planners else planners)
    try:
        methods = trial_methods(estimators, strategies, planners)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    out = Path("results") / f"{cfg.name}.csv" if out is None else Path(out)
    steps_out = None if steps_out is None else Path(steps_out)
    _check_output_paths(out, steps_out)

    likelihoods = Path(likelihoods)
    load_trained(cfg, config_path, likelihoods)  # refuses a missing or stale file
    eff = effective_config(cfg, trials, strategies, thresholds, estimators, planners)
    sha = file_sha256(likelihoods)
    plan = RunPlan(
        config=eff,
        config_path=config_path,
        likelihoods=likelihoods,
        likelihood_sha256=sha,
        run_hash=run_hash(eff, sha),
        methods=tuple(methods),
        thresholds=tuple(thresholds),
        trials=trials,
        workers=workers,
        out=out,
        steps_out=steps_out,
        resume=resume,
        force=force,
        reuse=np.zeros(trials, dtype=bool),
    )
    if not resume and not force:
        existing = [p for p in (out, steps_out) if p is not None and p.exists()]
        if existing:
            raise UserError(f"{existing[0]} already exists; add --resume to finish that run or --force to overwrite it")
    if resume:
        reuse = _scan_for_resume(plan)
        prev = _previous_provenance(out) if reuse.any() else []
        notes = ()
        if prev and prev[-1].get("source_sha256") not in (None, source_sha256()):
            notes = (
                f"the avp source code changed since {out} was started; the {int(reuse.sum())} kept trials "
                "come from the older code (use --force to redo them)",
            )
        plan = dataclasses.replace(plan, reuse=reuse, previous_provenance=prev, notes=notes)
    return plan


def _check_output_paths(out: Path, steps_out: Path | None) -> None:
    for opt, p in (("--out", out), ("--steps", steps_out)):
        if p is not None and p.is_dir():
            raise UserError(f"{opt} {p} is a directory; give a CSV file name")
        if p is not None and p.parent.exists() and not p.parent.is_dir():
            raise UserError(f"{opt} {p}: {p.parent} is not a directory")
    if steps_out is not None and steps_out.resolve() == out.resolve():
        raise UserError(f"--steps {steps_out} is the results file; give another file name")
    for p in sidecar_paths(out):
        if steps_out is not None and steps_out.resolve() == p.resolve():
            raise UserError(f"--steps {steps_out} would be overwritten by the run's {p.name}; give another name")


# ------------------------------------------------------------------------------------------ reading CSVs


def _iter_lines(path: Path) -> Iterator[tuple[int, bytes]]:
    """(byte offset, line incl. newline) of every line after the header."""
    with open(path, "rb") as f:
        pos = len(f.readline())
        for line in f:
            yield pos, line
            pos += len(line)


def _read_header(path: Path) -> list[str] | None:
    """The header's fields, or None for an empty file or one whose header line is incomplete."""
    with open(path, "rb") as f:
        line = f.readline()
    if not line.endswith(b"\n"):
        return None
    return next(csv.reader([line.decode("utf-8", errors="replace")]))


def _fields(line: bytes) -> list[str]:
    text = line.decode("utf-8", errors="replace").rstrip("\r\n")
    if '"' not in text:
        return text.split(",")
    return next(csv.reader([text]), [])


class _RowReader:
    """Parse the lines of a CSV written by this module, with the column indices of `names`."""

    def __init__(self, columns: list[str], names: Sequence[str]):
        self.n = len(columns)
        self.idx = [columns.index(c) for c in names]

    def __call__(self, line: bytes) -> list[str] | None:
        """The values of `names`, or None when the line has the wrong number of fields."""
        f = _fields(line)
        if len(f) != self.n:
            return None
        return [f[i] for i in self.idx]


def _complete_lines(path: Path) -> Iterator[tuple[int, bytes, int]]:
    """(offset, line, line number) of each line; a last line without newline (a kill mid-write) is skipped."""
    for number, (pos, line) in enumerate(_iter_lines(path), start=2):
        if line.endswith(b"\n"):
            yield pos, line, number


def _numbered_lines(path: Path) -> Iterator[tuple[bytes, int, bool]]:
    """(line, line number, is the last line) of each line after the header."""
    prev = None
    for number, (_, line) in enumerate(_iter_lines(path), start=2):
        if prev is not None:
            yield (*prev, False)
        prev = (line, number)
    if prev is not None:
        yield (*prev, True)


def _scan_for_resume(plan: RunPlan) -> np.ndarray:
    """Check the existing files against this run and find the trials whose rows can be kept."""
    out, steps_out = plan.out, plan.steps_out
    cfg = plan.config
    combos = plan.combos
    index = {(e, s, p, t): k for k, (e, s, p, t) in enumerate(combos)}
    have = np.zeros((plan.trials, len(combos)), dtype=bool)
    views = np.zeros((plan.trials, len(combos)), dtype=np.int64)
    again = "use another --out, or --force to overwrite it"
    if out.is_file() and (header := _read_header(out)) is not None:
        expected = result_columns(cfg)
        if header != expected:
            raise UserError(
                f"cannot resume {out}: its columns differ from this run's ({_column_diff(header, expected)}); {again}"
            )
        names = ["config", "config_hash", "estimator", "strategy", "planner", "stop_angular_std_deg", "trial",
                 "views"]  # fmt: skip
        read = _RowReader(header, names)
        for line, number, last in _numbered_lines(out):
            vals = read(line) if line.endswith(b"\n") else None
            if vals is None:
                if last:
                    continue  # truncated by a kill: redone
                raise UserError(
                    f"cannot resume {out}: line {number} has a wrong number of fields (expected "
                    f"{len(header)}); the file was not written by `avp run-trials` alone; {again}"
                )
            config, chash, est, strat, planner, thr, trial, nviews = vals
            if config != cfg.name:
                raise UserError(
                    f"cannot resume {out}: it holds results of config {config!r}, this run is of {cfg.name!r}; {again}"
                )
            if chash != plan.config_hash:
                raise UserError(
                    f"cannot resume {out}: it was written with another config or likelihood file (config_hash "
                    f"{chash}, this run's {plan.config_hash}); {again}"
                )
            try:
                key = (est, strat, planner, float(thr))
                t = int(trial)
            except ValueError:
                raise UserError(f"cannot resume {out}: line {number} is not a results row; {again}") from None
            if key not in index or not 0 <= t < plan.trials:
                what = (
                    f"trial {t} (this run has trials 0..{plan.trials - 1})"
                    if key in index
                    else f"{est} {strat}/{planner} at threshold {float(thr):g}°"
                )
                raise UserError(
                    f"cannot resume {out}: it has rows this run would not produce, e.g. {what}; resume with the "
                    f"options of the first run (see {sidecar_paths(out)[1].name}) or {again}"
                )
            k = index[key]
            if have[t, k]:
                raise UserError(f"cannot resume {out}: line {number} repeats trial {t} of {est} {strat} "
                                f"at {float(thr):g}°; {again}")  # fmt: skip
            have[t, k] = True
            views[t, k] = int(nviews)
    done = have.all(axis=1)
    if steps_out is not None and done.any():
        counts = np.zeros_like(views)
        if steps_out.is_file() and (header := _read_header(steps_out)) is not None:
            expected = step_columns(cfg)
            if header != expected:
                raise UserError(
                    f"cannot resume {steps_out}: its columns differ from this run's steps columns "
                    f"({_column_diff(header, expected)}); use another --steps, or --force to overwrite it"
                )
            read = _RowReader(header, ["config", "estimator", "strategy", "planner", "stop_angular_std_deg",
                                       "trial"])  # fmt: skip
            for line, number, last in _numbered_lines(steps_out):
                vals = read(line) if line.endswith(b"\n") else None
                if vals is None:
                    if last:
                        continue
                    raise UserError(f"cannot resume {steps_out}: line {number} has a wrong number of fields; "
                                    "use another --steps, or --force to overwrite it")  # fmt: skip
                config, est, strat, planner, thr, trial = vals
                if config != cfg.name:
                    raise UserError(
                        f"cannot resume {steps_out}: it holds steps of config {config!r}, this run is of "
                        f"{cfg.name!r}; use another --steps, or --force to overwrite it"
                    )
                k = index.get((est, strat, planner, float(thr)))
                t = int(trial)
                if k is not None and 0 <= t < plan.trials:
                    counts[t, k] += 1
        done &= (counts == views).all(axis=1)
    return done


def _column_diff(got: list[str], want: list[str]) -> str:
    missing = [c for c in want if c not in got]
    extra = [c for c in got if c not in want]
    parts = []
    if missing:
        parts.append("missing " + ", ".join(missing))
    if extra:
        parts.append("extra " + ", ".join(extra))
    return "; ".join(parts) or "same columns in another order"


def _previous_provenance(out: Path) -> list:
    path = sidecar_paths(out)[1]
    try:
        prov = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(prov, dict):
        return []
    earlier = prov.pop("previous_runs", [])
    return [*earlier, prov] if isinstance(earlier, list) else [prov]


# ------------------------------------------------------------------------------------------ rewriting CSVs


@contextlib.contextmanager
def _atomic_output(path: Path, mode: str = "wb"):
    """A temp file in the same directory, moved over `path` on success, removed on failure."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def sort_csv(path: Path, keys: Sequence[tuple[str, type]]) -> int:
    """Rewrite a CSV sorted by `keys` ((column, str|int|float), most significant first), atomically.

    Memory: one (key codes, offset, length) entry per row, never the rows themselves. Returns the row
    count."""
    header = _read_header(path)
    if header is None:
        return 0
    read = _RowReader(header, [k for k, _ in keys])
    cols: list[array] = [array("d") if t is float else array("q") for _, t in keys]
    codes: list[dict[str, int]] = [{} for _ in keys]
    offsets, lengths = array("q"), array("q")
    for pos, line, number in _complete_lines(path):
        vals = read(line)
        if vals is None:
            raise ValueError(f"{path}: line {number} has a wrong number of fields")
        for j, ((_, kind), v) in enumerate(zip(keys, vals, strict=True)):
            cols[j].append(codes[j].setdefault(v, len(codes[j])) if kind is str else kind(v))
        offsets.append(pos)
        lengths.append(len(line))
    sort_keys = []
    for j, (_, kind) in enumerate(keys):
        a = np.frombuffer(cols[j], dtype=np.float64 if kind is float else np.int64)
        if kind is str:  # first-seen codes → ranks in string order
            names = sorted(codes[j])
            rank = np.empty(len(names), dtype=np.int64)
            for r, name in enumerate(names):
                rank[codes[j][name]] = r
            a = rank[a] if len(a) else a
        sort_keys.append(a)
    order = np.lexsort(sort_keys[::-1]) if offsets else np.zeros(0, dtype=np.int64)
    off, ln = np.frombuffer(offsets, dtype=np.int64), np.frombuffer(lengths, dtype=np.int64)
    with open(path, "rb") as src, _atomic_output(path) as dst:
        dst.write(src.readline())
        for i in order:
            src.seek(int(off[i]))
            dst.write(src.read(int(ln[i])))
    return len(offsets)


def _keep_trials(path: Path, reuse: np.ndarray) -> int:
    """Rewrite `path` atomically with only the rows of the trials marked in `reuse`; returns the rows kept."""
    header = _read_header(path)
    if header is None:
        return 0
    read = _RowReader(header, ["trial"])
    kept = 0
    with open(path, "rb") as src, _atomic_output(path) as dst:
        dst.write(src.readline())
        for _, line, _ in _complete_lines(path):
            vals = read(line)
            if vals is None:
                continue
            t = int(vals[0])
            if 0 <= t < len(reuse) and reuse[t]:
                dst.write(line)
                kept += 1
    return kept


def _csv_line(values: Sequence) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


# ------------------------------------------------------------------------------------------ workers


class _TrialRunner:
    """Runs every method × threshold of one trial → (trial, results CSV text, steps CSV text)."""

    def __init__(self, config_data: dict, likelihoods: str, config_hash: str, combos, record_steps: bool,
                 setup: TrialSetup | None = None):  # fmt: skip
        cfg = Config.model_validate(config_data)
        self.setup = setup if setup is not None else TrialSetup.build(cfg, LikelihoodTable.load(likelihoods))
        self.columns = result_columns(cfg)
        self.step_columns = step_columns(cfg)
        self.config_hash = config_hash
        self.runs: dict[Method, list[float]] = {}  # every threshold of a method in one pass
        for e, s, p, t in combos:
            self.runs.setdefault(Method(e, s, p), []).append(t)
        self.record_steps = record_steps

    def __call__(self, trial: int) -> tuple[int, str, str]:
        cfg = self.setup.config
        res, stp = io.StringIO(), io.StringIO()
        rw, sw = csv.writer(res, lineterminator="\n"), csv.writer(stp, lineterminator="\n")
        for method, thresholds in self.runs.items():
            for outcome in run_trial_thresholds(self.setup, trial, method, thresholds, self.record_steps):
                rw.writerow(csv_values(result_row(cfg, outcome, self.config_hash), self.columns))
                for s in step_rows(cfg, outcome, self.config_hash):
                    sw.writerow(csv_values(s, self.step_columns))
        return trial, res.getvalue(), stp.getvalue()


_WORKER: _TrialRunner | None = None
_LIMITS = None  # the worker's thread limit, held for its lifetime


def _one_blas_thread():
    """Single-threaded BLAS while trials run: no oversubscription with N worker processes, and the same
    floating-point paths whatever the worker count."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a scikit-learn dependency
        return contextlib.nullcontext()
    return threadpool_limits(1)


def _init_worker(*args) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler (inherited by fork)
    global _WORKER, _LIMITS
    _LIMITS = _one_blas_thread()
    _LIMITS.__enter__()
    _WORKER = _TrialRunner(*args)


def _work(trial: int) -> tuple[int, str, str]:
    assert _WORKER is not None, "worker not initialized"
    return _WORKER(trial)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """In the main thread, SIGTERM raises KeyboardInterrupt (so a kill stops the run like Ctrl-C)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _results_in_process(runner: _TrialRunner, todo: list[int]) -> Iterator[tuple[int, str, str]]:
    for t in todo:
        yield runner(t)


class _Pool:
    """A process pool with at most `window` trials in flight, results as they finish."""

    def __init__(self, workers: int, initargs: tuple, window: int):
        import multiprocessing

        ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else None)
        self.executor = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=initargs)
        self.window = window
        self.pending: set[Future] = set()

    def results(self, todo: list[int]) -> Iterator[tuple[int, str, str]]:
        it = iter(todo)
        for t in it:
            self.pending.add(self.executor.submit(_work, t))
            if len(self.pending) >= self.window:
                break
        while self.pending:
            finished, self.pending = wait(self.pending, return_when=FIRST_COMPLETED)
            for f in sorted(finished, key=lambda f: f.result()[0] if f.exception() is None else -1):
                yield f.result()
                nxt = next(it, None)
                if nxt is not None:
                    self.pending.add(self.executor.submit(_work, nxt))

    def finished_results(self) -> list[tuple[int, str, str]]:
        """Results of tasks that completed but were not yet yielded (used on interrupt)."""
        return [f.result() for f in self.pending if f.done() and not f.cancelled() and f.exception() is None]

    def close(self, kill: bool) -> None:
        if kill:
            processes = list(getattr(self.executor, "_processes", {}).values())
            self.executor.shutdown(wait=False, cancel_futures=True)
            for p in processes:
                with contextlib.suppress(Exception):
                    p.terminate()
            for p in processes:
                with contextlib.suppress(Exception):
                    p.join(timeout=5)
        else:
            self.executor.shutdown(wait=True)


# ------------------------------------------------------------------------------------------ provenance


def _git_commit() -> tuple[str | None, bool | None]:
    src = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()  # fmt: skip
        status = subprocess.run(["git", "--no-optional-locks", "-C", str(src), "status", "--porcelain",
                                 "--untracked-files=no"], capture_output=True, text=True, timeout=5,
                                check=True).stdout  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None, None
    return head or None, bool(status.strip())


def source_sha256() -> str:
    """sha256 of the avp_cli source files (path + content), to tell whether kept rows came from other code."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _library_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("numpy", "scipy", "scikit-learn", "pandas", "pydantic", "typer", "tqdm", "pyyaml"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _provenance(plan: RunPlan, started: str, wall: float, trials_run: int, rows: int, complete: bool,
                interrupted: bool) -> dict:  # fmt: skip
    import avp_cli

    commit, dirty = _git_commit()
    cfg = plan.config
    return {
        "avp_version": avp_cli.__version__,
        "git_commit": commit,
        "git_dirty": dirty,
        "source_sha256": source_sha256(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "libraries": _library_versions(),
        "command": [Path(sys.argv[0]).name, *sys.argv[1:]] if sys.argv else [],
        "config": cfg.name,
        "config_file": plan.config_path,
        "seed": cfg.seed,
        "config_hash": plan.run_hash,
        "config_hash_column": plan.config_hash,
        "likelihood_file": str(plan.likelihoods),
        "likelihood_sha256": plan.likelihood_sha256,
        "likelihood_config_hash": cfg.likelihood_hash(),
        "trials": plan.trials,
        "methods": [
            {"estimator": m.estimator, "strategy": m.strategy, "planner": m.planner} for m in plan.methods
        ],
        "thresholds_deg": list(plan.thresholds),
        "workers": plan.workers,
        "results": str(plan.out),
        "steps": None if plan.steps_out is None else str(plan.steps_out),
        "resumed": plan.resume and bool(plan.reuse.any()),
        "trials_reused": int(plan.reuse.sum()),
        "trials_run": trials_run,
        "trials_finished": int(plan.reuse.sum()) + trials_run,
        "rows": rows,
        "started": started,
        "ended": _now() if complete or interrupted else None,
        "wall_s": round(wall, 3),
        "complete": complete,
        "interrupted": interrupted,
        "previous_runs": plan.previous_provenance,
    }


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _write_text(path: Path, text: str) -> None:
    with _atomic_output(path, "w") as f:
        f.write(text)


# ------------------------------------------------------------------------------------------ execute


def execute(plan: RunPlan, progress: bool = False) -> RunSummary:
    """Run a prepared plan. Raises `Interrupted` on Ctrl-C/SIGTERM and `WorkerDied` if a worker is killed,
    both after the finished rows are safely in the files (resume to finish)."""
    from tqdm import tqdm

    start_wall = time.perf_counter()
    started = _now()
    cfg = plan.config
    out, steps_out = plan.out, plan.steps_out
    config_yaml, prov_path = sidecar_paths(out)
    reuse = plan.reuse
    n_reused = int(reuse.sum())
    todo = [int(t) for t in np.flatnonzero(~reuse)]
    counts = {"rows": 0, "step_rows": 0, "runs": 0}

    def summary(complete: bool) -> RunSummary:
        return RunSummary(out, steps_out, counts["rows"], counts["step_rows"], plan.trials, counts["runs"],
                          n_reused, time.perf_counter() - start_wall, complete)  # fmt: skip

    def write_provenance(complete: bool, interrupted: bool) -> None:
        prov = _provenance(plan, started, time.perf_counter() - start_wall, counts["runs"], counts["rows"],
                           complete, interrupted)  # fmt: skip
        _write_text(prov_path, json.dumps(prov, indent=2) + "\n")

    # 1. the files: kept rows (resume) or a header; the resolved config; provenance (not complete yet)
    out.parent.mkdir(parents=True, exist_ok=True)
    if steps_out is not None:
        steps_out.parent.mkdir(parents=True, exist_ok=True)
    if n_reused:
        counts["rows"] = _keep_trials(out, reuse)
        if steps_out is not None:
            counts["step_rows"] = _keep_trials(steps_out, reuse)
    else:
        _write_text(out, _csv_line(result_columns(cfg)))
        if steps_out is not None:
            _write_text(steps_out, _csv_line(step_columns(cfg)))
    _write_text(config_yaml, cfg.resolved_yaml())
    write_provenance(False, False)

    # 2. the trials, appended as they finish
    initargs = (cfg.model_dump(mode="json"), str(plan.likelihoods), plan.config_hash, plan.combos,
                steps_out is not None)  # fmt: skip
    workers = min(plan.workers, max(len(todo), 1))
    pool: _Pool | None = None
    stopped: BaseException | None = None
    bar = tqdm(total=plan.trials, initial=n_reused, desc=f"run-trials {cfg.name}", unit="trial",
               file=sys.stderr, disable=not progress, dynamic_ncols=True, mininterval=0.5)  # fmt: skip
    with (
        open(out, "a", newline="", encoding="utf-8") as res_f,
        open(steps_out, "a", newline="", encoding="utf-8") if steps_out is not None else _nothing() as stp_f,
    ):

        def write(result: tuple[int, str, str]) -> None:
            _, res_text, steps_text = result
            if stp_f is not None and steps_text:  # steps first: a trial with results has all its steps
                stp_f.write(steps_text)
                stp_f.flush()
                counts["step_rows"] += steps_text.count("\n")
            res_f.write(res_text)
            res_f.flush()
            counts["rows"] += res_text.count("\n")
            counts["runs"] += 1
            bar.update(1)

        clean = False
        with _sigterm_as_interrupt(), _one_blas_thread():
            try:
                if workers == 1:
                    source = _results_in_process(_TrialRunner(*initargs), todo)
                else:
                    pool = _Pool(workers, initargs, IN_FLIGHT_PER_WORKER * workers)
                    source = pool.results(todo)
                for result in source:
                    write(result)
                clean = True
            except KeyboardInterrupt as exc:
                stopped = exc
                if pool is not None:
                    for result in pool.finished_results():
                        write(result)
            except BrokenProcessPool as exc:
                stopped = exc
            finally:
                bar.close()
                if pool is not None:
                    pool.close(kill=not clean)
    if stopped is not None:
        write_provenance(False, True)
        if isinstance(stopped, BrokenProcessPool):
            raise WorkerDied(summary(False), stopped)
        raise Interrupted(summary(False))

    # 3. sorted, atomically (an interrupt here leaves the valid unsorted files; resume sorts them)
    try:
        with _sigterm_as_interrupt():
            counts["rows"] = sort_csv(out, RESULT_SORT)
            if steps_out is not None:
                counts["step_rows"] = sort_csv(steps_out, STEP_SORT)
    except KeyboardInterrupt:
        write_provenance(False, True)
        raise Interrupted(summary(False)) from None
    write_provenance(True, False)
    return summary(True)


@contextlib.contextmanager
def _nothing() -> Iterator[None]:
    yield None


def run_trials(cfg: Config, likelihoods: Path, *, progress: bool = False, **options) -> RunSummary:
    """`prepare` + `execute`: validate, then run (see `prepare` for the options)."""
    return execute(prepare(cfg, likelihoods, **options), progress=progress)


__all__ = [
    "Interrupted",
    "RunPlan",
    "RunSummary",
    "WorkerDied",
    "execute",
    "prepare",
    "run_hash",
    "run_trials",
    "sort_csv",
]
