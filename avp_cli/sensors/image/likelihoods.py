"""Likelihoods of SIFT matches over the object pose, from the views features are seen in and their scales.

**How an observed keypoint enters the update.** A test view yields matches (t, u, v, s): feature type t, the
keypoint's pixel (u, v) and size s (px). Its ray has the horizontal bearing b = bearing(u, v) (exact for the
pitched camera, `render.PinholeCamera.bearing`). For the object at the camera-frame pose q' = (x', y', θ')
(r = |(x', y')|, β = atan2(y', x')) the keypoint has the canonical coordinates

    α = β + π − θ'          the camera's azimuth in the object frame (rad, periodic)
    ℓ = r · tan(b − β)      the keypoint's lateral offset from the object's axis (m)
    a = log(r · s / f)      its log size at unit distance (scale ∝ 1/distance; f the focal length, px)

which, for one physical feature, depend on the azimuth only. From the training views (r = r₀, β = 0: α is the
view's azimuth, ℓ = r₀ tan b, a = log(r₀ s / f_train)) a mixture g_tc over z = (α, ℓ, a) is fitted per
feature type t and class c (`fit_densities`: one component per run of at most 4 views of a physical
feature, up to ``max_components``, by scikit-learn EM where a type has several physical features; the
spreads floored by ``min_std``, the azimuth floor being the view step / √12 of a feature seen between
views); ρ_tc = N_tc · (2π/V) · g_tc is then the expected number of type-t keypoints per view at azimuth α
per unit (ℓ, a) (N_tc training keypoints, V views). The measurement model of one match at y = (u, log s) is

    p(y, t | q', c) = λ_t κ + p_t ρ_tc(z(q'; y)) |∂ℓ/∂u|

with λ_t the clutter rate (false matches of type t per view), κ = 1/(W·Δ) their density (uniform over the W
image columns and the log-size range Δ), and p_t the probability that a type-t training keypoint is matched
under test conditions. Divided by κ (the same for every pose and class), the likelihood of the match is

    L(q') = λ_t + (p_t / κ) |∂ℓ/∂u| ρ_tc(z(q'; y)).

Each component k of ρ_tc (mean μ_k, covariance Σ_k) is mapped to q' exactly at its mean — r* = f e^{a_k}/s,
β* = b − atan(ℓ_k / r*), θ'* = β* + π − α_k — and linearly around it: with J = ∂z/∂q' (|det J| = sec²(b−β)/r),
N(z(q'); μ_k, Σ_k) ≈ N(q'; q'*, J⁻¹ Σ_k J⁻ᵀ) / |det J|, so the weight gains the factor (p_t/κ) · r*² · |∂b/∂u|.
L is the floor λ_t plus a scaled Gaussian mixture over q' — `belief.FeatureLikelihood`'s form — and
`avp_cli.core.frames` moves it to the world frame of the camera pose; the belief update is the existing product.
So the column fixes the object's bearing (through ℓ), the size its distance (through a), and the type's
azimuth range with the ℓ–α correlation its orientation: position is observable. Unmatched types contribute
nothing (the paper's positive-only naive Bayes, eq. 4).

**Detection probability and clutter** come from calibration views: ``calibration_views`` renders per tin under
drawn bad conditions at random azimuths and distances (not the grid's cells), matched like the running
sensor. H_t correct and F_t false matches of type t (see `detect`), O_t = Σ_views ∫ρ_tc the type-t keypoints
the training density expects there; p_t = (H_t + k p̄)/(O_t + k) and λ_t = (F_t + k λ̄_t)/(n + k), shrunk with
k = ``shrinkage`` pseudo-counts towards the global rates p̄ = ΣH/ΣO and λ̄_t = (ΣF/n) · m_t/M (m_t of the M
database keypoints have type t; n views).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as SkGaussianMixture

from avp_cli.core.frames import components_to_world
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering.belief import FeatureLikelihood
from avp_cli.sensors.image.parallel import MapTasks, parallel_map
from avp_cli.sensors.synthetic.training import working_point

TWO_PI = 2.0 * np.pi
PERIODIC = np.array([False, False, True])  # the state (x, y, θ)
SEGMENT_VIEWS = 4  # a physical feature's component spans at most this many consecutive training views
ARRAYS = ("log_weights", "means", "covariances", "detection", "clutter", "counts")


def canonical(azimuth, distance, bearing, size, focal_px) -> np.ndarray:
    """(M, 3) z = (α, ℓ, a) of training keypoints: view azimuth (rad), lateral offset distance·tan(bearing)
    (m), log(distance·size/focal) (log m)."""
    return np.stack(
        [np.mod(azimuth, TWO_PI), distance * np.tan(bearing), np.log(distance * np.asarray(size, float) / focal_px)],
        axis=-1,
    )


@dataclass(frozen=True)
class TypeLikelihoods:
    """ρ_tc = Σ_l exp(log_weights[c, t, l]) N(z; means[c, t, l], covariances[c, t, l]) over z = (α, ℓ, a), and
    per type the detection probability (T,), clutter rate (T,) and the clutter density κ (1/(px · log px)).

    Shapes: C classes, T types, L components (−inf pads); counts (C, T) training keypoints.
    """

    log_weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    detection: np.ndarray
    clutter: np.ndarray
    counts: np.ndarray
    clutter_density: float
    metadata: dict = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ARRAYS}

    def expected_counts(self, azimuths: np.ndarray, obj: int) -> np.ndarray:
        """(N, T) ∫ρ_t,obj dℓ da at azimuths (N,) rad: the type-t training keypoints expected per view."""
        lw = self.log_weights[obj]  # (T, L)
        mu, var = self.means[obj, ..., 0], self.covariances[obj, ..., 0, 0]
        d = np.mod(np.asarray(azimuths)[:, None, None] - mu[None] + np.pi, TWO_PI) - np.pi
        shifts = TWO_PI * np.arange(-2, 3)
        dens = np.exp(-0.5 * (d[..., None] + shifts) ** 2 / var[None, ..., None]).sum(-1)
        dens /= np.sqrt(TWO_PI * var)[None]
        return (np.exp(lw)[None] * dens).sum(-1)

    # ---- one observation → per class a scaled mixture --------------------------------------------------
    def match_components(self, camera, types, u, v, size):
        """Camera-frame likelihood components of matches (n,) of `types` at pixels (u, v) with `size` px.

        Returns floor (n,) λ_t, log-weights (n, C, L) (−inf pads), means (n, C, L, 3) over (x', y', θ'),
        covariances (n, C, L, 3, 3) — see the module docstring.
        """
        types = np.asarray(types, dtype=int)
        u, v, size = (np.asarray(x, dtype=float) for x in (u, v, size))
        b = camera.bearing(u, v)[:, None, None]
        dbdu = camera.bearing_per_pixel(u, v)[:, None, None]
        lw = np.moveaxis(self.log_weights[:, types], 1, 0)  # (n, C, L)
        mu = np.moveaxis(self.means[:, types], 1, 0)
        cov = np.moveaxis(self.covariances[:, types], 1, 0)
        r = camera.focal_px * np.exp(mu[..., 2]) / size[:, None, None]
        beta = b - np.arctan(mu[..., 1] / r)
        delta = b - beta
        cb, sb, td = np.cos(beta), np.sin(beta), np.tan(delta)
        sec2 = 1.0 + td**2
        jac = np.zeros((*r.shape, 3, 3))
        jac[..., 0, 0], jac[..., 0, 1], jac[..., 0, 2] = -sb / r, cb / r, -1.0
        jac[..., 1, 0], jac[..., 1, 1] = td * cb + sec2 * sb, td * sb - sec2 * cb
        jac[..., 2, 0], jac[..., 2, 1] = cb / r, sb / r
        inv = np.linalg.inv(jac)
        s = inv @ cov @ np.swapaxes(inv, -1, -2)
        means = np.stack([r * cb, r * sb, np.mod(beta + np.pi - mu[..., 0], TWO_PI)], axis=-1)
        with np.errstate(divide="ignore"):
            gain = np.log(self.detection[types] / self.clutter_density)[:, None, None]
        log_w = lw + gain + np.log(r**2 * dbdu)
        return self.clutter[types], log_w, means, 0.5 * (s + np.swapaxes(s, -1, -2))

    def likelihoods(self, camera, camera_pose, types, u, v, size) -> list[list[FeatureLikelihood]]:
        """Per match, per class: L(q) = λ_t + scaled mixture over the world state q for the camera pose (3,)."""
        floor, lw, m, s = self.match_components(camera, types, u, v, size)
        if len(floor) == 0:
            return []
        mw, sw = components_to_world(m, s, np.asarray(camera_pose, dtype=float))
        out = []
        for i in range(len(floor)):  # matches of one view
            row = []
            for c in range(lw.shape[1]):  # classes
                keep = np.isfinite(lw[i, c])
                row.append(
                    FeatureLikelihood(
                        float(floor[i]),
                        GaussianMixture.from_log_weights(lw[i, c][keep], mw[i, c][keep], sw[i, c][keep], PERIODIC),
                    )
                )
            out.append(row)
        return out


# ---- fitting ----------------------------------------------------------------------------------------------
def fit_densities(
    z: np.ndarray,
    obj: np.ndarray,
    ftype: np.ndarray,
    feature: np.ndarray,
    n_types: int,
    n_views: np.ndarray,
    min_std: np.ndarray,
    max_components: int,
    seed: int,
    workers: int = 1,
    map_tasks: MapTasks | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
    """ρ_tc per class and type from training keypoints z (M, 3) with their object, type and physical feature.

    A physical feature's keypoints, in azimuth order, are cut into *segments* of at most `SEGMENT_VIEWS`
    (along a wide azimuth range its lateral offset follows a sine, which one Gaussian would only chord),
    or into `max_components` equal ones.
    For a type with several physical features in a class, scikit-learn EM fits one component per segment
    (up to `max_components`, else k-means++ initialisation), in units of `min_std` (3,) with reg_covar = 1,
    i.e. every covariance gains diag(min_std²); the azimuth is unwrapped at its working point (the emptiest
    5° bin). For a single physical feature (most types) the components are its segments' sample moments
    (+ the same floor), weighted by their sizes: the hard-assignment fixed point of that EM, computed
    directly (≈ 100× faster than a scikit-learn fit of a few points). n_views (C,) training views. The EM
    fits run in `workers` processes of `map_tasks` (each fit has its own seed: the result does not depend on them).
    Returns log-weights (C, T, L), means (C, T, L, 3), covariances (C, T, L, 3, 3), counts (C, T), info.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # 3×3 BLAS calls: threads only spin (10× slower on a busy machine)
        return _fit_densities(
            z, obj, ftype, feature, n_types, n_views, min_std, max_components, seed, workers, map_tasks
        )


def _fit_densities(z, obj, ftype, feature, n_types, n_views, min_std, max_components, seed, workers, map_tasks):
    n_obj = len(n_views)
    lw = np.full((n_obj, n_types, max_components), -np.inf)
    means = np.zeros((n_obj, n_types, max_components, 3))
    covs = np.broadcast_to(np.diag(min_std**2), (n_obj, n_types, max_components, 3, 3)).copy()
    counts = np.zeros((n_obj, n_types), dtype=np.int64)
    key = obj.astype(np.int64) * n_types + ftype
    segment = _segments(z[:, 0], feature, max_components)
    order = np.lexsort((segment, key))
    z, key, segment, feature = z[order], key[order], segment[order], feature[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    ends = np.r_[starts[1:], len(key)]
    fits, em_jobs = [], []
    for s0, s1 in zip(starts, ends, strict=True):  # one (class, type) group each
        zs, seg = z[s0:s1], segment[s0:s1]
        n_seg = int(np.count_nonzero(np.r_[True, seg[1:] != seg[:-1]]))
        k = min(n_seg, max_components)
        if k == 1:
            fits.append(_moments(zs, min_std))
        elif feature[s0] == feature[s1 - 1]:  # one physical feature
            fits.append(_segment_moments(zs, seg, min_std))
        else:
            fits.append(None)
            em_jobs.append((zs, seg, k, min_std, seed + int(key[s0])))
    em = iter(parallel_map(_em_job, em_jobs, workers=workers, initializer=_no_setup, chunksize=16, map_tasks=map_tasks))
    for s0, s1, fit in zip(starts, ends, fits, strict=True):
        c, t = divmod(int(key[s0]), n_types)
        w, m, S = next(em) if fit is None else fit
        counts[c, t] = s1 - s0
        lw[c, t, : len(w)] = np.log((s1 - s0) * TWO_PI / n_views[c] * w)
        means[c, t, : len(w)], covs[c, t, : len(w)] = m, S
    return lw, means, covs, counts, {"groups": len(starts), "em_fits": len(em_jobs)}


def _no_setup() -> None:
    """The EM workers need nothing set up."""


def _em_job(job: tuple):
    """`_em` of one (points, segments, k, min_std, seed) job (a worker runs with one BLAS thread)."""
    return _em(*job)


def _segments(azimuth: np.ndarray, feature: np.ndarray, max_components: int) -> np.ndarray:
    """(M,) segment id: each physical feature's keypoints, ordered by azimuth unwrapped at its circular mean,
    in consecutive runs of at most `SEGMENT_VIEWS` (as equal as possible), at most `max_components` runs."""
    out = np.empty(len(feature), dtype=np.int64)
    ids, inverse, n = np.unique(feature, return_inverse=True, return_counts=True)
    c = np.zeros(len(ids)), np.zeros(len(ids))
    np.add.at(c[0], inverse, np.cos(azimuth))
    np.add.at(c[1], inverse, np.sin(azimuth))
    rel = np.mod(azimuth - np.arctan2(c[1], c[0])[inverse] + np.pi, TWO_PI)
    order = np.lexsort((rel, inverse))
    rank = np.empty(len(feature), dtype=np.int64)
    first = np.r_[0, np.cumsum(n)[:-1]]
    rank[order] = np.arange(len(feature)) - first[inverse[order]]
    pieces = np.minimum(np.ceil(n / SEGMENT_VIEWS), max_components).astype(np.int64)  # per feature
    out[:] = ids[inverse] * 64 + rank * pieces[inverse] // n[inverse]
    return out


def _moments(z: np.ndarray, min_std: np.ndarray):
    """One component: circular mean of α, then mean and (ML) covariance of the unwrapped z, + diag(min_std²)."""
    a0 = float(np.arctan2(np.sin(z[:, 0]).mean(), np.cos(z[:, 0]).mean()))
    y = z.copy()
    y[:, 0] = np.mod(z[:, 0] - a0 + np.pi, TWO_PI) - np.pi
    m = y.mean(0)
    d = y - m
    S = d.T @ d / len(y) + np.diag(min_std**2)
    m[0] = np.mod(m[0] + a0, TWO_PI)
    return np.ones(1), m[None], S[None]


def _segment_moments(z: np.ndarray, segment: np.ndarray, min_std: np.ndarray):
    """One component per segment (ids sorted): its `_moments`, weighted by its share of the points."""
    cuts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1], True])
    parts = [_moments(z[a:b], min_std) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    w = np.diff(cuts) / len(z)
    return w, np.concatenate([p[1] for p in parts]), np.concatenate([p[2] for p in parts])


def _em(z: np.ndarray, segment: np.ndarray, k: int, min_std: np.ndarray, seed: int):
    wp = working_point(z[:, 0])
    y = z.copy()
    y[:, 0] = np.mod(z[:, 0] - wp, TWO_PI)
    y /= min_std
    ids, inverse = np.unique(segment, return_inverse=True)
    init = None
    if len(ids) == k:  # one component per segment, started at its mean
        init = np.zeros((k, 3))
        np.add.at(init, inverse, y)
        init /= np.bincount(inverse, minlength=k)[:, None]
    gm = SkGaussianMixture(
        k,
        covariance_type="full",
        reg_covar=1.0,
        max_iter=100,
        tol=1e-4,
        means_init=init,
        init_params="k-means++",
        random_state=seed % (2**31),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gm.fit(y)
    m = gm.means_ * min_std
    m[:, 0] = np.mod(m[:, 0] + wp, TWO_PI)
    S = gm.covariances_ * np.outer(min_std, min_std)
    return gm.weights_, m, 0.5 * (S + np.swapaxes(S, 1, 2))


def calibrate(
    expected: np.ndarray,
    hits: np.ndarray,
    false: np.ndarray,
    n_views: int,
    type_keypoints: np.ndarray,
    shrinkage: float,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Detection probability (T,) and clutter rate (T,) from calibration counts (see the module docstring).

    expected (T,) O_t, hits (T,) H_t, false (T,) F_t over `n_views` views; type_keypoints (T,) m_t.
    """
    p_bar = hits.sum() / max(expected.sum(), 1e-12)
    lam_bar = false.sum() / max(n_views, 1) * type_keypoints / max(type_keypoints.sum(), 1)
    p = np.clip((hits + shrinkage * p_bar) / (expected + shrinkage), 0.0, 1.0)
    lam = (false + shrinkage * lam_bar) / (n_views + shrinkage)
    info = {
        "global_detection_probability": float(p_bar),
        "false_matches_per_view": float(false.sum() / max(n_views, 1)),
        "correct_matches_per_view": float(hits.sum() / max(n_views, 1)),
        "views": int(n_views),
    }
    return p, lam, info
