"""The report's figures (PNG, matplotlib's object API, no display needed): the distributions of views
and errors per method and threshold, and the paper's Figures 4 (posterior sequence) and 5 (viewpoint
sequence) of one trial."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from avp_cli.report.load import method_label, printable
from avp_cli.report.stats import FLIP_DEG, iter_groups, sweep_table
from avp_cli.report.sweep import figure_sweep
from avp_cli.report.trends import figure_errors_trend, figure_views_trend, many_thresholds
from avp_cli.report.trial import TrialSteps, angular_marginal, class_mixture, select_trial, xy_marginal


def _figure(**kw):
    from matplotlib.figure import Figure

    return Figure(**kw)


def _group_label(key: Mapping) -> str:
    return f"{method_label(key)} @ {key['stop_angular_std_deg']:g}°"


def _method_colors(df: pd.DataFrame) -> dict[str, str]:
    labels = [method_label(k) for k, _ in iter_groups(df)]
    unique = list(dict.fromkeys(labels))
    palette = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"]
    return {m: palette[i % len(palette)] for i, m in enumerate(unique)}


def figure_views(df: pd.DataFrame, path: Path) -> Path:
    """Distribution of the number of views: one panel per config × threshold, bars per method (with many
    thresholds the mean against the threshold, `trends.figure_views_trend`)."""
    colors = _method_colors(df)
    if many_thresholds(df):
        return figure_views_trend(df, path, colors)
    configs = sorted(set(df["config"]))
    thresholds = sorted(set(df["stop_angular_std_deg"]))
    fig = _figure(figsize=(5.2 * len(thresholds), 3.6 * len(configs) + 0.6), layout="constrained")
    axes = fig.subplots(len(configs), len(thresholds), squeeze=False)
    vmax = int(df["views"].max())
    for i, config in enumerate(configs):
        for j, thr in enumerate(thresholds):
            ax = axes[i][j]
            sub = df[(df["config"] == config) & (df["stop_angular_std_deg"] == thr)]
            groups = list(iter_groups(sub))
            width = 0.8 / max(len(groups), 1)
            for n, (key, g) in enumerate(groups):
                counts = g["views"].value_counts(normalize=True).sort_index()
                label = method_label(key)
                ax.bar(
                    counts.index + (n - (len(groups) - 1) / 2) * width,
                    counts.to_numpy(),
                    width=width,
                    color=colors[label],
                    label=f"{label} (mean {g['views'].mean():.2f})",
                )
                ax.axvline(g["views"].mean(), color=colors[label], ls="--", lw=1)
            ax.set_title(f"{printable(config)}: stop at σθ ≤ {thr:g}°")
            ax.set_xlabel("number of views")
            ax.set_ylabel("share of trials")
            ax.set_xticks(range(1, vmax + 1))
            ax.set_xlim(0.4, vmax + 0.6)
            if groups:
                ax.set_ylim(0, ax.get_ylim()[1] * (1.15 + 0.08 * len(groups)))
                ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("Number of views until the stop rule, per method and threshold (dashed: mean)")
    fig.savefig(path, dpi=110)
    return path


def figure_errors(df: pd.DataFrame, path: Path) -> Path:
    """Translational and angular error distributions, one box per method × threshold (with many thresholds
    the median and quartiles against the threshold, `trends.figure_errors_trend`)."""
    configs = sorted(set(df["config"]))
    colors = _method_colors(df)
    if many_thresholds(df):
        return figure_errors_trend(df, path, colors)
    n_groups = max(len(list(iter_groups(df[df["config"] == c]))) for c in configs)
    fig = _figure(figsize=(12, (0.45 * n_groups + 1.4) * len(configs) + 0.6), layout="constrained")
    axes = fig.subplots(len(configs), 2, squeeze=False)
    for i, config in enumerate(configs):
        groups = list(iter_groups(df[df["config"] == config]))[::-1]
        labels = [_group_label(k) for k, _ in groups]
        for j, (col, unit) in enumerate(
            (("translational_error_m", "translational error (m)"), ("angular_error_deg", "angular error (°)"))
        ):
            ax = axes[i][j]
            data = [g[col].dropna().to_numpy() for _, g in groups]
            box = ax.boxplot(
                data,
                orientation="horizontal",
                showmeans=True,
                patch_artist=True,
                tick_labels=labels,
                widths=0.6,
                meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "k"},
                flierprops={"marker": ".", "markersize": 3, "alpha": 0.5},
            )
            for patch, (key, _) in zip(box["boxes"], groups, strict=True):
                patch.set_facecolor(colors[method_label(key)])
                patch.set_alpha(0.6)
            ax.set_xlabel(unit)
            ax.set_title(f"{printable(config)}: {unit.split(' (')[0]}")
            if col == "angular_error_deg":
                if any(len(x) and x.max() > FLIP_DEG for x in data):
                    ax.set_xscale("symlog", linthresh=10.0, linscale=1.0)
                    ax.axvline(FLIP_DEG, color="grey", ls=":", lw=1)
                    ax.set_xlim(0, 200)
                    ax.set_xlabel(f"{unit}; linear below 10°, log above")
                    ax.set_title(f"{printable(config)}: angular error (dotted: {FLIP_DEG:g}° flip)")
                else:
                    ax.set_xlim(left=0)
            ax.grid(axis="x", alpha=0.3)
            if j == 1:
                ax.tick_params(labelleft=False)
    fig.suptitle("Error distributions per method and threshold (box: quartiles, line: median, ◇: mean)")
    fig.savefig(path, dpi=110)
    return path


def _prism_outline(cfg: Mapping | None, obj: str, x: float, y: float, theta_deg: float) -> np.ndarray | None:
    """Vertices of the object's prism at the pose (face 0's outward normal along theta), if configured."""
    if not cfg:
        return None
    for o in cfg.get("objects") or []:
        if isinstance(o, dict) and str(o.get("name")) == str(obj) and isinstance(o.get("prism"), dict):
            try:
                n = int(o["prism"]["sides"])
                r = float(o["prism"]["circumradius"])
            except (KeyError, TypeError, ValueError):
                return None
            a = np.deg2rad(theta_deg) + np.pi / n + 2 * np.pi * np.arange(n + 1) / n
            return np.column_stack([x + r * np.cos(a), y + r * np.sin(a)])
    return None


def _viewpoints(steps: pd.DataFrame, config: str, cfg: Mapping | None) -> pd.DataFrame:
    """Viewpoint index → position and heading: those seen in the steps file, completed from the config ring
    (viewpoint i at angle 2πi/count around the centre, looking at it) when that agrees with what was seen."""
    seen = (
        steps[steps["config"] == config]
        .groupby("viewpoint")[["viewpoint_x", "viewpoint_y", "viewpoint_heading_deg"]]
        .first()
    )
    ring = (cfg or {}).get("viewpoints", {}).get("ring") if isinstance(cfg, Mapping) else None
    if not isinstance(ring, dict):
        return seen
    try:
        count, radius = int(ring["count"]), float(ring["radius"])
        cx, cy = (float(v) for v in ring.get("center", [0, 0]))
    except (KeyError, TypeError, ValueError):
        return seen
    a = 2 * np.pi * np.arange(count) / count
    full = pd.DataFrame(
        {
            "viewpoint_x": cx + radius * np.cos(a),
            "viewpoint_y": cy + radius * np.sin(a),
            "viewpoint_heading_deg": np.rad2deg(a + np.pi) % 360,
        },
        index=pd.Index(range(count), name="viewpoint"),
    )
    common = seen.index.intersection(full.index)
    agrees = len(common) == len(seen) and np.allclose(
        full.loc[common, ["viewpoint_x", "viewpoint_y"]],
        seen.loc[common, ["viewpoint_x", "viewpoint_y"]],
        atol=1e-3,
    )
    return full.combine_first(seen) if agrees else seen


def _extent(vps: pd.DataFrame, ts: TrialSteps) -> tuple[float, float, float, float]:
    xs = np.r_[vps["viewpoint_x"].to_numpy(), ts.result["true_x"], ts.result["est_x"]]
    ys = np.r_[vps["viewpoint_y"].to_numpy(), ts.result["true_y"], ts.result["est_y"]]
    pad = 0.12 * max(np.ptp(xs), np.ptp(ys), 1.0)
    cx, cy = (xs.max() + xs.min()) / 2, (ys.max() + ys.min()) / 2
    half = max(np.ptp(xs), np.ptp(ys)) / 2 + pad
    return cx - half, cx + half, cy - half, cy + half


def _trial_title(ts: TrialSteps) -> str:
    k, r = ts.key, ts.result
    return (
        f"{k['config']}, {method_label(k)}, stop at σθ ≤ {k['stop_angular_std_deg']:g}°, "
        f"trial {k['trial']}: "
        f"true {r['true_object']} at ({r['true_x']:.2f}, {r['true_y']:.2f}, {r['true_theta_deg']:.1f}°), "
        f"estimate {r['est_object']} at ({r['est_x']:.2f}, {r['est_y']:.2f}, {r['est_theta_deg']:.1f}°)"
    )


def figure_posteriors(ts: TrialSteps, steps: pd.DataFrame, cfg: Mapping | None, path: Path) -> Path:
    """The paper's Figure 4: per step, x–y contours of the most probable class's posterior integrated over
    the angle (top) and the angular marginal as a polar plot (bottom); the true pose in red."""
    n = len(ts.steps)
    ncols = min(n, 6)
    nrows = math.ceil(n / ncols)
    fig = _figure(figsize=(2.7 * ncols, 5.6 * nrows + 0.8), layout="constrained")
    grid = fig.add_gridspec(2 * nrows, ncols, height_ratios=[1.15, 1] * nrows)
    vps = _viewpoints(steps, ts.key["config"], cfg)
    x0, x1, y0, y1 = _extent(vps, ts)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 160), np.linspace(y0, y1, 160))
    points = np.column_stack([gx.ravel(), gy.ravel()])
    theta = np.linspace(0, 2 * np.pi, 361)
    r = ts.result
    tx, ty, tt = float(r["true_x"]), float(r["true_y"]), np.deg2rad(float(r["true_theta_deg"]))
    arrow = 0.08 * (x1 - x0)
    for i, (_, row) in enumerate(ts.steps.iterrows()):
        w, mu, cov = class_mixture(ts, i)
        top = fig.add_subplot(grid[2 * (i // ncols), i % ncols])
        dens = xy_marginal(w, mu, cov, points).reshape(gx.shape)
        if dens.max() > 0:
            top.contourf(gx, gy, dens, levels=np.linspace(0.1, 1.0, 7) * dens.max(), cmap="Blues", alpha=0.8)
            top.contour(gx, gy, dens, levels=np.linspace(0.1, 0.9, 5) * dens.max(), colors="navy", linewidths=0.6)
        top.scatter(vps["viewpoint_x"], vps["viewpoint_y"], marker="s", s=10, c="lightgrey")
        top.scatter([row["viewpoint_x"]], [row["viewpoint_y"]], marker="s", s=30, c="k")
        top.plot([tx], [ty], "rx", ms=7, mew=2)
        top.arrow(tx, ty, arrow * np.cos(tt), arrow * np.sin(tt), color="r", width=0.0, head_width=arrow / 3)
        outline = _prism_outline(cfg, str(r["true_object"]), tx, ty, float(r["true_theta_deg"]))
        if outline is not None:
            top.plot(outline[:, 0], outline[:, 1], "r-", lw=0.8)
        top.set_xlim(x0, x1)
        top.set_ylim(y0, y1)
        top.set_aspect("equal")
        top.tick_params(labelsize=7)
        detected = _saw(row["detected"])
        top.set_title(
            f"step {row['step']}: viewpoint {row['viewpoint']}\nsaw {detected}\n"
            f"P({ts.best[i]}) = {_best_prob(row):.2f}",
            fontsize=8,
        )
        if i % ncols == 0:
            top.set_ylabel("y (m)", fontsize=8)
        top.set_xlabel("x (m)", fontsize=8)

        pol = fig.add_subplot(grid[2 * (i // ncols) + 1, i % ncols], projection="polar")
        p = angular_marginal(w, mu, cov, theta)
        pol.plot(theta, p, color="navy", lw=1)
        pol.fill(theta, p, color="tab:blue", alpha=0.35)
        pmax = float(p.max()) if p.max() > 0 else 1.0
        pol.plot([tt, tt], [0, 1.05 * pmax], color="r", lw=1.5)
        pol.set_ylim(0, 1.1 * pmax)
        pol.set_yticklabels([])
        pol.tick_params(labelsize=7)
        pol.set_title(
            f"θ marginal, σθ = {row.get('std_theta_deg', math.nan):.1f}°" if "std_theta_deg" in row else "θ marginal",
            fontsize=8,
        )
    fig.suptitle(
        "Figure 4 — posterior of the most probable class after each step: x–y integrated over θ (top, "
        "■ current viewpoint) and θ marginal (polar, radius scaled per step); true pose in red\n" + _trial_title(ts),
        fontsize=9,
    )
    fig.savefig(path, dpi=110)
    return path


def _saw(detected: str, width: int = 40) -> str:
    """A step's detections for a panel title: the names (';'-separated in the steps file) if they fit in
    `width` characters, else their count (an image view's matches are long)."""
    items = [d for d in detected.split(";") if d]
    text = ", ".join(items)
    return "nothing" if not items else text if len(text) <= width else f"{len(items)} detections"


def _best_prob(row: pd.Series) -> float:
    probs = json.loads(row["class_probabilities"])
    return float(max(probs.values()))


def figure_viewpoints(ts: TrialSteps, steps: pd.DataFrame, cfg: Mapping | None, path: Path) -> Path:
    """The paper's Figure 5: the viewpoint ring numbered, the chosen sequence as numbered arrows, the true
    pose and the final estimate (object outlines when the config is available)."""
    fig = _figure(figsize=(7.2, 7.6), layout="constrained")
    ax = fig.add_subplot()
    vps = _viewpoints(steps, ts.key["config"], cfg)
    x0, x1, y0, y1 = _extent(vps, ts)
    size = x1 - x0
    cx, cy = vps["viewpoint_x"].mean(), vps["viewpoint_y"].mean()
    ring = (cfg or {}).get("viewpoints", {}).get("ring") if isinstance(cfg, Mapping) else None
    if isinstance(ring, dict) and "radius" in ring:
        c = ring.get("center", [0, 0])
        ax.add_patch(_circle((float(c[0]), float(c[1])), float(ring["radius"])))
    for idx, vp in vps.iterrows():
        h = np.deg2rad(vp["viewpoint_heading_deg"])
        ax.plot(
            vp["viewpoint_x"], vp["viewpoint_y"], marker=(3, 0, np.rad2deg(h) - 90), ms=13, color="dimgrey", ls="none"
        )
        out = np.array([vp["viewpoint_x"] - cx, vp["viewpoint_y"] - cy])
        out = out / (np.linalg.norm(out) or 1.0)
        label_at = (vp["viewpoint_x"] + 0.07 * size * out[0], vp["viewpoint_y"] + 0.07 * size * out[1])
        ax.annotate(str(idx), label_at, ha="center", va="center", fontsize=11, fontweight="bold")
    seq = ts.steps["viewpoint"].to_list()
    pos = ts.steps[["viewpoint_x", "viewpoint_y"]].to_numpy(dtype=float)
    first = pos[0]
    ax.plot(*first, "o", ms=20, mfc="none", mec="tab:green", mew=2, label="viewpoint of step 1")
    inward = np.array([cx, cy]) - first
    inward = inward / (np.linalg.norm(inward) or 1.0)
    badge = {"boxstyle": "circle,pad=0.25", "fc": "tab:green", "ec": "none"}
    ax.annotate(
        "1",
        first + 0.09 * size * inward,
        ha="center",
        va="center",
        fontsize=9,
        color="white",
        fontweight="bold",
        bbox=badge,
    )
    for k in range(1, len(seq)):
        a, b = pos[k - 1], pos[k]
        if np.allclose(a, b):
            ax.annotate(f"{k + 1}", b, xytext=(12, 12), textcoords="offset points", color="tab:blue")
            continue
        ax.annotate(
            "",
            xy=b,
            xytext=a,
            arrowprops={
                "arrowstyle": "-|>",
                "color": "tab:blue",
                "lw": 1.5,
                "shrinkA": 9,
                "shrinkB": 9,
                "connectionstyle": "arc3,rad=0.15",
            },
        )
        mid = (a + b) / 2
        normal = np.array([-(b - a)[1], (b - a)[0]])
        mid = mid - 0.075 * normal
        ax.annotate(
            str(k + 1),
            mid,
            ha="center",
            va="center",
            fontsize=9,
            color="white",
            fontweight="bold",
            bbox={"boxstyle": "circle,pad=0.25", "fc": "tab:blue", "ec": "none"},
        )
    r = ts.result
    for label, obj, x, y, t, color, ls in (
        ("true pose", r["true_object"], r["true_x"], r["true_y"], r["true_theta_deg"], "tab:red", "-"),
        ("final estimate", r["est_object"], r["est_x"], r["est_y"], r["est_theta_deg"], "tab:orange", "--"),
    ):
        x, y, t = float(x), float(y), float(t)
        outline = _prism_outline(cfg, str(obj), x, y, t)
        if outline is not None:
            ax.plot(outline[:, 0], outline[:, 1], color=color, ls=ls, lw=1.5)
        ax.plot(
            [x],
            [y],
            marker="o" if ls == "-" else "x",
            color=color,
            ms=6,
            ls="none",
            label=f"{label}: {obj} ({x:.2f}, {y:.2f}, {t:.1f}°)",
        )
        length = 0.1 * size
        ax.annotate(
            "",
            xy=(x + length * np.cos(np.deg2rad(t)), y + length * np.sin(np.deg2rad(t))),
            xytext=(x, y),
            arrowprops={"arrowstyle": "->", "color": color, "lw": 1.5, "ls": ls},
        )
    ax.set_xlim(x0 - 0.05 * size, x1 + 0.05 * size)
    ax.set_ylim(y0 - 0.05 * size, y1 + 0.05 * size)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.2)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=8, ncols=1, frameon=False)
    fig.suptitle(
        "Figure 5 — viewpoint sequence " + " → ".join(map(str, seq)) + "\n"
        f"{ts.key['config']}, {method_label(ts.key)}, σθ ≤ {ts.key['stop_angular_std_deg']:g}°, "
        f"trial {ts.key['trial']}\nbold: viewpoint index; numbered arrow n: the move to step n's viewpoint; "
        "short arrows: object heading θ",
        fontsize=9,
    )
    fig.savefig(path, dpi=110)
    return path


def _circle(center: tuple[float, float], radius: float):
    from matplotlib.patches import Circle

    return Circle(center, radius, fill=False, ls=":", color="grey")


FIGURE_FILES = ("views.png", "errors.png", "sweep.png")
"""What `write_figures` writes into its directory (sweep.png for the results of a sweep); with a steps table
also `TRIAL_FIGURE_FILES`."""
TRIAL_FIGURE_FILES = ("figure4.png", "figure5.png")


def write_figures(
    df: pd.DataFrame,
    steps_df: pd.DataFrame | None,
    out_dir: Path,
    trial: int | None = None,
    configs: Mapping[str, dict] | None = None,
) -> list[Path]:
    """Write `views.png` and `errors.png`, for a sweep's results `sweep.png` (`report.sweep.figure_sweep`);
    with a steps table also `figure4.png` (posterior sequence) and `figure5.png` (viewpoint sequence) of one
    trial (see `select_trial`). Returns the paths written."""
    out_dir = Path(out_dir)
    ts = select_trial(df, steps_df, trial) if steps_df is not None else None  # validate before writing
    out_dir.mkdir(parents=True, exist_ok=True)
    views, errors, sweep = (out_dir / name for name in FIGURE_FILES)
    paths = [figure_views(df, views), figure_errors(df, errors)]
    if not (table := sweep_table(df)).empty:
        paths.append(figure_sweep(table, sweep))
    if ts is not None:
        cfg = (configs or {}).get(str(ts.key["config"]))
        posteriors, sequence = (out_dir / name for name in TRIAL_FIGURE_FILES)
        paths.append(figure_posteriors(ts, steps_df, cfg, posteriors))
        paths.append(figure_viewpoints(ts, steps_df, cfg, sequence))
    return paths
