"""The figure of a sweep: mean views and errors with their 95 % confidence intervals against each swept
value (`stats.sweep_table`).

A row of panels per swept key (views, translational error, angular error against its values: numbers at
their value, names in order of appearance); a line per combination of the other swept keys, the method and
the threshold (a swept key that a results column repeats, e.g. ``trials.strategies``, does not split the
lines again by that column, and the planner follows a swept strategy).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from avp_cli.report.load import BASE, GROUP, SAME_AS
from avp_cli.report.stats import MEASURES

LABELS = {
    "views": "views",
    "translational_error_m": "translational error (m)",
    "angular_error_deg": "angular error (°)",
}
METHOD_KEYS = GROUP[1:]  # estimator, strategy, planner, threshold


def swept_of(table: pd.DataFrame) -> list[str]:
    """The swept keys of a sweep table: its columns between the base config and the estimator."""
    names = list(table.columns)
    return names[names.index(BASE) + 1 : names.index("estimator")]


def _axis(values: pd.Series) -> list[str] | None:
    """None when a swept key's values are numbers (drawn at their value), else their labels in order."""
    if not pd.to_numeric(values, errors="coerce").isna().any():
        return None
    return list(dict.fromkeys(values.astype(str)))


def _x(values: pd.Series, labels: list[str] | None) -> np.ndarray:
    if labels is None:
        return pd.to_numeric(values).to_numpy(dtype=float)
    return np.array([labels.index(v) for v in values.astype(str)], dtype=float)


def _line_label(key: dict, table: pd.DataFrame) -> str:
    """A line's legend: the other swept values, then the method and threshold where they vary."""
    parts = [f"{k.split('.')[-1]}={v}" for k, v in key.items() if k not in (BASE, *METHOD_KEYS)]
    if BASE in key and table[BASE].nunique() > 1:
        parts.insert(0, key[BASE])
    if "estimator" in key and table["estimator"].nunique() > 1:
        parts.append(key["estimator"])
    if "strategy" in key:
        parts.append(key["strategy"])
    if key.get("planner", "random") != "random" and len(set(table["planner"]) - {"random"}) > 1:
        parts.append(key["planner"])
    if "stop_angular_std_deg" in key:
        parts.append(f"σθ≤{key['stop_angular_std_deg']:g}°")
    return ", ".join(parts)


def figure_sweep(table: pd.DataFrame, path: Path, swept: Sequence[str] | None = None) -> Path:
    """Draw the sweep table's means (95 % CI bars) against each swept key's values into `path` (PNG)."""
    from matplotlib.figure import Figure

    swept = list(swept if swept is not None else swept_of(table))
    repeated = {SAME_AS[k] for k in swept if k in SAME_AS}  # results columns a swept key already names
    fig = Figure(figsize=(16, 3.4 * len(swept) + 0.6), layout="constrained")
    axes = fig.subplots(len(swept), len(MEASURES), squeeze=False)
    for i, key in enumerate(swept):
        tied = {"planner"} if SAME_AS.get(key) == "strategy" else set()  # the planner follows the strategy
        others = [k for k in (BASE, *swept, *METHOD_KEYS) if k != key and k not in repeated | tied]
        lines = list(table[table[key] != ""].groupby(others, sort=False))
        labels = _axis(table.loc[table[key] != "", key])
        xs = _x(table.loc[table[key] != "", key], labels)
        spread = 0.012 * (np.ptp(xs) or 1.0)  # lines side by side, so that the bars stay readable
        for j, (col, prefix) in enumerate(MEASURES.items()):
            ax = axes[i][j]
            for n, (line, g) in enumerate(lines):
                mean = g[f"mean_{col}"].to_numpy(dtype=float)
                bars = np.abs(g[[f"{prefix}_ci_low", f"{prefix}_ci_high"]].to_numpy(dtype=float).T - mean)
                ax.errorbar(
                    _x(g[key], labels) + spread * (n - (len(lines) - 1) / 2),
                    mean,
                    yerr=bars,
                    marker="o",
                    ms=4,
                    capsize=3,
                    lw=1.2,
                    label=_line_label(dict(zip(others, line, strict=True)), table),
                )
            if labels is not None:
                ax.set_xticks(range(len(labels)), labels)
            ax.set_xlabel(key)
            ax.set_ylabel(f"mean {LABELS[col]}")
            ax.grid(alpha=0.3)
        axes[i][-1].legend(fontsize=7 if len(lines) <= 8 else 5, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle("Sweep: mean views and errors against each swept value (bars: 95 % CI of the mean)")
    fig.savefig(path, dpi=110)
    return path
