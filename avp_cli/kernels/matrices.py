"""Small dense matrices as loops: Cholesky factor and solve, inverse and log-determinant (closed forms for
D ≤ 3, as `arrays.inv_logdet`), matrix-vector and quadratic forms, and a belief × likelihood component product's
posterior (`arrays.pair_posterior`: gain c₁(c₁ + c₂)⁻¹, mean and symmetrised covariance), also as `_gain_cov`
on rows of padded arrays without array views.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.scalars import _wrap_point


@njit(cache=True)
def _cholesky(a, low):
    """Lower Cholesky factor of a (D, D) into low; False if a is not positive definite."""
    d = a.shape[0]
    for j in range(d):
        v = a[j, j]
        for k in range(j):
            v -= low[j, k] * low[j, k]
        if not v > 0.0:
            return False
        low[j, j] = np.sqrt(v)
        for i in range(j + 1, d):
            u = a[i, j]
            for k in range(j):
                u -= low[i, k] * low[j, k]
            low[i, j] = u / low[j, j]
        for i in range(j):
            low[i, j] = 0.0
    return True


@njit(cache=True)
def _cholesky_solve(low, b, out):
    """out = (L Lᵀ)⁻¹ b."""
    d = b.shape[0]
    for i in range(d):
        u = b[i]
        for k in range(i):
            u -= low[i, k] * out[k]
        out[i] = u / low[i, i]
    for i in range(d - 1, -1, -1):
        u = out[i]
        for k in range(i + 1, d):
            u -= low[k, i] * out[k]
        out[i] = u / low[i, i]


@njit(cache=True, inline="always")
def _sym3_inverse(a, b, c, e, f, i):
    """Inverse of the symmetric [[a, b, c], [b, e, f], [c, f, i]] by cofactors (`arrays.inv_logdet`'s
    order): its entries (00, 01, 02, 11, 12, 22) and the determinant. The numba mirror of the batched numpy
    cofactors of `arrays.inv_logdet` (the reference): one matrix as scalars, the same operations, so the
    same bits."""
    A = e * i - f * f
    B = c * f - b * i
    C = b * f - c * e
    E = a * i - c * c
    F = b * c - a * f
    Ii = a * e - b * b
    det = a * A + b * B + c * C
    return A / det, B / det, C / det, E / det, F / det, Ii / det, det


@njit(cache=True, inline="always")
def _inv_logdet(s, inv):
    """Inverse of a symmetric positive-definite s (D, D) into inv; returns log det s (`arrays.inv_logdet`:
    cofactors up to D = 3, Cholesky above)."""
    d = s.shape[0]
    if d == 1:
        inv[0, 0] = 1.0 / s[0, 0]
        return np.log(s[0, 0])
    if d == 2:
        a, b, c = s[0, 0], s[0, 1], s[1, 1]
        det = a * c - b * b
        inv[0, 0] = c / det
        inv[0, 1] = -b / det
        inv[1, 0] = -b / det
        inv[1, 1] = a / det
        return np.log(det)
    if d == 3:
        v00, v01, v02, v11, v12, v22, det = _sym3_inverse(s[0, 0], s[0, 1], s[0, 2], s[1, 1], s[1, 2], s[2, 2])
        inv[0, 0], inv[0, 1], inv[0, 2] = v00, v01, v02
        inv[1, 0], inv[1, 1], inv[1, 2] = v01, v11, v12
        inv[2, 0], inv[2, 1], inv[2, 2] = v02, v12, v22
        return np.log(det)
    return _inv_logdet_cholesky(s, inv)


@njit(cache=True)
def _inv_logdet_cholesky(s, inv):
    d = s.shape[0]
    low = np.zeros((d, d))
    if not _cholesky(s, low):
        for i in range(d):
            for j in range(d):
                inv[i, j] = np.nan
        return np.nan
    e = np.zeros(d)
    col = np.empty(d)
    logdet = 0.0
    for j in range(d):
        logdet += 2.0 * np.log(low[j, j])
        for i in range(d):
            e[i] = 0.0
        e[j] = 1.0
        _cholesky_solve(low, e, col)
        for i in range(d):
            inv[i, j] = col[i]
    return logdet


@njit(cache=True, inline="always")
def _matvec(a, v, out):
    """out = a v, summed over j in order (`arrays.matvec`)."""
    d = v.shape[0]
    for i in range(d):
        u = a[i, 0] * v[0]
        for j in range(1, d):
            u = u + a[i, j] * v[j]
        out[i] = u
    return out


@njit(cache=True, inline="always")
def _quad(a, v, tmp):
    """vᵀ a v as (v * matvec(a, v)).sum()."""
    _matvec(a, v, tmp)
    q = 0.0
    for i in range(v.shape[0]):
        q += v[i] * tmp[i]
    return q


@njit(cache=True, inline="always")
def _posterior(m1, c1, inv, dd, pidx, mean, cov, gain):
    """`arrays.pair_posterior` for one pair: mean (D,) and covariance (D, D) of N(m1, c1)·N(m1 + dd, ·);
    the gain c1 (c1 + c2)⁻¹ into gain (D, D)."""
    d = m1.shape[0]
    _matmul(c1, inv, gain)
    _matvec(gain, dd, mean)
    for i in range(d):
        mean[i] = m1[i] + mean[i]
    for p in pidx:
        mean[p] = _wrap_point(mean[p])
    _covariance_update(gain, c1, cov)


@njit(cache=True, inline="always")
def _symmetrize(x):
    """x (D, D) ← ½(x + xᵀ) in place (`arrays.symmetrize`)."""
    d = x.shape[0]
    for i in range(d):
        for k in range(i + 1, d):
            s = 0.5 * (x[i, k] + x[k, i])
            x[i, k] = s
            x[k, i] = s
        x[i, i] = 0.5 * (x[i, i] + x[i, i])


@njit(cache=True, inline="always")
def _covariance_update(gain, c1, cov):
    """cov = sym(c1 − gain c1)."""
    d = c1.shape[0]
    _matmul(gain, c1, cov)
    for i in range(d):
        for k in range(d):
            cov[i, k] = c1[i, k] - cov[i, k]
    _symmetrize(cov)


@njit(cache=True, inline="always")
def _matmul(a, b, out):
    """out = a b (D, D), each entry summed over j in order (`arrays.matmul`); out must not be a or b."""
    d = a.shape[0]
    for i in range(d):
        for k in range(d):
            u = a[i, 0] * b[0, k]
            for j in range(1, d):
                u = u + a[i, j] * b[j, k]
            out[i, k] = u


@njit(cache=True, inline="always")
def _gain_cov3(c00, c01, c02, c10, c11, c12, c20, c21, c22, v00, v01, v02, v10, v11, v12, v20, v21, v22):
    """`_gain_cov` in D = 3 as scalars: the gain G = c₁(c₁ + c₂)⁻¹ (row-major) of c₁ = [c..] and
    (c₁ + c₂)⁻¹ = [v..], then the symmetrised covariance sym(c₁ − G c₁) as its entries 00, 01, 02, 11, 12, 22."""
    g00 = c00 * v00 + c01 * v10 + c02 * v20
    g01 = c00 * v01 + c01 * v11 + c02 * v21
    g02 = c00 * v02 + c01 * v12 + c02 * v22
    g10 = c10 * v00 + c11 * v10 + c12 * v20
    g11 = c10 * v01 + c11 * v11 + c12 * v21
    g12 = c10 * v02 + c11 * v12 + c12 * v22
    g20 = c20 * v00 + c21 * v10 + c22 * v20
    g21 = c20 * v01 + c21 * v11 + c22 * v21
    g22 = c20 * v02 + c21 * v12 + c22 * v22
    s00 = c00 - (g00 * c00 + g01 * c10 + g02 * c20)
    s01 = c01 - (g00 * c01 + g01 * c11 + g02 * c21)
    s02 = c02 - (g00 * c02 + g01 * c12 + g02 * c22)
    s10 = c10 - (g10 * c00 + g11 * c10 + g12 * c20)
    s11 = c11 - (g10 * c01 + g11 * c11 + g12 * c21)
    s12 = c12 - (g10 * c02 + g11 * c12 + g12 * c22)
    s20 = c20 - (g20 * c00 + g21 * c10 + g22 * c20)
    s21 = c21 - (g20 * c01 + g21 * c11 + g22 * c21)
    s22 = c22 - (g20 * c02 + g21 * c12 + g22 * c22)
    return (
        g00,
        g01,
        g02,
        g10,
        g11,
        g12,
        g20,
        g21,
        g22,
        0.5 * (s00 + s00),
        0.5 * (s01 + s10),
        0.5 * (s02 + s20),
        0.5 * (s11 + s11),
        0.5 * (s12 + s21),
        0.5 * (s22 + s22),
    )


@njit(cache=True, inline="always")
def _gain_cov(c, cls, k, inv, q, gain, rg, cov, r):
    """`_posterior`'s gain c₁(c₁ + c₂)⁻¹ into gain[rg] and covariance into cov[r] for c₁ = c[cls, k] and
    (c₁ + c₂)⁻¹ = inv[q], the same operations without array views."""
    dim = c.shape[2]
    if dim == 3:  # the loops below as scalars
        c00, c01, c02 = c[cls, k, 0, 0], c[cls, k, 0, 1], c[cls, k, 0, 2]
        c10, c11, c12 = c[cls, k, 1, 0], c[cls, k, 1, 1], c[cls, k, 1, 2]
        c20, c21, c22 = c[cls, k, 2, 0], c[cls, k, 2, 1], c[cls, k, 2, 2]
        v00, v01, v02 = inv[q, 0, 0], inv[q, 0, 1], inv[q, 0, 2]
        v10, v11, v12 = inv[q, 1, 0], inv[q, 1, 1], inv[q, 1, 2]
        v20, v21, v22 = inv[q, 2, 0], inv[q, 2, 1], inv[q, 2, 2]
        g00, g01, g02, g10, g11, g12, g20, g21, g22, s00, s01, s02, s11, s12, s22 = _gain_cov3(
            c00, c01, c02, c10, c11, c12, c20, c21, c22, v00, v01, v02, v10, v11, v12, v20, v21, v22
        )
        gain[rg, 0, 0], gain[rg, 0, 1], gain[rg, 0, 2] = g00, g01, g02
        gain[rg, 1, 0], gain[rg, 1, 1], gain[rg, 1, 2] = g10, g11, g12
        gain[rg, 2, 0], gain[rg, 2, 1], gain[rg, 2, 2] = g20, g21, g22
        cov[r, 0, 0], cov[r, 0, 1], cov[r, 0, 2] = s00, s01, s02
        cov[r, 1, 0], cov[r, 1, 1], cov[r, 1, 2] = s01, s11, s12
        cov[r, 2, 0], cov[r, 2, 1], cov[r, 2, 2] = s02, s12, s22
        return
    for i in range(dim):
        for kk in range(dim):
            u = c[cls, k, i, 0] * inv[q, 0, kk]
            for j in range(1, dim):
                u = u + c[cls, k, i, j] * inv[q, j, kk]
            gain[rg, i, kk] = u
    for i in range(dim):
        for kk in range(dim):
            u = gain[rg, i, 0] * c[cls, k, 0, kk]
            for j in range(1, dim):
                u = u + gain[rg, i, j] * c[cls, k, j, kk]
            cov[r, i, kk] = c[cls, k, i, kk] - u
    _symmetrize(cov[r])


key_cache_on_sources(globals(), __file__)
