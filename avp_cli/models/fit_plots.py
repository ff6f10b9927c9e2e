"""Figures that show whether a likelihood fit is good: the fitted detection probability P(f | q, v) beside the
true one (the sensor's), per object × feature (`avp train-likelihoods --plot DIR`).

The curves are computed by the caller, who knows the sensor (`avp_cli.sensors.synthetic.fit.fit_curves`);
this module only draws a `FitCurves`. Every probability is in [0, 1]; angles in radians, positions in metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

COLUMNS = 5  # θ panels per row


@dataclass(frozen=True)
class FitCurves:
    """One object × feature: the fit against the truth over θ and over x–y.

    ``theta`` (T,) rad in [0, 2π); ``viewpoints`` (V',) indices of the viewpoints drawn; ``fitted_theta`` and
    ``true_theta`` (V', T): P(f | (cx, cy, θ), v) at the trial region's centre ``centre`` (2,);
    ``region_mae`` (V',) the mean |fitted − true| over ``trials.true_pose_region`` × θ uniform (the training's
    held-out trial-region calibration) per drawn viewpoint, NaN when unknown; ``xy_viewpoint`` and
    ``xy_theta`` (rad) the viewpoint and the fixed θ of the x–y panels, ``xs`` (X,), ``ys`` (Y,) their grid,
    ``fitted_xy`` and ``true_xy`` (Y, X); ``trial_region`` ((x0, x1), (y0, y1)); ``camera`` (3,) the pose of
    ``xy_viewpoint``."""

    object: str
    feature: str
    theta: np.ndarray
    viewpoints: np.ndarray
    fitted_theta: np.ndarray
    true_theta: np.ndarray
    region_mae: np.ndarray
    centre: np.ndarray
    xy_viewpoint: int
    xy_theta: float
    xs: np.ndarray
    ys: np.ndarray
    fitted_xy: np.ndarray
    true_xy: np.ndarray
    trial_region: tuple[tuple[float, float], tuple[float, float]]
    camera: np.ndarray

    @property
    def title(self) -> str:
        """The figure's title: the object, the feature and the worst and mean trial-region MAE."""
        mae = self.region_mae[np.isfinite(self.region_mae)]
        if not mae.size:
            return f"{self.object}/{self.feature}: fitted vs true P(detected)"
        worst = int(self.viewpoints[np.nanargmax(self.region_mae)])
        return (
            f"{self.object}/{self.feature}: fitted vs true P(detected); trial-region MAE "
            f"{mae.max():.3f} (worst, viewpoint {worst}), mean {mae.mean():.3f}"
        )


def draw_fit(curves: FitCurves, path: str | Path) -> Path:
    """Write the figure of `curves` as a PNG at `path`; returns it.

    Top rows: per drawn viewpoint, the fitted (blue) and true (black, dashed) P over θ at the trial region's
    centre, its trial-region MAE in the panel's title. Bottom row, for ``xy_viewpoint`` at θ = ``xy_theta``:
    the fitted P, the true P and fitted − true over x–y, the trial region dotted, the camera a red arrow."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    n = len(curves.viewpoints)
    rows = -(-n // COLUMNS)
    fig = plt.figure(figsize=(2.6 * COLUMNS, 2.1 * rows + 3.6))
    grid = fig.add_gridspec(rows + 1, 3 * COLUMNS, height_ratios=[1.0] * rows + [1.7])
    deg = np.rad2deg(curves.theta)
    for i, v in enumerate(curves.viewpoints):
        r, k = divmod(i, COLUMNS)
        ax = fig.add_subplot(grid[r, 3 * k : 3 * k + 3])
        ax.plot(deg, curves.true_theta[i], color="black", ls="--", lw=1.2, label="true (sensor)")
        ax.plot(deg, curves.fitted_theta[i], color="tab:blue", lw=1.2, label="fitted")
        mae = curves.region_mae[i]
        ax.set_title(f"viewpoint {int(v)}" + (f" · MAE {mae:.3f}" if np.isfinite(mae) else ""), fontsize=8)
        ax.set(xlim=(0, 360), ylim=(-0.03, 1.03), xticks=[0, 90, 180, 270, 360])
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.set_ylabel("P(detected)", fontsize=8)
        if i == 0:
            ax.legend(fontsize=6, loc="lower left")
    ax.set_xlabel("θ (°) at the trial region's centre", fontsize=8)
    extent = (curves.xs[0], curves.xs[-1], curves.ys[0], curves.ys[-1])
    diff = curves.fitted_xy - curves.true_xy
    bound = max(float(np.abs(diff).max()), 1e-3)
    panels = [
        ("fitted", curves.fitted_xy, "viridis", 0.0, 1.0),
        ("true (sensor)", curves.true_xy, "viridis", 0.0, 1.0),
        ("fitted − true", diff, "RdBu_r", -bound, bound),
    ]
    width = COLUMNS  # grid columns per x–y panel
    (x0, x1), (y0, y1) = curves.trial_region
    for j, (name, values, cmap, lo, hi) in enumerate(panels):
        ax = fig.add_subplot(grid[rows, width * j : width * j + width])
        im = ax.imshow(values, origin="lower", extent=extent, cmap=cmap, vmin=lo, vmax=hi, aspect="equal")
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="white", lw=1.2))
        cx, cy, heading = curves.camera
        ax.plot(cx, cy, "o", color="red", ms=5)
        ax.annotate(
            "",
            xy=(cx + 0.6 * np.cos(heading), cy + 0.6 * np.sin(heading)),
            xytext=(cx, cy),
            arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5},
        )
        ax.set_title(f"{name}, viewpoint {curves.xy_viewpoint}, θ = {np.rad2deg(curves.xy_theta):.0f}°", fontsize=8)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        if j == 0:
            ax.set_ylabel("y (m)", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.02).ax.tick_params(labelsize=7)
    fig.suptitle(curves.title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
