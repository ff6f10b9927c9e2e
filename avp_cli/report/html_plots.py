"""The interactive figures of the HTML report, as plotly JSON ({"data": [...], "layout": {...}}): every trial
of a config as a point (hover: its trial, viewpoint sequence and errors; a legend entry per method and
threshold that toggles it), and a sweep's curves (`stats.sweep_table`) against each swept value.

They draw the rows and tables the report already has (`stats.iter_groups`, `stats.sweep_table` and the
grouping of `sweep.figure_sweep`); nothing is computed here that the tables do not show.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import numpy as np
import pandas as pd

from avp_cli.report.load import BASE, SAME_AS, method_label, printable
from avp_cli.report.stats import MEASURES, iter_groups
from avp_cli.report.sweep import LABELS, METHOD_KEYS, _axis, _line_label, _x, swept_of

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f")
ANGLE_FLOOR_DEG = 0.01
"""Angular errors below this are drawn at it (the axis is logarithmic)."""
HOVER_TRIAL = (
    "<b>trial %{customdata[0]}</b> (%{fullData.name})<br>"
    "views %{customdata[2]}: %{customdata[1]}<br>"
    "translational error %{customdata[3]:.3f} m<br>angular error %{customdata[4]:.2f}°<br>"
    "true %{customdata[5]}, estimate %{customdata[6]}<br>stopped by %{customdata[7]}<extra></extra>"
)


def _json(fig) -> dict:
    """A plotly Figure as plain JSON data (numpy arrays as lists)."""
    return json.loads(fig.to_json())


def _layout(**kw) -> dict:
    return {"template": "plotly_white", "margin": {"l": 60, "r": 20, "t": 60, "b": 50}, **kw}


def trials_figure(df: pd.DataFrame, config: str) -> dict:
    """Each trial of `config` at (translational error, angular error), a trace per method × threshold."""
    import plotly.graph_objects as go

    fig = go.Figure()
    groups = list(iter_groups(df[df["config"] == config]))
    labels = list(dict.fromkeys(method_label(k) for k, _ in groups))
    symbols = {t: s for t, s in zip(sorted({k["stop_angular_std_deg"] for k, _ in groups}), range(40), strict=False)}
    for key, g in groups:
        label = method_label(key)
        seq = g["viewpoint_sequence"].astype(str) if "viewpoint_sequence" in g else pd.Series("", index=g.index)
        custom = np.column_stack(
            [
                g["trial"].to_numpy(),
                seq.to_numpy(),
                g["views"].to_numpy(),
                g["translational_error_m"].round(4).to_numpy(),
                g["angular_error_deg"].round(3).to_numpy(),
                g["true_object"].astype(str).to_numpy(),
                g["est_object"].astype(str).to_numpy(),
                g["stopped_by"].astype(str).to_numpy(),
            ]
        ).tolist()
        fig.add_trace(
            go.Scatter(
                x=g["translational_error_m"].round(4).to_numpy(),
                y=np.maximum(g["angular_error_deg"].to_numpy(dtype=float), ANGLE_FLOOR_DEG).round(3),
                mode="markers",
                name=f"{label} @ {key['stop_angular_std_deg']:g}°",
                legendgroup=label,
                marker={
                    "color": PALETTE[labels.index(label) % len(PALETTE)],
                    "symbol": symbols[key["stop_angular_std_deg"]],
                    "size": 6,
                    "opacity": 0.6,
                },
                customdata=custom,
                hovertemplate=HOVER_TRIAL,
            )
        )
    fig.update_layout(
        **_layout(
            title={
                "text": f"{printable(config)}: every trial's errors (hover a point; click a legend entry to hide it)"
            },
            xaxis={"title": {"text": "translational error (m)"}, "rangemode": "tozero"},
            yaxis={"title": {"text": f"angular error (°, log; below {ANGLE_FLOOR_DEG:g}° drawn at it)"}, "type": "log"},
            legend={"title": {"text": "method @ stop threshold"}},
        )
    )
    return _json(fig)


def _lines(table: pd.DataFrame, key: str, swept: Sequence[str]):
    """(others, rows) of each line of a swept key's panel: the grouping of `sweep.figure_sweep`."""
    repeated = {SAME_AS[k] for k in swept if k in SAME_AS}
    tied = {"planner"} if SAME_AS.get(key) == "strategy" else set()
    others = [k for k in (BASE, *swept, *METHOD_KEYS) if k != key and k not in repeated | tied]
    rows = table[table[key] != ""]
    return others, list(rows.groupby(others, sort=False)), _axis(rows[key])


def sweep_figures(table: pd.DataFrame) -> list[tuple[str, dict]]:
    """(swept key, figure) per swept key: mean views and errors with 95 % CI bars against its values, a line
    per combination of the other keys, the method and threshold (legend entries toggle them)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    swept = swept_of(table)
    out = []
    for key in swept:
        others, lines, labels = _lines(table, key, swept)
        fig = make_subplots(rows=1, cols=len(MEASURES), subplot_titles=[f"mean {LABELS[c]}" for c in MEASURES])
        for n, (line, g) in enumerate(lines):
            name = _line_label(dict(zip(others, line, strict=True)), table) or "all"
            color = PALETTE[n % len(PALETTE)]
            xs = _x(g[key], labels)
            x = xs if labels is None else [labels[int(i)] for i in xs]  # names on a categorical axis
            for j, (col, prefix) in enumerate(MEASURES.items()):
                mean = g[f"mean_{col}"].to_numpy(dtype=float)
                low, high = (g[f"{prefix}_ci_{s}"].to_numpy(dtype=float) for s in ("low", "high"))
                fig.add_trace(
                    go.Scatter(
                        x=x,
                        y=mean,
                        error_y={
                            "type": "data",
                            "symmetric": False,
                            "array": np.nan_to_num(high - mean),
                            "arrayminus": np.nan_to_num(mean - low),
                        },
                        mode="lines+markers",
                        name=name,
                        legendgroup=name,
                        showlegend=j == 0,
                        line={"color": color},
                        customdata=np.column_stack([g["trials"], low, high]),
                        hovertemplate=(
                            f"{key} = %{{x}}<br>{LABELS[col]} %{{y:.3f}} [%{{customdata[1]:.3f}}, "
                            "%{customdata[2]:.3f}]<br>%{customdata[0]} trials<extra>%{fullData.name}</extra>"
                        ),
                    ),
                    row=1,
                    col=j + 1,
                )
        for j in range(len(MEASURES)):
            fig.update_xaxes(title_text=key, row=1, col=j + 1)
        fig.update_layout(
            **_layout(
                title={
                    "text": f"Sweep over {key}: means with 95 % CI (hover a point; click a legend entry to hide it)"
                },
                legend={"orientation": "h", "y": -0.25},
            )
        )
        out.append((key, _json(fig)))
    return out
