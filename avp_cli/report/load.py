"""Reading the CSVs of a run and checking them against the schema of `avp_cli.run.records`.

Every problem with a file is a `UserError` of the form ``file: line N: column: what is wrong`` (exit 2 at
the CLI), never a traceback, a silently dropped row or a phantom group: a torn last line, bytes that are
not UTF-8, a row with the wrong number of fields, a non-numeric cell, a fractional or negative trial index
or view count, a stop threshold that is not a finite positive number, a `class_correct` that is not a
boolean, a trial given twice, and steps that belong to another run (their `config_hash`).

A sweep's file (`avp sweep`) has a column per swept key before ``config``; each of its points is a config of
its own here: ``config`` becomes the point (``octagon planner.revisit_penalty=0.5``, keys that a results
column repeats left out), the name stays in ``base_config``, and ``df.attrs["swept"]`` lists the keys.
"""

from __future__ import annotations

import contextlib
import csv
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from avp_cli.errors import UserError, shown
from avp_cli.io.outputs import sidecar_paths
from avp_cli.io.yaml_input import read_yaml
from avp_cli.planning.methods import ORACLE, RANDOM
from avp_cli.run.records import (
    BOOLEAN_TEXT,
    NUMBER_KINDS,
    OPTIONAL_DEFAULTS,
    RESULT_BOUNDS,
    RESULTS_COLUMNS,
    STEPS_COLUMNS,
    Bound,
    column,
)

_THRESHOLD = "stop_angular_std_deg"
GROUP = ["config", "estimator", "strategy", "planner", "stop_angular_std_deg"]
"""A group of rows: one method at one threshold of one config."""
METHOD = ["estimator", "strategy", "planner"]
HASH = "config_hash"
BASE = "base_config"
"""The config's name; `config` is the sweep point for the rows of a sweep."""
SWEPT = "swept"
"""The key of `DataFrame.attrs` that lists the swept keys, in file order."""
#: A swept key that a results column repeats: left out of the point when every row's value is the column's.
SAME_AS = {
    "trials.stop.angular_std_deg": _THRESHOLD,
    "trials.strategies": "strategy",
    "estimator.kind": "estimator",
    "planner.criterion": "planner",
}

NUMERIC_RESULTS = tuple(c for c in RESULTS_COLUMNS if column(c).kind in NUMBER_KINDS)
NUMERIC_STEPS = tuple(c for c in STEPS_COLUMNS if column(c).kind in NUMBER_KINDS)
_OPTIONAL_NUMERIC = ("path_length_m",)
"""Numeric results columns that older files lack: checked when present."""


def printable(text) -> str:
    """`text` with every non-printable character (tab, CR, newline, …) shown as a space: a config name read from
    a CSV, fit for a figure's title."""
    return "".join(ch if ch.isprintable() else " " for ch in str(text))


def method_label(row: Mapping) -> str:
    """`estimator strategy`, with `/planner` when the planner is not the strategy's name; the oracle marked as
    knowing the truth (no robot could run it)."""
    label = f"{row['estimator']} {row['strategy']}"
    if row["strategy"] != RANDOM and row["planner"] != row["strategy"]:
        label += f"/{row['planner']}"
    return label + " (knows the truth)" if row["strategy"] == ORACLE else label


# ------------------------------------------------------------------------------------------------ one file


class Rows:
    """The data rows of one CSV file as `pandas` reads them, with the physical line of each row."""

    def __init__(self, path: Path, what: str):
        self.path, self.what = path, what
        self.header: list[str] = []
        self.lines = self._scan()
        self.df = self._read()

    def error(self, row: int, column: str, problem: str, hint: str = "") -> UserError:
        """`file: line N: column: problem, found 'cell'[; hint]` for data row `row` (0-based)."""
        cell = self._cell(row, column)
        hint = f"; {hint}" if hint else ""
        return UserError(f"{self.path}: line {self.line(row)}: {column}: {problem}, found {shown(cell)}{hint}")

    def line(self, row: int) -> int:
        return int(self.lines[row])

    def _records(self) -> Iterator[tuple[int, list[str]]]:
        """(line number, fields) of each non-blank record, the header first."""
        with open(self.path, newline="", encoding="utf-8") as f, _large_fields():
            reader = csv.reader(f)
            for record in reader:
                if record:
                    yield reader.line_num, record

    def _scan(self) -> np.ndarray:
        path, what = self.path, self.what
        if not path.exists():
            raise UserError(f"{what} file {path} does not exist; give the CSV that `avp run-trials` wrote")
        if path.is_dir():
            raise UserError(f"{what} file {path} is a directory, not a CSV")
        if not path.is_file():
            raise UserError(f"{what} file {path} is not a regular file; give the CSV that `avp run-trials` wrote")
        try:
            size = path.stat().st_size
            with open(path, "rb") as f:
                if size:
                    f.seek(size - 1)
                    torn = f.read(1) != b"\n"
        except OSError as exc:
            raise UserError(f"{what} file {path} cannot be read: {exc.strerror or exc}") from None
        if size == 0:
            raise UserError(f"{what} file {path} is empty; run `avp run-trials` to fill it")
        if torn:
            raise UserError(
                f"{path}: line {_count_lines(path)}: the last line is torn (the file does not end with a "
                "newline): the run was stopped while writing it; finish it with `avp run-trials … --resume`, "
                "which drops the torn line"
            )
        lines, fields = [], None
        try:
            for number, record in self._records():
                if fields is None:
                    fields, self.header = len(record), record
                elif len(record) != fields:
                    raise UserError(
                        f"{path}: line {number}: has {len(record)} field{'s' * (len(record) != 1)}, the header "
                        f"has {fields}; give the CSV as `avp run-trials` wrote it"
                    )
                else:
                    lines.append(number)
        except UnicodeDecodeError:
            number, byte = _undecodable(path)
            raise UserError(
                f"{path}: line {number}: not UTF-8 text (byte 0x{byte:02x}); give the CSV that `avp run-trials` wrote"
            ) from None
        except csv.Error as exc:
            raise UserError(f"{what} file {path} is not a readable CSV: {exc}") from None
        if not lines:
            raise UserError(f"{what} file {path} has a header but no rows; run `avp run-trials` to fill it")
        return np.asarray(lines)

    def _read(self) -> pd.DataFrame:
        try:
            df = pd.read_csv(
                self.path,
                keep_default_na=False,
                na_values=["", "nan", "NaN"],
                dtype={**cell_dtypes(self.header), **dict.fromkeys(self.swept, str)},
            )
        except (pd.errors.ParserError, UnicodeDecodeError, ValueError, OSError) as exc:
            raise UserError(f"{self.what} file {self.path} is not a readable CSV: {exc}") from None
        if len(df) != len(self.lines):  # pandas and csv disagree on records: name rows by position
            self.lines = np.arange(2, len(df) + 2)
        return df

    @property
    def swept(self) -> list[str]:
        """The columns before ``config``: the swept keys of a sweep's file."""
        return self.header[: self.header.index("config")] if "config" in self.header else []

    def _cell(self, row: int, column: str) -> str:
        records = self._records()
        header = next(records)[1]
        for i, (_, record) in enumerate(records):
            if i == row:
                return record[header.index(column)]
        return str(self.df[column].iloc[row])


def cell_dtypes(header: Sequence[str]) -> dict[str, type]:
    """`pandas.read_csv` dtypes of the columns of `header` that do not hold numbers in the records schema
    (`avp_cli.run.records.column`): read as text, booleans parsed by `parse_bools`."""
    return {c: str for c in header if column(c).kind not in NUMBER_KINDS}


@contextlib.contextmanager
def _large_fields() -> Iterator[None]:
    """Allow the long JSON posteriors of a steps file (the csv module stops at 128 kB per field)."""
    old = csv.field_size_limit()
    csv.field_size_limit(max(old, 1 << 30))
    try:
        yield
    finally:
        csv.field_size_limit(old)


def _count_lines(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 20), b"")) + 1


def _undecodable(path: Path) -> tuple[int, int]:
    """(line number, byte) of the first byte that is not UTF-8."""
    with open(path, "rb") as f:
        for number, line in enumerate(f, start=1):
            try:
                line.decode("utf-8")
            except UnicodeDecodeError as exc:
                return number, line[exc.start]
    return 1, 0


# ------------------------------------------------------------------------------------------------ columns


def check_columns(rows: Rows, required: Sequence[str]) -> None:
    missing = [c for c in required if c not in rows.df.columns]
    if missing:
        raise UserError(
            f"{rows.what} file {rows.path} lacks the required column{'s' if len(missing) > 1 else ''} "
            f"{', '.join(missing)}; was it written by `avp run-trials`"
            f"{' --steps' if rows.what == 'steps' else ''}?"
        )


def first_hit(mask: pd.Series | np.ndarray) -> int | None:
    hits = np.flatnonzero(np.asarray(mask))
    return int(hits[0]) if hits.size else None


def coerce_numeric(rows: Rows, columns: Sequence[str]) -> None:
    """Numbers where numbers belong, each within its bound of the records schema (`avp_cli.run.records`: whole
    numbers for indices and counts, finite values, errors ≥ 0, probabilities in [0, 1], …); the whole
    numbers become int64 (the bounds keep them far from overflow)."""
    df = rows.df
    for col in columns:
        converted = pd.to_numeric(df[col], errors="coerce")
        bad = first_hit(converted.isna() & df[col].notna())
        if bad is not None:
            raise rows.error(bad, col, "must be a number")
        bound = column(col).bound or Bound()
        bad = first_hit(~bound.allows(converted.to_numpy(dtype=float)))
        if bad is not None:
            raise rows.error(bad, col, f"must be {bound.describe()}")
        df[col] = converted.astype(np.int64) if bound.whole else converted.astype(float)


def _check_max_views(rows: Rows) -> None:
    """Views ≤ the config's `trials.max_views` where the resolved config beside the file records it (for a
    sweep over `trials.max_views`, each row's swept value)."""
    df = rows.df
    limit = pd.Series(np.nan, index=df.index)
    cfg = _resolved(rows.path)
    recorded = cfg.get("trials", {}).get("max_views") if isinstance(cfg.get("trials"), dict) else None
    if isinstance(recorded, int) and not isinstance(recorded, bool):
        limit[df["config"].astype(str) == str(cfg.get("name"))] = recorded
    if "trials.max_views" in rows.swept:
        swept = pd.to_numeric(df["trials.max_views"], errors="coerce")
        limit = swept.where(swept.notna(), limit)
    bad = first_hit(df["views"] > limit)
    if bad is not None:
        high = float(limit.iloc[bad])
        where = (
            "its swept trials.max_views"
            if "trials.max_views" in rows.swept
            else (f"the config's trials.max_views in {config_path(rows.path)}")
        )
        raise rows.error(bad, "views", f"must be {RESULT_BOUNDS['views'].describe(high, where)}")


def _resolved(path: Path) -> dict:
    """The resolved config beside a results file, {} if there is none or it is unreadable."""
    candidate = config_path(path)
    try:
        cfg = read_yaml(candidate, "resolved config") if candidate.is_file() else None
    except UserError:
        return {}
    return cfg if isinstance(cfg, dict) else {}


def fill_method_columns(df: pd.DataFrame) -> None:
    for col, default in OPTIONAL_DEFAULTS.items():
        if col not in df.columns:
            df[col] = default
    if "planner" not in df.columns:
        df["planner"] = df["strategy"]
    for col in ("config", "estimator", "strategy", "planner"):
        df[col] = df[col].astype(str)
    df.loc[df["strategy"] == RANDOM, "planner"] = RANDOM


def parse_bools(rows: Rows) -> None:
    """The boolean columns of the records schema (`class_correct`): `True` or `False` exactly
    (`records.BOOLEAN_TEXT`); a `yes`, `1` or empty cell was not written by avp."""
    for col in [c for c in rows.df.columns if column(c).kind == "bool"]:
        parsed = rows.df[col].map(BOOLEAN_TEXT)
        bad = first_hit(parsed.isna())
        if bad is not None:
            raise rows.error(bad, col, "must be True or False")
        rows.df[col] = parsed.astype(bool)


def _check_one_hash(df: pd.DataFrame) -> None:
    """The rows of one config (or sweep point) are of one run: one `config_hash`, none empty in a file that has
    the column (files of older versions without it are left alone)."""
    if HASH not in df.columns:
        return
    hashed = df[df["_has_hash"]]
    hashes = hashed[HASH].fillna("")
    first = hashes.groupby(hashed["config"], sort=False).transform("first")
    bad = first_hit(hashes != first)
    if bad is None:
        return
    row = hashed.iloc[bad]
    origin = hashed[(hashed["config"] == row["config"])].iloc[0]
    raise UserError(
        f"{row['source']}: line {row['source_line']}: {HASH}: must be the one hash of config {row['config']} "
        f"({origin[HASH]}, as on line {origin['source_line']} of {origin['source']}), found {shown(hashes.iloc[bad])}; "
        "the rows of one config must come from one run: give each run once, or rename the config of another run"
    )


# ------------------------------------------------------------------------------------------------ results


def load_results(paths: Sequence[Path]) -> pd.DataFrame:
    """Read and validate one or more results CSVs into one DataFrame (grouped later by `config`).

    Adds the columns `source` and `source_line` (the file and line of each row). Raises `UserError` for a
    missing, unreadable, empty or torn file, missing columns (all named), a bad cell (named by file, line
    and column) and a (config, method, threshold, trial) that appears twice.
    """
    if not paths:
        raise UserError("give at least one results CSV")
    frames = []
    for path in paths:
        df = read_results(Path(path))
        df["_has_hash"] = HASH in df.columns
        frames.append(df)
    df = pd.concat(frames, ignore_index=True)
    df.attrs[SWEPT] = list(dict.fromkeys(k for f in frames for k in f.attrs[SWEPT]))
    _check_one_hash(df)
    del df["_has_hash"]
    key = GROUP + ["trial"]
    dup = df.duplicated(key, keep=False)
    if dup.any():
        first = df[dup].iloc[0]
        sources = sorted(set(df[dup & (df[key] == first[key]).all(axis=1)]["source"]))
        raise UserError(
            f"trial {first['trial']} of config {first['config']}, {method_label(first)}, threshold "
            f"{first['stop_angular_std_deg']:g}° appears more than once (in {', '.join(sources)}); "
            "give each run once, or rename the config of a second run"
        )
    return df


def read_results(path: Path) -> pd.DataFrame:
    """One results CSV, each cell checked against the records schema (as `load_results` checks it, without
    the checks across files), with the columns `source` and `source_line`."""
    rows = Rows(path, "results")
    check_columns(rows, RESULTS_COLUMNS)
    coerce_numeric(rows, [*NUMERIC_RESULTS, *(c for c in _OPTIONAL_NUMERIC if c in rows.df.columns)])
    fill_method_columns(rows.df)
    _check_max_views(rows)
    parse_bools(rows)
    label_points(rows.df, rows.swept)
    rows.df["source"] = str(path)
    rows.df["source_line"] = rows.lines
    return rows.df


def read_typed(path: Path, what: str = "results") -> pd.DataFrame:
    """A CSV of a run read with the cell types of the records schema, without the checks of `read_results`
    (for tables of partial files): text columns as text, booleans `True`/`False` exactly, numbers as pandas
    reads them. `UserError` for an unreadable file or a bad boolean (file, line, column)."""
    rows = Rows(path, what)
    parse_bools(rows)
    return rows.df


def label_points(df: pd.DataFrame, swept: Sequence[str]) -> None:
    """Name each row's sweep point in `config` (the name kept in `BASE`): the name, then ``key=value`` for
    each swept key but those whose value every row's results column repeats."""
    df[BASE] = df["config"]
    df.attrs[SWEPT] = list(swept)
    for key in swept:
        df[key] = df[key].fillna("")
        if not _repeated(df, key):
            df["config"] = df["config"] + f" {key}=" + df[key]


def _repeated(df: pd.DataFrame, key: str) -> bool:
    column = SAME_AS.get(key)
    if column is None:
        return False
    if column == _THRESHOLD:
        return bool(np.isclose(pd.to_numeric(df[key], errors="coerce"), df[column]).all())
    return bool((df[key] == df[column]).all())


def swept_keys(df: pd.DataFrame) -> list[str]:
    """The swept keys of loaded results (`load_results`): empty unless a file is a sweep's."""
    return list(df.attrs.get(SWEPT, []))


def point_configs(df: pd.DataFrame, configs: Mapping[str, dict]) -> dict[str, dict]:
    """`configs` (by name) and the config of each sweep point of `df` that has its base config: the base
    with the point's swept values (`avp_cli.config.overrides.with_columns`)."""
    from avp_cli.config.overrides import with_columns

    out = dict(configs)
    swept = swept_keys(df)
    if not swept:
        return out
    for (point, base), g in df.groupby(["config", BASE], sort=False):
        if point in out or base not in configs:
            continue
        first = g.iloc[0]
        with contextlib.suppress(ValueError):  # a key the base config lacks: no config for that point
            out[point] = with_columns(
                configs[base], {k: first[k] for k in swept if isinstance(first[k], str) and first[k]}
            )  # not another sweep's key
    return out


def load_configs(paths: Sequence[Path]) -> dict[str, dict]:
    """The resolved configs written beside the results files (`config_path`), by config name; a missing or
    unreadable one is skipped (the report says what it leaves out for want of it)."""
    configs: dict[str, dict] = {}
    for path in paths:
        cfg = _resolved(Path(path))
        if "name" in cfg:
            configs.setdefault(str(cfg["name"]), cfg)
    return configs


def config_path(results: Path) -> Path:
    """The resolved config of a results file: `<name>.config.yaml` beside it (`avp_cli.io.outputs.sidecar_paths`),
    or `<stem>.config.yaml` as older versions wrote it, if only that exists."""
    current = sidecar_paths(Path(results))[0]
    older = Path(results).with_name(f"{Path(results).stem}.config.yaml")
    return older if older.is_file() and not current.is_file() else current
