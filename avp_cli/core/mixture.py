"""Gaussian mixtures on ℝᵐ × Sⁿ: product (eq. 7–8), merging (eq. 9), reduction, pdf, sampling, mode.

Periodic dimensions (angles, radians, period 2π) are *wrapped* Gaussians: a component stands for the
density Σ_k N(x + 2πk; μ, Σ) restricted to [0, 2π). Weights are kept as log-weights and need not sum
to one: a feature likelihood is a *scaled* mixture.

The batched array functions under this class (over log-weights, means, covariances) are in
`avp_cli.core.arrays`.
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.arrays import (
    LOG_2PI,
    NEGLIGIBLE_COPY,
    batch_copies,
    descending_order,
    inv_logdet,
    logsumexp,
    matvec,
    merge_groups,
    merged_moments,
    nearest,
    product,
    shift_grid,
    symmetrize,
    tie_key,
    wrap_diff,
    wrap_point,
)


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
        covariances = symmetrize(covariances)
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
        self._means = wrap_point(means, periodic)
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
        """(N, K, S) squared Mahalanobis distances of points x (N, D) to the 2π-copies of every component that
        its wrapped density needs (`copies_per_side`)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if x.shape[-1] != self.dim:
            raise ValueError(f"points must have shape (N, {self.dim}), got {x.shape}")
        inv, _ = inv_logdet(self._covariances)  # (K, D, D)
        d = wrap_diff(x[:, None, :] - self._means[None], self._periodic)  # (N, K, D)
        n = batch_copies(self._covariances[None], inv[None], matvec(inv[None], d), self._periodic)
        ds = d[:, :, None, :] + shift_grid(self._periodic, n)  # (N, K, S, D)
        return np.einsum("nksd,kde,nkse->nks", ds, inv, ds)

    def component_logpdf(self, x) -> np.ndarray:
        """log N_wrapped(x; μ_k, Σ_k) at points x (N, D) → (N, K), weights excluded."""
        _, logdet = inv_logdet(self._covariances)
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

        Exact across the 0/2π cut and for any width: every pair keeps its copies at the nearest alignment
        and the 2π-shifts its summed covariance needs (`copies_per_side`); shifted copies below
        NEGLIGIBLE_COPY of the heaviest component's weight are dropped.
        """
        self._check_compatible(other)
        lw, m, c, n_s = product(
            self._log_weights,
            self._means,
            self._covariances,
            other._log_weights,
            other._means,
            other._covariances,
            self._periodic,
        )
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

        Orders and nearest leaders compare weights and distances rounded to 1/TIE_SCALE (see `tie_key`).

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
        order = np.flatnonzero(keep)[descending_order(lw[keep])]
        lw, m, c = lw[order], m[order], c[order]
        lw = lw + (total - logsumexp(lw))
        k = lw.size
        inv, _ = inv_logdet(c)

        def distance2(rows: np.ndarray) -> np.ndarray:
            """Squared Mahalanobis distances (R, K) from components `rows` under their own covariances."""
            d = wrap_diff(m[None, :, :] - m[rows, None, :], p)
            return (d * matvec(inv[rows, None], d)).sum(-1)

        # Leaders are taken in weight order, so the first rows are computed in one block, others on demand.
        n_block = min(k, max_components + 4)
        block = distance2(np.arange(n_block))
        group = np.full(k, -1)
        free = np.ones(k, dtype=bool)
        leaders: list[int] = []
        rows: list[np.ndarray] = []
        while len(leaders) < max_components and free.any():  # at most max_components groups
            leader = int(np.argmax(free))
            row = block[leader] if leader < n_block else distance2(np.array([leader]))[0]
            members = free & (row <= merge_distance**2)
            members[leader] = True
            group[members] = len(leaders)
            leaders.append(leader)
            rows.append(row)
            free &= ~members
        if free.any():
            group[free] = nearest(np.stack(rows)[:, free])
        return GaussianMixture.from_log_weights(*merge_groups(lw, m, c, p, group, np.asarray(leaders)), p)

    # -- sampling and point estimates ---------------------------------------------------------
    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points (n, D) drawn from the normalized mixture; periodic dims wrapped to [0, 2π)."""
        w = np.exp(self._log_weights - self.log_total_weight)
        comp = rng.choice(self.n_components, size=n, p=w / w.sum())
        chol = np.linalg.cholesky(self._covariances)
        z = rng.standard_normal((n, self.dim))
        x = self._means[comp] + np.einsum("nde,ne->nd", chol[comp], z)
        return wrap_point(x, self._periodic)

    def mode(self, iterations: int = 100, tol: float = 1e-9, starts: int = 8) -> np.ndarray:
        """The global maximum (D,) of the pdf, searched from the `starts` highest component peaks.

        Each step is Newton's on log p where its Hessian is negative definite (quadratic convergence near
        a maximum), else the fixed-point step x ← (Σ_k r_k Σ_k⁻¹)⁻¹ Σ_k r_k Σ_k⁻¹ μ_k with responsibilities
        r_k(x) (Carreira-Perpiñán 2000), an ascent step everywhere; means are aligned to the nearest 2π-copy
        of x. The converged point with the highest pdf wins (compared by `tie_key`, the first on ties).
        """
        p = self._periodic
        dim = self.dim
        inv, logdet = inv_logdet(self._covariances)  # (K, D, D)
        base = self._log_weights - 0.5 * logdet  # log peak height of each component
        order = descending_order(base)[:starts]
        x = self._means[order].copy()  # (S, D)
        active = np.ones(len(x), dtype=bool)
        inv_flat = inv.reshape(-1, dim * dim)
        for _ in range(iterations):
            xa = x[active]
            d = wrap_diff(self._means[None] - xa[:, None], p)  # (S, K, D)
            inv_d = matvec(inv[None], d)  # Σ_k⁻¹ (μ_k − x)
            r = base - 0.5 * (d * inv_d).sum(-1)
            r = np.exp(r - r.max(axis=1, keepdims=True))
            r /= r.sum(axis=1, keepdims=True)  # (S, K) responsibilities
            grad = (r[..., None] * inv_d).sum(1)  # ∇ log p
            precision = (r @ inv_flat).reshape(-1, dim, dim)  # Σ_k r_k Σ_k⁻¹
            a_inv, _ = inv_logdet(precision)
            step = matvec(a_inv, grad)  # fixed-point step
            outer = (r[..., None, None] * inv_d[..., :, None] * inv_d[..., None, :]).sum(1)
            hessian = outer - precision - grad[:, :, None] * grad[:, None, :]  # ∇² log p
            newton = np.linalg.eigvalsh(hessian).max(axis=1) < 0
            if newton.any():
                step[newton] = -np.linalg.solve(hessian[newton], grad[newton][..., None])[..., 0]
            x[active] = wrap_point(xa + step, p)
            moving = np.abs(step).max(axis=1) >= tol
            active[np.flatnonzero(active)[~moving]] = False
            if not active.any():
                break
        return x[int(np.argmax(tie_key(self.logpdf(x))))]


def _as_periodic(periodic, dim: int) -> np.ndarray:
    if periodic is None:
        return np.zeros(dim, dtype=bool)
    periodic = np.asarray(periodic, dtype=bool)
    if periodic.shape != (dim,):
        raise ValueError(f"periodic must have shape ({dim},), got {periodic.shape}")
    return periodic
