"""The report's tables as text — markdown (titled tables), CSV, JSON — and as files.

Each table's markdown columns are one spec (`COLUMNS`): a header and a cell formatter, and, for columns
that are there only when the table has them (the paper's figures, the constant guess), the table column
that shows them.

A confidence interval of fewer than `MIN_CI_N` trials (pairs) is "n too small" in markdown and NaN bounds
in the data: empty cells in CSV, null in JSON.

Text cells that a spreadsheet would run as a formula (starting with ``=``, ``+``, ``-``, ``@``, a tab or a
carriage return: a config named ``=cmd|' /C calc'!A0``) get a leading ``'`` in the CSV outputs (OWASP's
rule); only text cells: numbers, also negative ones such as ``-0.23`` in a numeric column, and text cells
that are a plain decimal number (a swept value ``-0.5``) stay as they are.
The markdown escapes them with a backslash (and ``|``), so that they read as typed.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from avp_cli.errors import UserError
from avp_cli.report.load import BASE, GROUP, method_label
from avp_cli.report.stats import MIN_CI_N

TITLES = {
    "sweep": "Sweep: views and errors (95 % CI) per point, method and threshold",
    "table1": "Table I: views and errors per method and threshold",
    "accuracy": "Accuracy: error quantiles, flipped angles, calibration (truth within 2σ)",
    "paired": "Paired comparison with random (same trials): method − random",
    "headroom": "Headroom: each planner's share of what the oracle (it knows the truth) saves over random",
}
TABLE_FILES = ("table1.md", "table1.csv", "paired.csv", "sweep.csv", "headroom.csv")
"""What `write_tables` writes into its directory (sweep.csv for the results of a sweep, headroom.csv for results
with an oracle's)."""
EMPTY = {"paired": "(no planned method with a random baseline on the same trials)"}


FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
"""What a spreadsheet reads as the start of a formula (OWASP, CSV injection)."""


_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
"""A plain decimal number (`-0.23`, `1e-3`): a text cell that is one is a number, not a formula."""


def formula_like(value: object) -> bool:
    """A text cell that a spreadsheet would run: starts with a `FORMULA_START` and is no plain number."""
    return isinstance(value, str) and value.startswith(FORMULA_START) and not _NUMBER.fullmatch(value)


def text(value: object) -> str:
    """A text cell of the markdown (a config, method or swept value as the file has it): a `formula_like`
    cell escaped with a backslash; tab, CR and newline (which a table row cannot hold) as spaces."""
    s = str(value).replace("\t", " ").replace("\r", " ").replace("\n", " ")
    return "\\" + s if formula_like(str(value)) else s


def _num(x: float, digits: int = 2) -> str:
    return "–" if pd.isna(x) else f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return "–" if pd.isna(x) else f"{100 * x:.1f} %"


def _p(x: float) -> str:
    if pd.isna(x):
        return "–"
    return f"{x:.3f}" if x >= 1e-3 else f"{x:.1e}"


def _ci(mean: float, low: float, high: float, digits: int = 2, n: int | None = None) -> str:
    """``mean [low, high]``; ``mean (n too small)`` for fewer than `MIN_CI_N` values."""
    if n is not None and 0 < n < MIN_CI_N:
        return f"{_num(mean, digits)} (n too small)"
    if pd.isna(low):
        return _num(mean, digits)
    return f"{_num(mean, digits)} [{_num(low, digits)}, {_num(high, digits)}]"


@dataclass(frozen=True)
class Column:
    """One markdown column: its header and its cell; shown only if the table has `when` (if set)."""

    header: str
    cell: Callable[[pd.Series], str]
    when: str | None = None


def num(header: str, col: str, digits: int = 2, when: str | None = None) -> Column:
    """A number with `digits` decimals."""
    return Column(header, lambda r: _num(r[col], digits), when=when)


def pct(header: str, col: str) -> Column:
    """A share as a percentage."""
    return Column(header, lambda r: _pct(r[col]))


LEAD = (
    Column("config", lambda r: text(r["config"])),
    Column("method", lambda r: text(method_label(r))),
    Column("threshold (°)", lambda r: f"{r['stop_angular_std_deg']:g}"),
)

COLUMNS: dict[str, tuple[Column, ...]] = {
    "table1": (
        *LEAD,
        Column("trials", lambda r: str(r["trials"])),
        Column(
            "mean views (95 % CI)", lambda r: _ci(r["mean_views"], r["views_ci_low"], r["views_ci_high"], n=r["trials"])
        ),
        num("transl. error (m)", "mean_translational_error_m"),
        num("angular error (°)", "mean_angular_error_deg"),
        num("guess transl. (m)", "guess_translational_error_m", when="guess_translational_error_m"),
        num("guess angular (°)", "guess_angular_error_deg", when="guess_angular_error_deg"),
        pct("class accuracy", "class_accuracy"),
        Column("object class accuracy", lambda r: _pct(r["object_accuracy"]), when="object_accuracy"),
        pct("stopped by max_views", "share_max_views"),
        num("step ms (median)", "step_ms_median", 3),
        num("paper views", "paper_mean_views", when="paper_mean_views"),
        num("paper transl. (m)", "paper_translational_error_m", when="paper_mean_views"),
        num("paper angular (°)", "paper_angular_error_deg", when="paper_mean_views"),
    ),
    "accuracy": (
        *LEAD,
        Column("trials", lambda r: str(r["trials"])),
        num("transl. median (m)", "median_translational_error_m"),
        num("transl. p90 (m)", "p90_translational_error_m"),
        num("angular median (°)", "median_angular_error_deg"),
        num("angular p90 (°)", "p90_angular_error_deg"),
        pct("flipped > 90°", "share_flipped"),
        pct("x within 2σ", "within_2sigma_x"),
        pct("y within 2σ", "within_2sigma_y"),
        pct("θ within 2σ", "within_2sigma_theta"),
        pct("all within 2σ", "within_2sigma_joint"),
    ),
    "paired": (
        *LEAD,
        Column("baseline", lambda r: text(f"{r['baseline_estimator']} random")),
        Column("pairs", lambda r: str(r["pairs"])),
        num("views", "mean_views"),
        num("views (random)", "mean_views_random"),
        Column(
            "Δ views (95 % CI)",
            lambda r: _ci(r["mean_difference"], r["difference_ci_low"], r["difference_ci_high"], n=r["pairs"]),
        ),
        Column("Wilcoxon p", lambda r: _p(r["wilcoxon_p"])),
        num("ratio", "ratio", 3),
        num("paper Δ views", "paper_mean_difference", when="paper_mean_difference"),
        num("paper ratio", "paper_ratio", 3, when="paper_mean_difference"),
    ),
    "headroom": (
        *LEAD,
        Column("pairs", lambda r: str(r["pairs"])),
        num("views (random)", "mean_views_random"),
        num("views (oracle)", "mean_views_oracle"),
        num("views", "mean_views"),
        Column(
            "oracle × random (95 % CI)",
            lambda r: _ci(r["oracle_ratio"], r["oracle_ratio_ci_low"], r["oracle_ratio_ci_high"], 3, n=r["pairs"]),
        ),
        num("× random", "ratio", 3),
        Column(
            "share of the oracle's gain (95 % CI)",
            lambda r: _ci(r["share"], r["share_ci_low"], r["share_ci_high"], 3, n=r["pairs"]),
        ),
    ),
}
"""The markdown columns of each table, in order (the sweep table's: `sweep_columns`)."""

SWEEP_MEASURES = (
    Column("trials", lambda r: str(r["trials"])),
    Column("views (95 % CI)", lambda r: _ci(r["mean_views"], r["views_ci_low"], r["views_ci_high"], n=r["trials"])),
    Column(
        "transl. error (m)",
        lambda r: _ci(
            r["mean_translational_error_m"],
            r["translational_error_ci_low"],
            r["translational_error_ci_high"],
            3,
            n=r["trials"],
        ),
    ),
    Column(
        "angular error (°)",
        lambda r: _ci(
            r["mean_angular_error_deg"], r["angular_error_ci_low"], r["angular_error_ci_high"], 1, n=r["trials"]
        ),
    ),
    num("median angular (°)", "median_angular_error_deg", 1),
    pct("class accuracy", "class_accuracy"),
)


def sweep_columns(t: pd.DataFrame) -> tuple[Column, ...]:
    """The sweep table's markdown columns: the config if there are several, each swept key, the method and
    threshold, then `SWEEP_MEASURES`."""
    names = list(t.columns)
    swept = names[names.index(BASE) + 1 : names.index("estimator")]
    base = (Column("config", lambda r: text(r[BASE])),) if t[BASE].nunique() > 1 else ()
    keys = tuple(Column(text(k), _swept_cell(k)) for k in swept)
    return (*base, *keys, *LEAD[1:], *SWEEP_MEASURES)


def _swept_cell(key: str) -> Callable[[pd.Series], str]:
    """The cell of the swept key `key` ("–" for a point that does not set it)."""
    return lambda r: text(r[key]) or "–"


def markdown_rows(name: str, t: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    """(header, rows of cells) of a table by its spec; a table without a spec shows every column as is."""
    spec = sweep_columns(t) if name == "sweep" else COLUMNS.get(name)
    if spec is None:
        rows = [[text(v) if isinstance(v, str) else str(v) for v in r] for r in t.itertuples(index=False)]
        return [text(c) for c in t.columns], rows
    shown = [c for c in spec if c.when is None or c.when in t.columns]
    return [c.header for c in shown], [[c.cell(r) for c in shown] for _, r in t.iterrows()]


def csv_safe(t: pd.DataFrame) -> pd.DataFrame:
    """A copy of `t` whose `formula_like` text cells begin with ``'`` (and whose formula-like column names,
    a sweep's keys, too); numbers, negative ones too, stay as they are."""
    out = t.rename(columns=lambda c: f"'{c}" if formula_like(c) else c)
    for col in out.columns:
        if not pd.api.types.is_numeric_dtype(out[col]):
            out[col] = [f"'{v}" if formula_like(v) else v for v in out[col]]
    return out


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def esc(s: str) -> str:
        return s.replace("|", "\\|")

    lines = ["| " + " | ".join(map(esc, header)) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(lines)


def _json_ready(t: pd.DataFrame) -> list[dict]:
    records = []
    for rec in t.to_dict(orient="records"):
        clean = {}
        for k, v in rec.items():
            if isinstance(v, np.generic):
                v = v.item()
            if isinstance(v, float) and math.isnan(v):
                v = None
            clean[k] = v
        records.append(clean)
    return records


def merged_table(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Table I and the accuracy table side by side, one row per (config, method, threshold)."""
    t1 = tables["table1"]
    acc = tables.get("accuracy")
    if acc is None or acc.empty or t1.empty:
        return t1
    return t1.merge(acc.drop(columns=["trials"]), on=GROUP, how="left")


def render(
    tables: Mapping[str, pd.DataFrame], fmt: str = "markdown", notes: Mapping[str, Sequence[str]] | None = None
) -> str:
    """The tables as text: `markdown` (titled tables, each followed by its `notes`), `csv` (Table I merged
    with the accuracy columns, one CSV) or `json` (one object, a list of records per table; NaN → null)."""
    if fmt == "markdown":
        parts = []
        for name, t in tables.items():
            parts.append(f"## {TITLES.get(name, name)}\n")
            if t.empty:
                parts.append(EMPTY.get(name, "(empty)") + "\n")
            else:
                parts.append(markdown_table(*markdown_rows(name, t)) + "\n")
            if notes and notes.get(name):
                parts.append("".join(f"- {n}.\n" for n in notes[name]))
        return "\n".join(parts)
    if fmt == "csv":
        return csv_safe(merged_table(tables)).to_csv(index=False)
    if fmt == "json":
        return json.dumps({name: _json_ready(t) for name, t in tables.items()}, indent=2) + "\n"
    raise UserError(f"unknown format {fmt!r}; use markdown, csv or json")


def write_tables(
    tables: Mapping[str, pd.DataFrame], out_dir: Path, notes: Mapping[str, Sequence[str]] | None = None
) -> list[Path]:
    """Write `table1.md` (all tables, with their notes), `table1.csv` (merged Table I), `paired.csv`, for a
    sweep `sweep.csv` and with an oracle `headroom.csv`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md, csv, paired, sweep, room = (out_dir / name for name in TABLE_FILES)
    md.write_text(render(tables, "markdown", notes))
    csv.write_text(render(tables, "csv"))
    paths = [md, csv]
    if "paired" in tables:
        csv_safe(tables["paired"]).to_csv(paired, index=False)
        paths.append(paired)
    for name, path in (("sweep", sweep), ("headroom", room)):
        if name in tables:
            csv_safe(tables[name]).to_csv(path, index=False)
            paths.append(path)
    return paths
