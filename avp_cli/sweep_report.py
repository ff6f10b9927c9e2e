"""The report of a sweep: views and errors with 95 % confidence intervals per point and method, and their
figure against each swept value.

The swept columns of a sweep's CSV (`avp_cli.sweep`) are those before ``config``. One table row per
(swept values, estimator, strategy, planner, threshold); the figure has a row of panels per swept key
(views, translational error, angular error against its values; one line per combination of the other
keys and methods, bars: the 95 % Student-t interval of the mean).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

REPORT_FILES = ("sweep.md", "sweep.csv", "sweep.png")
METHOD = ["estimator", "strategy", "planner", "stop_angular_std_deg"]
#: A swept key that a results column repeats (its figure does not split lines by that column).
SAME_AS = {"trials.stop.angular_std_deg": "stop_angular_std_deg", "trials.strategies": "strategy",
           "estimator.kind": "estimator", "planner.criterion": "planner"}
MEASURES = (("views", "views"), ("translational_error_m", "translational error (m)"),
            ("angular_error_deg", "angular error (°)"))


def load_sweep(path: Path) -> tuple[pd.DataFrame, list[str]]:
    """The rows of a sweep's CSV and its swept keys (the columns before ``config``)."""
    df = pd.read_csv(path, keep_default_na=False, na_values=[""])
    columns = list(df.columns)
    if "config" not in columns:
        raise ValueError(f"{path} is not a sweep's results file (no config column)")
    return df, columns[: columns.index("config")]


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """(mean, half width of its two-sided Student-t interval); nan half width below two values."""
    from scipy.special import stdtrit  # the t quantile (scipy.stats costs a second to import)

    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    if x.size == 0:
        return math.nan, math.nan
    if x.size < 2:
        return float(x.mean()), math.nan
    return float(x.mean()), float(stdtrit(x.size - 1, 0.5 + level / 2) * x.std(ddof=1) / math.sqrt(x.size))


def sweep_table(loaded: tuple[pd.DataFrame, list[str]]) -> pd.DataFrame:
    """One row per point × method × threshold, in file order: trials, mean ± CI half width of views and of
    both errors, the median angular error and the class accuracy."""
    df, swept = loaded
    keys = swept + METHOD
    rows = []
    for key, g in df.groupby(keys, sort=False, dropna=False):
        row = dict(zip(keys, key, strict=True))
        row["trials"] = len(g)
        for col, _ in MEASURES:
            row[f"mean_{col}"], row[f"{col}_ci"] = mean_ci(g[col])
        row["median_angular_error_deg"] = float(g["angular_error_deg"].median())
        row["class_accuracy"] = float(g["class_correct"].astype(str).eq("True").mean())
        rows.append(row)
    return pd.DataFrame(rows)


def _pm(mean: float, half: float, digits: int) -> str:
    if math.isnan(mean):
        return "—"
    return f"{mean:.{digits}f}" if math.isnan(half) else f"{mean:.{digits}f} ± {half:.{digits}f}"


def render(table: pd.DataFrame) -> str:
    """The table as markdown (± the 95 % CI half width)."""
    lead = list(table.columns)[: list(table.columns).index("estimator")]  # the swept keys
    header = [*lead, "method", "stop σθ (°)", "trials", "views", "transl. error (m)", "angular error (°)",
              "median ang. (°)", "class acc."]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in table.to_dict("records"):
        method = r["strategy"] if r["strategy"] == "random" else f"{r['strategy']}/{r['planner']}"
        cells = [str(r[c]) for c in lead] + [
            f"{r['estimator']} {method}", f"{r['stop_angular_std_deg']:g}", str(r["trials"]),
            _pm(r["mean_views"], r["views_ci"], 2),
            _pm(r["mean_translational_error_m"], r["translational_error_m_ci"], 3),
            _pm(r["mean_angular_error_deg"], r["angular_error_deg_ci"], 1),
            f"{r['median_angular_error_deg']:.1f}", f"{r['class_accuracy']:.3f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _positions(values: pd.Series) -> tuple[np.ndarray, list[str] | None]:
    """x positions of a swept key's values: the numbers, or 0..n-1 with their labels."""
    numeric = pd.to_numeric(values, errors="coerce")
    if not numeric.isna().any():
        return numeric.to_numpy(dtype=float), None
    labels = list(dict.fromkeys(values.astype(str)))
    return np.array([labels.index(v) for v in values.astype(str)], dtype=float), labels


def _line_label(key: dict, table: pd.DataFrame) -> str:
    """A line's legend: the other swept values, the method and (when not swept) the threshold."""
    parts = [f"{k.split('.')[-1]}={_short(v)}" for k, v in key.items() if k not in METHOD]
    method = key.get("strategy", "")
    if "planner" in key and method != "random" and table["planner"].nunique() > 1:
        method += f"/{key['planner']}"
    if "estimator" in key and table["estimator"].nunique() > 1:
        method = f"{key['estimator']} {method}"
    parts.append(method.strip())
    if "stop_angular_std_deg" in key:
        parts.append(f"σθ≤{key['stop_angular_std_deg']:g}°")
    return ", ".join(p for p in parts if p)


def _short(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def figure(table: pd.DataFrame, swept: Sequence[str], path: Path) -> Path:
    """Views and errors (mean, 95 % CI bars) against each swept key's values: a row of panels per key."""
    from matplotlib.figure import Figure

    repeated = {SAME_AS[k] for k in swept if k in SAME_AS}  # results columns a swept key already names
    fig = Figure(figsize=(16, 3.4 * len(swept) + 0.6), layout="constrained")
    axes = fig.subplots(len(swept), len(MEASURES), squeeze=False)
    for i, key in enumerate(swept):
        others = [k for k in (*swept, *METHOD) if k != key and k not in repeated]
        lines = list(table.groupby(others, sort=False, dropna=False))
        spread = 0.015 * (np.ptp(_positions(table[key])[0]) or 1.0)  # lines side by side, bars readable
        for j, (col, label) in enumerate(MEASURES):
            ax = axes[i][j]
            for n, (line, g) in enumerate(lines):
                x, ticks = _positions(g[key])
                ax.errorbar(x + spread * (n - (len(lines) - 1) / 2), g[f"mean_{col}"], yerr=g[f"{col}_ci"],
                            marker="o", ms=4, capsize=3, lw=1.2,
                            label=_line_label(dict(zip(others, line, strict=True)), table))
                if ticks is not None:
                    ax.set_xticks(range(len(ticks)), ticks)
            ax.set_xlabel(key)
            ax.set_ylabel(f"mean {label}")
            ax.grid(alpha=0.3)
        axes[i][-1].legend(fontsize=7 if len(lines) <= 8 else 5, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle("Sweep: mean views and errors against each swept value (bars: 95 % CI of the mean)")
    fig.savefig(path, dpi=110)
    return path


def write_report(results: Path, out_dir: Path) -> list[Path]:
    """Write `REPORT_FILES` of the sweep in `results` into `out_dir` (created); returns their paths."""
    from avp_cli.outputs import write_atomic

    loaded = load_sweep(results)
    table = sweep_table(loaded)
    out_dir.mkdir(parents=True, exist_ok=True)
    md, csv_path, png = (out_dir / name for name in REPORT_FILES)
    write_atomic(md, render(table))
    write_atomic(csv_path, table.to_csv(index=False))
    return [md, csv_path, figure(table, loaded[1], png)]
