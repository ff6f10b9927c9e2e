"""Expected entropy over the few feature types a candidate view may show, for models with thousands of types.

The paper's criterion (eq. 12–13) multiplies in the estimated observation Ô(a), the features predicted with
probability ≥ ½. With image features that set is empty: each of ~5,000 feature types is matched with
probability ~0.01–0.05 in a view, so every candidate would score the current entropy. This criterion keeps
the expectation instead of thresholding it, restricted to the types that matter:

1. **Predicted probabilities, sparse.** For candidate a and belief component k (class c, weight w_k, mean q_k,
   covariance Σ_k) the camera sees the object from azimuth α_k = atan2(y_k − y_a, x_k − x_a) + π − θ_k, with
   linearized variance σ²_k = gᵀ Σ_k g, g = (−Δy/ρ², Δx/ρ², −1). The expected number of correct type-t
   matches is n_akt = p_t ∫ρ_tc(α, ℓ, a) dℓ da convolved over N(α_k, σ²_k) (`avp_cli.sensors.image.likelihoods`:
   p_t the calibrated detection probability, ρ_tc the training density). It is read from per-class tables over
   1° azimuth bins, pre-convolved at σ ∈ {0, 8, 16, 32, 64}° and uniform (the level nearest σ_k in ratio);
   components whose object centre is outside the field of view count 0. P_t(a) = 1 − exp(−Σ_k w_k n_akt)
   (Poisson). Only the ``max_types`` most probable types with P_t(a) > ε enter; the rest are negligible.
2. **The outcome of a type.** The match a type would give is predicted from its dominant belief component k*
   and training component l*: bearing b = β* + atan(ℓ_l*/r*), size f·e^{a_l*}/r* (the inverse of the
   likelihood's canonical coordinates), in the centre row. Its likelihood is the real measurement model
   (`TypeLikelihoods.match_components`, floor = clutter rate) moved to the world frame, and h_t(a) is the
   mixed-state entropy bound (class entropy + Σ_c P(c) · eq. 12 per class) of belief × likelihood, computed
   exactly on the product's components without reduction.
3. **The expectation.** Non-detections are not multiplied in (the image filter is positive-only, eq. 4), so
   one type's own expectation is exact: P_t h_t + (1 − P_t) h₀. Over the selected types, detected
   independently, the outcome's entropy is taken as that of its most informative detection, giving

       E[h | a] = Σ_j P_j Π_{i<j} (1 − P_i) min(h_j, h₀) + Π_i (1 − P_i) h₀     (types in ascending h_j),

   the exact expectation of min(h₀, min_{t∈o} h_t) over all 2^n detection subsets o (`expected_best`;
   tests enumerate them). Why not the full enumeration: 2^n posterior products per candidate for n ≈ 30
   relevant types. Why not the additive first-order form h₀ + Σ_t P_t (h_t − h₀): one match of a
   distinctive type already lowers the entropy by ~10 nats from a broad belief, so summing over tens of
   types predicts entropies far below anything reachable; the best-detection form is bounded and keeps
   the ranking by the chance of at least one informative match (on 200 paired jam-tin trials both forms
   needed the same views within ±0.3). Why not sampling outcomes: hundreds of belief updates per step.
   Clutter matches are left out (they mostly keep the floor's share of the belief).

4. **The stop rule (``stop_weight`` κ > 0).** The trial stops when the most probable class has probability
   ≥ p* and its merged angular std is ≤ σ*; the entropy does not know that rule. With κ > 0 the score is

       E[h | a] − κ · P(stop | a),    P(stop | a) = 1 − Π_{t: posterior after t's match stops} (1 − P_t),

   the chance that at least one selected type is matched whose predicted posterior meets the rule (each
   type's posterior is the one of step 2, read for its class probability and angular variance). The
   score then depends on the threshold, so a trial runs once per threshold (`for_stop`,
   `avp_cli.run.trials.run_trial_thresholds`). Why both terms: before any candidate can stop the trial,
   P(stop | a) is 0 everywhere and the entropy ranks; once one can, κ of a few nats lets a likely stop
   outweigh the entropy's preference for what the rule ignores (position). It pays when the belief's
   position entropy is large against its angle's (a prior wider than the truth's spread); the README's
   experiment-B section has the figures.

Lower is better; the chooser adds the revisit penalty (eq. 13). Shapes: V candidates, C classes, K belief
components, T types, L likelihood components per (class, type), M ≤ ``max_types`` selected types.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from avp_cli.core.arrays import WRAP_LOG, logsumexp, merged_moments, pair_evidence, pair_posterior, tie_key
from avp_cli.core.entropy import gaussian_entropy, mixed_state_entropy
from avp_cli.planning.base import Criterion, PaddedView
from avp_cli.planning.gmm_entropy import padded

TWO_PI = 2.0 * np.pi
PERIODIC = np.array([False, False, True])
LEVELS_DEG = (0.0, 8.0, 16.0, 32.0, 64.0)  # azimuth spreads of the pre-convolved tables; then uniform
BINS = 360


@dataclass(frozen=True)
class TypeOutcomes:
    """The selected types of every candidate and what each would do (M slots, −1 where fewer)."""

    types: np.ndarray  # (V, M) int, −1 pads
    probability: np.ndarray  # (V, M) P_t(a), 0 for pads
    u: np.ndarray  # (V, M) predicted keypoint column (px)
    v: np.ndarray  # (V, M) its row (the centre row)
    size: np.ndarray  # (V, M) its size (px)
    entropy: np.ndarray  # (V, M) h_t(a) in nats (h₀ for pads)
    prior_entropy: float  # h₀
    stops: np.ndarray | None = None  # (V, M) bool: the posterior after type t's match meets the stop rule

    @property
    def stop_probability(self) -> np.ndarray:
        """(V,) P(at least one detected type's posterior meets the stop rule), detections independent."""
        assert self.stops is not None  # the outcomes of a stop-aware criterion (`for_stop`)
        return -np.expm1(np.log1p(-np.where(self.stops, self.probability, 0.0)).sum(1))

    @property
    def expected(self) -> np.ndarray:
        """(V,) E[min(h₀, min_{t detected} h_t)] in nats, the types detected independently with P_t."""
        return expected_best(self.probability, self.entropy, self.prior_entropy)


def expected_best(prob: np.ndarray, entropy: np.ndarray, h0: float) -> np.ndarray:
    """(V,) E[min(h₀, min_{t∈o} h_t)] over outcomes o of independent detections with probabilities prob (V, M):
    Σ_j P_j Π_{i before j} (1 − P_i) min(h_j, h₀) + Π_i (1 − P_i) h₀, the types taken in ascending h."""
    h = np.minimum(entropy, h0)
    order = np.argsort(h, axis=1, kind="stable")
    p, h = np.take_along_axis(prob, order, 1), np.take_along_axis(h, order, 1)
    none_before = np.cumprod(np.c_[np.ones(len(p)), 1.0 - p], axis=1)  # (V, M + 1)
    return (p * none_before[:, :-1] * h).sum(1) + none_before[:, -1] * h0


def planning_components(lw: np.ndarray, m: np.ndarray, c: np.ndarray, keep: int, relative: float = 1e-4):
    """The belief's components that matter for planning: per class the `keep` heaviest whose weight is at
    least `relative` × the heaviest of all (joint weights, not renormalized). Padded (C, K'), −inf pads.
    Ordered by `tie_key` (ties in index order): a belief's mirrored components weigh the same up to rounding,
    and which of them enters must not depend on the last bits (the numba and numpy updates differ there)."""
    top = np.max(lw)
    order = np.argsort(-tie_key(lw), axis=1, kind="stable")[:, :keep]
    lw_k = np.take_along_axis(lw, order, 1)
    lw_k = np.where(lw_k >= top + np.log(relative), lw_k, -np.inf)
    k = max(int(np.isfinite(lw_k).sum(1).max()), 1)
    order, lw_k = order[:, :k], lw_k[:, :k]
    return lw_k, np.take_along_axis(m, order[..., None], 1), np.take_along_axis(c, order[..., None, None], 1)


def azimuth_tables(types, bins: int = BINS, levels_deg=LEVELS_DEG) -> np.ndarray:
    """(C, len(levels) + 1, bins, T) float32 expected correct matches p_t ∫ρ_tc dℓ da at bin-centre azimuths
    2π(i + ½)/bins, convolved with the wrapped normal N(0, σ²) of each level; the last level the azimuth
    average. Level 0 is evaluated directly, the others by circular convolution of it (FFT along the bins:
    the wrapped normal's Fourier coefficients are exp(−½ σ² k²))."""
    lw, mu, var = types.log_weights, types.means[..., 0], types.covariances[..., 0, 0]  # (C, T, L)
    n_c, n_t, _ = lw.shape
    alpha = TWO_PI * (np.arange(bins) + 0.5) / bins
    w = np.exp(lw) * types.detection[None, :, None]  # (C, T, L), 0 for pads
    out = np.empty((n_c, len(levels_deg) + 1, bins, n_t), dtype=np.float32)
    freq = np.arange(bins // 2 + 1)
    for c in range(n_c):
        base = np.zeros((bins, n_t))
        for k in range(lw.shape[-1]):  # components: a few
            d = np.mod(alpha[:, None] - mu[c, :, k][None] + np.pi, TWO_PI) - np.pi  # (bins, T)
            v = var[c, :, k][None]
            dens = sum(np.exp(-0.5 * (d + s) ** 2 / v) for s in (-TWO_PI, 0.0, TWO_PI)) / np.sqrt(TWO_PI * v)
            base += w[c, :, k][None] * dens
        spectrum = np.fft.rfft(base, axis=0)
        for i, s in enumerate(levels_deg):
            kernel = np.exp(-0.5 * np.deg2rad(s) ** 2 * freq**2)[:, None]
            out[c, i] = base if s == 0 else np.fft.irfft(spectrum * kernel, n=bins, axis=0)
        out[c, -1] = w[c].sum(-1) / TWO_PI  # ∫ over α of each component is its weight
    return np.maximum(out, 0.0)


def level_of(sigma: np.ndarray, levels_deg=LEVELS_DEG) -> np.ndarray:
    """Index of the table level nearest each azimuth spread σ (rad) in ratio (geometric midpoints; the first
    edge half the second level; the last level, uniform, from 90°)."""
    lv = np.asarray(levels_deg[1:], dtype=float)
    edges = np.deg2rad(np.r_[lv[0] / 2.0, np.sqrt(lv[:-1] * lv[1:]), 90.0])
    return np.searchsorted(edges, sigma)


def to_world(means: np.ndarray, covariances: np.ndarray, poses: np.ndarray):
    """Camera-frame components (R, …, 3), (R, …, 3, 3) to the world frame of each row's camera pose (R, 3)."""
    h = poses[:, 2]
    rot = np.zeros((len(h), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = (
        np.cos(h),
        -np.sin(h),
        np.sin(h),
        np.cos(h),
        1.0,
    )
    extra = (None,) * (means.ndim - 2)
    r = rot[(slice(None), *extra)]
    m = np.einsum("...ij,...j->...i", r, means)
    m[..., :2] += poses[(slice(None), *extra, slice(0, 2))]
    m[..., 2] = np.mod(m[..., 2] + poses[(slice(None), *extra, 2)], TWO_PI)
    c = r @ covariances @ np.swapaxes(r, -1, -2)
    return m, 0.5 * (c + np.swapaxes(c, -1, -2))


class SparseExpectedEntropyCriterion(Criterion):
    """E[h | a] over the types with non-negligible predicted probability (see the module docstring).

    Args:
        types: `avp_cli.sensors.image.likelihoods.TypeLikelihoods` (C classes, T types).
        camera: the test camera (`avp_cli.sensors.image.render.PinholeCamera`).
        viewpoints: (V, 3) candidate camera poses (x m, y m, heading rad).
        epsilon: types predicted with probability ≤ ε are left out.
        max_types: most types per candidate (the most probable).
        keep: belief components per class that enter (`planning_components`).
        cap: component products per class kept in each predicted posterior (their mass rescaled to the whole).
        detection_scale: factor of every predicted match rate (the running sensor's kept share of matches).
        backend: ``numba`` (the compiled posterior entropies) or ``numpy`` (the reference).
        stop_weight: κ of step 4 (nats); 0 scores the expected entropy alone, independent of the stop rule.
    """

    name = "sparse_expected_entropy"
    #: (class probability, angular std in rad) of the trial's stop rule, set by `for_stop`
    stop: tuple[float, float] | None = None

    def __init__(
        self,
        types,
        camera,
        viewpoints: np.ndarray,
        epsilon: float = 0.005,
        max_types: int = 16,
        keep: int = 8,
        cap: int = 6,
        detection_scale: float = 1.0,
        backend: str = "numba",
        stop_weight: float = 0.0,
    ):
        if not 0.0 <= epsilon < 1.0 or max_types < 1 or keep < 1:
            raise ValueError(f"need 0 ≤ epsilon < 1, max_types ≥ 1 and keep ≥ 1 (got {epsilon}, {max_types}, {keep})")
        if backend not in ("numpy", "numba"):
            raise ValueError(f"unknown backend {backend!r} (known: numpy, numba)")
        self.backend = backend
        self.stop_weight = float(stop_weight)
        self.stop_aware = self.stop_weight > 0.0  # then the scores depend on the stop rule (`for_stop`)
        self.keep, self.cap = int(keep), int(cap)
        self.types = types
        self.camera = camera
        self.viewpoints = np.asarray(viewpoints, dtype=float)
        self.epsilon = float(epsilon)
        self.max_types = int(max_types)
        self.tables = azimuth_tables(types)
        if detection_scale != 1.0:
            self.tables *= np.float32(detection_scale)
        self.half_fov = float(np.arctan((camera.width / 2.0) / camera.focal_px))

    def for_stop(self, class_probability: float, angular_std_rad: float) -> SparseExpectedEntropyCriterion:
        """A copy scoring E[h | a] − stop_weight · P(stop | a) for this stop rule (shares the tables)."""
        out = copy.copy(self)
        out.stop = (float(class_probability), float(angular_std_rad))
        return out

    def scores(self, estimator: PaddedView, rng: np.random.Generator | None = None) -> np.ndarray:
        o = self.outcomes_of(*estimator.padded())  # the image estimator's arrays, without a `Belief` round trip
        if self.stop is None or self.stop_weight == 0.0:
            return o.expected
        return o.expected - self.stop_weight * o.stop_probability

    # ---- step 1: predicted probabilities ------------------------------------------------------------------
    def geometry(self, m: np.ndarray, c: np.ndarray):
        """Per candidate and belief component (V, C, K): azimuth α, its spread σ, distance r, bearing β, and
        whether the object's centre is in the field of view."""
        a = self.viewpoints[:, None, None, :]
        dx, dy = m[None, ..., 0] - a[..., 0], m[None, ..., 1] - a[..., 1]
        rho2 = dx**2 + dy**2
        phi = np.arctan2(dy, dx)
        alpha = np.mod(phi + np.pi - m[None, ..., 2], TWO_PI)
        beta = np.mod(phi - a[..., 2] + np.pi, TWO_PI) - np.pi
        g = np.stack([-dy / rho2, dx / rho2, -np.ones_like(dx)], -1)  # (V, C, K, 3)
        sigma = np.sqrt(np.maximum(np.einsum("vcki,ckij,vckj->vck", g, c, g), 0.0))
        return alpha, sigma, np.sqrt(rho2), beta, np.abs(beta) < self.half_fov

    def predicted(self, lw: np.ndarray, m: np.ndarray, c: np.ndarray):
        """Expected correct matches per (V, C, K, T) and the geometry (see `geometry`)."""
        alpha, sigma, r, beta, seen = self.geometry(m, c)
        n_c, k = lw.shape
        b = np.minimum((alpha / TWO_PI * BINS).astype(int), BINS - 1)
        lev = level_of(sigma)
        cls = np.broadcast_to(np.arange(n_c)[None, :, None], b.shape)
        counts = self.tables[cls, lev, b]  # (V, C, K, T)
        w = np.where(np.isfinite(lw), np.exp(lw), 0.0)[None] * seen  # (V, C, K)
        return counts, w, (alpha, sigma, r, beta)

    # ---- steps 2–3 ----------------------------------------------------------------------------------------
    def outcomes(self, belief) -> TypeOutcomes:
        """Every candidate's selected types, their probabilities, predicted matches and posterior entropies."""
        return self.outcomes_of(*padded(belief))

    def outcomes_of(self, lw: np.ndarray, m: np.ndarray, c: np.ndarray) -> TypeOutcomes:
        """`outcomes` of the belief as padded arrays (C, K), (C, K, 3), (C, K, 3, 3) (−inf pads)."""
        lw, m, c = planning_components(lw, m, c, self.keep)  # joint weights (Σ = 1 before pruning)
        counts, w, (alpha, sigma, r, beta) = self.predicted(lw, m, c)
        n_v, n_c, n_k, n_t = counts.shape
        expected = np.einsum("vck,vckt->vt", w, counts, dtype=np.float64)  # (V, T)
        prob = -np.expm1(-expected)
        n_sel = int(min(self.max_types, n_t))
        order = (
            np.argpartition(-prob, n_sel - 1, axis=1)[:, :n_sel] if n_sel < n_t else np.tile(np.arange(n_t), (n_v, 1))
        )
        ranked = np.argsort(-np.take_along_axis(prob, order, 1), axis=1, kind="stable")
        order = np.take_along_axis(order, ranked, 1)  # (V, M), most probable first
        p_sel = np.take_along_axis(prob, order, 1)
        valid = p_sel > self.epsilon
        types = np.where(valid, order, -1)
        p_sel = np.where(valid, p_sel, 0.0)
        h0 = float(_stats(lw[None], m[None], c[None])[0][0])
        u = np.zeros((n_v, n_sel))
        vv = np.zeros((n_v, n_sel))
        size = np.zeros((n_v, n_sel))
        entropy = np.full((n_v, n_sel), h0)
        stops = None if self.stop is None else np.zeros((n_v, n_sel), dtype=bool)
        rows, slots = np.nonzero(valid)
        if rows.size:
            t = order[rows, slots]
            # the dominant belief component k* and, within it, the type's dominant training component l*
            contrib = w[rows] * counts[rows, :, :, t]  # (R, C, K)
            best = np.argmax(contrib.reshape(len(rows), -1), axis=1)
            ck, kk = np.divmod(best, n_k)
            al, sg, rr, bt = (x[rows, ck, kk] for x in (alpha, sigma, r, beta))
            tl = self.types
            mu, var = tl.means[ck, t], tl.covariances[ck, t]  # (R, L, 3), (R, L, 3, 3)
            d = np.mod(al[:, None] - mu[..., 0] + np.pi, TWO_PI) - np.pi
            v2 = var[..., 0, 0] + sg[:, None] ** 2
            score = tl.log_weights[ck, t] - 0.5 * d**2 / v2 - 0.5 * np.log(v2)
            ll = np.argmax(score, axis=1)
            lat, loga = mu[np.arange(len(rows)), ll, 1], mu[np.arange(len(rows)), ll, 2]
            cam = self.camera
            bearing = bt + np.arctan(lat / rr)
            cu, cv = cam.centre
            u[rows, slots] = cu - cam.focal_px * np.cos(cam.pitch) * np.tan(bearing)
            vv[rows, slots] = cv
            size[rows, slots] = cam.focal_px * np.exp(loga) / rr
            h, p_best, var = self.posterior_stats(lw, m, c, rows, t, u[rows, slots], vv[rows, slots], size[rows, slots])
            entropy[rows, slots] = h
            if stops is not None and self.stop is not None:
                stops[rows, slots] = (p_best >= self.stop[0]) & (var <= self.stop[1] ** 2)
        return TypeOutcomes(types, p_sel, u, vv, size, entropy, h0, stops)

    def posterior_stats(self, lw, m, c, viewpoint, types, u, v, size):
        """(R,) ×3 of belief × the likelihood of a match (types, u, v, size) (R,) seen from viewpoint (R,): the
        mixed-state entropy bound, the most probable class's probability and that class's merged angular
        variance (rad²). The posterior keeps the floor's share of the belief plus, per class, the `cap`
        heaviest component products (eq. 8, with their 2π copies) carrying the whole product's mass,
        unreduced otherwise. The numba backend runs the compiled `sparse_kernel.posterior_entropies` (the
        same to rounding), numpy the reference `_posteriors` and `_stats`."""
        if self.backend == "numba":
            floor, llw, lm, lc = self.types.match_components(self.camera, types, u, v, size)
            lm, lc = to_world(lm, lc, self.viewpoints[viewpoint])
            with np.errstate(divide="ignore"):
                log_floor = np.log(floor)
            from avp_cli.planning.sparse_kernel import posterior_entropies

            return posterior_entropies(
                *(np.ascontiguousarray(a, dtype=float) for a in (lw, m, c, log_floor, llw, lm, lc)), self.cap, WRAP_LOG
            )
        return _stats(*self._posteriors(lw, m, c, viewpoint, types, u, v, size))

    def _posteriors(self, lw, m, c, viewpoint, types, u, v, size):
        """The predicted posteriors as padded joint mixtures (R, C, K + cap) (see `posterior_stats`)."""
        floor, llw, lm, lc = self.types.match_components(self.camera, types, u, v, size)
        lm, lc = to_world(lm, lc, self.viewpoints[viewpoint])
        bm, bc = m[None, :, :, None], c[None, :, :, None]  # (1, C, K, 1, …) against (R, C, 1, L, …)
        log_n, inv, d, shifts = pair_evidence(bm, bc, lm[:, :, None], lc[:, :, None], PERIODIC)
        n_r, n_c, n_k, n_l, n_s = log_n.shape
        plw = (lw[None, :, :, None, None] + llw[:, :, None, :, None] + log_n).reshape(n_r, n_c, -1)
        keep = min(self.cap, plw.shape[-1])
        top = np.argpartition(-plw, keep - 1, axis=-1)[..., :keep]  # (R, C, keep)
        kept = np.take_along_axis(plw, top, -1)
        with np.errstate(invalid="ignore"):
            gap = logsumexp(plw, axis=-1) - logsumexp(kept, axis=-1)
        kept = kept + np.where(np.isfinite(gap), gap, 0.0)[..., None]
        kk, ll, ss = top // (n_l * n_s), (top // n_s) % n_l, top % n_s
        ri, ci = np.arange(n_r)[:, None, None], np.arange(n_c)[None, :, None]
        pm, pc = pair_posterior(
            np.broadcast_to(m[None], (n_r, *m.shape))[ri, ci, kk],
            np.broadcast_to(c[None], (n_r, *c.shape))[ri, ci, kk],
            inv[ri, ci, kk, ll],
            d[ri, ci, kk, ll] + shifts[ss],
            PERIODIC,
        )
        with np.errstate(divide="ignore"):
            base = lw[None] + np.log(floor)[:, None, None]  # (R, C, K): the floor keeps the belief's share
        all_lw = np.concatenate([base, kept], -1)
        all_m = np.concatenate([np.broadcast_to(m[None], (n_r, *m.shape)), pm], -2)
        all_c = np.concatenate([np.broadcast_to(c[None], (n_r, *c.shape)), pc], -3)
        return all_lw, all_m, all_c


def _stats(lw, m, c):
    """(R,) ×3 of mixtures (R, C, K) with joint log-weights: class entropy + Σ_c P(c) h_c (eq. 12 per class),
    the most probable class's probability and its merged angular variance (rad²)."""
    total = logsumexp(lw, axis=-1)  # (R, C)
    safe = np.where(np.isfinite(total)[..., None], lw, 0.0)
    _, _, cov = merged_moments(safe, m, c, PERIODIC)
    h = np.where(np.isfinite(total), gaussian_entropy(cov), 0.0)
    p = np.exp(total - logsumexp(total, axis=-1)[:, None])
    best = np.argmax(p, axis=1)
    rows = np.arange(len(p))
    return mixed_state_entropy(total, h), p[rows, best], cov[rows, best, 2, 2]
