"""Point estimates of a belief: `merged_moments` (`arrays.merged_moments`, each class mixture's merged
mean and covariance, eq. 9, circular dims about their circular mean) and `mode` (`GaussianMixture.mode`:
fixed-point iterations from the heaviest components, the best density wins).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import LOG_2PI, TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.matrices import _cholesky, _cholesky_solve, _inv_logdet, _matvec, _quad
from avp_cli.kernels.pairs import _copies, shift_grid
from avp_cli.kernels.scalars import _copy1, _descending, _lse, _psum, _tie_key, _wrap_angle, _wrap_point


@njit(cache=True)
def _moments(lw, m, c, n, pidx, mean, cov):
    """`arrays.merged_moments` of one mixture (n components): mean (D,), covariance (D, D) about the
    weighted circular mean; returns the total log-weight."""
    dim = m.shape[1]
    ref = np.zeros(dim)
    if pidx.shape[0]:
        mx = -np.inf
        for k in range(n):
            mx = max(mx, lw[k])
        for p in pidx:
            sn = 0.0
            cs = 0.0
            for k in range(n):
                w = np.exp(lw[k] - mx)
                sn += w * np.sin(m[k, p])
                cs += w * np.cos(m[k, p])
            ref[p] = np.arctan2(sn, cs)
    total = _lse(lw, n)
    w = np.empty(n)
    dev = np.empty((n, dim))
    shift = np.zeros(dim)
    for k in range(n):
        w[k] = np.exp(lw[k] - total)
        for i in range(dim):
            dev[k, i] = m[k, i] - ref[i]
        for p in pidx:
            dev[k, p] = _wrap_angle(dev[k, p])
        for i in range(dim):
            shift[i] += w[k] * dev[k, i]
    for i in range(dim):
        for j in range(dim):
            a = 0.0
            b = 0.0
            for k in range(n):
                a += (w[k] * (dev[k, i] - shift[i])) * (dev[k, j] - shift[j])
                b += w[k] * c[k, i, j]
            cov[i, j] = a + b
    for i in range(dim):
        mean[i] = ref[i] + shift[i]
        for j in range(i + 1, dim):
            s = 0.5 * (cov[i, j] + cov[j, i])
            cov[i, j] = s
            cov[j, i] = s
        cov[i, i] = 0.5 * (cov[i, i] + cov[i, i])
    for p in pidx:
        mean[p] = _wrap_point(mean[p])
    return total


@njit(cache=True)
def merged_moments(lw, m, c, counts, pidx):
    """Eq. 9 per class of a padded belief → totals (C,), means (C, D), covariances (C, D, D)."""
    n_c, dim = lw.shape[0], m.shape[2]
    totals = np.empty(n_c)
    means = np.empty((n_c, dim))
    covs = np.empty((n_c, dim, dim))
    for i in range(n_c):
        totals[i] = _moments(lw[i], m[i], c[i], counts[i], pidx, means[i], covs[i])
    return totals, means, covs


@njit(cache=True)
def _logpdf(x, lw, m, c, inv, logdet, pidx, d, tmp, wrap_log):
    """log Σ_k w_k N_wrapped(x; μ_k, Σ_k) (`GaussianMixture.logpdf`), each component with the 2π-copies it
    needs at x."""
    n, dim, n_p = lw.shape[0], x.shape[0], pidx.shape[0]
    comp = np.empty(n)
    ds = np.empty(dim)
    grid, largest = shift_grid(n_p, 1)
    grid_n = 1
    per_copy = np.empty(grid.shape[0])
    for k in range(n):
        for i in range(dim):
            d[i] = x[i] - m[k, i]
        for p in pidx:
            d[p] = _wrap_angle(d[p])
        _matvec(inv[k], d, tmp)
        n_k = _copies(c[k], inv[k], tmp, pidx, wrap_log)
        if n_k > grid_n:
            grid, largest = shift_grid(n_p, n_k)
            grid_n = n_k
            per_copy = np.empty(grid.shape[0])
        j = 0
        for g in range(grid.shape[0]):
            if largest[g] <= n_k:
                _copy1(d, ds)
                for a in range(n_p):
                    ds[pidx[a]] += TWO_PI * grid[g, a]
                per_copy[j] = -0.5 * _quad(inv[k], ds, tmp)
                j += 1
        comp[k] = _lse(per_copy, j) - 0.5 * (dim * LOG_2PI + logdet[k]) + lw[k]
    return _lse(comp, n)


@njit(cache=True)
def mode(lw, m, c, pidx, iterations, tol, starts, consts):
    """`GaussianMixture.mode` of one mixture lw (K,), m (K, D), c (K, D, D) → the global maximum (D,)."""
    n, dim = lw.shape[0], m.shape[1]
    inv, logdet, base = np.empty((n, dim, dim)), np.empty(n), np.empty(n)
    keys = np.empty(n)
    for k in range(n):
        logdet[k] = _inv_logdet(c[k], inv[k])
        base[k] = lw[k] - 0.5 * logdet[k]
        keys[k] = _tie_key(base[k], consts[0])
    order = _descending(keys, n)
    n_starts = min(starts, n)
    x = np.empty((n_starts, dim))
    for s in range(n_starts):
        _copy1(m[order[s]], x[s])
    active = np.ones(n_starts, dtype=np.bool_)
    d, inv_d = np.empty((n, dim)), np.empty((n, dim))
    r = np.empty(n)
    grad, step, tmp = np.empty(dim), np.empty(dim), np.empty(dim)
    precision, a_inv = np.empty((dim, dim)), np.empty((dim, dim))
    hessian, low = np.empty((dim, dim)), np.empty((dim, dim))
    for _ in range(iterations):
        for s in range(x.shape[0]):
            if not active[s]:
                continue
            for k in range(n):
                for i in range(dim):
                    d[k, i] = m[k, i] - x[s, i]
                for p in pidx:
                    d[k, p] = _wrap_angle(d[k, p])
                _matvec(inv[k], d[k], inv_d[k])
                q = 0.0
                for i in range(dim):
                    q += d[k, i] * inv_d[k, i]
                r[k] = base[k] - 0.5 * q
            top = r.max()
            for k in range(n):
                r[k] = np.exp(r[k] - top)
            total = _psum(r, n)
            for i in range(dim):
                grad[i] = 0.0
                for j in range(dim):
                    precision[i, j] = 0.0
                    hessian[i, j] = 0.0
            for k in range(n):
                r[k] = r[k] / total
                for i in range(dim):
                    grad[i] += r[k] * inv_d[k, i]
                    for j in range(dim):
                        precision[i, j] += r[k] * inv[k, i, j]
                        hessian[i, j] += r[k] * inv_d[k, i] * inv_d[k, j]
            _inv_logdet(precision, a_inv)
            _matvec(a_inv, grad, step)
            for i in range(dim):
                for j in range(dim):
                    hessian[i, j] = -(hessian[i, j] - precision[i, j] - grad[i] * grad[j])  # −∇² log p
            if _cholesky(hessian, low):  # ∇² log p negative definite: Newton's step
                _cholesky_solve(low, grad, step)
            moving = False
            for i in range(dim):
                x[s, i] = x[s, i] + step[i]
                moving = moving or abs(step[i]) >= tol
            for p in pidx:
                x[s, p] = _wrap_point(x[s, p])
            active[s] = moving
        if not active.any():
            break
    best, best_key = 0, -np.inf
    dk = np.empty(dim)
    for s in range(x.shape[0]):
        key = _tie_key(_logpdf(x[s], lw, m, c, inv, logdet, pidx, dk, tmp, consts[1]), consts[0])
        if key > best_key:
            best, best_key = s, key
    out = np.empty(dim)
    _copy1(x[best], out)
    return out


key_cache_on_sources(globals(), __file__)
