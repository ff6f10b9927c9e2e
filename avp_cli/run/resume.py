"""Which trials of an interrupted run can be kept: one scan of its results file and of its steps file.

A trial is kept when the results file has exactly one row for each of its (method, threshold) and, with a
steps file, the steps file has one row per view of each of them. Both files are read by the same loop and
must belong to this run — same columns, config name and `config_hash` (so a steps file of another run or
config is refused, never truncated), only rows this run would produce, every cell of the type its column
holds, derived cells (`class_correct`) agreeing with the cells they derive from — or `UserError` says
``cannot resume FILE: line N: …``. A torn last line (no newline: a kill in the middle of a write, wherever in
the line) is dropped and its trial redone.

A results file is only ever continued by the kind of command that wrote it: `run-trials --resume` refuses a
file beside which a sweep's records lie, and `check_sweep_files` refuses, before a resumed sweep writes
anything, a combined file (or steps file, or record beside it) that is not this sweep's: a `run-trials`
file, other swept keys, points, config or `config_hash`. The ``plan`` arguments are `avp_cli.run.plan.RunPlan`s
and ``sweep`` a `avp_cli.run.sweep.Sweep` (duck-typed: both modules import this one).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avp_cli.errors import UserError
from avp_cli.io.csvfiles import column_diff, complete_lines, is_torn, numbered_lines, read_header, split_fields
from avp_cli.io.outputs import sidecar_paths
from avp_cli.run.records import BOOLEAN_TEXT, column, result_columns, step_columns

_SHOWN = 40  # characters of a bad cell quoted in a message


class _BadLine(Exception):
    """What is wrong with one line (the message after ``line N:``)."""


def _show(value: str) -> str:
    return repr(value if len(value) <= _SHOWN else value[:_SHOWN] + "…")


def _parse_int(name: str, low: int) -> Callable[[str], object]:
    def parse(v: str) -> int:
        try:
            n = int(v)
        except ValueError:
            n = None
        if n is None or n < low:
            raise _BadLine(f"column {name} must be a whole number ≥ {low} (got {_show(v)})")
        return n

    return parse


def _parse_float(name: str) -> Callable[[str], object]:
    def parse(v: str) -> float:
        try:
            return float(v)
        except ValueError:
            raise _BadLine(f"column {name} must be a number (got {_show(v)})") from None

    return parse


def _parse_bool(name: str) -> Callable[[str], object]:
    def parse(v: str) -> bool:
        if v not in BOOLEAN_TEXT:
            raise _BadLine(f"column {name} must be True or False (got {_show(v)})")
        return BOOLEAN_TEXT[v]

    return parse


def _parse_json(name: str, brackets: str) -> Callable[[str], object]:
    def parse(v: str) -> str:
        if not (v.startswith(brackets[0]) and v.endswith(brackets[1])):
            raise _BadLine(f"column {name} must be JSON in {brackets} (got {_show(v)})")
        return v

    return parse


def cell_parser(name: str) -> Callable[[str], object]:
    """The parser of a column's cells, by its kind in the records schema (`avp_cli.run.records.column`);
    whole numbers are checked against the lower end of their bound only (the report checks the rest)."""
    col = column(name)
    if col.kind == "text":
        return str
    if col.kind == "int":
        assert col.bound is not None
        return _parse_int(name, int(col.bound.low))
    if col.kind == "bool":
        return _parse_bool(name)
    if col.kind == "json":
        return _parse_json(name, col.brackets)
    if col.kind == "viewpoints":
        return _parse_sequence
    return _parse_float(name)


def _parse_sequence(v: str) -> tuple[int, ...]:
    try:
        seq = tuple(int(x) for x in v.split("-"))
    except ValueError:
        raise _BadLine(f"column viewpoint_sequence must be viewpoint numbers joined by - (got {_show(v)})") from None
    return seq


_KEY = ("config", "config_hash", "estimator", "strategy", "planner", "stop_angular_std_deg", "trial")


class _Lines:
    """Check the lines of a file with header `columns`; return what the scan needs of each."""

    def __init__(self, columns: list[str]):
        self.n = len(columns)
        self.checks = [(i, cell_parser(c)) for i, c in enumerate(columns) if column(c).kind != "text"]
        self.key = [columns.index(c) for c in _KEY]
        self.views = columns.index("views") if "views" in columns else None
        self.sequence = columns.index("viewpoint_sequence") if "viewpoint_sequence" in columns else None
        self.posterior = columns.index("posterior") if "posterior" in columns else None
        derived = ("class_correct", "true_object", "est_object")
        self.classes = [columns.index(c) for c in derived] if set(derived) <= set(columns) else None

    def __call__(self, line: bytes, last: bool) -> tuple[list, int | None]:
        """(the values of `_KEY`, typed; the row's views or None) — or `_BadLine`."""
        fields = split_fields(line)
        if len(fields) != self.n:
            raise _BadLine(
                f"it has {len(fields)} fields, expected {self.n}; the file was not written by `avp run-trials` alone"
            )
        values: list = list(fields)
        for i, parse in self.checks:
            values[i] = parse(fields[i])
        if self.posterior is not None and last:  # where a write can be cut: the whole last field must parse
            try:
                json.loads(fields[self.posterior])
            except ValueError:
                raise _BadLine("column posterior is not valid JSON") from None
        if self.classes is not None:  # derived: a kept row must say what its true and estimated class say
            correct, true, est = (values[i] for i in self.classes)
            if correct != (true == est):
                raise _BadLine(
                    f"column class_correct is {correct} but true_object is {_show(true)} and est_object {_show(est)}"
                )
        views = None
        if self.views is not None:
            views, seq = values[self.views], values[self.sequence]  # type: ignore[index]
            if len(seq) != views:
                raise _BadLine(f"column views is {views} but viewpoint_sequence has {len(seq)} viewpoints")
        return [values[i] for i in self.key], views


@dataclass
class _Scan:
    counts: np.ndarray  # (trials, combos) rows seen per trial and (method, threshold)
    views: np.ndarray  # (trials, combos) the results rows' views (zeros for a steps file)


def _scan(plan, path: Path, option: str, what: str, columns: list[str]) -> _Scan:
    """Read one file of the run (results or steps) and count its rows per (trial, combo)."""
    index = {c: k for k, c in enumerate(plan.combos)}
    counts = np.zeros((plan.trials, len(plan.combos)), dtype=np.int64)
    views = np.zeros_like(counts)
    header = read_header(path) if path.is_file() else None
    if header is None:
        return _Scan(counts, views)
    again = f"use another {option}, or --force to overwrite it"
    if header != columns:
        raise UserError(
            f"cannot resume {path}: its columns differ from this run's {what} columns "
            f"({column_diff(header, columns)}); {again}"
        )
    parse = _Lines(header)
    name, chash = plan.config.name, plan.config_hash
    for _, line, number, last in numbered_lines(path):
        if last and is_torn(line):
            continue  # cut short by a kill: that trial is redone
        try:
            (config, chash_row, est, strat, planner, thr, t), nviews = parse(line, last)
        except _BadLine as exc:
            raise UserError(f"cannot resume {path}: line {number}: {exc}; {again}") from None
        if config != name:
            raise UserError(
                f"cannot resume {path}: it holds {what} of config {config!r}, this run is of {name!r}; {again}"
            )
        if chash_row != chash:
            raise UserError(
                f"cannot resume {path}: it was written with another config or likelihood file "
                f"(config_hash {chash_row}, this run's {chash}); {again}"
            )
        k = index.get((est, strat, planner, thr))
        if k is None or not t < plan.trials:
            example = (
                f"trial {t} (this run has trials 0..{plan.trials - 1})"
                if k is not None
                else f"{est} {strat}/{planner} at threshold {thr:g}°"
            )
            raise UserError(
                f"cannot resume {path}: it has {what} rows this run would not produce, e.g. {example}; "
                f"resume with the options of the first run (see {sidecar_paths(plan.out)[1].name}) "
                f"or {again}"
            )
        counts[t, k] += 1
        if nviews is not None:
            if counts[t, k] > 1:
                raise UserError(
                    f"cannot resume {path}: line {number} repeats trial {t} of {est} {strat} at {thr:g}°; {again}"
                )
            views[t, k] = nviews
    return _Scan(counts, views)


def _scan_file(plan, path: Path, option: str, what: str, columns: list[str]) -> _Scan:
    try:
        return _scan(plan, path, option, what, columns)
    except OSError as exc:
        raise UserError(f"cannot resume {path}: cannot read it ({exc.strerror or exc})") from None


def reusable_trials(plan) -> np.ndarray:
    """(trials,) bool: the trials whose rows the existing files of `plan` hold completely (see the module
    docstring). Raises `UserError` when a file does not belong to this run."""
    if "sweep" in _written_by(plan.out):
        raise UserError(
            f"cannot resume {plan.out}: the files beside it are a sweep's (finish it with `avp sweep "
            "… --resume`); use another --out, or --force to overwrite it"
        )
    results = _scan_file(plan, plan.out, "--out", "results", result_columns(plan.config))
    done = (results.counts == 1).all(axis=1)
    if plan.steps_out is not None:
        steps = _scan_file(plan, plan.steps_out, "--steps", "steps", step_columns(plan.config))
        done &= (steps.counts == results.views).all(axis=1)
    return done


# ------------------------------------------------------------------------------------------------ sweeps


def _written_by(out: Path) -> set[str]:
    """What wrote the records beside results file `out`: a subset of {"sweep", "run-trials", "other"} (empty
    when there are none). A sweep's resolved config starts with its ``# --set`` lines and its provenance
    lists the swept keys; a run's provenance has its `config_hash`."""
    config_yaml, prov = sidecar_paths(out)
    kinds = set()
    first = _read(out, config_yaml, first_line=True)
    if first is not None:
        kinds.add("sweep" if first.startswith(b"# --set ") else "run-trials")
    data = _read(out, prov)
    if data is None:
        return kinds
    try:
        record = json.loads(data)
    except ValueError:
        record = None
    kinds.add(
        "other"
        if not isinstance(record, dict)
        else "sweep"
        if "sweep" in record
        else "run-trials"
        if "config_hash" in record
        else "other"
    )
    return kinds


def _read(out: Path, path: Path, first_line: bool = False) -> bytes | None:
    """The bytes (or first line) of a record beside `out`; None when there is none."""
    try:
        with open(path, "rb") as f:
            return f.readline() if first_line else f.read()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise UserError(f"cannot resume {out}: cannot read {path} ({exc.strerror or exc})") from None


def check_sweep_files(sweep, plans: tuple) -> None:
    """Refuse (`UserError`, nothing written) to resume `sweep` when its existing combined results file, its
    combined steps file or the records beside them are not this sweep's. `plans`: per run its `RunPlan`, or
    None while its likelihoods are untrained (that run's `config_hash` is then checked once it is known)."""
    swept = [s.key for s in sweep.settings]
    _check_sweep_csv(sweep, plans, sweep.out, "--out", "results", list(sweep.columns))
    if sweep.steps is not None:
        _check_sweep_csv(sweep, plans, sweep.steps, "--steps", "steps", swept + step_columns(sweep.config))
    config_yaml, prov = sidecar_paths(sweep.out)
    again = "use another --out, or --force to overwrite it"
    kinds = _written_by(sweep.out)
    if kinds - {"sweep"}:
        what = "`avp run-trials`" if kinds - {"sweep"} == {"run-trials"} else "no avp sweep"
        raise UserError(
            f"cannot resume {sweep.out}: the records beside it ({config_yaml.name}, {prov.name}) were "
            f"written by {what}, not by a sweep; a results file is only continued by the run that "
            f"wrote it; {again}"
        )
    try:
        keys = [s["key"] for s in json.loads(_read(sweep.out, prov) or b"{}")["sweep"]]
    except (KeyError, TypeError):
        keys = None
    if keys is not None and keys != swept:
        raise UserError(
            f"cannot resume {sweep.out}: it is a sweep of --set {', '.join(map(str, keys))} (see "
            f"{prov.name}), this sweep sets {', '.join(swept)}; {again}"
        )


def _check_sweep_csv(sweep, plans: tuple, path: Path, option: str, what: str, columns: list[str]) -> None:
    """Every row of the combined file `path` (if any) is of a point of `sweep`, with its run's config."""
    again = f"use another {option}, or --force to overwrite it"
    try:
        header = read_header(path) if path.is_file() else None
        if header is None:
            return  # no file, or nothing in it to keep
        n = len(sweep.settings)
        if header == columns[n:]:
            raise UserError(
                f"cannot resume {path}: it is a {what} file of `avp run-trials`, not of a sweep; a "
                f"{what} file is only continued by the run that wrote it; {again}"
            )
        if header != columns:
            raise UserError(
                f"cannot resume {path}: its columns differ from this sweep's {what} columns "
                f"({column_diff(header, columns)}); {again}"
            )
        points = {tuple(s.column(v) for s, v in zip(sweep.settings, p.values, strict=True)): p for p in sweep.points}
        ci, hi = header.index("config"), header.index("config_hash")
        for _, line, number in complete_lines(path):
            fields = split_fields(line)
            if len(fields) != len(header):
                raise UserError(
                    f"cannot resume {path}: line {number}: it has {len(fields)} fields, expected {len(header)}; {again}"
                )
            point = points.get(tuple(fields[:n]))
            if point is None:
                values = " ".join(f"{k}={v}" for k, v in zip(header[:n], fields[:n], strict=True))
                raise UserError(
                    f"cannot resume {path}: line {number}: {values} is not a point of this sweep; "
                    f"resume with the --set values of the first sweep or {again}"
                )
            name, plan = sweep.runs[point.run].config.name, plans[point.run] if plans else None
            if fields[ci] != name:
                raise UserError(
                    f"cannot resume {path}: line {number}: it holds {what} of config {fields[ci]!r}, "
                    f"this sweep is of {name!r}; {again}"
                )
            if plan is not None and fields[hi] != plan.config_hash:
                raise UserError(
                    f"cannot resume {path}: line {number}: it was written with another config or "
                    f"likelihood file (config_hash {fields[hi]}, this sweep's {plan.config_hash}); "
                    f"{again}"
                )
    except OSError as exc:
        raise UserError(f"cannot resume {path}: cannot read it ({exc.strerror or exc})") from None
