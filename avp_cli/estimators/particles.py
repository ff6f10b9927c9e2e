"""The sampling-based peer of the paper's filter (section II, Deinzer's Condensation + Parzen estimates).

A `ParticleEstimator` holds N weighted particles per object class over ℝᵐ × Sⁿ, drawn from the same
prior as the Gaussian-mixture belief, and multiplies in the same trained feature likelihoods, evaluated
pointwise: P(f | q, c, a) = floor[f] + Σ_l w_l N_wrapped(q; μ_l, Σ_l) at every particle, for every detected
feature (the trial loop's naive-Bayes update, eq. 4; a non-detection carries no update, as for the GMM).

Weights are joint log-weights log P(class, particle) summed to one over all classes, so the class
probabilities are the classes' particle masses. After an update a class whose effective sample size
falls below `resample_threshold`·N is resampled systematically (its class mass kept) and roughened: every
particle is jittered by N(0, (roughening·h)² Σ), Σ the class's weighted covariance before resampling and
h = (4 / (N (D + 2)))^(1/(D + 4)) Silverman's factor, angles wrapped back to [0, 2π).

Pose estimate: the mode of a Gaussian kernel density of the particles (bandwidth Silverman's factor ×
the weighted covariance), evaluated at (a systematic subsample of) the particles, the best refined by
mean-shift. Moments (eq. 9 on particles): weighted circular mean and wrapped deviations in angles.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from avp_cli.arrays import LOG_2PI, inv_logdet, logsumexp, merged_moments, wrap_diff, wrap_point
from avp_cli.entropy import gaussian_entropy
from avp_cli.likelihood import LikelihoodTable, feature_probabilities
from avp_cli.mixture import GaussianMixture

CRITERIA = ("merged_upper_bound", "parzen")


# ---- weighted particle statistics ------------------------------------------------------------------------
def weighted_moments(lw: np.ndarray, x: np.ndarray, periodic: np.ndarray):
    """Eq. 9 on weighted points: (total log-weight (...), mean (..., D), covariance (..., D, D)).

    Args: log-weights (..., N) (need not be normalized; −inf allowed), points (..., N, D) broadcastable
    against them. Periodic dims: the weighted circular mean is the reference, deviations are wrapped about
    it, and the mean is the reference plus the mean wrapped deviation (`avp_cli.arrays.merged_moments`).
    """
    x = np.broadcast_to(x, (*np.shape(lw), x.shape[-1]))
    return merged_moments(lw, x, None, periodic)


def effective_sample_size(lw: np.ndarray) -> np.ndarray:
    """(Σw)² / Σw² of log-weights (..., N) → (...)."""
    return np.exp(2.0 * logsumexp(lw, axis=-1) - logsumexp(2.0 * lw, axis=-1))


def systematic_indices(lw: np.ndarray, n: int, offset: float) -> np.ndarray:
    """Systematic resampling: n indices into log-weights (N,) at the points (offset + k)/n, offset ∈ [0, 1)."""
    w = np.exp(lw - logsumexp(lw))
    cdf = np.cumsum(w)
    cdf[-1] = 1.0
    return np.minimum(np.searchsorted(cdf, (offset + np.arange(n)) / n, side="right"), lw.size - 1)


def silverman_factor(n: int, dim: int) -> float:
    """Silverman's rule of thumb for a Gaussian kernel: h = (4 / (n (D + 2)))^(1/(D + 4)) (times the std)."""
    return float((4.0 / (max(n, 1) * (dim + 2))) ** (1.0 / (dim + 4)))


def _regularized(cov: np.ndarray) -> np.ndarray:
    """cov with a tiny ridge so that a collapsed particle set still has a Cholesky factor."""
    dim = cov.shape[-1]
    ridge = 1e-12 * np.maximum(np.trace(cov, axis1=-2, axis2=-1)[..., None, None], 1e-12)
    return cov + ridge * np.eye(dim)


def kde_kernel_matrix(points: np.ndarray, sources: np.ndarray, bandwidth: np.ndarray, periodic) -> np.ndarray:
    """K[i, j] = N(points_i − sources_j; 0, bandwidth) (nearest 2π-copy in angles) → (M, J)."""
    inv, logdet = inv_logdet(_regularized(bandwidth))
    dim = points.shape[-1]
    d = [points[:, j, None] - sources[None, :, j] for j in range(dim)]  # (M, J) planes
    for j in np.flatnonzero(periodic):
        d[j] = (d[j] + np.pi) % (2.0 * np.pi) - np.pi
    maha = sum(inv[i, i] * d[i] * d[i] for i in range(dim))
    maha = maha + sum(2.0 * inv[i, j] * d[i] * d[j] for i in range(dim) for j in range(i + 1, dim))
    return np.exp(-0.5 * maha - 0.5 * (dim * LOG_2PI + logdet))


def parzen_entropy(x: np.ndarray, lw: np.ndarray, bandwidth: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Parzen (resubstitution) estimate of −E[log p] in nats of weighted points, batched over weight sets.

    h = −Σ_i w_i log p̂(x_i), p̂(x) = Σ_j w_j N(x − x_j; 0, bandwidth).

    Args: points (M, D); log-weights (..., M) (normalized here); bandwidth (D, D), shared by the batch.
    """
    k = kde_kernel_matrix(x, x, bandwidth, periodic)  # (M, M), symmetric
    w = np.exp(lw - logsumexp(lw, axis=-1, keepdims=True))
    dens = w @ k  # (..., M): p̂(x_i) = Σ_j w_j K[j, i]
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(w > 0, w * np.log(dens), 0.0)
    return -terms.sum(axis=-1)


def class_entropy_term(class_log_mass: np.ndarray) -> np.ndarray:
    """H(class) in nats from per-class log masses (..., C)."""
    p = np.exp(class_log_mass - logsumexp(class_log_mass, axis=-1, keepdims=True))
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.where(p > 0, p * np.log(p), 0.0).sum(axis=-1), p


class ParticleEstimator:
    """N weighted particles per class, updated by the trained likelihoods evaluated pointwise.

    Args:
        prior: the pose prior of every class (normalized or not); particles are drawn from it.
        names: class names, in the table's class order.
        table: trained likelihoods.
        count: particles per class.
        rng: drives the initial draw, resampling and roughening (the caller seeds it from the trial).
        resample_threshold: resample a class when its effective sample size < threshold · count.
        roughening: jitter std as a multiple of Silverman's factor × the class's weighted std (0: none).
        criterion: `entropy()`: "merged_upper_bound" (eq. 12 on the weighted covariance) or "parzen".
        kde_points: at most this many particles (a systematic subsample) enter the kernel density
            estimates of `pose_estimate` and the Parzen entropy.
    """

    kind = "particles"

    def __init__(
        self,
        prior: GaussianMixture,
        names: Sequence[str],
        table: LikelihoodTable,
        count: int,
        rng: np.random.Generator,
        resample_threshold: float = 0.5,
        roughening: float = 0.5,
        criterion: str = "merged_upper_bound",
        kde_points: int = 1000,
    ):
        if criterion not in CRITERIA:
            raise ValueError(f"unknown particle entropy criterion {criterion!r}; known: {', '.join(CRITERIA)}")
        if count < 2:
            raise ValueError(f"a particle filter needs at least 2 particles per class, got {count}")
        if len(names) != len(table.objects):
            raise ValueError(f"{len(names)} class names for a likelihood table of {len(table.objects)} classes")
        self.names = tuple(names)
        self.table = table
        self.periodic = np.asarray(table.periodic, dtype=bool)
        self.count = int(count)
        self.rng = rng
        self.resample_threshold = float(resample_threshold)
        self.roughening = float(roughening)
        self.criterion = criterion
        self.kde_points = int(kde_points)
        n_c = len(self.names)
        prior = prior.normalized()
        self.particles = np.stack([prior.sample(self.count, rng) for _ in range(n_c)])  # (C, N, D)
        self.log_weights = np.full((n_c, self.count), -np.log(n_c * self.count))  # joint, Σ exp = 1
        self.resample_count = 0

    # ---- Bayes' rule -------------------------------------------------------------------------------------
    def log_likelihood(self, viewpoint: int, detected: np.ndarray) -> np.ndarray:
        """(C, N) log Π_{f detected} P(f | particle, c, viewpoint) (eq. 4)."""
        feats = np.flatnonzero(detected)
        out = np.zeros(self.log_weights.shape)
        if feats.size == 0:
            return out
        for c in range(len(self.names)):  # a loop over classes (few), not particles
            p = feature_probabilities(self.table, c, self.particles[c], [viewpoint], feats)[:, 0, :]
            with np.errstate(divide="ignore"):
                out[c] = np.log(p).sum(axis=-1)
        return out

    def update(self, viewpoint: int, detected: np.ndarray) -> None:
        """Multiply the particle weights by the detected features' likelihoods, normalize, resample if degenerate."""
        lw = self.log_weights + self.log_likelihood(viewpoint, np.asarray(detected, dtype=bool))
        total = logsumexp(lw)
        if not np.isfinite(total):
            raise ValueError("the observation has zero likelihood at every particle (a zero false-positive floor?)")
        self.log_weights = lw - total
        self._resample_degenerate()

    def _resample_degenerate(self) -> None:
        n = self.count
        mass = logsumexp(self.log_weights, axis=-1)  # (C,)
        ess = effective_sample_size(self.log_weights)
        for c in np.flatnonzero(np.isfinite(mass) & (ess < self.resample_threshold * n)):
            self.resample_class(int(c))

    def resample_class(self, c: int) -> None:
        """Systematic resampling of class c (its mass kept), then roughening; angles wrapped to [0, 2π)."""
        n, dim = self.count, self.periodic.size
        lw = self.log_weights[c]
        mass = logsumexp(lw)
        _, _, cov = weighted_moments(lw, self.particles[c], self.periodic)
        x = self.particles[c][systematic_indices(lw, n, float(self.rng.random()))]
        if self.roughening > 0:
            scale = self.roughening * silverman_factor(n, dim)
            chol = np.linalg.cholesky(_regularized(cov))
            x = x + scale * self.rng.standard_normal((n, dim)) @ chol.T
        self.particles[c] = wrap_point(x, self.periodic)
        self.log_weights[c] = mass - np.log(n)
        self.resample_count += 1

    # ---- read-outs -----------------------------------------------------------------------------------------
    @property
    def class_probabilities(self) -> np.ndarray:
        mass = logsumexp(self.log_weights, axis=-1)
        return np.exp(mass - logsumexp(mass))

    def merged(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-class weighted mean (C, D) and covariance (C, D, D) (eq. 9 on the particles)."""
        _, mean, cov = weighted_moments(self.log_weights, self.particles, self.periodic)
        return mean, cov

    def kde_indices(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """(particle indices (M,), normalized log-weights (M,)) of class c's kernel density points.

        All particles when count ≤ `kde_points`, else a deterministic systematic subsample (offset ½, equal
        weights), so read-outs do not consume the filter's random stream.
        """
        lw = self.log_weights[c]
        if self.count <= self.kde_points:
            return np.arange(self.count), lw - logsumexp(lw)
        idx = systematic_indices(lw, self.kde_points, 0.5)
        return idx, np.full(idx.size, -np.log(idx.size))

    def kde_sample(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """(points (M, D), normalized log-weights (M,)) of class c's kernel density (see `kde_indices`)."""
        idx, lw = self.kde_indices(c)
        return self.particles[c][idx], lw

    def kde_bandwidth(self, c: int, n_points: int) -> np.ndarray:
        """(D, D) Gaussian kernel covariance: Silverman's factor² × the class's weighted covariance."""
        _, _, cov = weighted_moments(self.log_weights[c], self.particles[c], self.periodic)
        return silverman_factor(n_points, self.periodic.size) ** 2 * _regularized(cov)

    def pose_estimate(self, mean_shift_steps: int = 30) -> tuple[int, np.ndarray]:
        """(most probable class, mode (D,) of its particles' kernel density).

        The density is evaluated at the KDE points (see `kde_sample`), the best one is refined by
        mean-shift iterations (x ← x + Σ r_j wrap(x_j − x) / Σ r_j) to the nearby local maximum.
        """
        c = int(np.argmax(self.class_probabilities))
        x, lw = self.kde_sample(c)
        bw = self.kde_bandwidth(c, x.shape[0])
        w = np.exp(lw)
        dens = w @ kde_kernel_matrix(x, x, bw, self.periodic)
        best = x[int(np.argmax(dens))].copy()
        inv, _ = inv_logdet(_regularized(bw))
        for _ in range(mean_shift_steps):
            d = wrap_diff(x - best, self.periodic)  # (M, D)
            r = w * np.exp(-0.5 * (d * (d @ inv)).sum(-1))
            if r.sum() <= 0:
                break
            step = (r @ d) / r.sum()
            best = wrap_point(best + step, self.periodic)
            if np.max(np.abs(step)) < 1e-9:
                break
        return c, best

    def entropy(self) -> float:
        """H(class) + Σ_c P(c) h_c, h_c by `criterion` (nats)."""
        mass = logsumexp(self.log_weights, axis=-1)
        class_term, p = class_entropy_term(mass)
        if self.criterion == "merged_upper_bound":
            h = gaussian_entropy(self.merged()[1])
        else:
            h = np.empty(len(self.names))
            for c in range(len(self.names)):
                x, lw = self.kde_sample(c)
                h[c] = parzen_entropy(x, lw, self.kde_bandwidth(c, x.shape[0]), self.periodic)
        return float(class_term + (p * h).sum())

    def posterior(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per class the moment-matched Gaussian of its particles, as a one-component mixture."""
        mean, cov = self.merged()
        return [(np.ones(1), m[None], s[None]) for m, s in zip(mean, cov, strict=True)]
