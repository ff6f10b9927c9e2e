"""Offline training of the feature likelihoods (paper §VI.A).

For every object c and feature f:

1. Sample ``ceil(samples / V)`` states uniformly in ``likelihood.region`` × [0, 2π) with
   ``default_rng([seed, 1, c])`` and express each in the camera frame of every viewpoint (camera at the
   origin looking along +x): ``samples`` (state, viewpoint) pairs. The sensor geometry is invariant under
   rigid motion, so the likelihood of viewpoint v is the camera-frame likelihood moved rigidly to viewpoint
   v; pooling the viewpoints averages the clipping by the (square) region over the ring.
2. Keep the pairs from which f is visible; choose a working point for the angle — the centre of the emptiest
   5° bin of the visible angles — so that the cut 0/2π lies where there is no data; fit
   `sklearn.mixture.GaussianMixture` with 1..``max_components`` full-covariance components and keep the
   lowest BIC; rotate the means back and wrap them to [0, 2π).
3. Scale ("raise the weights", paper §VI.A): ĝ(q) = Σ_l a_l N(q; μ_l, κΣ_l) with amplitudes a ≥ 0 from a
   non-negative least-squares fit of the visibility indicator at the sampled pairs, capped so that max ĝ ≤
   1, and the covariance inflation κ among ``likelihood.covariance_inflation`` (default [1] = the paper's EM
   covariances; angular std capped at 2 rad) with the smallest mean |ĝ − 1[visible]| (EM fits a *density*
   to a uniform block, which is narrower and peakier than the block's indicator; a single global scale
   would push P above 1 at the peak; wider κ fit the plateau better but carry less information). Then P(f | q, v) =
   fp + (d − fp)·ĝ(q): log-weights log((d − fp)·a_l); components whose amplitude is 0 are dropped. See
   `scale_to_indicator`.
4. Calibration on held-out states (``default_rng([seed, 2, c])``, ``holdout`` × samples pairs): per
   likelihood the mean absolute error |P_model − P_true| with P_true = d or fp from the geometry, and the
   share of visible held-out pairs within Mahalanobis distance 2 of the nearest component (the paper's
   Figure 3 reports 97 %).
"""

from __future__ import annotations

import math
import sys
import warnings
from dataclasses import dataclass, replace

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as SkGaussianMixture

from avp_cli.config import Config
from avp_cli.errors import UserError
from avp_cli.likelihood import LikelihoodTable
from avp_cli.mixture import GaussianMixture
from avp_cli.provenance import versions
from avp_cli.sensors.synthetic import SyntheticSensor

TWO_PI = 2.0 * np.pi
_BINS = 72  # working-point histogram: 5° bins
EM_POINTS = 10_000  # visible pairs given to EM (a deterministic subsample when more are visible)
SCALE_POINTS = 10_000  # sampled pairs used to fit the amplitudes to the visibility indicator
KAPPAS = (1.0,)  # covariance inflations tried by `scale_to_indicator` (config: likelihood.covariance_inflation)
MAX_ANGULAR_STD = 2.0  # rad: inflation stops here (GaussianMixture.product is exact to ~1e-3 up to ~2 rad)


def sample_states(rng: np.random.Generator, n: int, region: dict[str, tuple[float, float]]) -> np.ndarray:
    """(n, 3) states [x, y, θ] uniform in region['x'] × region['y'] × [0, 2π)."""
    lo = np.array([region["x"][0], region["y"][0], 0.0])
    hi = np.array([region["x"][1], region["y"][1], TWO_PI])
    return lo + (hi - lo) * rng.random((n, 3))


def to_camera_frame(states: np.ndarray, viewpoints: np.ndarray) -> np.ndarray:
    """(N, V, 3) states (N, 3) in the frame of each camera pose (V, 3): p' = R(−h)(p − c), θ' = θ − h
    (wrapped).
    """
    d = states[:, None, :2] - viewpoints[None, :, :2]
    ch, sh = np.cos(viewpoints[:, 2]), np.sin(viewpoints[:, 2])
    x = ch * d[..., 0] + sh * d[..., 1]
    y = -sh * d[..., 0] + ch * d[..., 1]
    t = np.mod(states[:, None, 2] - viewpoints[None, :, 2], TWO_PI)
    return np.stack([x, y, t], axis=-1)


def to_world_frame(means: np.ndarray, covs: np.ndarray, viewpoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame components (L, 3), (L, 3, 3) moved to each viewpoint: (V, L, 3), (V, L, 3, 3)."""
    ch, sh = np.cos(viewpoints[:, 2]), np.sin(viewpoints[:, 2])
    T = np.zeros((len(viewpoints), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1], T[:, 2, 2] = ch, -sh, sh, ch, 1.0
    m = np.einsum("vij,lj->vli", T, means)
    m[..., :2] += viewpoints[:, None, :2]
    m[..., 2] = np.mod(m[..., 2] + viewpoints[:, None, 2], TWO_PI)
    c = np.einsum("vij,ljk,vmk->vlim", T, covs, T)
    return m, 0.5 * (c + np.swapaxes(c, -1, -2))


def working_point(angles: np.ndarray) -> float:
    """The centre (rad) of the emptiest 5° bin of ``angles`` (rad); ties go to the middle of the longest
    run.
    """
    counts = np.bincount((np.mod(angles, TWO_PI) / TWO_PI * _BINS).astype(int) % _BINS, minlength=_BINS)
    empty = counts == counts.min()
    # longest circular run of minimal bins: run length ending at each bin over two laps
    run = np.zeros(2 * _BINS, dtype=int)
    e2 = np.concatenate([empty, empty])
    for i in range(2 * _BINS):  # 144 histogram bins, not states
        run[i] = run[i - 1] + 1 if e2[i] and i else int(e2[i])
    end = int(np.argmax(np.minimum(run, _BINS)))
    length = min(run[end], _BINS)
    centre_bin = end - (length - 1) / 2.0
    return float(np.mod((centre_bin + 0.5) / _BINS * TWO_PI, TWO_PI))


def fit_wrapped_mixture(
    X: np.ndarray, periodic: np.ndarray, max_components: int, random_state: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """EM fit of points X (M, D) with BIC over 1..max_components; periodic dims by a working point.

    Returns normalized weights (K,), means (K, D) (periodic dims in [0, 2π)), covariances (K, D, D) and info
    (chosen K, BIC per K, working points in rad).
    """
    idx = np.flatnonzero(periodic)
    wp = np.array([working_point(X[:, i]) for i in idx])  # one per angular dim
    Y = X.copy()
    Y[:, idx] = np.mod(X[:, idx] - wp, TWO_PI)  # the cut now lies at the working point
    best, bics = None, []
    for k in range(1, max_components + 1):  # BIC over model sizes (≤ max_components fits)
        gm = SkGaussianMixture(
            k,
            covariance_type="full",
            random_state=random_state,
            reg_covar=1e-6,
            max_iter=200,
            tol=1e-4,
            init_params="k-means++",
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gm.fit(Y)
        bics.append(float(gm.bic(Y)))
        if best is None or bics[-1] < bics[best[0] - 1]:
            best = (k, gm)
    k, gm = best
    means = gm.means_.copy()
    means[:, idx] = np.mod(means[:, idx] + wp, TWO_PI)
    covs = 0.5 * (gm.covariances_ + np.swapaxes(gm.covariances_, 1, 2))
    return gm.weights_.copy(), means, covs, {"n_components": k, "bic": bics, "working_point": wp.tolist()}


def scale_to_indicator(
    X: np.ndarray,
    y: np.ndarray,
    means: np.ndarray,
    covs: np.ndarray,
    periodic: np.ndarray,
    kappas: tuple[float, ...] = KAPPAS,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Turn a fitted density into ĝ(q) = Σ_l a_l N(q; μ_l, κΣ_l) ≈ 1[visible] with 0 ≤ ĝ ≤ 1.

    For each inflation κ in ``kappas`` (default `KAPPAS`): amplitudes a ≥ 0 by non-negative least squares of
    the indicator y (M,) at the sampled pairs X (M, D), then all divided by max(1, peak ĝ) (peak over X and
    the means) so that
    P = fp + (d − fp)·ĝ stays a probability; keep the κ with the smallest mean |ĝ − y| (which is the MAE of P
    divided by d − fp). Returns a (L,), the inflated covariances (L, D, D), κ and that error.
    """
    from scipy.optimize import nnls

    pts = np.concatenate([X, means])
    idx = np.flatnonzero(periodic)
    ang_var = covs[:, idx, idx].max(axis=1) if len(idx) else np.zeros(len(covs))  # (L,)
    best = None
    for kappa in kappas:  # a handful of candidate widths
        # never inflate an angular std beyond MAX_ANGULAR_STD (wrapped products stay exact, see arrays.py)
        k_l = np.maximum(1.0, np.minimum(kappa, MAX_ANGULAR_STD**2 / np.maximum(ang_var, 1e-300)))
        wide = k_l[:, None, None] * covs
        A = np.exp(GaussianMixture(np.ones(len(means)), means, wide, periodic).component_logpdf(pts))  # (M+L, L)
        a = nnls(A[: len(X)], y)[0]
        a = a / max(1.0, float((A @ a).max()))
        err = float(np.abs(A[: len(X)] @ a - y).mean())
        if best is None or err < best[3]:
            best = (a, wide, kappa, err)
    return best


def train_likelihoods(cfg: Config, *, progress: bool = False) -> LikelihoodTable:
    """Fit every object × feature likelihood of ``cfg`` (see the module docstring); returns the table with its
    calibration in ``metadata``. Deterministic for a given config and seed. Raises `UserError` (before any
    file is written) when some object is never seen from any viewpoint: nothing could be learnt about it.

    BLAS runs single-threaded here: EM works on 3×3 matrices, where a multi-threaded BLAS only spins (5×
    slower on a busy 2-core machine) and thread counts could change the last bits of the result.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _train(cfg, progress)


@dataclass(frozen=True)
class _Fit:
    """One object × feature likelihood in the camera frame, scaled: ĝ(q) = Σ_l amplitudes[l] N(q; means[l],
    covariances[l]); ``info`` is what EM and the scaling report (BIC, working point, κ, indicator error)."""

    amplitudes: np.ndarray  # (k,) > 0
    means: np.ndarray  # (k, D)
    covariances: np.ndarray  # (k, D, D), inflated by κ
    info: dict


def _train(cfg: Config, progress: bool) -> LikelihoodTable:
    """Sample, fit and place every object × feature likelihood (steps 1–3), then calibrate (step 4)."""
    from tqdm import tqdm

    sensor = SyntheticSensor.from_config(cfg)
    table = _empty_table(cfg, sensor)
    carried = [np.flatnonzero(incidence.any(axis=0)) for incidence in sensor.face_features]  # per object
    bar = tqdm(
        total=sum(map(len, carried)), desc="fitting likelihoods", unit="mixture", file=sys.stderr, disable=not progress
    )
    entries: list[dict] = []
    with bar:
        for c, features in enumerate(carried):  # object classes
            cam, visible = _camera_frame_samples(cfg, sensor, c)
            for f in map(int, features):  # the feature types object c carries
                bar.set_postfix_str(f"{cfg.objects[c].name}/{sensor.feature_names[f]}")
                fit = _fit_feature(cfg, c, f, cam, visible[:, :, f].reshape(-1))
                if fit is not None:
                    _place(table, c, f, fit, sensor)
                entries.append(_entry(cfg, sensor, c, f, fit))
                bar.update()
            _refuse_unseen(cfg, c, entries)
    n_hold = math.ceil(cfg.likelihood.samples * cfg.likelihood.holdout / len(sensor.viewpoints))
    cal = calibrate(table, sensor, cfg, n_hold)
    return replace(table, metadata=_metadata(cfg, sensor, entries, cal))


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


def _camera_frame_samples(cfg: Config, sensor: SyntheticSensor, c: int) -> tuple[np.ndarray, np.ndarray]:
    """Step 1 for object c: (camera-frame pairs (N·V, D), visibility (N, V, F)) of ceil(samples / V) states
    drawn with ``default_rng([seed, 1, c])``."""
    n_fit = math.ceil(cfg.likelihood.samples / len(sensor.viewpoints))
    states = sample_states(np.random.default_rng([cfg.seed, 1, c]), n_fit, cfg.likelihood.region)
    cam = to_camera_frame(states, sensor.viewpoints).reshape(-1, cfg.periodic.size)
    return cam, sensor.visible(c, states)


def _fit_feature(cfg: Config, c: int, f: int, cam: np.ndarray, shown: np.ndarray) -> _Fit | None:
    """Steps 2–3 for object c, feature f from the camera-frame pairs ``cam`` (M, D) and their visibility
    ``shown`` (M,): EM on (a subsample of) the visible pairs, then the amplitudes and κ fitted to the
    indicator on (a subsample of) all pairs; components of amplitude 0 dropped. None when f is visible at
    fewer than 10·D pairs (the likelihood stays at its floor)."""
    periodic = cfg.periodic
    seed = int(np.random.default_rng([cfg.seed, 3, c, f]).integers(2**31 - 1))
    if shown.sum() < 10 * periodic.size:
        return None
    sub = np.random.default_rng([cfg.seed, 4, c, f])  # the EM subsample first, then the scaling subsample
    fit_idx = np.flatnonzero(shown)
    if len(fit_idx) > EM_POINTS:
        fit_idx = np.sort(sub.choice(fit_idx, EM_POINTS, replace=False))
    _, m, S, info = fit_wrapped_mixture(cam[fit_idx], periodic, cfg.likelihood.max_components, seed)
    scale_idx = np.arange(len(cam))
    if len(scale_idx) > SCALE_POINTS:
        scale_idx = np.sort(sub.choice(scale_idx, SCALE_POINTS, replace=False))
    a, S, kappa, err = scale_to_indicator(
        cam[scale_idx], shown[scale_idx].astype(float), m, S, periodic, tuple(cfg.likelihood.covariance_inflation)
    )
    keep = a > 0
    return _Fit(a[keep], m[keep], S[keep], dict(info, covariance_inflation=kappa, indicator_l1_error=err))


def _place(table: LikelihoodTable, c: int, f: int, fit: _Fit, sensor: SyntheticSensor) -> None:
    """Write one fit, moved to every viewpoint, into the table's arrays: log-weights log((d − fp)·a_l)."""
    k = len(fit.amplitudes)
    d, fp = sensor.detection_probability[f], sensor.false_positive_probability[f]
    table.log_weights[c, :, f, :k] = np.log((d - fp) * fit.amplitudes)
    table.means[c, :, f, :k], table.covariances[c, :, f, :k] = to_world_frame(
        fit.means, fit.covariances, sensor.viewpoints
    )


def _entry(cfg: Config, sensor: SyntheticSensor, c: int, f: int, fit: _Fit | None) -> dict:
    """The metadata entry of one likelihood: components, BIC, working point, scale, κ, indicator error and
    the spread (std of the moment-matched single Gaussian, eq. 9, of the camera-frame mixture)."""
    entry = {"object": cfg.objects[c].name, "feature": sensor.feature_names[f]}
    if fit is None:
        return dict(entry, n_components=0, note="never visible in the region: P = floor")
    merged = GaussianMixture(fit.amplitudes, fit.means, fit.covariances, periodic=cfg.periodic).merged()
    sd = np.sqrt(np.diag(merged.covariances[0]))
    return dict(
        entry,
        n_components=len(fit.amplitudes),
        bic=fit.info["bic"],
        working_point_deg=float(np.rad2deg(fit.info["working_point"][0])),
        scale=float(fit.amplitudes.sum()),
        covariance_inflation=fit.info["covariance_inflation"],
        indicator_l1_error=fit.info["indicator_l1_error"],
        spread={"x_std_m": float(sd[0]), "y_std_m": float(sd[1]), "theta_std_deg": float(np.rad2deg(sd[2]))},
    )


def _refuse_unseen(cfg: Config, c: int, entries: list[dict]) -> None:
    """`UserError` when no feature of object c was fitted: it is never seen, nothing could be learnt."""
    name = cfg.objects[c].name
    if any(e["n_components"] for e in entries if e["object"] == name):
        return
    cam = cfg.camera
    raise UserError(
        f"objects[{c}]: no feature of object '{name}' is visible from any viewpoint often enough to fit a "
        f"likelihood (placed in likelihood.region, with camera.max_range {cam.max_range:g} m, aperture_deg "
        f"{cam.aperture_deg:g}, max_incidence_deg {cam.max_incidence_deg:g}): trials could learn nothing of it"
    )


def _metadata(cfg: Config, sensor: SyntheticSensor, entries: list[dict], cal: dict[str, np.ndarray]) -> dict:
    """The file's metadata: config hash and provenance, the per-likelihood entries with their held-out
    calibration over the viewpoints, and the worst calibration over the fitted likelihoods."""
    for e in entries:
        c, f = cfg.object_names.index(e["object"]), sensor.feature_names.index(e["feature"])
        e["calibration"] = {
            "mae": cal["mae"][c, :, f].tolist(),
            "coverage_2sigma": cal["coverage"][c, :, f].tolist(),
        }
    fitted = [e for e in entries if e["n_components"]]
    return {
        "config_hash": cfg.likelihood_hash(),
        "config_name": cfg.name,
        "seed": cfg.seed,
        "versions": versions(),
        "method": "EM (scikit-learn) in the camera frame pooled over viewpoints, BIC, working point, "
        "NNLS amplitudes + covariance inflation fitted to the visibility indicator, peak <= 1",
        "dims": cfg.dim_names,
        "viewpoints": sensor.viewpoints.tolist(),
        "likelihoods": entries,
        "worst": {
            "mae": max(max(e["calibration"]["mae"]) for e in fitted),
            "coverage_2sigma": min(min(e["calibration"]["coverage_2sigma"]) for e in fitted),
        },
    }


def calibrate(table: LikelihoodTable, sensor: SyntheticSensor, cfg: Config, n_states: int) -> dict[str, np.ndarray]:
    """Held-out calibration: ``mae`` (C, V, F) mean |P_model − P_true| and ``coverage`` (C, V, F) share of
    visible held-out pairs within Mahalanobis 2 of the nearest component (NaN when nothing is visible)."""
    C, V, F, _ = table.log_weights.shape
    mae, cov = np.zeros((C, V, F)), np.full((C, V, F), np.nan)
    for c in range(C):
        states = sample_states(np.random.default_rng([cfg.seed, 2, c]), n_states, cfg.likelihood.region)
        vis = sensor.visible(c, states)
        truth = np.where(vis, sensor.detection_probability, sensor.false_positive_probability)
        mae[c] = np.abs(table.probabilities(c, states) - truth).mean(axis=0)
        for v in range(V):  # likelihoods: viewpoints × features
            for f in range(F):
                keep = np.isfinite(table.log_weights[c, v, f])
                if keep.any() and vis[:, v, f].any():
                    dist = table.mixture(c, v, f).mahalanobis(states[vis[:, v, f]]).min(axis=1)
                    cov[c, v, f] = float((dist <= 2.0).mean())
    return {"mae": mae, "coverage": cov}


def summary(table: LikelihoodTable) -> str:
    """A plain-text table: one row per object × feature (components, spread, worst calibration over
    viewpoints).
    """
    rows = [
        f"{'object':<12} {'feature':<10} {'K':>2} {'σx m':>6} {'σy m':>6} {'σθ °':>6} {'MAE max':>8} {'2σ cov min':>10}"
    ]
    for e in table.metadata["likelihoods"]:
        if not e["n_components"]:
            rows.append(f"{e['object']:<12} {e['feature']:<10} {0:>2}  (never visible: P = floor)")
            continue
        s, cal = e["spread"], e["calibration"]
        rows.append(
            f"{e['object']:<12} {e['feature']:<10} {e['n_components']:>2} {s['x_std_m']:>6.2f} "
            f"{s['y_std_m']:>6.2f} {s['theta_std_deg']:>6.1f} {max(cal['mae']):>8.3f} "
            f"{min(cal['coverage_2sigma']):>10.1%}"
        )
    n = sum(1 for e in table.metadata["likelihoods"] if e["n_components"]) * table.n_viewpoints
    w = table.metadata["worst"]
    rows.append(
        f"{n} likelihoods fitted ({table.n_viewpoints} viewpoints); worst MAE {w['mae']:.3f}, "
        f"worst 2σ coverage {w['coverage_2sigma']:.1%}"
    )
    return "\n".join(rows)
