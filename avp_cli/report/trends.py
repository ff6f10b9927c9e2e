"""The figures of views and errors for results with many stop thresholds: against the threshold, a line per
method, instead of a panel (a box) per threshold.

A panel per threshold costs matplotlib a fixed time each (about 0.3 s) and makes an image wider than any
screen past a few; `figures.figure_views` and `figures.figure_errors` draw these instead when a config has
more than `MAX_THRESHOLD_PANELS` thresholds, so the time stays linear in the groups with a small factor.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from avp_cli.report.load import METHOD, method_label, printable
from avp_cli.report.stats import table1

MAX_THRESHOLD_PANELS = 6
"""The most thresholds of one config drawn as a panel (box) each."""


def many_thresholds(df: pd.DataFrame) -> bool:
    """Whether some config of `df` has more than `MAX_THRESHOLD_PANELS` thresholds."""
    return bool(df.groupby("config")["stop_angular_std_deg"].nunique().max() > MAX_THRESHOLD_PANELS)


def _lines(t: pd.DataFrame, config: str):
    """(label, rows sorted by threshold) of each method of one config in a per-group table `t`."""
    of = t[t["config"] == config]
    for _, g in of.groupby(METHOD, sort=False):
        yield method_label(g.iloc[0]), g.sort_values("stop_angular_std_deg")


def figure_views_trend(df: pd.DataFrame, path: Path, colors: dict[str, str]) -> Path:
    """Mean views (bars: the 95 % CI of Table I, none where n is too small) against the threshold, a panel
    per config."""
    from matplotlib.figure import Figure

    t = table1(df)
    configs = sorted(set(df["config"]))
    fig = Figure(figsize=(9, 3.6 * len(configs) + 0.6), layout="constrained")
    axes = fig.subplots(len(configs), 1, squeeze=False)[:, 0]
    for ax, config in zip(axes, configs, strict=True):
        for label, g in _lines(t, config):
            mean = g["mean_views"].to_numpy(dtype=float)
            bars = np.nan_to_num(np.abs(g[["views_ci_low", "views_ci_high"]].to_numpy(dtype=float).T - mean))
            ax.errorbar(
                g["stop_angular_std_deg"],
                mean,
                yerr=bars,
                marker="o",
                ms=3,
                capsize=2,
                lw=1.2,
                color=colors.get(label),
                label=label,
            )
        ax.set_title(f"{printable(config)}: mean views against the stop threshold")
        ax.set_xlabel("stop threshold σθ (°)")
        ax.set_ylabel("mean views")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle("Number of views until the stop rule, per method (bars: 95 % CI of the mean)")
    fig.savefig(path, dpi=110)
    return path


def figure_errors_trend(df: pd.DataFrame, path: Path, colors: dict[str, str]) -> Path:
    """Median translational and angular error (band: quartiles) against the threshold, a row per config."""
    from matplotlib.figure import Figure

    keys = ["config", *METHOD, "stop_angular_std_deg"]
    columns = (("translational_error_m", "translational error (m)"), ("angular_error_deg", "angular error (°)"))
    q = df.groupby(keys, sort=False)[[c for c, _ in columns]].quantile([0.25, 0.5, 0.75]).unstack()
    q.columns = [f"{c}_{p:g}" for c, p in q.columns]
    t = q.reset_index()
    configs = sorted(set(df["config"]))
    fig = Figure(figsize=(12, 3.6 * len(configs) + 0.6), layout="constrained")
    axes = fig.subplots(len(configs), 2, squeeze=False)
    for i, config in enumerate(configs):
        for j, (col, unit) in enumerate(columns):
            ax = axes[i][j]
            for label, g in _lines(t, config):
                x = g["stop_angular_std_deg"].to_numpy(dtype=float)
                ax.plot(x, g[f"{col}_0.5"], marker="o", ms=3, lw=1.2, color=colors.get(label), label=label)
                ax.fill_between(x, g[f"{col}_0.25"], g[f"{col}_0.75"], color=colors.get(label), alpha=0.2)
            ax.set_title(f"{printable(config)}: {unit.split(' (')[0]}")
            ax.set_xlabel("stop threshold σθ (°)")
            ax.set_ylabel(f"median {unit}")
            ax.grid(alpha=0.3)
        axes[i][1].legend(fontsize=8, loc="upper left")
    fig.suptitle("Errors against the stop threshold, per method (line: median, band: quartiles)")
    fig.savefig(path, dpi=110)
    return path
