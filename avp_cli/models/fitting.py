"""Fitting one scaled mixture to the visibility of a feature: EM (scikit-learn) with BIC over the number of
components, then amplitudes and a covariance inflation fitted to the visibility indicator (paper §VI.A).

Two fits, one per ``likelihood.frame`` (see `avp_cli.sensors.synthetic.training` for the sampling):

* `fit_viewpoint_feature` — the paper's: a full (x', y', θ') EM fit of the camera-frame poses from which
  the feature is visible.
* `fit_camera_feature` — factored by the sensor's geometry. The feature's visibility is (nearly) the
  product of "the object is in view" (a function of the position (x', y') alone: range and cone) and "a
  face carrying f faces the camera" (a function of the *aspect* α = θ' − atan2(y', x') alone, up to the face
  offsets). EM fits the aspects of the visible poses (1-D, wrapped, BIC over 1..K components) and one
  Gaussian N(μ, Σ) their positions; component k is N(xy; μ, κ_xy Σ) · N(α; μα_k, κ σα_k²) with the bearing
  linearized at μ — atan2(y', x') ≈ β₀ + g·(xy − μ), g = (−μ_y, μ_x)/|μ|² — which is *exactly* a Gaussian
  in (x', y', θ') (a shear of unit determinant): its angular mean is μα_k + β₀ and θ' is correlated with the
  position as the bearing is. The joint fit spends its components on the position's spread instead (its
  lobes tile x–y); the factored one spends them on the aspect windows, where the information is.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as SkGaussianMixture

from avp_cli.core.arrays import LOG_2PI
from avp_cli.core.mixture import GaussianMixture

TWO_PI = 2.0 * np.pi
_BINS = 72  # working-point histogram: 5° bins
EM_POINTS = 10_000  # visible pairs given to the joint EM (a deterministic subsample when more are visible)
ASPECT_EM_POINTS = 4_000  # visible pairs given to the 1-D aspect EM of the camera frame
ASPECT_EM_TOL = 1e-3  # its convergence threshold: 4× fewer iterations than 1e-4 at the same fidelity
SCALE_POINTS = 10_000  # sampled pairs used to fit the amplitudes to the visibility indicator
KAPPAS = (1.0,)  # covariance inflations tried by `scale_to_indicator` (config: likelihood.covariance_inflation)
XY_INFLATIONS = (1.0, 2.0, 4.0)  # camera frame: inflations of the position factor tried with every κ
MAX_ANGULAR_STD = 2.0  # rad: inflation stops here (GaussianMixture.product is exact to ~1e-3 up to ~2 rad)


@dataclass(frozen=True)
class Fit:
    """One object × feature likelihood in the camera frame, scaled: ĝ(q') = Σ_l amplitudes[l] N(q'; means[l],
    covariances[l]); ``info`` is what EM and the scaling report (BIC, working point, κ, indicator error)."""

    amplitudes: np.ndarray  # (k,) > 0
    means: np.ndarray  # (k, D)
    covariances: np.ndarray  # (k, D, D), inflated by κ
    info: dict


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
    X: np.ndarray, periodic: np.ndarray, max_components: int, random_state: int, tol: float = 1e-4
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """EM fit of points X (M, D) with BIC over 1..max_components; periodic dims by a working point; ``tol``
    is scikit-learn's convergence threshold (change of the mean log-likelihood per point).

    Returns normalized weights (K,), means (K, D) (periodic dims in [0, 2π)), covariances (K, D, D) and info
    (chosen K, BIC per K, working points in rad).
    """
    idx = np.flatnonzero(periodic)
    wp = np.array([working_point(X[:, i]) for i in idx])  # one per angular dim
    Y = X.copy()
    Y[:, idx] = np.mod(X[:, idx] - wp, TWO_PI)  # the cut now lies at the working point
    best: tuple[int, SkGaussianMixture] | None = None
    bics: list[float] = []
    for k in range(1, max_components + 1):  # BIC over model sizes (≤ max_components fits)
        gm = SkGaussianMixture(
            k,
            covariance_type="full",
            random_state=random_state,
            reg_covar=1e-6,
            max_iter=200,
            tol=tol,
            init_params="k-means++",
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            gm.fit(Y)
        bics.append(float(gm.bic(Y)))
        if best is None or bics[-1] < bics[best[0] - 1]:
            best = (k, gm)
    assert best is not None  # max_components ≥ 1 fits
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
    pts = np.concatenate([X, means])
    idx = np.flatnonzero(periodic)
    ang_var = covs[:, idx, idx].max(axis=1) if len(idx) else np.zeros(len(covs))  # (L,)
    best: tuple[np.ndarray, np.ndarray, float, float] | None = None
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
    assert best is not None  # kappas is not empty
    return best


def fit_viewpoint_feature(
    cam: np.ndarray,
    shown: np.ndarray,
    periodic: np.ndarray,
    max_components: int,
    kappas,
    seed: int,
    sub: np.random.Generator,
) -> Fit | None:
    """The paper's fit from camera-frame pairs ``cam`` (M, D) and their visibility ``shown`` (M,): EM
    (seeded by ``seed``) on (a subsample of) the visible pairs, then the amplitudes and κ among ``kappas``
    fitted to the indicator on (a subsample of) all pairs; ``sub`` draws the EM subsample first, then the
    scaling subsample; components of amplitude 0 dropped. None when f is visible at fewer than 10·D pairs
    (the likelihood stays at its floor)."""
    if shown.sum() < 10 * periodic.size:
        return None
    fit_idx = np.flatnonzero(shown)
    if len(fit_idx) > EM_POINTS:
        fit_idx = np.sort(sub.choice(fit_idx, EM_POINTS, replace=False))
    _, m, S, info = fit_wrapped_mixture(cam[fit_idx], periodic, max_components, seed)
    scale_idx = np.arange(len(cam))
    if len(scale_idx) > SCALE_POINTS:
        scale_idx = np.sort(sub.choice(scale_idx, SCALE_POINTS, replace=False))
    a, S, kappa, err = scale_to_indicator(cam[scale_idx], shown[scale_idx].astype(float), m, S, periodic, tuple(kappas))
    keep = a > 0
    return Fit(a[keep], m[keep], S[keep], dict(info, covariance_inflation=kappa, indicator_l1_error=err))


def l1_amplitudes(A: np.ndarray, y: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float]:
    """Amplitudes a ≥ 0 minimizing the mean |A[:M] a − y| subject to A a ≤ 1 at every row of A (M + k, k)
    — the sampled points, then the component means — and that error; ``start`` (a feasible solution, e.g.
    the NNLS one scaled to peak ≤ 1) is kept when the linear program fails.

    With 0 ≤ ĝ ≤ 1 and y ∈ {0, 1}, |ĝ − y| = y + (1 − 2y)ĝ is linear in a: a linear program (HiGHS) finds the
    exact L1 optimum, which keeps the plateaus at 1 where least squares would lower them to pay for the
    edges. This is the indicator error the calibration reports (times d − fp).
    """
    from scipy.optimize import linprog

    M = len(y)
    cost = ((1.0 - 2.0 * y)[:, None] * A[:M]).sum(axis=0) / M
    res = linprog(cost, A_ub=A, b_ub=np.ones(len(A)), bounds=(0, None), method="highs")
    a = np.maximum(res.x, 0.0) if res.status == 0 else start
    a = a / max(1.0, float((A @ a).max()))
    return a, float(np.abs(A[:M] @ a - y).mean())


def aspect(rel: np.ndarray) -> np.ndarray:
    """(M,) aspect angle α = θ' − atan2(y', x') in [0, 2π) of camera-frame poses (M, 3): the object's heading
    relative to the line of sight."""
    return np.mod(rel[:, 2] - np.arctan2(rel[:, 1], rel[:, 0]), TWO_PI)


def aspect_components(
    mu: np.ndarray, cov_xy: np.ndarray, mean_aspect: np.ndarray, var_aspect: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The (x', y', θ') Gaussians (k, 3), (k, 3, 3) of N(xy; mu (2,), cov_xy (2, 2)) · N(α; mean_aspect (k,),
    var_aspect (k,)) with the bearing linearized at mu (see the module docstring); angular means in [0, 2π).

    The conditional variance of θ' given the position is var_aspect; its marginal adds g cov_xy gᵀ.
    """
    g = np.array([-mu[1], mu[0]]) / (mu @ mu)
    k = len(mean_aspect)
    means = np.empty((k, 3))
    means[:, :2] = mu
    means[:, 2] = np.mod(mean_aspect + np.arctan2(mu[1], mu[0]), TWO_PI)
    cg = cov_xy @ g
    covs = np.empty((k, 3, 3))
    covs[:, :2, :2] = cov_xy
    covs[:, :2, 2] = covs[:, 2, :2] = cg
    covs[:, 2, 2] = var_aspect + g @ cg
    return means, covs


def aspect_densities(X: np.ndarray, mu, cov_xy, mean_aspect, var_aspect) -> np.ndarray:
    """(M, k) pdf of the `aspect_components` at camera-frame points X (M, 3), factored: N(xy) times the
    wrapped conditional N(θ' − β₀ − g·(xy − mu); μα_k, σ_k²) (3 nearest 2π-copies; exact to < 1e-9 for
    σ_k ≤ `MAX_ANGULAR_STD`)."""
    inv = np.linalg.inv(cov_xy)
    d = X[:, :2] - mu
    log_xy = -0.5 * np.einsum("mi,ij,mj->m", d, inv, d) - 0.5 * (2 * LOG_2PI + np.log(np.linalg.det(cov_xy)))
    g = np.array([-mu[1], mu[0]]) / (mu @ mu)
    r = X[:, 2] - np.arctan2(mu[1], mu[0]) - d @ g  # (M,) the aspect, linearized
    r = np.mod(r[:, None] - mean_aspect[None, :] + np.pi, TWO_PI) - np.pi  # (M, k) in [−π, π)
    dens = sum(np.exp(-0.5 * (r + s) ** 2 / var_aspect) for s in (-TWO_PI, 0.0, TWO_PI))
    return np.exp(log_xy)[:, None] * dens / np.sqrt(TWO_PI * var_aspect)


def fit_camera_feature(
    rel: np.ndarray, shown: np.ndarray, max_components: int, kappas, seed: int, sub: np.random.Generator
) -> Fit | None:
    """The factored camera-frame fit (module docstring) from camera-frame poses ``rel`` (M, 3) and their
    visibility ``shown`` (M,).

    EM (seeded by ``seed``) on the aspects of (a subsample of) the visible poses; the position factor the
    mean and covariance of their (x', y'); then for every κ in ``kappas`` (aspect variances, capped so
    that the angular std stays ≤ `MAX_ANGULAR_STD`) × κ_xy in `XY_INFLATIONS` (position covariance):
    amplitudes ≥ 0 by NNLS of the indicator on (a subsample of) all poses, divided by max(1, peak); the
    pair with the smallest mean |ĝ − 1[visible]| is kept and its amplitudes refined to the L1 optimum
    (`l1_amplitudes`). ``sub`` draws the subsamples. None when f is visible at fewer than 30 poses.
    """
    if shown.sum() < 30:
        return None
    fit_idx = np.flatnonzero(shown)
    if len(fit_idx) > ASPECT_EM_POINTS:
        fit_idx = np.sort(sub.choice(fit_idx, ASPECT_EM_POINTS, replace=False))
    seen = rel[fit_idx]
    _, m_a, v_a, info = fit_wrapped_mixture(
        aspect(seen)[:, None], np.array([True]), max_components, seed, tol=ASPECT_EM_TOL
    )
    m_a, v_a = m_a[:, 0], v_a[:, 0, 0]
    mu = seen[:, :2].mean(axis=0)
    cov_xy = np.cov(seen[:, :2].T) + 1e-9 * np.eye(2)
    scale_idx = np.arange(len(rel))
    if len(scale_idx) > SCALE_POINTS:
        scale_idx = np.sort(sub.choice(scale_idx, SCALE_POINTS, replace=False))
    X, y = rel[scale_idx], shown[scale_idx].astype(float)
    g = np.array([-mu[1], mu[0]]) / (mu @ mu)
    best: tuple[float, np.ndarray, np.ndarray, np.ndarray, float, float] | None = None
    for kx in XY_INFLATIONS:  # a few widths of the position factor
        c_xy = kx * cov_xy
        room = max(MAX_ANGULAR_STD**2 - g @ c_xy @ g, 0.0)  # what the bearing leaves of the angular variance
        for kappa in kappas:  # a handful of aspect widths
            var = np.maximum(v_a, np.minimum(kappa * v_a, room))
            means, _ = aspect_components(mu, c_xy, m_a, var)
            A = aspect_densities(np.concatenate([X, means]), mu, c_xy, m_a, var)  # (M + k, k)
            a = nnls(A[: len(X)], y)[0]
            a = a / max(1.0, float((A @ a).max()))
            err = float(np.abs(A[: len(X)] @ a - y).mean())
            if best is None or err < best[0]:
                best = (err, a, c_xy, var, kappa, kx)
    assert best is not None  # kappas and XY_INFLATIONS are not empty
    err, a, c_xy, var, kappa, kx = best
    means, _ = aspect_components(mu, c_xy, m_a, var)
    a, err = l1_amplitudes(aspect_densities(np.concatenate([X, means]), mu, c_xy, m_a, var), y, a)
    keep = a > 0
    means, covs = aspect_components(mu, c_xy, m_a[keep], var[keep])
    extra = {"covariance_inflation": kappa, "position_inflation": kx, "indicator_l1_error": err}
    return Fit(a[keep], means, covs, dict(info, **extra))
