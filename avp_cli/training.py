"""Offline training of the feature likelihoods (paper §VI.A, issue 3 §3).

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
import platform
import sys
import warnings
from pathlib import Path

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as SkGaussianMixture

from avp_cli.config import Config
from avp_cli.likelihood import LikelihoodTable
from avp_cli.mixture import GaussianMixture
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


def to_world_frame(
    means: np.ndarray, covs: np.ndarray, viewpoints: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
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

    For each inflation κ in `KAPPAS`: amplitudes a ≥ 0 by non-negative least squares of the indicator y
    (M,) at
    the sampled pairs X (M, D), then all divided by max(1, peak ĝ) (peak over X and the means) so that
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


def _versions() -> dict[str, str]:
    import scipy
    import sklearn

    import avp_cli

    return {
        "avp_cli": avp_cli.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "scikit-learn": sklearn.__version__,
        "python": platform.python_version(),
    }


def train_likelihoods(cfg: Config, *, progress: bool = False) -> LikelihoodTable:
    """Fit every object × feature likelihood of ``cfg`` (see the module docstring); returns the table with its
    calibration in ``metadata``. Deterministic for a given config and seed.

    BLAS runs single-threaded here: EM works on 3×3 matrices, where a multi-threaded BLAS only spins (5×
    slower
    on a busy 2-core machine) and thread counts could change the last bits of the result.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _train(cfg, progress)


def _train(cfg: Config, progress: bool) -> LikelihoodTable:
    from tqdm import tqdm

    sensor = SyntheticSensor.from_config(cfg)
    vps = sensor.viewpoints
    V, F, C = len(vps), len(sensor.feature_names), len(cfg.objects)
    L, D = cfg.likelihood.max_components, 3
    periodic = cfg.periodic
    d, fp = sensor.detection_probability, sensor.false_positive_probability
    n_fit = math.ceil(cfg.likelihood.samples / V)
    n_hold = math.ceil(cfg.likelihood.samples * cfg.likelihood.holdout / V)
    region = cfg.likelihood.region

    log_w = np.full((C, V, F, L), -np.inf)
    means = np.zeros((C, V, F, L, D))
    covs = np.broadcast_to(np.eye(D), (C, V, F, L, D, D)).copy()
    entries = []
    jobs = [(c, f) for c in range(C) for f in range(F) if sensor.face_features[c][:, f].any()]
    bar = tqdm(
        total=len(jobs), desc="fitting likelihoods", unit="mixture", file=sys.stderr, disable=not progress
    )
    for c in range(C):  # object classes
        states = sample_states(np.random.default_rng([cfg.seed, 1, c]), n_fit, region)
        vis = sensor.visible(c, states)  # (N, V, F)
        cam = to_camera_frame(states, vps).reshape(-1, D)  # (N·V, 3)
        for f in range(F):  # feature types
            if not sensor.face_features[c][:, f].any():
                continue
            bar.set_postfix_str(f"{cfg.objects[c].name}/{sensor.feature_names[f]}")
            shown = vis[:, :, f].reshape(-1)
            seed = int(np.random.default_rng([cfg.seed, 3, c, f]).integers(2**31 - 1))
            if shown.sum() < 10 * D:
                bar.update()
                entries.append(
                    {
                        "object": cfg.objects[c].name,
                        "feature": sensor.feature_names[f],
                        "n_components": 0,
                        "note": "never visible in the region: P = floor",
                    }
                )
                continue
            sub = np.random.default_rng([cfg.seed, 4, c, f])
            fit_idx = np.flatnonzero(shown)
            if len(fit_idx) > EM_POINTS:
                fit_idx = np.sort(sub.choice(fit_idx, EM_POINTS, replace=False))
            w, m, S, info = fit_wrapped_mixture(cam[fit_idx], periodic, L, seed)
            scale_idx = np.arange(len(cam))
            if len(scale_idx) > SCALE_POINTS:
                scale_idx = np.sort(sub.choice(scale_idx, SCALE_POINTS, replace=False))
            a, S, kappa, err = scale_to_indicator(
                cam[scale_idx], shown[scale_idx].astype(float), m, S, periodic,
                tuple(cfg.likelihood.covariance_inflation),
            )
            m, S, w = m[a > 0], S[a > 0], w[a > 0]
            a = a[a > 0]
            k = len(a)
            mw, Sw = to_world_frame(m, S, vps)
            log_w[c, :, f, :k] = np.log((d[f] - fp[f]) * a)
            means[c, :, f, :k], covs[c, :, f, :k] = mw, Sw
            merged = GaussianMixture(a, m, S, periodic=periodic).merged()
            sd = np.sqrt(np.diag(merged.covariances[0]))
            entries.append(
                {
                    "object": cfg.objects[c].name,
                    "feature": sensor.feature_names[f],
                    "n_components": k,
                    "bic": info["bic"],
                    "working_point_deg": float(np.rad2deg(info["working_point"][0])),
                    "scale": float(a.sum()),
                    "covariance_inflation": kappa,
                    "indicator_l1_error": err,
                    "spread": {
                        "x_std_m": float(sd[0]),
                        "y_std_m": float(sd[1]),
                        "theta_std_deg": float(np.rad2deg(sd[2])),
                    },
                }
            )
            bar.update()
    bar.close()

    table = LikelihoodTable(
        objects=tuple(cfg.object_names),
        features=tuple(sensor.feature_names),
        floor=fp.astype(float),
        log_weights=log_w,
        means=means,
        covariances=covs,
        periodic=periodic,
        metadata={},
    )
    cal = calibrate(table, sensor, cfg, n_hold)
    for e in entries:
        c, f = cfg.object_names.index(e["object"]), sensor.feature_names.index(e["feature"])
        e["calibration"] = {
            "mae": cal["mae"][c, :, f].tolist(),
            "coverage_2sigma": cal["coverage"][c, :, f].tolist(),
        }
    fitted = [e for e in entries if e["n_components"]]
    metadata = {
        "config_hash": cfg.likelihood_hash(),
        "config_name": cfg.name,
        "seed": cfg.seed,
        "versions": _versions(),
        "method": "EM (scikit-learn) in the camera frame pooled over viewpoints, BIC, working point, "
        "NNLS amplitudes + covariance inflation fitted to the visibility indicator, peak <= 1",
        "dims": cfg.dim_names,
        "viewpoints": vps.tolist(),
        "likelihoods": entries,
        "worst": {
            "mae": max((max(e["calibration"]["mae"]) for e in fitted), default=0.0),
            "coverage_2sigma": min((min(e["calibration"]["coverage_2sigma"]) for e in fitted), default=1.0),
        },
    }
    return LikelihoodTable(
        objects=table.objects,
        features=table.features,
        floor=table.floor,
        log_weights=log_w,
        means=means,
        covariances=covs,
        periodic=periodic,
        metadata=metadata,
    )


def calibrate(
    table: LikelihoodTable, sensor: SyntheticSensor, cfg: Config, n_states: int
) -> dict[str, np.ndarray]:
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
        f"{'object':<12} {'feature':<10} {'K':>2} {'σx m':>6} {'σy m':>6} {'σθ °':>6} "
        f"{'MAE max':>8} {'2σ cov min':>10}"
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


def plot_likelihoods(table: LikelihoodTable, cfg: Config, out_dir: str | Path) -> list[Path]:
    """One PNG per object × feature like the paper's Figure 3: the 2σ ellipses of every component of every
    viewpoint's likelihood in the x–y plane over the viewpoint ring, and their angular extent (μθ ± 2σθ)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Rectangle

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    vps = np.asarray(table.metadata["viewpoints"])
    V = len(vps)
    colours = plt.get_cmap("tab10")(np.arange(V) % 10)
    paths = []
    (x0, x1), (y0, y1) = cfg.likelihood.region["x"], cfg.likelihood.region["y"]
    for c, obj in enumerate(table.objects):
        for f, feat in enumerate(table.features):
            if not np.isfinite(table.log_weights[c, :, f]).any():
                continue
            fig = plt.figure(figsize=(11, 5.2))
            ax = fig.add_subplot(1, 2, 1)
            pax = fig.add_subplot(1, 2, 2, projection="polar")
            ax.add_patch(
                Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls=":", color="grey", label="region")
            )
            for v in range(V):
                mix = table.mixture(c, v, f)
                merged = mix.merged()
                parts = [(mix, 0.35, 0.8, "--")] if v == 0 else []
                for gm, a, lw, ls in [*parts, (merged, 1.0, 1.8, "-")]:
                    for m, S in zip(gm.means, gm.covariances, strict=True):
                        ev, evec = np.linalg.eigh(S[:2, :2])
                        ang = np.degrees(np.arctan2(evec[1, 1], evec[0, 1]))
                        ax.add_patch(
                            Ellipse(
                                m[:2],
                                4 * np.sqrt(ev[1]),
                                4 * np.sqrt(ev[0]),
                                angle=ang,
                                fill=False,
                                color=colours[v],
                                alpha=a,
                                lw=lw,
                                ls=ls,
                            )
                        )
                        sd = 2 * np.sqrt(S[2, 2])
                        arc = np.linspace(m[2] - min(sd, np.pi), m[2] + min(sd, np.pi), 90)
                        pax.plot(
                            arc,
                            np.full_like(arc, v + 1.0 - (0.3 if ls == "--" else 0.0)),
                            color=colours[v],
                            alpha=a,
                            lw=lw * 1.6,
                            ls=ls,
                        )
                hx, hy = np.cos(vps[v, 2]), np.sin(vps[v, 2])
                ax.annotate(
                    "",
                    xy=(vps[v, 0] + 0.4 * hx, vps[v, 1] + 0.4 * hy),
                    xytext=(vps[v, 0], vps[v, 1]),
                    arrowprops={"arrowstyle": "->", "color": colours[v]},
                )
                ax.text(
                    vps[v, 0] * 1.12, vps[v, 1] * 1.12, str(v), color=colours[v], ha="center", va="center"
                )
            r = cfg.viewpoints.ring.radius + 2.5
            ax.set(xlim=(-r, r), ylim=(-r, r), aspect="equal", xlabel="x (m)", ylabel="y (m)")
            ax.set_title("2σ ellipse per viewpoint (merged; dashed: components of viewpoint 0)", fontsize=9)
            pax.set_title("angular extent μθ ± 2σθ per viewpoint (radius: viewpoint index + 1)", fontsize=9)
            pax.set_rticks(np.arange(1, V + 1))
            pax.tick_params(labelsize=7)
            fig.suptitle(f"{obj}: likelihood P({feat} detected | q, viewpoint)")
            fig.tight_layout()
            path = out_dir / f"{obj}_{feat}.png"
            fig.savefig(path, dpi=90)
            plt.close(fig)
            paths.append(path)
    return paths
