"""Training the table-top likelihoods in the camera frame, exact in azimuth.

Turning the scene about the vertical axis through the hemisphere's centre c maps the camera at (azimuth φ,
elevation e) to (0, e) and a state q = (x, y, z, yaw) to q' = (R(−φ)((x, y) − c), z, yaw − φ): linear in the
position, a shift in yaw, and the sensor does not change under it. So one scaled mixture per elevation ring ×
hypothesis (class × stable pose) × feature, fitted to the visibility from the ring's camera at azimuth 0, is
P(f | q, v) for every viewpoint v of the ring: N(q'; μ', Σ') is exactly N(q; c + T μ', T Σ' Tᵀ) with
T = blockdiag(R(φ), 1, 1) and yaw shifted by φ (`to_viewpoint`).

Per ring r, hypothesis h: ``samples`` camera-frame states (x', y') uniform on the disc of
`config.training_radius`, z uniform in ``trials.true_pose_region.z``, yaw' uniform, drawn by
``default_rng([seed, 1, r, h])``; per feature `fit_feature` (EM by scikit-learn on the visible states, yaw by a
working point, BIC over 1..K, components wide in yaw spread around the circle; amplitudes and κ fitted to the
indicator), seeded by ``default_rng([seed, 3, r, h, f])``, subsamples by ``default_rng([seed, 4, r, h, f])``.
Then the calibration over ``trials.true_pose_region`` (`avp_cli.models.calibration`).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from typing import Any

import numpy as np

from avp_cli.errors import UserError
from avp_cli.io.provenance import versions
from avp_cli.models.calibration import WARN_MAE, calibrate
from avp_cli.models.fitting import Fit, fit_wrapped_mixture, scale_to_indicator
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.sensors.tabletop.config import TabletopConfig, training_radius
from avp_cli.sensors.tabletop.geometry import TabletopSensor

TWO_PI = 2.0 * np.pi
PERIODIC = np.array([False, False, False, True])
WIDE_YAW = np.deg2rad(60.0)  # rad: a fitted component this wide in yaw is spread around the circle
YAW_COMPONENTS = 8  # components a wide one is spread into
POSITION_INFLATIONS = (1.0, 4.0, 16.0, 64.0)  # factors tried on the EM covariances' (x, y, z) block
EM_POINTS = 4_000  # visible states given to EM (a deterministic subsample when more are visible)
EM_TOL = 1e-3  # scikit-learn's convergence threshold (mean log-likelihood change per point)
SCALE_POINTS = 6_000  # training states the amplitudes are fitted on
TRIAL_HOLDOUT = 1000  # held-out states per hypothesis in trials.true_pose_region (seen from every viewpoint)


def to_viewpoint(means: np.ndarray, covs: np.ndarray, centre_xy: np.ndarray, azimuth: np.ndarray):
    """Camera-frame components (k, 4), (k, 4, 4) in the world frame of the cameras at ``azimuth`` (V,):
    (V, k, 4), (V, k, 4, 4), yaw in [0, 2π)."""
    c, s = np.cos(azimuth), np.sin(azimuth)
    T = np.zeros((len(azimuth), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1], T[:, 2, 2], T[:, 3, 3] = c, -s, s, c, 1.0, 1.0
    m = np.einsum("vij,kj->vki", T, means)
    m[..., :2] += centre_xy
    m[..., 3] = np.mod(m[..., 3] + azimuth[:, None], TWO_PI)
    S = np.einsum("vij,kjl,vml->vkim", T, covs, T)
    return m, 0.5 * (S + np.swapaxes(S, -1, -2))


def to_camera(states: np.ndarray, centre_xy: np.ndarray, azimuth: float) -> np.ndarray:
    """World states (N, 4) in the camera frame of the camera at ``azimuth`` (rad): the inverse turn."""
    c, s = np.cos(azimuth), np.sin(azimuth)
    d = states[:, :2] - centre_xy
    xy = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])
    return np.column_stack([xy, states[:, 2], np.mod(states[:, 3] - azimuth, TWO_PI)])


def camera_frame_samples(cfg: TabletopConfig, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4) camera-frame states of the training distribution (module docstring)."""
    u = rng.random((n, 4))
    r, a = training_radius(cfg) * np.sqrt(u[:, 0]), TWO_PI * u[:, 1]
    z0, z1 = cfg.trials.true_pose_region["z"]
    return np.column_stack([r * np.cos(a), r * np.sin(a), z0 + (z1 - z0) * u[:, 2], TWO_PI * u[:, 3]])


def ring_camera(cfg: TabletopConfig, ring: int) -> np.ndarray:
    """(3,) the position of ring ``ring``'s camera at azimuth 0."""
    h = cfg.viewpoints.hemisphere
    e = np.deg2rad(h.elevations_deg[ring])
    return np.asarray(h.center) + h.radius_m * np.array([np.cos(e), 0.0, np.sin(e)])


def fit_ring(cfg: TabletopConfig, sensor: TabletopSensor, ring: int, h: int, f: int) -> tuple[Fit | None, int]:
    """The camera-frame fit of ring × hypothesis × feature and the number of visible training states."""
    lik = cfg.likelihood
    q = camera_frame_samples(cfg, np.random.default_rng([cfg.seed, 1, ring, h]), lik.samples)
    world = q + np.array([*cfg.viewpoints.hemisphere.center[:2], 0.0, 0.0])
    shown = sensor.visible_from(h, world, ring_camera(cfg, ring))[:, f]
    seed = int(np.random.default_rng([cfg.seed, 3, ring, h, f]).integers(2**31 - 1))
    sub = np.random.default_rng([cfg.seed, 4, ring, h, f])
    return fit_feature(q, shown, lik.max_components, tuple(lik.covariance_inflation), seed, sub), int(shown.sum())


def spread_yaw(means: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each component whose yaw std is ≥ `WIDE_YAW` (a feature seen whatever the yaw: a top face) replaced by
    `YAW_COMPONENTS` components at yaw 2πk/K with yaw std 2π/K and its position part, yaw uncorrelated: one
    Gaussian cannot be flat on the circle, K spread ones nearly are (as the prior's, `Config.prior_mixture`)."""
    wide = covs[:, 3, 3] >= WIDE_YAW**2
    if not wide.any():
        return means, covs
    m, S = [means[~wide]], [covs[~wide]]
    for k in np.flatnonzero(wide):  # the (few) wide components
        mk = np.repeat(means[k][None], YAW_COMPONENTS, axis=0)
        mk[:, 3] = TWO_PI * np.arange(YAW_COMPONENTS) / YAW_COMPONENTS
        Sk = np.repeat(covs[k][None], YAW_COMPONENTS, axis=0)
        Sk[:, 3, :3] = Sk[:, :3, 3] = 0.0
        Sk[:, 3, 3] = (TWO_PI / YAW_COMPONENTS) ** 2
        m.append(mk)
        S.append(Sk)
    return np.concatenate(m), np.concatenate(S)


def fit_feature(q: np.ndarray, shown: np.ndarray, max_components: int, kappas, seed: int, sub) -> Fit | None:
    """`fit_viewpoint_feature` with the wide yaw components spread (`spread_yaw`) before the scaling: EM on
    (a subsample of) the visible states, amplitudes ≥ 0 and κ fitted to the indicator; None when fewer than
    40 states see the feature. The (x, y, z) block of the covariances is inflated by the factor of
    `POSITION_INFLATIONS` (and the whole by the κ of ``kappas``) that fits the indicator best."""
    if shown.sum() < 10 * PERIODIC.size:
        return None
    idx = np.flatnonzero(shown)
    if len(idx) > EM_POINTS:
        idx = np.sort(sub.choice(idx, EM_POINTS, replace=False))
    _, m, S, info = fit_wrapped_mixture(q[idx], PERIODIC, max_components, seed, tol=EM_TOL)
    m, S = spread_yaw(m, S)
    scale = np.arange(len(q))
    if len(scale) > SCALE_POINTS:
        scale = np.sort(sub.choice(scale, SCALE_POINTS, replace=False))
    best = None
    for kx in POSITION_INFLATIONS:  # a few widths of the (x, y, z) block: visibility is nearly flat in position
        root = np.sqrt(np.array([kx, kx, kx, 1.0]))
        fitted = scale_to_indicator(q[scale], shown[scale].astype(float), m, S * root[:, None] * root, PERIODIC, kappas)
        if best is None or fitted[3] < best[0][3]:
            best = (fitted, kx)
    assert best is not None
    (a, S, kappa, err), kx = best
    keep = a > 0
    extra = {"covariance_inflation": kappa, "position_inflation": kx, "indicator_l1_error": err}
    return Fit(a[keep], m[keep], S[keep], dict(info, **extra))


def train_tabletop(cfg: TabletopConfig, *, progress: bool = False) -> LikelihoodTable:
    """Every ring × hypothesis × feature likelihood of ``cfg``, moved to every viewpoint, calibrated over the
    trial region; single-threaded BLAS (4×4 matrices). `UserError` when a hypothesis is never seen."""
    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    sensor = TabletopSensor.from_config(cfg)
    R, H, F = len(cfg.viewpoints.hemisphere.elevations_deg), len(sensor.hypotheses), len(sensor.feature_names)
    V = len(sensor.positions)
    fits: list[tuple[int, int, int, Fit]] = []
    carried = [np.flatnonzero(hyp.incidence.any(axis=0)) for hyp in sensor.hypotheses]
    centre = np.asarray(cfg.viewpoints.hemisphere.center[:2], dtype=float)
    entries: list[dict[str, Any]] = []
    bar = tqdm(
        total=R * sum(map(len, carried)),
        desc="fitting likelihoods",
        unit="mixture",
        file=sys.stderr,
        disable=not progress,
    )
    with threadpool_limits(limits=1), bar:
        for h, feats in enumerate(carried):
            for ring in range(R):
                for f in map(int, feats):
                    fit, n_visible = fit_ring(cfg, sensor, ring, h, f)
                    entry = {
                        "object": cfg.object_names[h],
                        "feature": sensor.feature_names[f],
                        "ring": ring,
                        "visible": n_visible,
                    }
                    if fit is not None:
                        d, fp = sensor.detection_probability[f], sensor.false_positive_probability[f]
                        fits.append((h, ring, f, fit))
                        entry.update(
                            n_components=len(fit.amplitudes),
                            covariance_inflation=fit.info["covariance_inflation"],
                            position_inflation=fit.info["position_inflation"],
                            indicator_l1_error=fit.info["indicator_l1_error"],
                            camera_frame={
                                "log_weights": np.log((d - fp) * fit.amplitudes).tolist(),
                                "means": fit.means.tolist(),
                                "covariances": fit.covariances.tolist(),
                            },
                        )
                    else:
                        entry.update(n_components=0, note="visible at too few training states: P = floor")
                    entries.append(entry)
                    bar.update()
            if not any(fit_h == h for fit_h, *_ in fits):
                raise UserError(
                    f"hypothesis {cfg.object_names[h]}: no feature is visible from any viewpoint often enough to fit "
                    "a likelihood (check camera.aperture_deg, camera.max_range, viewpoints.hemisphere): trials could "
                    "learn nothing of it"
                )
    L = max(len(fit.amplitudes) for *_, fit in fits)  # a wide yaw component spread may exceed max_components
    lw = np.full((H, V, F, L), -np.inf)
    means = np.zeros((H, V, F, L, 4))
    covs = np.broadcast_to(np.eye(4), (H, V, F, L, 4, 4)).copy()
    for h, ring, f, fit in fits:  # each fit moved to the azimuths of its ring
        on_ring, k = np.flatnonzero(sensor.ring == ring), len(fit.amplitudes)
        d, fp = sensor.detection_probability[f], sensor.false_positive_probability[f]
        lw[h, on_ring, f, :k] = np.log((d - fp) * fit.amplitudes)
        means[h, on_ring, f, :k], covs[h, on_ring, f, :k] = to_viewpoint(
            fit.means, fit.covariances, centre, sensor.azimuth[on_ring]
        )
    table = LikelihoodTable(
        tuple(cfg.object_names),
        tuple(sensor.feature_names),
        sensor.false_positive_probability.astype(float),
        lw,
        means,
        covs,
        PERIODIC.copy(),
        {},
    )
    region = cfg.trials.true_pose_region
    lo = np.array([region["x"][0], region["y"][0], region["z"][0], 0.0])
    hi = np.array([region["x"][1], region["y"][1], region["z"][1], TWO_PI])
    n_hold = max(TRIAL_HOLDOUT, int(cfg.likelihood.samples * cfg.likelihood.holdout / V))
    held = [lo + (hi - lo) * np.random.default_rng([cfg.seed, 5, h]).random((n_hold, 4)) for h in range(H)]
    cal = calibrate(table, sensor, held)
    for e in entries:
        h, f = cfg.object_names.index(e["object"]), sensor.feature_names.index(e["feature"])
        on_ring = sensor.ring == e["ring"]
        e["trial_region"] = {
            "mae": cal["mae"][h, on_ring, f].tolist(),
            "coverage_2sigma": cal["coverage"][h, on_ring, f].tolist(),
        }
    fitted = [e for e in entries if e["n_components"]]
    meta = {
        "config_hash": cfg.likelihood_hash(),
        "config_name": cfg.name,
        "seed": cfg.seed,
        "versions": versions(),
        "frame": "camera (per elevation ring, exact in azimuth)",
        "method": "EM (scikit-learn) in the ring's camera frame, BIC, yaw working point, NNLS amplitudes + "
        "covariance inflation fitted to the visibility indicator; moved exactly to every azimuth",
        "dims": cfg.dim_names,
        "viewpoints": sensor.viewpoints.tolist(),
        "camera_positions": sensor.positions.tolist(),
        "fits": len(fitted),
        "likelihoods": entries,
        "worst": {
            "trial_region_mae": max(max(e["trial_region"]["mae"]) for e in fitted),
            "mean_trial_region_mae": float(np.mean([np.mean(e["trial_region"]["mae"]) for e in fitted])),
        },
    }
    meta["warnings"] = [
        f"warning: likelihood {e['object']}/{e['feature']} ring {e['ring']}: mean absolute error "
        f"{max(e['trial_region']['mae']):.3f} of P(detected) over trials.true_pose_region (above {WARN_MAE:g}); try "
        f"likelihood.max_components (now {cfg.likelihood.max_components}) or likelihood.samples (now "
        f"{cfg.likelihood.samples})"
        for e in fitted
        if max(e["trial_region"]["mae"]) > WARN_MAE
    ]
    return replace(table, metadata=meta)


def summary(table: LikelihoodTable) -> str:
    """One row per hypothesis × feature × ring (components, visible share, trial-region MAE), then the totals."""
    rows = [f"{'hypothesis':<18} {'feature':<10} {'ring':>4} {'K':>2} {'trial MAE':>9} {'2σ cov':>7}"]
    for e in table.metadata["likelihoods"]:
        tr = e["trial_region"]
        cov = [c for c in tr["coverage_2sigma"] if c == c]
        cov_text = f"{min(cov):.1%}" if cov else "n/a"
        rows.append(
            f"{e['object']:<18} {e['feature']:<10} {e['ring']:>4} {e['n_components']:>2} "
            f"{max(tr['mae']):>9.3f} {cov_text:>7}"
        )
    m = table.metadata
    rows.append(
        f"{m['fits']} mixtures fitted (rings × hypotheses × features), moved to {table.n_viewpoints} viewpoints; "
        f"in trials.true_pose_region: worst MAE {m['worst']['trial_region_mae']:.3f}, mean MAE "
        f"{m['worst']['mean_trial_region_mae']:.3f}"
    )
    return "\n".join(rows)
