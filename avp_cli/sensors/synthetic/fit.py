"""Whether a trained likelihood fits its sensor: the fitted P(f | q, v) against the sensor's true detection
probability (d_f where the feature is visible, fp_f elsewhere), per object × feature, over θ at the trial
region's centre for each viewpoint and over x–y at a fixed θ (`avp train-likelihoods CONFIG --plot DIR`).

`fit_curves` computes the curves (`avp_cli.models.fit_plots.FitCurves`, data a report can draw its own way);
`write_fit_figures` draws one PNG per object × feature with `avp_cli.models.fit_plots.draw_fit`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from avp_cli.models.fit_plots import FitCurves, draw_fit
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.sensors.synthetic.sensor import SyntheticSensor
from avp_cli.sensors.synthetic.training import trial_centre

MAX_VIEWPOINTS = 10  # θ panels per figure: of more viewpoints every k-th is drawn
THETA_POINTS = 721  # θ samples over [0, 2π): 0.5° apart, finer than the narrowest notch of the zoo
XY_POINTS = 121  # x–y samples per axis
XY_MARGIN = 1.0  # m around the trial region and the camera


def fit_curves(cfg, table: LikelihoodTable, sensor: SyntheticSensor | None = None) -> list[FitCurves]:
    """The `FitCurves` of every fitted object × feature of `table`, trained for `cfg` (its sensor `sensor`,
    default `SyntheticSensor.from_config(cfg)`), in the table's order (objects, then features).

    The θ curves are at (cx, cy) = the centre of ``trials.true_pose_region``; the per-viewpoint MAE is the
    training's held-out one over that region (``metadata['likelihoods'][i]['trial_region']['mae']``; NaN for a
    file without it). The x–y panels are for the viewpoint of the worst MAE (else 0), at the θ where its
    fitted and true curves differ most, over the trial region and the camera with `XY_MARGIN` around them.
    ValueError when the table's viewpoints are not the sensor's."""
    sensor = SyntheticSensor.from_config(cfg) if sensor is None else sensor
    views = np.asarray(table.metadata.get("viewpoints", sensor.viewpoints), dtype=float)
    if views.shape != sensor.viewpoints.shape or not np.allclose(views, sensor.viewpoints):
        raise ValueError("the likelihood table's viewpoints are not the config's (retrain it)")
    V = len(views)
    shown = np.arange(0, V, -(-V // MAX_VIEWPOINTS))
    centre = trial_centre(cfg)
    theta = np.linspace(0.0, 2.0 * np.pi, THETA_POINTS, endpoint=False)
    at_centre = np.column_stack([np.full_like(theta, centre[0]), np.full_like(theta, centre[1]), theta])
    region = cfg.trials.true_pose_region
    entries = {(e["object"], e["feature"]): e for e in table.metadata.get("likelihoods", [])}
    out = []
    for c, obj in enumerate(table.objects):
        fitted_c = table.probabilities(c, at_centre)  # (T, V, F)
        true_c = sensor.detection_probability_of(c, at_centre)
        for f, feat in enumerate(table.features):
            if not np.isfinite(table.log_weights[c, :, f]).any():
                continue  # not carried by this object: P = floor, nothing fitted
            mae_all = np.asarray(entries.get((obj, feat), {}).get("trial_region", {}).get("mae", [np.nan] * V))
            vx = int(np.nanargmax(mae_all)) if np.isfinite(mae_all).any() else 0
            gap = np.abs(fitted_c[:, vx, f] - true_c[:, vx, f])
            t_xy = float(theta[int(np.argmax(gap))])
            xs, ys = _xy_grid(region, views[vx])
            gx, gy = np.meshgrid(xs, ys)
            states = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, t_xy)])
            out.append(
                FitCurves(
                    object=obj,
                    feature=feat,
                    theta=theta,
                    viewpoints=shown,
                    fitted_theta=fitted_c[:, shown, f].T.copy(),
                    true_theta=true_c[:, shown, f].T.copy(),
                    region_mae=mae_all[shown].astype(float),
                    centre=centre,
                    xy_viewpoint=vx,
                    xy_theta=t_xy,
                    xs=xs,
                    ys=ys,
                    fitted_xy=table.probabilities(c, states, [vx], [f])[:, 0, 0].reshape(gx.shape),
                    true_xy=sensor.detection_probability_of(c, states)[:, vx, f].reshape(gx.shape),
                    trial_region=(tuple(region["x"]), tuple(region["y"])),
                    camera=views[vx].copy(),
                )
            )
    return out


def _xy_grid(region: dict, camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(X,), (Y,) grids over the trial region and the camera's position, `XY_MARGIN` around them."""
    lo = np.minimum([region["x"][0], region["y"][0]], camera[:2]) - XY_MARGIN
    hi = np.maximum([region["x"][1], region["y"][1]], camera[:2]) + XY_MARGIN
    return np.linspace(lo[0], hi[0], XY_POINTS), np.linspace(lo[1], hi[1], XY_POINTS)


def write_fit_figures(
    cfg, table: LikelihoodTable, out_dir: str | Path, sensor: SyntheticSensor | None = None
) -> list[Path]:
    """One PNG ``<object>_<feature>_fit.png`` per fitted object × feature in `out_dir` (created); returns the
    paths. The entry point for other callers (the HTML report): `cfg` a synthetic config, `table` its trained
    `LikelihoodTable` (`LikelihoodTable.load(path)`)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [draw_fit(cv, out_dir / f"{cv.object}_{cv.feature}_fit.png") for cv in fit_curves(cfg, table, sensor)]
