"""Offline training of the feature likelihoods (paper §VI.A), in the viewpoint or the camera frame.

The sensor's response depends only on the object's pose relative to the camera, so every likelihood is one
scaled mixture per object × feature in the camera frame (camera at the origin looking along +x), moved
exactly to every candidate viewpoint (`avp_cli.core.frames`) into the table's (C, V, F, L, …) arrays.

``likelihood.frame: viewpoint`` (the paper's; ``configs/octagon.yaml``):

1. Sample ``ceil(samples / V)`` states uniformly in ``likelihood.region`` × [0, 2π) with
   ``default_rng([seed, 1, c])`` and express each in the camera frame of every viewpoint: ``samples``
   (state, viewpoint) pairs; pooling the viewpoints averages the clipping by the (square) region.
2. `avp_cli.models.fitting.fit_viewpoint_feature`: EM on the visible pairs in (x', y', θ') with a working point
   for the angle, BIC over 1..``max_components``; amplitudes and κ fitted to the visibility indicator.

``likelihood.frame: camera`` (the default):

1. Draw ``samples`` object poses, the position normal about the centre of ``trials.true_pose_region`` with
   std ``likelihood.position_std`` per linear dim truncated to ``likelihood.region``, θ uniform, and as many
   camera poses from the viewpoint set's support (`avp_cli.config.viewpoints.ViewpointSet.sample`), all with
   ``default_rng([seed, 1, c])``; the relative poses are the training pairs. Centring the sample on the
   trials keeps the fitted position factor centred where the object stands: a uniform wide region puts the
   centroid of the visible poses (range and cone clip it) away from the trials, and each detection then
   pulls the estimate towards it.
2. `avp_cli.models.fitting.fit_camera_feature`: EM on the aspect angle, a position factor, the bearing linearized —
   exact Gaussians in (x', y', θ'); amplitudes and (κ, κ_xy) fitted to the indicator.

Both: P(f | q, v) = fp + (d − fp)·ĝ(q) with log-weights log((d − fp)·a_l) (components of amplitude 0
dropped), EM seeded by ``default_rng([seed, 3, c, f])``, subsamples by ``default_rng([seed, 4, c, f])``.
Then `avp_cli.models.calibration` measures the fit on held-out states, over the sampling distribution and over
``trials.true_pose_region`` (where the trials happen), and words a warning when the latter is too coarse.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np
from scipy.special import ndtr, ndtri

from avp_cli.config.schema import Config
from avp_cli.core.frames import relative_poses, to_camera_frame, to_world_frame  # noqa: F401
from avp_cli.core.mixture import GaussianMixture
from avp_cli.errors import UserError
from avp_cli.io.provenance import versions
from avp_cli.models.calibration import calibrate, fidelity_warnings
from avp_cli.models.fitting import (  # noqa: F401  (the fitting steps, importable from here)
    Fit,
    fit_camera_feature,
    fit_viewpoint_feature,
    fit_wrapped_mixture,
    scale_to_indicator,
    working_point,
)
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.sensors.synthetic.sensor import SyntheticSensor

TWO_PI = 2.0 * np.pi


def sample_states(rng: np.random.Generator, n: int, region: dict[str, tuple[float, float]]) -> np.ndarray:
    """(n, 3) states [x, y, θ] uniform in region['x'] × region['y'] × [0, 2π)."""
    lo = np.array([region["x"][0], region["y"][0], 0.0])
    hi = np.array([region["x"][1], region["y"][1], TWO_PI])
    return lo + (hi - lo) * rng.random((n, 3))


def sample_about(
    rng: np.random.Generator, n: int, centre, std: float, region: dict[str, tuple[float, float]]
) -> np.ndarray:
    """(n, 3) states: x, y normal about ``centre`` (2,) with ``std`` (m), truncated to ``region`` (inverse
    CDF, per dim), θ uniform in [0, 2π)."""
    lo = np.array([region["x"][0], region["y"][0]])
    hi = np.array([region["x"][1], region["y"][1]])
    a, b = ndtr((lo - centre) / std), ndtr((hi - centre) / std)
    u = rng.random((n, 3))
    xy = centre + std * ndtri(a + (b - a) * u[:, :2])
    return np.column_stack([np.clip(xy, lo, hi), TWO_PI * u[:, 2]])


def trial_centre(cfg: Config) -> np.ndarray:
    """(2,) centre (m) of ``trials.true_pose_region``."""
    region = cfg.trials.true_pose_region
    return np.array([0.5 * (region["x"][0] + region["x"][1]), 0.5 * (region["y"][0] + region["y"][1])])


def sampling_states(cfg: Config, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) object states of the frame's sampling distribution (module docstring, step 1)."""
    lik = cfg.likelihood
    if lik.frame == "viewpoint":
        return sample_states(rng, n, lik.region)
    return sample_about(rng, n, trial_centre(cfg), lik.position_std, lik.region)


def train_likelihoods(cfg: Config, *, progress: bool = False, sensor: SyntheticSensor | None = None) -> LikelihoodTable:
    """Fit every object × feature likelihood of ``cfg`` (see the module docstring) to ``sensor`` (default the
    config's `SyntheticSensor`; an experiment kind's may differ in its detection probabilities); returns the
    table with its calibration in ``metadata``. Deterministic for a given config and seed. Raises `UserError`
    (before any file is written) when some object is never seen from any viewpoint: nothing could be learnt
    about it.

    BLAS runs single-threaded here: EM works on 3×3 matrices, where a multi-threaded BLAS only spins (5×
    slower on a busy 2-core machine) and thread counts could change the last bits of the result.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _train(cfg, progress, SyntheticSensor.from_config(cfg) if sensor is None else sensor)


def _train(cfg: Config, progress: bool, sensor: SyntheticSensor) -> LikelihoodTable:
    """Sample, fit and place every object × feature likelihood, then calibrate."""
    from tqdm import tqdm

    table = _empty_table(cfg, sensor)
    carried = [np.flatnonzero(incidence.any(axis=0)) for incidence in sensor.face_features]  # per object
    bar = tqdm(
        total=sum(map(len, carried)), desc="fitting likelihoods", unit="mixture", file=sys.stderr, disable=not progress
    )
    entries: list[dict] = []
    lik = cfg.likelihood
    with bar:
        for c, features in enumerate(carried):  # object classes
            poses, visible = _training_pairs(cfg, sensor, c)  # (M, 3), (M, F)
            for f in map(int, features):  # the feature types object c carries
                bar.set_postfix_str(f"{cfg.objects[c].name}/{sensor.feature_names[f]}")
                seed = int(np.random.default_rng([cfg.seed, 3, c, f]).integers(2**31 - 1))
                sub = np.random.default_rng([cfg.seed, 4, c, f])  # the EM subsample first, then the scaling one
                if lik.frame == "viewpoint":
                    fit = fit_viewpoint_feature(
                        poses, visible[:, f], cfg.periodic, lik.max_components, lik.covariance_inflation, seed, sub
                    )
                else:
                    fit = fit_camera_feature(
                        poses, visible[:, f], lik.max_components, lik.covariance_inflation, seed, sub
                    )
                if fit is not None:
                    _place(table, c, f, fit, sensor)
                entries.append(_entry(cfg, sensor, c, f, fit))
                bar.update()
            _refuse_unseen(cfg, c, entries)
    n_hold = math.ceil(lik.samples * lik.holdout / len(sensor.viewpoints))
    cal = {
        "sampling": calibrate(
            table,
            sensor,
            [sampling_states(cfg, np.random.default_rng([cfg.seed, 2, c]), n_hold) for c in range(len(cfg.objects))],
        ),
        "trial_region": calibrate(
            table,
            sensor,
            [
                sample_states(
                    np.random.default_rng([cfg.seed, 5, c]), max(n_hold, TRIAL_HOLDOUT_MIN), cfg.trials.true_pose_region
                )
                for c in range(len(cfg.objects))
            ],
        ),
    }
    return replace(table, metadata=_metadata(cfg, sensor, entries, cal))


TRIAL_HOLDOUT_MIN = 1000  # held-out states in trials.true_pose_region per object (each seen from every viewpoint)


def _training_pairs(cfg: Config, sensor: SyntheticSensor, c: int) -> tuple[np.ndarray, np.ndarray]:
    """Step 1 for object c: camera-frame poses (M, 3) and the visibility (M, F) of each feature there."""
    rng = np.random.default_rng([cfg.seed, 1, c])
    if cfg.likelihood.frame == "viewpoint":
        n_fit = math.ceil(cfg.likelihood.samples / len(sensor.viewpoints))
        states = sample_states(rng, n_fit, cfg.likelihood.region)
        cam = to_camera_frame(states, sensor.viewpoints).reshape(-1, cfg.periodic.size)
        return cam, sensor.visible(c, states).reshape(-1, len(sensor.feature_names))
    states = sampling_states(cfg, rng, cfg.likelihood.samples)
    rel = relative_poses(states, cfg.viewpoint_set().sample(rng, len(states)))
    return rel, sensor.visible_from(c, rel, np.zeros(3))


def _empty_table(cfg: Config, sensor: SyntheticSensor) -> LikelihoodTable:
    """Every likelihood at its floor: log-weights −inf, means 0, covariances identity (C, V, F, L, …)."""
    C, V, F = len(cfg.objects), len(sensor.viewpoints), len(sensor.feature_names)
    L, D = cfg.likelihood.max_components, cfg.periodic.size
    return LikelihoodTable(
        objects=tuple(cfg.object_names),
        features=tuple(sensor.feature_names),
        floor=sensor.false_positive_probability.astype(float),
        log_weights=np.full((C, V, F, L), -np.inf),
        means=np.zeros((C, V, F, L, D)),
        covariances=np.broadcast_to(np.eye(D), (C, V, F, L, D, D)).copy(),
        periodic=cfg.periodic,
        metadata={},
    )


def _place(table: LikelihoodTable, c: int, f: int, fit: Fit, sensor: SyntheticSensor) -> None:
    """Write one fit, moved to every viewpoint, into the table's arrays: log-weights log((d − fp)·a_l)."""
    k = len(fit.amplitudes)
    d, fp = sensor.detection_probability[f], sensor.false_positive_probability[f]
    table.log_weights[c, :, f, :k] = np.log((d - fp) * fit.amplitudes)
    table.means[c, :, f, :k], table.covariances[c, :, f, :k] = to_world_frame(
        fit.means, fit.covariances, sensor.viewpoints
    )


def _entry(cfg: Config, sensor: SyntheticSensor, c: int, f: int, fit: Fit | None) -> dict:
    """The metadata entry of one likelihood: components, BIC, working point, scale, κ, indicator error, the
    spread (std of the moment-matched single Gaussian, eq. 9, of the camera-frame mixture) and the
    camera-frame mixture itself (log-weights log((d − fp)·a_l), means, covariances), from which a table for
    any camera pose can be materialized (`LikelihoodTable.at_poses`)."""
    entry = {"object": cfg.objects[c].name, "feature": sensor.feature_names[f]}
    if fit is None:
        return dict(entry, n_components=0, note="never visible in the region: P = floor")
    merged = GaussianMixture(fit.amplitudes, fit.means, fit.covariances, periodic=cfg.periodic).merged()
    sd = np.sqrt(np.diag(merged.covariances[0]))
    d, fp = sensor.detection_probability[f], sensor.false_positive_probability[f]
    return dict(
        entry,
        n_components=len(fit.amplitudes),
        bic=fit.info["bic"],
        working_point_deg=float(np.rad2deg(fit.info["working_point"][0])),
        scale=float(fit.amplitudes.sum()),
        covariance_inflation=fit.info["covariance_inflation"],
        **({"position_inflation": fit.info["position_inflation"]} if "position_inflation" in fit.info else {}),
        indicator_l1_error=fit.info["indicator_l1_error"],
        spread={"x_std_m": float(sd[0]), "y_std_m": float(sd[1]), "theta_std_deg": float(np.rad2deg(sd[2]))},
        camera_frame={
            "log_weights": np.log((d - fp) * fit.amplitudes).tolist(),
            "means": fit.means.tolist(),
            "covariances": fit.covariances.tolist(),
        },
    )


def _refuse_unseen(cfg: Config, c: int, entries: list[dict]) -> None:
    """`UserError` when no feature of object c was fitted: it is never seen, nothing could be learnt."""
    name = cfg.objects[c].name
    if any(e["n_components"] for e in entries if e["object"] == name):
        return
    cam = cfg.camera
    where = "in likelihood.region" if cfg.likelihood.frame == "viewpoint" else "about trials.true_pose_region"
    raise UserError(
        f"objects[{c}]: no feature of object '{name}' is visible from any viewpoint often enough to fit a "
        f"likelihood (placed {where}, with camera.max_range {cam.max_range:g} m, aperture_deg "
        f"{cam.aperture_deg:g}, max_incidence_deg {cam.max_incidence_deg:g}): trials could learn nothing of it"
    )


def _metadata(cfg: Config, sensor: SyntheticSensor, entries: list[dict], cal: dict[str, dict]) -> dict:
    """The file's metadata: config hash and provenance, the per-likelihood entries with their held-out
    calibration over the viewpoints (sampling distribution and trial region), the worst figures over the
    fitted likelihoods and the fidelity warnings."""
    for e in entries:
        c, f = cfg.object_names.index(e["object"]), sensor.feature_names.index(e["feature"])
        for key, name in (("sampling", "calibration"), ("trial_region", "trial_region")):
            e[name] = {
                "mae": cal[key]["mae"][c, :, f].tolist(),
                "coverage_2sigma": cal[key]["coverage"][c, :, f].tolist(),
            }
    fitted = [e for e in entries if e["n_components"]]
    method = {
        "viewpoint": "EM (scikit-learn) in the camera frame pooled over viewpoints, BIC, working point, "
        "NNLS amplitudes + covariance inflation fitted to the visibility indicator, peak <= 1",
        "camera": "camera frame: EM (scikit-learn) on the aspect angle with BIC, a position factor, the "
        "bearing linearized; NNLS amplitudes + inflations fitted to the visibility indicator, peak <= 1; "
        "moved exactly to every viewpoint",
    }[cfg.likelihood.frame]
    meta = {
        "config_hash": cfg.likelihood_hash(),
        "config_name": cfg.name,
        "seed": cfg.seed,
        "versions": versions(),
        "frame": cfg.likelihood.frame,
        "method": method,
        "dims": cfg.dim_names,
        "viewpoints": sensor.viewpoints.tolist(),
        "trial_region": {k: list(v) for k, v in cfg.trials.true_pose_region.items()},
        "likelihoods": entries,
        "worst": {
            "mae": max(max(e["calibration"]["mae"]) for e in fitted),
            "coverage_2sigma": min(min(e["calibration"]["coverage_2sigma"]) for e in fitted),
            "trial_region_mae": max(max(e["trial_region"]["mae"]) for e in fitted),
            "trial_region_coverage_2sigma": _nanmin(e["trial_region"]["coverage_2sigma"] for e in fitted),
        },
    }
    meta["warnings"] = fidelity_warnings(meta, cfg)
    return meta


def _nanmin(lists) -> float | None:
    """The smallest finite value of some lists (None when there is none: nothing visible there)."""
    values = [v for vs in lists for v in vs if v == v]
    return min(values) if values else None


def summary(table: LikelihoodTable) -> str:
    """A plain-text table: one row per object × feature (components, spread, worst calibration over the
    viewpoints over the sampling distribution and over the trial region)."""
    rows = [
        f"{'object':<12} {'feature':<10} {'K':>2} {'σx m':>6} {'σy m':>6} {'σθ °':>6} "
        f"{'MAE max':>8} {'2σ cov min':>10} {'trial MAE':>9} {'trial 2σ':>8}"
    ]
    for e in table.metadata["likelihoods"]:
        if not e["n_components"]:
            rows.append(f"{e['object']:<12} {e['feature']:<10} {0:>2}  (never visible: P = floor)")
            continue
        s, cal, tr = e["spread"], e["calibration"], e.get("trial_region")
        trial = f" {max(tr['mae']):>9.3f} {_pct(_nanmin([tr['coverage_2sigma']])):>8}" if tr is not None else ""
        rows.append(
            f"{e['object']:<12} {e['feature']:<10} {e['n_components']:>2} {s['x_std_m']:>6.2f} "
            f"{s['y_std_m']:>6.2f} {s['theta_std_deg']:>6.1f} {max(cal['mae']):>8.3f} "
            f"{_pct(min(cal['coverage_2sigma'])):>10}{trial}"
        )
    n = sum(1 for e in table.metadata["likelihoods"] if e["n_components"]) * table.n_viewpoints
    w = table.metadata["worst"]
    line = (
        f"{n} likelihoods fitted ({table.n_viewpoints} viewpoints, {table.metadata.get('frame', 'viewpoint')} "
        f"frame); worst MAE {w['mae']:.3f}, worst 2σ coverage {_pct(w['coverage_2sigma'])}"
    )
    if "trial_region_mae" in w:
        line += (
            f"; in trials.true_pose_region: worst MAE {w['trial_region_mae']:.3f}, worst 2σ coverage "
            f"{_pct(w['trial_region_coverage_2sigma'])}"
        )
    return "\n".join([*rows, line])


def _pct(value: float | None) -> str:
    return "n/a" if value is None or value != value else f"{value:.1%}"
