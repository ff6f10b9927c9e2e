"""Compiled (numba) kernels of the particle filter and its criteria, the sampling-based peers.

Each mirrors a numpy reference, which stays the readable definition and the tests' oracle:
`log_likelihood` is `ParticleEstimator.log_likelihood` (Σ_f log P(f | particle) of the detected features, eq. 4,
the probabilities `information.sample_probabilities`); `reweigh` is the normalization of `ParticleEstimator.update`
with `core.particle_stats.effective_sample_size`; `systematic_indices` and `resample` are
`particle_stats.systematic_indices` and `ParticleEstimator.resample_class` (the roughening's normals drawn by the
caller with numpy, the same calls as the reference); `point_moments` is `particle_stats.weighted_moments` (eq. 9
on weighted points, batched over weight sets); `kde_mode` is `ParticleEstimator.pose_estimate`'s density argmax
and mean-shift; `parzen_entropy` is `particle_stats.parzen_entropy`; `estimated_observation` is
`planning.particle_entropy`'s predicted observation and its log-likelihood; `gmm_sample` is the transform of
`GaussianMixture.sample` (components and normals drawn by the caller with numpy).

Over particles and features every sum is a loop here where the reference uses a BLAS product (the log-sum-exps
run in numpy's pairwise order), so the results agree with the reference to rounding (≤ 1e-12 relative), and every
discrete choice (resampling indices, the ESS test, detected ≥ ½, the density argmax) is the reference's but for
values within rounding of a boundary (the reference compares raw values there, as these kernels do). The kernel
of a kernel density is symmetric: each pair's value is computed once (half the exps of the reference's matrix)
and added to both points' densities of every weight set, no matrix kept. Same rules and the same cache stamp as
the other kernels (`cache.key_cache_on_sources`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import LOG_2PI, TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.information import sample_probabilities
from avp_cli.kernels.matrices import _cholesky as _lower_cholesky
from avp_cli.kernels.scalars import _lse, _psum, _wrap_angle, _wrap_point


@njit(cache=True)
def log_likelihood(particles, t_lw, t_m, t_c, floor, pidx, wrap_log):
    """(C, N) Σ_f log P(f | particle, c) for particles (C, N, D) and a table sliced to one viewpoint and the
    detected features, t_* (C, 1, F', L, …), floor (F',) (−inf where a probability is 0)."""
    n_c, n_p, dim = particles.shape
    classes = np.empty(n_c * n_p, dtype=np.int64)
    for c in range(n_c):
        classes[c * n_p : (c + 1) * n_p] = c
    p = sample_probabilities(classes, particles.reshape((n_c * n_p, dim)), t_lw, t_m, t_c, floor, pidx, wrap_log)
    out = np.empty((n_c, n_p))
    for c in range(n_c):
        for i in range(n_p):
            s = c * n_p + i
            acc = 0.0
            for f in range(p.shape[2]):
                acc += np.log(p[s, 0, f])
            out[c, i] = acc
    return out


@njit(cache=True)
def reweigh(lw, ll):
    """Bayes' rule on joint log-weights lw (C, N) with log-likelihoods ll (C, N) → (normalized log-weights
    (C, N), log evidence (−inf or NaN: no particle explains the observation), class log-masses (C,), effective
    sample sizes (Σw)²/Σw² per class (C,))."""
    n_c, n_p = lw.shape
    flat = np.empty(n_c * n_p)
    for c in range(n_c):
        for i in range(n_p):
            flat[c * n_p + i] = lw[c, i] + ll[c, i]
    total = _lse(flat, flat.size)
    out = np.empty((n_c, n_p))
    mass, ess = np.empty(n_c), np.empty(n_c)
    row, sq = np.empty(n_p), np.empty(n_p)
    for c in range(n_c):
        for i in range(n_p):
            out[c, i] = flat[c * n_p + i] - total
            row[i] = out[c, i]
            sq[i] = 2.0 * out[c, i]
        mass[c] = _lse(row, n_p)
        ess[c] = np.exp(2.0 * mass[c] - _lse(sq, n_p))
    return out, total, mass, ess


@njit(cache=True)
def systematic_indices(lw, n, offset):
    """n indices into log-weights lw (N,) at the points (offset + k)/n of the weights' CDF (offset ∈ [0, 1))."""
    size = lw.shape[0]
    total = _lse(lw, size)
    cdf = np.empty(size)
    acc = 0.0
    for i in range(size):
        acc += np.exp(lw[i] - total)
        cdf[i] = acc
    cdf[size - 1] = 1.0
    out = np.empty(n, dtype=np.int64)
    j = 0
    for k in range(n):
        u = (offset + k) / n
        while j < size and cdf[j] <= u:  # searchsorted(side="right"): the first cdf > u
            j += 1
        out[k] = min(j, size - 1)
    return out


@njit(cache=True, inline="always")
def _moments(lw, x, c, periodic, mean, cov):
    """Total log-weight of class c's points x[c] (N, D) under log-weights lw (N,), their mean (D,) and
    covariance (D, D) (written into mean, cov): the circular mean as reference in periodic dims, deviations
    wrapped about it (`arrays.merged_moments` with points)."""
    n_p, dim = x.shape[1], x.shape[2]
    ref = np.zeros(dim)
    top = -np.inf
    for i in range(n_p):
        top = max(top, lw[i])
    for p in range(dim):
        if periodic[p]:
            s, co = 0.0, 0.0
            for i in range(n_p):
                w = np.exp(lw[i] - top)
                s += w * np.sin(x[c, i, p])
                co += w * np.cos(x[c, i, p])
            ref[p] = np.arctan2(s, co)
    total = _lse(lw, n_p)
    shift = np.zeros(dim)
    d = np.empty(dim)
    for i in range(n_p):
        w = np.exp(lw[i] - total)
        for p in range(dim):
            d[p] = _wrap_angle(x[c, i, p] - ref[p]) if periodic[p] else x[c, i, p] - ref[p]
            shift[p] += w * d[p]
    second = np.zeros((dim, dim))
    for i in range(n_p):
        w = np.exp(lw[i] - total)
        for p in range(dim):
            d[p] = (_wrap_angle(x[c, i, p] - ref[p]) if periodic[p] else x[c, i, p] - ref[p]) - shift[p]
        for p in range(dim):
            for q in range(dim):
                second[p, q] += w * d[p] * d[q]
    for p in range(dim):
        mean[p] = _wrap_point(ref[p] + shift[p]) if periodic[p] else ref[p] + shift[p]
        for q in range(dim):
            cov[p, q] = 0.5 * (second[p, q] + second[q, p])
    return total


@njit(cache=True)
def point_moments(lw, x, periodic):
    """Eq. 9 on weighted points, batched: log-weights lw (B, C, N), points x (C, N, D), periodic (D,) bool →
    (total log-weights (B, C), means (B, C, D), covariances (B, C, D, D))."""
    n_b, n_c, n_p = lw.shape
    dim = x.shape[2]
    total = np.empty((n_b, n_c))
    mean = np.empty((n_b, n_c, dim))
    cov = np.empty((n_b, n_c, dim, dim))
    row = np.empty(n_p)
    for b in range(n_b):
        for c in range(n_c):
            for i in range(n_p):
                row[i] = lw[b, c, i]
            total[b, c] = _moments(row, x, c, periodic, mean[b, c], cov[b, c])
    return total, mean, cov


@njit(cache=True, inline="always")
def _cholesky(a, out):
    """Lower Cholesky factor of a symmetric positive-definite (D, D) matrix a, into out (`matrices._cholesky`);
    NaN throughout if a is not positive definite (the callers' matrices are: a ridged covariance, a mixture's
    validated covariances)."""
    if not _lower_cholesky(a, out):
        out[:, :] = np.nan


@njit(cache=True)
def resample(x, lw, offset, z, scale, periodic):
    """One class's particles x (N, D) after systematic resampling at `offset` under log-weights lw (N,) and
    roughening by scale·z (N, D) @ Lᵀ, L the Cholesky factor of their weighted covariance (a 1e-12·trace ridge,
    `particle_stats.regularized`), periodic dims wrapped to [0, 2π); scale 0: no roughening (z unused)."""
    n_p, dim = x.shape
    mean, cov = np.empty(dim), np.empty((dim, dim))
    _moments(lw, x.reshape((1, n_p, dim)), 0, periodic, mean, cov)
    trace = 0.0
    for p in range(dim):
        trace += cov[p, p]
    ridge = 1e-12 * max(trace, 1e-12)
    for p in range(dim):
        cov[p, p] += ridge
    chol = np.empty((dim, dim))
    _cholesky(cov, chol)
    idx = systematic_indices(lw, n_p, offset)
    out = np.empty((n_p, dim))
    for i in range(n_p):
        for p in range(dim):
            v = x[idx[i], p]
            if scale > 0:
                acc = 0.0
                for q in range(p + 1):
                    acc += (scale * z[i, q]) * chol[p, q]
                v = v + acc
            out[i, p] = _wrap_point(v) if periodic[p] else v
    return out


@njit(cache=True, inline="always")
def _kernel_value(x, i, j, inv, half_norm, periodic):
    """N(x_i − x_j; 0, bandwidth) with inverse inv and ½(D log 2π + log det) = half_norm, nearest 2π-copy in
    periodic dims (`particle_stats.kde_kernel_matrix`'s order of operations)."""
    dim = x.shape[1]
    maha = 0.0
    for a in range(dim):
        da = x[i, a] - x[j, a]
        if periodic[a]:
            da = (da + np.pi) % TWO_PI - np.pi
        maha += inv[a, a] * da * da
    off = 0.0
    for a in range(dim):
        da = x[i, a] - x[j, a]
        if periodic[a]:
            da = (da + np.pi) % TWO_PI - np.pi
        for b in range(a + 1, dim):
            db = x[i, b] - x[j, b]
            if periodic[b]:
                db = (db + np.pi) % TWO_PI - np.pi
            off += 2.0 * inv[a, b] * da * db
    return np.exp(-0.5 * (maha + off) - half_norm)


@njit(cache=True)
def _densities(x, w, inv, logdet, periodic):
    """(M, B) kernel densities Σ_j w[j, b] N(x_i − x_j; 0, bandwidth) at the points x (M, D) for the weight sets
    w (M, B), the kernel's inverse inv (D, D) and log-determinant given: the kernel is symmetric, so each pair's
    value is computed once and added to both points' densities."""
    m, n_b = w.shape
    half_norm = 0.5 * (x.shape[1] * LOG_2PI + logdet)
    dens = np.zeros((m, n_b))
    for i in range(m):
        k = _kernel_value(x, i, i, inv, half_norm, periodic)
        for b in range(n_b):
            dens[i, b] += w[i, b] * k
        for j in range(i + 1, m):
            k = _kernel_value(x, i, j, inv, half_norm, periodic)
            for b in range(n_b):
                dens[i, b] += w[j, b] * k
                dens[j, b] += w[i, b] * k
    return dens


@njit(cache=True)
def kde_mode(x, w, inv, logdet, periodic, steps):
    """The point of highest kernel density among x (M, D) (weights w (M,), kernel inverse inv (D, D) and its
    log-determinant), refined by up to `steps` mean-shift iterations x ← x + Σ r_j wrap(x_j − x) / Σ r_j."""
    m, dim = x.shape
    dens = _densities(x, w.reshape((m, 1)), inv, logdet, periodic)
    best_i, best = 0, -np.inf
    for i in range(m):
        if dens[i, 0] > best:
            best_i, best = i, dens[i, 0]
    point = x[best_i].copy()
    d = np.empty((m, dim))
    r = np.empty(m)
    step = np.empty(dim)
    for _ in range(steps):
        for j in range(m):
            for a in range(dim):
                d[j, a] = _wrap_angle(x[j, a] - point[a]) if periodic[a] else x[j, a] - point[a]
            maha = 0.0
            for a in range(dim):
                u = 0.0
                for b in range(dim):
                    u += d[j, b] * inv[b, a]
                maha += d[j, a] * u
            r[j] = w[j] * np.exp(-0.5 * maha)
        r_sum = _psum(r, m)
        if r_sum <= 0:
            break
        largest = 0.0
        for a in range(dim):
            acc = 0.0
            for j in range(m):
                acc += r[j] * d[j, a]
            step[a] = acc / r_sum
            largest = max(largest, abs(step[a]))
            v = point[a] + step[a]
            point[a] = _wrap_point(v) if periodic[a] else v
        if largest < 1e-9:
            break
    return point


@njit(cache=True)
def parzen_entropy(x, lw, inv, logdet, periodic):
    """h = −Σ_i w_i log Σ_j w_j K(x_i − x_j) (nats) of points x (M, D) for each weight set lw (B, M)
    (normalized here), the kernel's inverse inv (D, D) and log-determinant given → (B,)."""
    n_b, m = lw.shape
    w = np.empty((m, n_b))
    for b in range(n_b):
        total = _lse(lw[b], m)
        for j in range(m):
            w[j, b] = np.exp(lw[b, j] - total)
    dens = _densities(x, w, inv, logdet, periodic)
    out = np.empty(n_b)
    terms = np.empty(m)
    for b in range(n_b):
        for i in range(m):
            terms[i] = w[i, b] * np.log(dens[i, b]) if w[i, b] > 0 else 0.0
        out[b] = -_psum(terms, m)
    return out


@njit(cache=True)
def estimated_observation(prob, lw):
    """The predicted observation of every candidate and its log-likelihood at every particle: prob (C, N, V, F)
    detection probabilities, lw (C, N) joint log-weights → (detected (V, F) bool: Σ_cn w P ≥ ½, log-likelihoods
    (V, C, N) Σ_{f detected} log P)."""
    n_c, n_p, n_v, n_f = prob.shape
    pred = np.zeros((n_v, n_f))
    for c in range(n_c):
        for i in range(n_p):
            w = np.exp(lw[c, i])
            for v in range(n_v):
                for f in range(n_f):
                    pred[v, f] += w * prob[c, i, v, f]
    detected = pred >= 0.5
    ll = np.zeros((n_v, n_c, n_p))
    for c in range(n_c):
        for i in range(n_p):
            for v in range(n_v):
                acc = 0.0
                for f in range(n_f):
                    acc += np.log(prob[c, i, v, f]) * (1.0 if detected[v, f] else 0.0)
                ll[v, c, i] = acc
    return detected, ll


@njit(cache=True)
def gmm_sample(cdf, u, means, covs, z, periodic):
    """`GaussianMixture.sample`'s points (n, D): component k the first with cdf[k] > u_s (the numpy
    `Generator.choice` rule, cdf (K,) normalized, u (n,) uniforms), μ_k + L_k z_s (L_k the Cholesky factor of
    covs[k], z (n, D) standard normals), periodic dims wrapped to [0, 2π)."""
    n_k, dim = means.shape
    chol = np.empty((n_k, dim, dim))
    for k in range(n_k):
        _cholesky(covs[k], chol[k])
    out = np.empty((u.shape[0], dim))
    for s in range(u.shape[0]):
        k = 0
        while k < n_k - 1 and cdf[k] <= u[s]:
            k += 1
        for p in range(dim):
            acc = 0.0
            for q in range(p + 1):
                acc += chol[k, p, q] * z[s, q]
            v = means[k, p] + acc
            out[s, p] = _wrap_point(v) if periodic[p] else v
    return out


KERNELS = (
    log_likelihood,
    reweigh,
    systematic_indices,
    point_moments,
    resample,
    kde_mode,
    parzen_entropy,
    estimated_observation,
    gmm_sample,
)


key_cache_on_sources(globals(), __file__)


def warm_up() -> dict[str, int]:
    """Compile (or load from numba's cache) every kernel for the argument types the peers pass; returns
    {kernel: cache hits}."""
    from avp_cli.core.arrays import WRAP_LOG

    dim, n_c, n_p, n_f, n_l = 2, 1, 3, 1, 1
    periodic = np.array([False, True])
    t_c = np.zeros((n_c, 1, n_f, n_l, dim, dim))
    t_c[...] = np.eye(dim)
    x = np.zeros((n_c, n_p, dim))
    lw = np.full((n_c, n_p), -np.log(n_p))
    pidx = np.array([1], dtype=np.int64)
    t = (np.zeros((n_c, 1, n_f, n_l)), np.zeros((n_c, 1, n_f, n_l, dim)), t_c, np.full(n_f, 0.05))
    ll = log_likelihood(x, *t, pidx, WRAP_LOG)
    reweigh(lw, ll)
    systematic_indices(lw[0].copy(), n_p, 0.5)
    point_moments(lw[None], x, periodic)
    resample(x[0].copy(), lw[0].copy(), 0.5, np.zeros((n_p, dim)), 0.1, periodic)
    inv = np.eye(dim)
    kde_mode(x[0].copy(), np.full(n_p, 1.0 / n_p), inv, 0.0, periodic, 3)
    parzen_entropy(x[0].copy(), lw.copy(), inv, 0.0, periodic)
    estimated_observation(np.full((n_c, n_p, 2, n_f), 0.5), lw)
    gmm_sample(np.ones(1), np.full(2, 0.5), np.zeros((1, dim)), np.eye(dim)[None].copy(), np.zeros((2, dim)), periodic)
    return {kernel.py_func.__name__: sum(kernel.stats.cache_hits.values()) for kernel in KERNELS}
