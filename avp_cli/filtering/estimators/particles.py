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

Backends: `numpy` is the reference; `numba` runs the likelihoods, the normalization and effective sample sizes,
the resampling and roughening, the moments, the mode and the Parzen entropy as the compiled kernels of
`avp_cli.kernels.particles`, drawing the same random numbers with the same `rng` calls (the offset, then the
normals), so both backends give the same trials (floats to rounding).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from avp_cli.core.arrays import WRAP_LOG, inv_logdet, logsumexp, wrap_diff, wrap_point
from avp_cli.core.entropy import gaussian_entropy, mixed_state_entropy
from avp_cli.core.mixture import GaussianMixture
from avp_cli.core.particle_stats import (
    effective_sample_size,
    kde_kernel_matrix,
    parzen_entropy,
    regularized,
    silverman_factor,
    systematic_indices,
    weighted_moments,
)
from avp_cli.filtering.backend import check_backend, kernel_table
from avp_cli.models.likelihood import LikelihoodTable, feature_probabilities

CRITERIA = ("merged_upper_bound", "parzen")
ZERO_LIKELIHOOD = "the observation has zero likelihood at every particle (a zero false-positive floor?)"


def _kernels():
    """`avp_cli.kernels.particles`, imported on first use (importing this module stays cheap)."""
    from avp_cli.kernels import particles

    return particles


def parzen(x: np.ndarray, lw: np.ndarray, bandwidth: np.ndarray, periodic: np.ndarray, backend: str) -> np.ndarray:
    """`particle_stats.parzen_entropy` of points x (M, D) for weight sets lw (..., M) → (...), on `backend`."""
    if backend == "numba":
        inv, logdet = inv_logdet(regularized(bandwidth))
        sets = np.ascontiguousarray(np.reshape(lw, (-1, lw.shape[-1])), dtype=float)
        h = _kernels().parzen_entropy(np.ascontiguousarray(x), sets, inv, float(logdet), periodic)
        return h.reshape(lw.shape[:-1])
    return parzen_entropy(x, lw, bandwidth, periodic)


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
        point: the pose `pose_estimate` reports, ``mean`` (the weighted mean) or ``mode`` (kernel density).
        backend: ``numpy`` (the reference) or ``numba`` (the compiled kernels, see the module docstring).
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
        point: str = "mode",
        backend: str = "numpy",
    ):
        if point not in ("mean", "mode"):
            raise ValueError(f"unknown point estimate {point!r}; known: mean, mode")
        self.point = point
        check_backend(backend)
        self.backend = backend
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
        if self.backend == "numba":
            t = kernel_table(self.table)
            v = slice(viewpoint, viewpoint + 1)
            return _kernels().log_likelihood(
                np.ascontiguousarray(self.particles),
                np.ascontiguousarray(t.log_weights[:, v][:, :, feats]),
                np.ascontiguousarray(t.means[:, v][:, :, feats]),
                np.ascontiguousarray(t.covariances[:, v][:, :, feats]),
                np.ascontiguousarray(t.floor[feats]),
                t.pidx,
                WRAP_LOG,
            )
        for c in range(len(self.names)):  # a loop over classes (few), not particles
            p = feature_probabilities(self.table, c, self.particles[c], [viewpoint], feats)[:, 0, :]
            with np.errstate(divide="ignore"):
                out[c] = np.log(p).sum(axis=-1)
        return out

    def update(self, viewpoint: int, detected: np.ndarray) -> None:
        """Multiply the particle weights by the detected features' likelihoods, normalize, resample if degenerate."""
        ll = self.log_likelihood(viewpoint, np.asarray(detected, dtype=bool))
        if self.backend == "numba":
            lw, total, mass, ess = _kernels().reweigh(self.log_weights, ll)
            if not np.isfinite(total):
                raise ValueError(ZERO_LIKELIHOOD)
            self.log_weights = lw
            for c in np.flatnonzero(np.isfinite(mass) & (ess < self.resample_threshold * self.count)):
                self.resample_class(int(c))
            return
        lw = self.log_weights + ll
        total = logsumexp(lw)
        if not np.isfinite(total):
            raise ValueError(ZERO_LIKELIHOOD)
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
        if self.backend == "numba":  # the same draws in the same order: the offset, then the normals
            offset = float(self.rng.random())
            scale = self.roughening * silverman_factor(n, dim) if self.roughening > 0 else 0.0
            z = self.rng.standard_normal((n, dim)) if self.roughening > 0 else np.zeros((0, dim))
            x = _kernels().resample(np.ascontiguousarray(self.particles[c]), lw.copy(), offset, z, scale, self.periodic)
            self.particles[c] = x
            self.log_weights[c] = mass - np.log(n)
            self.resample_count += 1
            return
        _, _, cov = weighted_moments(lw, self.particles[c], self.periodic)
        x = self.particles[c][systematic_indices(lw, n, float(self.rng.random()))]
        if self.roughening > 0:
            scale = self.roughening * silverman_factor(n, dim)
            chol = np.linalg.cholesky(regularized(cov))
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
        if self.backend == "numba":
            _, mean, cov = _kernels().point_moments(self.log_weights[None], self.particles, self.periodic)
            return mean[0], cov[0]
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
        if self.backend == "numba":
            cov = _kernels().point_moments(self.log_weights[None, c : c + 1], self.particles[c : c + 1], self.periodic)
            cov = cov[2][0, 0]
        else:
            _, _, cov = weighted_moments(self.log_weights[c], self.particles[c], self.periodic)
        return silverman_factor(n_points, self.periodic.size) ** 2 * regularized(cov)

    def pose_estimate(self, mean_shift_steps: int = 30) -> tuple[int, np.ndarray]:
        """(most probable class, its weighted mean (D,) when `point` is mean, else the mode (D,) of its
        particles' kernel density).

        The density is evaluated at the KDE points (see `kde_sample`), the best one is refined by
        mean-shift iterations (x ← x + Σ r_j wrap(x_j − x) / Σ r_j) to the nearby local maximum.
        """
        c = int(np.argmax(self.class_probabilities))
        if self.point == "mean":
            return c, self.merged()[0][c]
        x, lw = self.kde_sample(c)
        bw = self.kde_bandwidth(c, x.shape[0])
        w = np.exp(lw)
        if self.backend == "numba":
            inv, logdet = inv_logdet(regularized(bw))
            x = np.ascontiguousarray(x)
            return c, _kernels().kde_mode(x, w, inv, float(logdet), self.periodic, mean_shift_steps)
        dens = w @ kde_kernel_matrix(x, x, bw, self.periodic)
        best = x[int(np.argmax(dens))].copy()
        inv, _ = inv_logdet(regularized(bw))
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
        if self.criterion == "merged_upper_bound":
            h = gaussian_entropy(self.merged()[1])
        else:
            h = np.empty(len(self.names))
            for c in range(len(self.names)):
                x, lw = self.kde_sample(c)
                h[c] = parzen(x, lw, self.kde_bandwidth(c, x.shape[0]), self.periodic, self.backend)
        return float(mixed_state_entropy(logsumexp(self.log_weights, axis=-1), h))

    def sample(self, n: int | None, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States of the joint belief → (classes (S,), poses (S, D), log-weights (S,), normalized).

        Every particle with its joint log-weight when n is None or ≥ C·N, else n particles by systematic
        resampling (offset from `rng`) with equal weights.
        """
        x, lw = self.particles, self.log_weights
        n_c, n_p = lw.shape
        classes = np.repeat(np.arange(n_c), n_p)
        flat_x, flat_lw = x.reshape(n_c * n_p, -1), lw.reshape(-1)
        if n is None or n >= n_c * n_p:
            return classes, flat_x, flat_lw - logsumexp(flat_lw)
        idx = systematic_indices(flat_lw, n, float(rng.random()))
        return classes[idx], flat_x[idx], np.full(n, -np.log(n))

    def posterior(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per class the moment-matched Gaussian of its particles, as a one-component mixture."""
        mean, cov = self.merged()
        return [(np.ones(1), m[None], s[None]) for m, s in zip(mean, cov, strict=True)]
