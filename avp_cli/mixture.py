"""Gaussian mixtures on ℝᵐ × Sⁿ: product (eq. 7–8), merging (eq. 9), reduction, pdf, sampling, mode.

Periodic dimensions (angles, radians, period 2π) are *wrapped* Gaussians: a component stands for the
density Σ_k N(x + 2πk; μ, Σ) restricted to [0, 2π). Weights are kept as log-weights and need not sum
to one: a feature likelihood is a *scaled* mixture.

The module-level private functions broadcast over leading batch dimensions, so the planner can
multiply all candidate viewpoints × features × component pairs in one array expression.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np

TWO_PI = 2.0 * np.pi
LOG_2PI = np.log(TWO_PI)
#: 2π-shifts kept per periodic dimension in a product: {-1, 0, +1} around the nearest alignment.
PRODUCT_SHIFTS = 1
#: 2π-shifts summed per periodic dimension when evaluating a wrapped density.
PDF_SHIFTS = 2
#: A shifted copy in a product is dropped when its weight is below this share of the heaviest component's.
NEGLIGIBLE_COPY = 1e-12


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle(s) in radians wrapped to [-π, π] (rint is an order of magnitude faster than np.mod)."""
    a = np.asarray(a, dtype=float)
    return a - TWO_PI * np.rint(a * (1.0 / TWO_PI))


def _wrap_diff(d: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Differences (..., D) with periodic dimensions wrapped to [-π, π) (a new array)."""
    d = np.array(d, dtype=float)
    pidx = np.flatnonzero(periodic)
    if pidx.size:
        d[..., pidx] = wrap_angle(d[..., pidx])
    return d


def _wrap_point(x: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Points (..., D) with periodic dimensions wrapped to [0, 2π) (in place when x is a float array)."""
    x = np.asarray(x, dtype=float)
    pidx = np.flatnonzero(periodic)
    if pidx.size:
        a = x[..., pidx]
        a = a - TWO_PI * np.floor(a * (1.0 / TWO_PI))
        a[a >= TWO_PI] = 0.0  # a = -tiny rounds to 2π
        x[..., pidx] = a
    return x


def logsumexp(a: np.ndarray, axis=None, keepdims: bool = False) -> np.ndarray:
    """log Σ exp(a) along `axis`, stable, −inf for an all −inf slice (scipy's is slow on small arrays)."""
    a = np.asarray(a, dtype=float)
    m = np.max(a, axis=axis, keepdims=True) if a.size else np.array(-np.inf)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out if keepdims else (np.squeeze(out, axis=axis) if axis is not None else out.reshape(()))[()]


def _shift_grid(periodic: np.ndarray, n: int) -> np.ndarray:
    """(S, D) array of 2π-shifts: every combination of {-n..n}·2π over the periodic dimensions, zero first."""
    return _cached_shift_grid(tuple(bool(p) for p in periodic), n)


@functools.lru_cache(maxsize=64)
def _cached_shift_grid(periodic: tuple[bool, ...], n: int) -> np.ndarray:
    idx = np.flatnonzero(periodic)
    ks = np.array(list(itertools.product(range(-n, n + 1), repeat=len(idx))), dtype=float)
    shifts = np.zeros((len(ks), len(periodic)))
    if len(idx):
        shifts[:, idx] = TWO_PI * ks
    shifts = shifts[np.argsort(np.abs(shifts).sum(axis=1), kind="stable")]
    shifts.setflags(write=False)
    return shifts


def _inv_logdet(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse and log-determinant of symmetric positive-definite matrices (..., D, D)."""
    d = s.shape[-1]
    if d == 1:
        return 1.0 / s, np.log(s[..., 0, 0])
    if d == 2:
        a, b, c = s[..., 0, 0], s[..., 0, 1], s[..., 1, 1]
        det = a * c - b * b
        inv = np.stack([np.stack([c, -b], -1), np.stack([-b, a], -1)], -2) / det[..., None, None]
        return inv, np.log(det)
    if d == 3:
        # Cofactors of a symmetric 3×3 matrix: several times faster than batched LAPACK for small matrices.
        a, b, c, _, e, f, _, _, i = np.moveaxis(s.reshape(*s.shape[:-2], 9), -1, 0)
        A = e * i - f * f
        B = c * f - b * i
        C = b * f - c * e
        E = a * i - c * c
        F = b * c - a * f
        I = a * e - b * b
        det = a * A + b * B + c * C
        inv = np.stack([A, B, C, B, E, F, C, F, I], -1) / det[..., None]
        return inv.reshape(s.shape), np.log(det)
    sign, logdet = np.linalg.slogdet(s)
    return np.linalg.inv(s), logdet


def _symmetrize(c: np.ndarray) -> np.ndarray:
    return 0.5 * (c + np.swapaxes(c, -1, -2))


def log_gaussian_overlap(
    m1: np.ndarray, c1: np.ndarray, m2: np.ndarray, c2: np.ndarray, periodic: np.ndarray, n_shifts: int
) -> np.ndarray:
    """log Σ_shifts N(m1; m2 + shift, c1 + c2) for broadcastable (..., D) means and (..., D, D) covariances.

    This is log ∫ N(x; m1, c1) N(x; m2, c2) dx for wrapped Gaussians (periodic dims).
    """
    d = _wrap_diff(m1 - m2, periodic)
    inv, logdet = _inv_logdet(c1 + c2)
    shifts = _shift_grid(periodic, n_shifts)
    ds = d[..., None, :] + shifts  # (..., S, D)
    maha = np.einsum("...sd,...de,...se->...s", ds, inv, ds)
    return logsumexp(-0.5 * maha, axis=-1) - 0.5 * (m1.shape[-1] * LOG_2PI + logdet)


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix–vector product (..., D, D) × (..., D) → (..., D), unrolled over D (small D is fast)."""
    out = a[..., :, 0] * v[..., None, 0]
    for j in range(1, v.shape[-1]):
        out = out + a[..., :, j] * v[..., None, j]
    return out


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched matrix product (..., D, D) × (..., D, D), unrolled over D."""
    out = a[..., :, 0, None] * b[..., None, 0, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j, None] * b[..., None, j, :]
    return out


def _pair_evidence(m1, c1, m2, c2, periodic):
    """log N(μ₂ + shift; μ₁, Σ₁ + Σ₂) for aligned pairs of components and their 2π-shifted copies.

    Args: means (..., D), covariances (..., D, D) of the two factors of each pair (any common batch
    shape); periodic (D,) bool. Returns (log-overlap (..., S), (Σ₁+Σ₂)⁻¹ (..., D, D), aligned
    difference μ₂ − μ₁ (..., D)). The S = 3^P copies (P periodic dims) are the second factor aligned
    to the nearest 2π-copy of the first, then shifted by {-2π, 0, +2π}; index 0 is the nearest. Summed
    over the copies this is ∫ N_wrapped(x; μ₁, Σ₁) N_wrapped(x; μ₂, Σ₂) dx, exact up to the truncated copies.
    """
    pidx = np.flatnonzero(periodic)
    d = m2 - m1
    d[..., pidx] = wrap_angle(d[..., pidx])
    inv, logdet = _inv_logdet(c1 + c2)
    inv_d = _mv(inv, d)
    maha = (d * inv_d).sum(-1)[..., None]
    if pidx.size:
        ks = _shift_grid(periodic, PRODUCT_SHIFTS)[:, pidx]  # (S, P)
        sub = inv[..., pidx[:, None], pidx]  # (..., P, P)
        cross = (inv_d[..., pidx, None] * ks.T).sum(-2)  # (..., S): shiftᵀ Σ⁻¹ d
        quad = (sub[..., None, :, :] * (ks[:, :, None] * ks[:, None, :])).sum((-1, -2))  # shiftᵀ Σ⁻¹ shift
        maha = maha + 2.0 * cross + quad
    return -0.5 * (m1.shape[-1] * LOG_2PI + logdet)[..., None] - 0.5 * maha, inv, d


def _pair_posterior(m1, c1, inv, d, periodic):
    """Mean (..., D) and covariance (..., D, D) of N(μ₁, Σ₁)·N(μ₁ + d, Σ₂) given inv = (Σ₁+Σ₂)⁻¹ (eq. 8)."""
    gain = _mm(c1, inv)
    mean = _wrap_point(m1 + _mv(gain, d), periodic)
    return mean, _symmetrize(c1 - _mm(gain, c1))


def _pair_products(lw1, m1, c1, lw2, m2, c2, periodic):
    """Products of aligned pairs of components (eq. 8), with every 2π-shifted copy (see `_pair_evidence`).

    Returns log-weights (..., S), means (..., S, D), covariances (..., D, D) (shared by the copies).
    """
    log_n, inv, d = _pair_evidence(m1, c1, m2, c2, periodic)
    pidx = np.flatnonzero(periodic)
    ks = _shift_grid(periodic, PRODUCT_SHIFTS)[:, pidx]  # (S, P)
    gain = _mm(c1, inv)
    mean = (m1 + _mv(gain, d))[..., None, :]  # the nearest alignment; the copies add gain · shift
    for j, p in enumerate(pidx):
        mean = mean + gain[..., None, :, p] * ks[:, j, None]
    return (lw1 + lw2)[..., None] + log_n, _wrap_point(mean, periodic), _symmetrize(c1 - _mm(gain, c1))


def _product(lw1, m1, c1, lw2, m2, c2, periodic):
    """Componentwise product of two mixtures (eq. 7–8), batched over leading dimensions.

    Args: log-weights (..., K1) and (..., K2), means (..., K, D), covariances (..., K, D, D);
    periodic (D,) bool. Returns log-weights (..., K1·K2·S), means (..., K1·K2·S, D), covariances of the
    product, pairs in row-major (i, j) order, each with its S shifted copies (see `_pair_products`).
    """
    lw, mean, cov = _pair_products(
        lw1[..., :, None],
        m1[..., :, None, :],
        c1[..., :, None, :, :],
        lw2[..., None, :],
        m2[..., None, :, :],
        c2[..., None, :, :, :],
        periodic,
    )
    n_s, dim = lw.shape[-1], m1.shape[-1]
    batch = lw.shape[:-3]
    k = lw.shape[-3] * lw.shape[-2] * n_s
    cov = np.broadcast_to(cov[..., None, :, :], (*cov.shape[:-2], n_s, dim, dim))
    return lw.reshape(*batch, k), mean.reshape(*batch, k, dim), cov.reshape(*batch, k, dim, dim)


def _moments(lw, m, c, periodic, ref):
    """Total log-weight, mean and covariance (eq. 9) of mixtures (..., K), periodic dims about `ref` (..., D).

    Deviations in periodic dims are taken as wrap(μ_k − ref), i.e. eq. 9 in the frame unwrapped at `ref`.
    """
    total = logsumexp(lw, axis=-1)
    w = np.exp(lw - total[..., None])[..., None, :]  # (..., 1, K); exp(−inf) = 0 for padding
    d = _wrap_diff(m - ref[..., None, :], periodic)
    shift = (w @ d)[..., 0, :]
    dev = d - shift[..., None, :]
    cov = (w * np.swapaxes(dev, -1, -2)) @ dev  # Σ_k w_k dev_k dev_kᵀ
    if c is not None:
        dim = c.shape[-1]
        cov = cov + (w @ c.reshape(*c.shape[:-2], dim * dim))[..., 0, :].reshape(*c.shape[:-3], dim, dim)
    return total, _wrap_point(ref + shift, periodic), _symmetrize(cov)


def _circular_reference(lw, m, periodic):
    """A reference point (..., D) for moments: weighted circular mean in periodic dims, 0 elsewhere."""
    ref = np.zeros(m.shape[:-2] + m.shape[-1:])
    pidx = np.flatnonzero(periodic)
    if pidx.size:
        w = np.exp(lw - np.max(lw, axis=-1, keepdims=True))[..., None, :]
        ang = m[..., pidx]
        ref[..., pidx] = np.arctan2((w @ np.sin(ang))[..., 0, :], (w @ np.cos(ang))[..., 0, :])
    return ref


def merged_moments(lw, m, c, periodic):
    """Batched eq. 9: (total log-weight (...), mean (..., D), covariance (..., D, D)) of mixtures (..., K).

    With c None the components are points (weighted samples, particles).
    """
    return _moments(lw, m, c, periodic, _circular_reference(lw, m, periodic))


class GaussianMixture:
    """A weighted sum of (wrapped) Gaussians over a D-dimensional space ℝᵐ × Sⁿ.

    Args:
        weights: (K,) non-negative weights (need not sum to 1).
        means: (K, D); periodic dimensions in radians (stored wrapped to [0, 2π)).
        covariances: (K, D, D) symmetric positive definite.
        periodic: (D,) bool, True for angular dimensions (period 2π); default all False.
    """

    __slots__ = ("_log_weights", "_means", "_covariances", "_periodic", "_log_total")

    def __init__(self, weights, means, covariances, periodic=None):
        weights = np.asarray(weights, dtype=float)
        means = np.asarray(means, dtype=float)
        covariances = np.asarray(covariances, dtype=float)
        if weights.ndim != 1:
            raise ValueError(f"weights must have shape (K,), got {weights.shape}")
        if means.ndim != 2 or means.shape[0] != weights.shape[0]:
            raise ValueError(f"means must have shape (K, D) with K={weights.shape[0]}, got {means.shape}")
        k, dim = means.shape
        if covariances.shape != (k, dim, dim):
            raise ValueError(f"covariances must have shape {(k, dim, dim)}, got {covariances.shape}")
        if not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ValueError(f"weights must be finite and non-negative, got {weights}")
        if not np.all(np.isfinite(means)) or not np.all(np.isfinite(covariances)):
            raise ValueError("means and covariances must be finite")
        scale = np.maximum(np.abs(covariances).max(axis=(1, 2)), 1e-300)
        asym = np.abs(covariances - np.swapaxes(covariances, 1, 2)).max(axis=(1, 2)) / scale
        if np.any(asym > 1e-8):
            bad = int(np.argmax(asym))
            raise ValueError(f"covariance {bad} is not symmetric (relative asymmetry {asym[bad]:.3g})")
        covariances = _symmetrize(covariances)
        try:
            np.linalg.cholesky(covariances)
        except np.linalg.LinAlgError:
            eig = np.linalg.eigvalsh(covariances).min(axis=1)
            bad = int(np.argmin(eig))
            raise ValueError(
                f"covariance {bad} is not positive definite (smallest eigenvalue {eig[bad]:.3g})"
            ) from None
        periodic = _as_periodic(periodic, dim)
        with np.errstate(divide="ignore"):
            lw = np.log(weights)
        self._init(lw, means, covariances, periodic)

    def _init(self, lw, means, covs, periodic):
        self._log_total = None  # computed on first use; a mixture is immutable
        self._log_weights = lw
        self._means = _wrap_point(means, periodic)
        self._covariances = covs
        self._periodic = periodic

    @classmethod
    def from_log_weights(cls, log_weights, means, covariances, periodic=None) -> GaussianMixture:
        """Build from log-weights (K,) without validation (internal fast path; inputs must be valid)."""
        self = cls.__new__(cls)
        means = np.asarray(means, dtype=float)
        self._init(
            np.asarray(log_weights, dtype=float),
            means,
            np.asarray(covariances, dtype=float),
            _as_periodic(periodic, means.shape[-1]),
        )
        return self

    # -- properties ---------------------------------------------------------------------------
    @property
    def log_weights(self) -> np.ndarray:
        """(K,) natural-log weights (−inf for a zero weight)."""
        return self._log_weights

    @property
    def weights(self) -> np.ndarray:
        """(K,) weights."""
        return np.exp(self._log_weights)

    @property
    def means(self) -> np.ndarray:
        """(K, D) means; periodic dims in [0, 2π)."""
        return self._means

    @property
    def covariances(self) -> np.ndarray:
        """(K, D, D) covariances."""
        return self._covariances

    @property
    def periodic(self) -> np.ndarray:
        """(D,) bool mask of the periodic (angular) dimensions."""
        return self._periodic

    @property
    def n_components(self) -> int:
        return self._log_weights.shape[0]

    @property
    def dim(self) -> int:
        return self._means.shape[1]

    @property
    def log_total_weight(self) -> float:
        """log Σ weights."""
        if self._log_total is None:
            self._log_total = float(logsumexp(self._log_weights)) if self.n_components else -np.inf
        return self._log_total

    @property
    def total_weight(self) -> float:
        """Σ weights: for a product, the evidence ∫ p·l (eq. 2)."""
        return float(np.exp(self.log_total_weight))

    def normalized(self) -> GaussianMixture:
        """The same mixture with weights summing to 1."""
        return self.scaled(-self.log_total_weight)

    def scaled(self, log_factor: float) -> GaussianMixture:
        """The mixture with every weight multiplied by exp(log_factor)."""
        out = self._with(self._log_weights + log_factor)
        if self._log_total is not None:
            out._log_total = self._log_total + log_factor
        return out

    def _with(self, lw, means=None, covs=None) -> GaussianMixture:
        return GaussianMixture.from_log_weights(
            lw,
            self._means if means is None else means,
            self._covariances if covs is None else covs,
            self._periodic,
        )

    def __repr__(self) -> str:
        return (
            f"GaussianMixture(n_components={self.n_components}, dim={self.dim}, total_weight={self.total_weight:.4g})"
        )

    # -- densities ----------------------------------------------------------------------------
    def _squared_distances(self, x) -> np.ndarray:
        """(N, K, S) squared Mahalanobis distances of points x (N, D) to every 2π-copy of every component."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.shape[-1] != self.dim:
            raise ValueError(f"points must have shape (N, {self.dim}), got {x.shape}")
        inv, _ = _inv_logdet(self._covariances)  # (K, D, D)
        d = _wrap_diff(x[:, None, :] - self._means[None], self._periodic)  # (N, K, D)
        ds = d[:, :, None, :] + _shift_grid(self._periodic, PDF_SHIFTS)  # (N, K, S, D)
        return np.einsum("nksd,kde,nkse->nks", ds, inv, ds)

    def component_logpdf(self, x) -> np.ndarray:
        """log N_wrapped(x; μ_k, Σ_k) at points x (N, D) → (N, K), weights excluded."""
        _, logdet = _inv_logdet(self._covariances)
        return logsumexp(-0.5 * self._squared_distances(x), axis=-1) - 0.5 * (self.dim * LOG_2PI + logdet)

    def mahalanobis(self, x) -> np.ndarray:
        """Mahalanobis distance of points x (N, D) to each component's nearest 2π-copy → (N, K)."""
        return np.sqrt(self._squared_distances(x).min(axis=-1))

    def logpdf(self, x) -> np.ndarray:
        """log of Σ_k w_k N_wrapped(x; μ_k, Σ_k) at points x (N, D) → (N,)."""
        return logsumexp(self.component_logpdf(x) + self._log_weights, axis=-1)

    def pdf(self, x) -> np.ndarray:
        """Σ_k w_k N_wrapped(x; μ_k, Σ_k) at points x (N, D) → (N,), weights included."""
        return np.exp(self.logpdf(x))

    # -- Bayesian operations ------------------------------------------------------------------
    def _check_compatible(self, other: GaussianMixture) -> None:
        if other.dim != self.dim:
            raise ValueError(f"dimension mismatch: {self.dim} vs {other.dim}")
        if not np.array_equal(other.periodic, self.periodic):
            raise ValueError(f"periodic masks differ: {self.periodic.tolist()} vs {other.periodic.tolist()}")

    def product(self, other: GaussianMixture) -> GaussianMixture:
        """The unnormalized mixture with pdf = self.pdf × other.pdf (eq. 7–8); its total weight is ∫ self·other.

        Exact across the 0/2π cut: every pair keeps its copies at the nearest alignment and ±2π,
        copies below NEGLIGIBLE_COPY of the heaviest component's weight are dropped.
        """
        self._check_compatible(other)
        lw, m, c = _product(
            self._log_weights,
            self._means,
            self._covariances,
            other._log_weights,
            other._means,
            other._covariances,
            self._periodic,
        )
        n_s = _shift_grid(self._periodic, PRODUCT_SHIFTS).shape[0]
        is_copy = (np.arange(lw.size) % n_s) != 0
        keep = ~(is_copy & (lw < lw.max(initial=-np.inf) + np.log(NEGLIGIBLE_COPY)))
        return GaussianMixture.from_log_weights(lw[keep], m[keep], c[keep], self._periodic)

    def merged(self) -> GaussianMixture:
        """One component with the same total weight, mean and covariance (eq. 9); circular mean in periodic dims."""
        lw, mean, cov = merged_moments(self._log_weights, self._means, self._covariances, self._periodic)
        return GaussianMixture.from_log_weights(np.array([lw]), mean[None], cov[None], self._periodic)

    def concatenated(self, other: GaussianMixture) -> GaussianMixture:
        """The sum of two mixtures (components of both)."""
        self._check_compatible(other)
        return GaussianMixture.from_log_weights(
            np.concatenate([self._log_weights, other._log_weights]),
            np.concatenate([self._means, other._means]),
            np.concatenate([self._covariances, other._covariances]),
            self._periodic,
        )

    def reduced(self, max_components: int, prune_below: float = 1e-4, merge_distance: float = 0.5) -> GaussianMixture:
        """Prune → merge → cap, preserving the total weight (Salmond's Mahalanobis-gate reduction).

        1. Prune: drop components whose weight is below `prune_below` × total weight (the heaviest stays);
           the survivors are rescaled to the original total.
        2. Merge: in order of decreasing weight, the heaviest unassigned component leads a group of every
           unassigned component whose Mahalanobis distance to it, under the leader's covariance, is
           ≤ `merge_distance` (in standard deviations).
        3. Cap: once `max_components` groups exist, every component still unassigned joins the group whose
           leader is nearest (same distance).
        Each group is merged moment-preservingly (eq. 9, periodic dims about the group's leader).
        """
        if max_components < 1:
            raise ValueError(f"max_components must be ≥ 1, got {max_components}")
        lw, m, c, p = self._log_weights, self._means, self._covariances, self._periodic
        total = self.log_total_weight
        if self.n_components == 0 or not np.isfinite(total):
            return self
        keep = lw >= total + np.log(prune_below) if prune_below > 0 else np.isfinite(lw)
        keep[np.argmax(lw)] = True
        order = np.flatnonzero(keep)[np.argsort(-lw[keep], kind="stable")]
        lw, m, c = lw[order], m[order], c[order]
        lw = lw + (total - logsumexp(lw))
        k = lw.size
        inv, _ = _inv_logdet(c)

        def distance2(rows: np.ndarray) -> np.ndarray:
            """Squared Mahalanobis distances (R, K) from components `rows` under their own covariances."""
            d = _wrap_diff(m[None, :, :] - m[rows, None, :], p)
            return (d * _mv(inv[rows, None], d)).sum(-1)

        # Leaders are taken in weight order, so the first rows are computed in one block, others on demand.
        n_block = min(k, max_components + 4)
        block = distance2(np.arange(n_block))
        group = np.full(k, -1)
        free = np.ones(k, dtype=bool)
        leaders, rows = [], []
        while len(leaders) < max_components and free.any():  # at most max_components groups
            leader = int(np.argmax(free))
            row = block[leader] if leader < n_block else distance2(np.array([leader]))[0]
            members = free & (row <= merge_distance**2)
            members[leader] = True
            group[members] = len(leaders)
            leaders.append(leader)
            rows.append(row)
            free &= ~members
        leaders = np.asarray(leaders)
        if free.any():
            group[free] = np.argmin(np.stack(rows)[:, free], axis=0)
        return GaussianMixture.from_log_weights(*_merge_groups(lw, m, c, p, group, leaders), p)

    # -- sampling and point estimates ---------------------------------------------------------
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points (n, D) drawn from the normalized mixture; periodic dims wrapped to [0, 2π)."""
        w = np.exp(self._log_weights - self.log_total_weight)
        comp = rng.choice(self.n_components, size=n, p=w / w.sum())
        chol = np.linalg.cholesky(self._covariances)
        z = rng.standard_normal((n, self.dim))
        x = self._means[comp] + np.einsum("nde,ne->nd", chol[comp], z)
        return _wrap_point(x, self._periodic)

    def mode(self, iterations: int = 100, tol: float = 1e-9, starts: int = 8) -> np.ndarray:
        """The global maximum (D,) of the pdf, searched from the `starts` highest component peaks.

        Each step is Newton's on log p where its Hessian is negative definite (quadratic convergence near
        a maximum), else the fixed-point step x ← (Σ_k r_k Σ_k⁻¹)⁻¹ Σ_k r_k Σ_k⁻¹ μ_k with responsibilities
        r_k(x) (Carreira-Perpiñán 2000), an ascent step everywhere; means are aligned to the nearest 2π-copy
        of x. The converged point with the highest pdf wins.
        """
        p = self._periodic
        dim = self.dim
        inv, logdet = _inv_logdet(self._covariances)  # (K, D, D)
        base = self._log_weights - 0.5 * logdet  # log peak height of each component
        order = np.argsort(-base, kind="stable")[:starts]
        x = self._means[order].copy()  # (S, D)
        active = np.ones(len(x), dtype=bool)
        inv_flat = inv.reshape(-1, dim * dim)
        for _ in range(iterations):
            xa = x[active]
            d = _wrap_diff(self._means[None] - xa[:, None], p)  # (S, K, D)
            inv_d = _mv(inv[None], d)  # Σ_k⁻¹ (μ_k − x)
            r = base - 0.5 * (d * inv_d).sum(-1)
            r = np.exp(r - r.max(axis=1, keepdims=True))
            r /= r.sum(axis=1, keepdims=True)  # (S, K) responsibilities
            grad = (r[..., None] * inv_d).sum(1)  # ∇ log p
            precision = (r @ inv_flat).reshape(-1, dim, dim)  # Σ_k r_k Σ_k⁻¹
            a_inv, _ = _inv_logdet(precision)
            step = _mv(a_inv, grad)  # fixed-point step
            outer = (r[..., None, None] * inv_d[..., :, None] * inv_d[..., None, :]).sum(1)
            hessian = outer - precision - grad[:, :, None] * grad[:, None, :]  # ∇² log p
            newton = np.linalg.eigvalsh(hessian).max(axis=1) < 0
            if newton.any():
                step[newton] = -np.linalg.solve(hessian[newton], grad[newton][..., None])[..., 0]
            x[active] = _wrap_point(xa + step, p)
            moving = np.abs(step).max(axis=1) >= tol
            active[np.flatnonzero(active)[~moving]] = False
            if not active.any():
                break
        return x[int(np.argmax(self.logpdf(x)))]


def _merge_groups(lw, m, c, periodic, group, leaders):
    """Merge components (K,) into groups (G,) moment-preservingly (eq. 9), periodic dims about each leader."""
    g, dim = leaders.size, m.shape[1]
    onehot = group[None, :] == np.arange(g)[:, None]  # (G, K)
    # No member outweighs its leader (leaders are taken in weight order): exp(lw − lw_leader) ≤ 1, no underflow.
    rel = np.where(onehot, np.exp(lw - lw[leaders][group])[None, :], 0.0)
    sums = rel.sum(axis=1)
    total = lw[leaders] + np.log(sums)
    w = rel / sums[:, None]  # (G, K), rows sum to 1
    d = _wrap_diff(m - m[leaders][group], periodic)
    shift = w @ d  # (G, D)
    dev = d - shift[group]
    second = c + dev[:, :, None] * dev[:, None, :]
    cov = (w @ second.reshape(-1, dim * dim)).reshape(g, dim, dim)
    return total, _wrap_point(m[leaders] + shift, periodic), _symmetrize(cov)


def _as_periodic(periodic, dim: int) -> np.ndarray:
    if periodic is None:
        return np.zeros(dim, dtype=bool)
    periodic = np.asarray(periodic, dtype=bool)
    if periodic.shape != (dim,):
        raise ValueError(f"periodic must have shape ({dim},), got {periodic.shape}")
    return periodic
