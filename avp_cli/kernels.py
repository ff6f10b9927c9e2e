"""Compiled (numba) kernels of one filter step and of the planner's scores, over padded arrays.

Each kernel mirrors a numpy reference, which stays the readable definition and the tests' oracle:
`gmm_update` is `Belief.update` + `GaussianMixture.reduced` for each detected feature (eq. 1–9, as
`GmmEstimator.update`), `planner_scores` is `planning.gmm_entropy` (predicted detection probabilities,
estimated posteriors with the `cap` truncation, H(class) + Σ P(c)·h_c with the merged upper bound,
eq. 2, 5, 12), `merged_moments` is `arrays.merged_moments` (eq. 9), `mode` is `GaussianMixture.mode`.
They agree to rounding (≤ 1e-12): sums run in numpy's order where that order is fixed (pairwise sums),
but numpy's SIMD exp/log and BLAS products differ from libm in the last bits, so every discrete choice
compares rounded values (`arrays.tie_key`) exactly as the reference does.

Arrays: a belief is log-weights (C, K), means (C, K, D), covariances (C, K, D, D) and counts (C,)
(components 0..counts[c]−1 of class c are used, the rest is padding); the likelihoods are the
`LikelihoodTable` arrays; periodic dims come as their indices pidx (P,). Each wrapped sum keeps the
2π-copies its own width needs (`arrays.copies_per_side`, per pair or component where numpy takes the
largest number of a batch: the extra copies there are below WRAP_TOLERANCE).

`@njit(cache=True)`; no fastmath (the −inf pads need IEEE semantics), no parallel (results must not
depend on the worker count). The reference's tunable constants come in as an argument (`constants()`),
not as globals, which a cached kernel would keep. `warm_up` compiles or loads every kernel.

One long module on purpose: numba invalidates a cached function only when the file defining it changes,
so helpers split into other files could leave stale compiled callers behind. The small helpers are
inlined (`inline="always"`: no array reference counting per call), which is what makes the kernels fast;
the per-pair quantities live in flat arrays addressed by row (no array views in the hot loops), each
belief × likelihood pair of the planner is set up once per viewpoint (the detection probabilities and the
first detected feature's product share it), the update builds means and covariances only for the
components its prune keeps, and the pose case (D = 3, at most one periodic dim) runs as straight scalar
code doing the general path's operations in the same order, so with the same bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli import arrays
from avp_cli.arrays import LOG_2PI, TWO_PI

_INV_2PI = 1.0 / TWO_PI
_LOG_2PI_E = LOG_2PI + 1.0
_NEGLIGIBLE_TERM = 80.0  # terms below e⁻⁸⁰ of a sum's largest are skipped (far below rounding)


# ---- scalar helpers ---------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _wrap_angle(a):
    return a - TWO_PI * np.rint(a * _INV_2PI)


@njit(cache=True, inline="always")
def _wrap_point(a):
    a = a - TWO_PI * np.floor(a * _INV_2PI)
    return 0.0 if a >= TWO_PI else a


@njit(cache=True, inline="always")
def _tie_key(x, scale):
    return np.rint(x * scale)


@njit(cache=True, inline="always")
def _copy1(src, dst):
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True, inline="always")
def _copy2(src, dst):
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, inline="always")
def _term(v, shift, expo):
    return np.exp(v - shift) if expo else v


@njit(cache=True, inline="always")
def _block(x, lo, n, shift, expo):
    """numpy's pairwise sum of a block of n ≤ 128 terms x[lo:lo+n] (8 accumulators)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += _term(x[i], shift, expo)
        return res
    r0, r1 = _term(x[lo], shift, expo), _term(x[lo + 1], shift, expo)
    r2, r3 = _term(x[lo + 2], shift, expo), _term(x[lo + 3], shift, expo)
    r4, r5 = _term(x[lo + 4], shift, expo), _term(x[lo + 5], shift, expo)
    r6, r7 = _term(x[lo + 6], shift, expo), _term(x[lo + 7], shift, expo)
    i = 8
    while i < n - n % 8:
        r0 += _term(x[lo + i], shift, expo)
        r1 += _term(x[lo + i + 1], shift, expo)
        r2 += _term(x[lo + i + 2], shift, expo)
        r3 += _term(x[lo + i + 3], shift, expo)
        r4 += _term(x[lo + i + 4], shift, expo)
        r5 += _term(x[lo + i + 5], shift, expo)
        r6 += _term(x[lo + i + 6], shift, expo)
        r7 += _term(x[lo + i + 7], shift, expo)
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += _term(x[lo + i], shift, expo)
        i += 1
    return res


@njit(cache=True)
def _pairwise(x, n, shift, expo):
    """Σ x[:n] (Σ exp(x[:n] − shift) when expo) in numpy's pairwise order (np.sum along a contiguous axis):
    blocks of ≤ 128, halves (rounded to multiples of 8) added as numpy's recursion adds them (here with an
    explicit stack)."""
    if n <= 128:
        return _block(x, 0, n, shift, expo)
    lo_s, n_s, state = np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64)
    values = np.empty(64)
    top, n_values = 0, 0
    lo_s[0], n_s[0], state[0] = 0, n, 0
    while top >= 0:
        lo, size = lo_s[top], n_s[top]
        half = size // 2
        half -= half % 8
        if size <= 128:
            values[n_values] = _block(x, lo, size, shift, expo)
            n_values += 1
            top -= 1
        elif state[top] == 0:
            state[top] = 1
            top += 1
            lo_s[top], n_s[top], state[top] = lo, half, 0
        elif state[top] == 1:
            state[top] = 2
            top += 1
            lo_s[top], n_s[top], state[top] = lo + half, size - half, 0
        else:
            values[n_values - 2] = values[n_values - 2] + values[n_values - 1]
            n_values -= 1
            top -= 1
    return values[0]


@njit(cache=True)
def _descending(keys, n):
    """Indices (n,) sorting keys[:n] decreasingly, ties in index order (a stable insertion sort: n is small)."""
    order = np.arange(n)
    for i in range(1, n):
        j, item = i, order[i]
        while j > 0 and keys[order[j - 1]] < keys[item]:
            order[j] = order[j - 1]
            j -= 1
        order[j] = item
    return order


@njit(cache=True)
def _psum(x, n):
    return _pairwise(x, n, 0.0, False)


@njit(cache=True)
def _lse(x, n):
    """log Σ exp(x[:n]) as `arrays.logsumexp`: −inf when empty or all −inf."""
    mx = -np.inf
    for i in range(n):
        if x[i] > mx:
            mx = x[i]
    if not np.isfinite(mx):
        mx = 0.0
    return np.log(_pairwise(x, n, mx, True)) + mx


@njit(cache=True)
def _log_sum(v, n):
    """log Σ exp(v[:n]) of a few class totals as `belief._log_sum` (sequential)."""
    top = -np.inf
    for i in range(n):
        top = max(top, v[i])
    if not np.isfinite(top):
        return top
    s = 0.0
    for i in range(n):
        s += np.exp(v[i] - top)
    return top + np.log(s)


# ---- small matrices ---------------------------------------------------------------------------------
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
        a, b, c, e, f, i = s[0, 0], s[0, 1], s[0, 2], s[1, 1], s[1, 2], s[2, 2]
        A = e * i - f * f
        B = c * f - b * i
        C = b * f - c * e
        E = a * i - c * c
        F = b * c - a * f
        Ii = a * e - b * b
        det = a * A + b * B + c * C
        inv[0, 0], inv[0, 1], inv[0, 2] = A / det, B / det, C / det
        inv[1, 0], inv[1, 1], inv[1, 2] = B / det, E / det, F / det
        inv[2, 0], inv[2, 1], inv[2, 2] = C / det, F / det, Ii / det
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
    for i in range(d):
        for k in range(d):
            u = c1[i, 0] * inv[0, k]
            for j in range(1, d):
                u = u + c1[i, j] * inv[j, k]
            gain[i, k] = u
    _matvec(gain, dd, mean)
    for i in range(d):
        mean[i] = m1[i] + mean[i]
    for p in pidx:
        mean[p] = _wrap_point(mean[p])
    _covariance_update(gain, c1, cov)


@njit(cache=True, inline="always")
def _covariance_update(gain, c1, cov):
    """cov = sym(c1 − gain c1)."""
    d = c1.shape[0]
    for i in range(d):
        for k in range(d):
            u = gain[i, 0] * c1[0, k]
            for j in range(1, d):
                u = u + gain[i, j] * c1[j, k]
            cov[i, k] = c1[i, k] - u
    for i in range(d):
        for k in range(i + 1, d):
            s = 0.5 * (cov[i, k] + cov[k, i])
            cov[i, k] = s
            cov[k, i] = s
        cov[i, i] = 0.5 * (cov[i, i] + cov[i, i])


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
        g00 = c00 * v00 + c01 * v10 + c02 * v20
        g01 = c00 * v01 + c01 * v11 + c02 * v21
        g02 = c00 * v02 + c01 * v12 + c02 * v22
        g10 = c10 * v00 + c11 * v10 + c12 * v20
        g11 = c10 * v01 + c11 * v11 + c12 * v21
        g12 = c10 * v02 + c11 * v12 + c12 * v22
        g20 = c20 * v00 + c21 * v10 + c22 * v20
        g21 = c20 * v01 + c21 * v11 + c22 * v21
        g22 = c20 * v02 + c21 * v12 + c22 * v22
        gain[rg, 0, 0], gain[rg, 0, 1], gain[rg, 0, 2] = g00, g01, g02
        gain[rg, 1, 0], gain[rg, 1, 1], gain[rg, 1, 2] = g10, g11, g12
        gain[rg, 2, 0], gain[rg, 2, 1], gain[rg, 2, 2] = g20, g21, g22
        s00 = c00 - (g00 * c00 + g01 * c10 + g02 * c20)
        s01 = c01 - (g00 * c01 + g01 * c11 + g02 * c21)
        s02 = c02 - (g00 * c02 + g01 * c12 + g02 * c22)
        s10 = c10 - (g10 * c00 + g11 * c10 + g12 * c20)
        s11 = c11 - (g10 * c01 + g11 * c11 + g12 * c21)
        s12 = c12 - (g10 * c02 + g11 * c12 + g12 * c22)
        s20 = c20 - (g20 * c00 + g21 * c10 + g22 * c20)
        s21 = c21 - (g20 * c01 + g21 * c11 + g22 * c21)
        s22 = c22 - (g20 * c02 + g21 * c12 + g22 * c22)
        s01 = 0.5 * (s01 + s10)
        s02 = 0.5 * (s02 + s20)
        s12 = 0.5 * (s12 + s21)
        s00 = 0.5 * (s00 + s00)
        s11 = 0.5 * (s11 + s11)
        s22 = 0.5 * (s22 + s22)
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
    for i in range(dim):
        for kk in range(i + 1, dim):
            s = 0.5 * (cov[r, i, kk] + cov[r, kk, i])
            cov[r, i, kk] = s
            cov[r, kk, i] = s
        cov[r, i, i] = 0.5 * (cov[r, i, i] + cov[r, i, i])


@njit(cache=True, inline="always")
def _pair_setup(m1, c1, m2, c2, pidx, inv, d, inv_d, s, wrap_log):
    """The shift-independent part of `arrays.pair_evidence` for one pair: (c1+c2)⁻¹ into inv, the aligned
    difference m2 − m1 into d, inv·d into inv_d (s (D, D) is work space); returns (−½(D log 2π + log|Σ|),
    dᵀΣ⁻¹d, copies per side)."""
    dim = m1.shape[0]
    for i in range(dim):
        d[i] = m2[i] - m1[i]
        for j in range(dim):
            s[i, j] = c1[i, j] + c2[i, j]
    for p in pidx:
        d[p] = _wrap_angle(d[p])
    logdet = _inv_logdet(s, inv)
    maha = _quad(inv, d, inv_d)
    return -0.5 * (dim * LOG_2PI + logdet), maha, _copies(s, inv, inv_d, pidx, wrap_log)


@njit(cache=True, inline="always")
def _copies(cov, inv, inv_d, pidx, wrap_log):
    """`arrays.copies_per_side` of one sum: cov, inv (D, D), inv_d = Σ⁻¹ d (D,)."""
    n_p = pidx.shape[0]
    if n_p == 0:
        return 0
    if n_p == 1:
        lam = inv[pidx[0], pidx[0]]
    else:
        trace = 0.0
        for p in pidx:
            trace += cov[p, p]
        lam = 1.0 / trace
    beta = 0.0
    for p in pidx:
        beta += inv_d[p] * inv_d[p]
    beta = np.sqrt(beta)
    t = (beta + np.sqrt(beta * beta + 2.0 * lam * wrap_log)) / lam
    return max(0, int(np.ceil(t / TWO_PI - 1.0)))


@njit(cache=True, inline="always")
def _copy_log(inv, inv_d, pidx, grid, g, base, maha):
    """log N of copy g of a pair set up by `_pair_setup`: base − ½(dᵀΣ⁻¹d + 2 sᵀΣ⁻¹d + sᵀΣ⁻¹s), s = 2π grid[g]."""
    n_p = pidx.shape[0]
    cross = 0.0
    quad = 0.0
    for a in range(n_p):
        ka = TWO_PI * grid[g, a]
        cross += inv_d[pidx[a]] * ka
        for b in range(n_p):
            quad += inv[pidx[a], pidx[b]] * (ka * (TWO_PI * grid[g, b]))
    return base - 0.5 * (maha + 2.0 * cross + quad)


@njit(cache=True, inline="always")
def _copy_log_q(inv, inv_d, q, pidx, grid, g, base, maha):
    """`_copy_log` of row q of the pair arrays inv (Q, D, D), inv_d (Q, D) (no array views)."""
    n_p = pidx.shape[0]
    cross = 0.0
    quad = 0.0
    for a in range(n_p):
        ka = TWO_PI * grid[g, a]
        cross += inv_d[q, pidx[a]] * ka
        for b in range(n_p):
            quad += inv[q, pidx[a], pidx[b]] * (ka * (TWO_PI * grid[g, b]))
    return base - 0.5 * (maha + 2.0 * cross + quad)


@njit(cache=True, inline="always")
def _pose_pair(c, m, cls, k, t_c, t_m, v, f, lc, p):
    """One pose pair (D = 3, periodic dim p, −1 for none) as scalars: belief component k of class cls of m
    (C, K, 3), c (C, K, 3, 3) against likelihood component lc of the table's (cls, v, f). Returns the inverse
    of the summed covariance (i00, i01, i02, i11, i12, i22), its determinant, and the difference of the means
    (d0, d1, d2), the periodic one wrapped to [−π, π] — `_pair_setup`'s operations in its order."""
    a = c[cls, k, 0, 0] + t_c[cls, v, f, lc, 0, 0]
    b = c[cls, k, 0, 1] + t_c[cls, v, f, lc, 0, 1]
    cc = c[cls, k, 0, 2] + t_c[cls, v, f, lc, 0, 2]
    e = c[cls, k, 1, 1] + t_c[cls, v, f, lc, 1, 1]
    ff = c[cls, k, 1, 2] + t_c[cls, v, f, lc, 1, 2]
    ii = c[cls, k, 2, 2] + t_c[cls, v, f, lc, 2, 2]
    d0 = t_m[cls, v, f, lc, 0] - m[cls, k, 0]
    d1 = t_m[cls, v, f, lc, 1] - m[cls, k, 1]
    d2 = t_m[cls, v, f, lc, 2] - m[cls, k, 2]
    if p == 0:
        d0 = _wrap_angle(d0)
    elif p == 1:
        d1 = _wrap_angle(d1)
    elif p == 2:
        d2 = _wrap_angle(d2)
    A = e * ii - ff * ff
    B = cc * ff - b * ii
    C = b * ff - cc * e
    E = a * ii - cc * cc
    F = b * cc - a * ff
    Ii = a * e - b * b
    det = a * A + b * B + cc * C
    return A / det, B / det, C / det, E / det, F / det, Ii / det, det, d0, d1, d2


@njit(cache=True)
def _pair_setups(m, c, cls, n, t_lw, t_m, t_c, v, f, pidx, wrap_log, q_base, q_maha, q_n, q_inv, q_d, q_inv_d,
                 o, lw, evidence):
    """`_pair_setup` of every pair (component k < n of class cls of m (C, K, D), c (C, K, D, D); likelihood
    component l of the table's (cls, v, f)) into row o + q, q = k·L + l, of q_base, q_maha, q_n (Q,), q_inv
    (Q, D, D), q_d, q_inv_d (Q, D); q_n = −1 where l is padding. Returns (the largest copies per side, with
    `evidence` the class's share of P(f detected from v) as `_evidence` of these pairs with weights lw, else 0).

    D = 3 with at most one periodic dim (the pose x, y, θ) runs as straight scalar code, the same
    operations in the same order as the general path (so the same bits), without its loops and views."""
    dim, n_l, n_p = m.shape[2], t_lw.shape[3], pidx.shape[0]
    n_max = 0
    top, total = -np.inf, 0.0  # the evidence's log Σ exp = top + log(total), in one pass (`_evidence`)
    if dim == 3 and n_p <= 1:
        p = pidx[0] if n_p == 1 else -1
        base0 = 3 * LOG_2PI
        for k in range(n):
            for lc in range(n_l):
                q = o + k * n_l + lc
                if not np.isfinite(t_lw[cls, v, f, lc]):
                    q_n[q] = -1
                    continue
                i00, i01, i02, i11, i12, i22, det, d0, d1, d2 = _pose_pair(c, m, cls, k, t_c, t_m, v, f, lc, p)
                x0 = i00 * d0 + i01 * d1 + i02 * d2
                x1 = i01 * d0 + i11 * d1 + i12 * d2
                x2 = i02 * d0 + i12 * d1 + i22 * d2
                q_inv[q, 0, 0], q_inv[q, 0, 1], q_inv[q, 0, 2] = i00, i01, i02
                q_inv[q, 1, 0], q_inv[q, 1, 1], q_inv[q, 1, 2] = i01, i11, i12
                q_inv[q, 2, 0], q_inv[q, 2, 1], q_inv[q, 2, 2] = i02, i12, i22
                q_d[q, 0], q_d[q, 1], q_d[q, 2] = d0, d1, d2
                q_inv_d[q, 0], q_inv_d[q, 1], q_inv_d[q, 2] = x0, x1, x2
                base = -0.5 * (base0 + np.log(det))
                maha = d0 * x0 + d1 * x1 + d2 * x2
                q_base[q], q_maha[q] = base, maha
                copies, lam, xp = 0, 0.0, 0.0
                if p >= 0:
                    lam = i00 if p == 0 else (i11 if p == 1 else i22)
                    xp = x0 if p == 0 else (x1 if p == 1 else x2)
                    beta = np.sqrt(xp * xp)
                    t = (beta + np.sqrt(beta * beta + 2.0 * lam * wrap_log)) / lam
                    copies = max(0, int(np.ceil(t / TWO_PI - 1.0)))
                q_n[q] = copies
                n_max = max(n_max, copies)
                if evidence:  # `_evidence`'s terms of this pair, copies in the grid's order 0, −1, +1, −2, …
                    w = lw[cls, k] + t_lw[cls, v, f, lc]
                    for g in range(2 * copies + 1):
                        kk = (g + 1) // 2
                        if g % 2 == 1:
                            kk = -kk
                        ka = TWO_PI * kk
                        x = w + (base - 0.5 * (maha + 2.0 * (xp * ka) + lam * (ka * (TWO_PI * kk))))
                        if x > top:
                            total = total * np.exp(top - x) + 1.0
                            top = x
                        elif x > top - _NEGLIGIBLE_TERM:
                            total += np.exp(x - top)
        if not evidence:
            return n_max, 0.0
        return n_max, (np.exp(top + np.log(total)) if total > 0.0 else 0.0)
    work = np.empty((dim, dim))
    for k in range(n):
        for lc in range(n_l):
            q = o + k * n_l + lc
            q_n[q] = -1
            if np.isfinite(t_lw[cls, v, f, lc]):
                q_base[q], q_maha[q], q_n[q] = _pair_setup(m[cls, k], c[cls, k], t_m[cls, v, f, lc],
                                                           t_c[cls, v, f, lc], pidx, q_inv[q], q_d[q], q_inv_d[q],
                                                           work, wrap_log)
                n_max = max(n_max, q_n[q])
    if not evidence:
        return n_max, 0.0
    grid, largest = shift_grid(n_p, n_max)
    return n_max, _evidence(lw, cls, n, t_lw, v, f, pidx, grid, largest, q_base, q_maha, q_n, q_inv, q_inv_d, o)


@njit(cache=True)
def shift_grid(n_p, n):
    """The multiples k (G, P) of 2π of `arrays.shift_grid(periodic, n)` in its order (|k|₁, then
    lexicographic) and their largest |k_a| (G,): a sum with n' ≤ n copies per side uses the entries
    whose largest |k_a| ≤ n', in this order."""
    side = 2 * n + 1
    total = side**n_p
    lex = np.empty((total, n_p), dtype=np.int64)
    l1 = np.empty(total, dtype=np.int64)
    for g in range(total):
        r, norm = g, 0
        for a in range(n_p - 1, -1, -1):
            lex[g, a] = r % side - n
            r //= side
            norm += abs(lex[g, a])
        l1[g] = norm
    grid = np.empty((total, n_p), dtype=np.int64)
    largest = np.zeros(total, dtype=np.int64)
    j = 0
    for level in range(n * n_p + 1):
        for g in range(total):
            if l1[g] == level:
                for a in range(n_p):
                    grid[j, a] = lex[g, a]
                    largest[j] = max(largest[j], abs(lex[g, a]))
                j += 1
    return grid, largest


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


# ---- the filter step --------------------------------------------------------------------------------
@njit(cache=True)
def _kept_in_order(row_lw, n, total, log_prune, tie_scale, idx):
    """Step 1 of `GaussianMixture.reduced` on one class's product components row_lw[:n] (log-weights, log
    total `total`): the indices kept by the prune (the heaviest always stays; without a prune every finite
    weight), ordered by decreasing tie key → (k,) int. idx (≥ n,) is scratch."""
    top = 0
    for i in range(1, n):
        if row_lw[i] > row_lw[top]:
            top = i
    prune = np.isfinite(log_prune)
    threshold = total + log_prune
    k = 0
    for i in range(n):
        if i == top or (row_lw[i] >= threshold if prune else np.isfinite(row_lw[i])):
            idx[k] = i
            k += 1
    keys = np.empty(k)
    for i in range(k):
        keys[i] = _tie_key(row_lw[idx[i]], tie_scale)
    order = _descending(keys, k)
    kept = np.empty(k, dtype=np.int64)
    for i in range(k):
        kept[i] = idx[order[i]]
    return kept


@njit(cache=True)
def _normalize_classes(o_lw, o_n, totals):
    """Normalize the reduced classes jointly (Σ_c Σ_i w = 1): log class totals (C,) into `totals`, the
    log-weights o_lw (C, K) shifted in place."""
    n_c = o_n.shape[0]
    for cls in range(n_c):
        totals[cls] = _lse(o_lw[cls], o_n[cls])
    log_total = _log_sum(totals, n_c)
    for cls in range(n_c):
        totals[cls] = totals[cls] + -log_total
        for i in range(o_n[cls]):
            o_lw[cls, i] = o_lw[cls, i] + -log_total


@njit(cache=True)
def _merge(s_lw, s_m, s_c, k, max_components, merge_distance2, pidx, o_lw, o_m, o_c, tie_scale):
    """Steps 2–3 of `GaussianMixture.reduced` on k pruned components s_* sorted by decreasing weight (and
    rescaled): the gated groups, the cap, each group merged about its leader (`arrays.merge_groups`) into
    o_*; returns the number of groups. A leader's distances are computed to the unassigned components only
    (the only ones its row is read for), its inverse only when it leads."""
    dim = s_m.shape[1]
    group = np.empty(k, dtype=np.int64)
    for j in range(k):
        group[j] = -1
    leaders = np.empty(max_components, dtype=np.int64)
    rows = np.empty((max_components, k))
    inv, d = np.empty((dim, dim)), np.empty(dim)
    wrap0, wrap1, wrap2 = False, False, False
    for p in pidx:
        wrap0, wrap1, wrap2 = wrap0 or p == 0, wrap1 or p == 1, wrap2 or p == 2
    n_groups, n_free, first_free = 0, k, 0
    while n_groups < max_components and n_free > 0:
        while group[first_free] >= 0:
            first_free += 1
        leader = first_free
        _inv_logdet(s_c[leader], inv)
        if dim == 3:  # the loop below as scalars
            i00, i01, i02, i10, i11, i12 = inv[0, 0], inv[0, 1], inv[0, 2], inv[1, 0], inv[1, 1], inv[1, 2]
            i20, i21, i22 = inv[2, 0], inv[2, 1], inv[2, 2]
            l0, l1, l2 = s_m[leader, 0], s_m[leader, 1], s_m[leader, 2]
            for j in range(k):
                if group[j] >= 0:
                    continue
                d0, d1, d2 = s_m[j, 0] - l0, s_m[j, 1] - l1, s_m[j, 2] - l2
                if wrap0:
                    d0 = _wrap_angle(d0)
                if wrap1:
                    d1 = _wrap_angle(d1)
                if wrap2:
                    d2 = _wrap_angle(d2)
                q = d0 * (i00 * d0 + i01 * d1 + i02 * d2)
                q += d1 * (i10 * d0 + i11 * d1 + i12 * d2)
                q += d2 * (i20 * d0 + i21 * d1 + i22 * d2)
                rows[n_groups, j] = q
        else:
            for j in range(k):
                if group[j] >= 0:
                    continue
                for i in range(dim):
                    d[i] = s_m[j, i] - s_m[leader, i]
                for p in pidx:
                    d[p] = _wrap_angle(d[p])
                q = 0.0  # dᵀ Σ⁻¹ d as `_quad`
                for i in range(dim):
                    u = inv[i, 0] * d[0]
                    for a in range(1, dim):
                        u = u + inv[i, a] * d[a]
                    q += d[i] * u
                rows[n_groups, j] = q
        for j in range(k):
            if group[j] < 0 and (j == leader or rows[n_groups, j] <= merge_distance2):
                group[j] = n_groups
                n_free -= 1
        leaders[n_groups] = leader
        n_groups += 1
    if n_free > 0:
        for j in range(k):
            if group[j] < 0:
                best, best_key = 0, _tie_key(rows[0, j], tie_scale)
                for g in range(1, n_groups):
                    key = _tie_key(rows[g, j], tie_scale)
                    if key < best_key:
                        best, best_key = g, key
                group[j] = best
    # merge each group about its leader (`arrays.merge_groups`); members[start[g]:start[g + 1]] in index order
    start = np.zeros(n_groups + 1, dtype=np.int64)
    for j in range(k):
        start[group[j] + 1] += 1
    for g in range(n_groups):
        start[g + 1] += start[g]
    members, fill = np.empty(k, dtype=np.int64), start[:n_groups].copy()
    for j in range(k):
        members[fill[group[j]]] = j
        fill[group[j]] += 1
    rel = np.zeros(k)
    dev = np.empty((k, dim))
    shift = np.empty(dim)
    for g in range(n_groups):
        lead = leaders[g]
        for a in range(start[g], start[g + 1]):
            j = members[a]
            rel[j] = np.exp(s_lw[j] - s_lw[lead])
        sums = _psum(rel, k)  # numpy's pairwise sum over the whole row (zeros outside the group)
        o_lw[g] = s_lw[lead] + np.log(sums)
        for i in range(dim):
            shift[i] = 0.0
        for a in range(start[g], start[g + 1]):
            j = members[a]
            for i in range(dim):
                dev[j, i] = s_m[j, i] - s_m[lead, i]
            for p in pidx:
                dev[j, p] = _wrap_angle(dev[j, p])
            w = rel[j] / sums
            for i in range(dim):
                shift[i] += w * dev[j, i]
        for a in range(dim):
            for b in range(dim):
                o_c[g, a, b] = 0.0
        for a2 in range(start[g], start[g + 1]):
            j = members[a2]
            w = rel[j] / sums
            for a in range(dim):
                for b in range(dim):
                    o_c[g, a, b] += w * (s_c[j, a, b] + (dev[j, a] - shift[a]) * (dev[j, b] - shift[b]))
        for a in range(start[g], start[g + 1]):
            rel[members[a]] = 0.0
        for a in range(dim):
            o_m[g, a] = s_m[lead, a] + shift[a]
            for b in range(a + 1, dim):
                s = 0.5 * (o_c[g, a, b] + o_c[g, b, a])
                o_c[g, a, b] = s
                o_c[g, b, a] = s
            o_c[g, a, a] = 0.5 * (o_c[g, a, a] + o_c[g, a, a])
        for p in pidx:
            o_m[g, p] = _wrap_point(o_m[g, p])
    return n_groups


@njit(cache=True, inline="always")
def _component(i, cls, code, code_g, m, c, n_l, q_inv, q_d, o, pidx, grid, done, g_gain, g_mean, g_cov, out_m,
               out_c, r):
    """Mean and covariance of product component i of class cls into out_m[r] (D,), out_c[r] (D, D): the
    belief's component k (code −1 − k, the floor part) or copy code_g of pair q = k·L + l (code q, eq. 8;
    set up in row o + q of q_*; the pair's gain, unwrapped mean and covariance computed once, in g_*[q],
    done[q] set)."""
    dim, n_p = m.shape[2], pidx.shape[0]
    e = code[cls, i]
    if e < 0:
        for a in range(dim):
            out_m[r, a] = m[cls, -1 - e, a]
            for b in range(dim):
                out_c[r, a, b] = c[cls, -1 - e, a, b]
        return
    q, g = e, code_g[cls, i]
    if not done[q]:
        k = q // n_l
        _gain_cov(c, cls, k, q_inv, o + q, g_gain, q, g_cov, q)
        for a in range(dim):  # m₁ + gain · d, unwrapped (`_posterior`)
            u = g_gain[q, a, 0] * q_d[o + q, 0]
            for b in range(1, dim):
                u = u + g_gain[q, a, b] * q_d[o + q, b]
            g_mean[q, a] = m[cls, k, a] + u
        done[q] = True
    for a in range(dim):
        out_m[r, a] = g_mean[q, a]
        for b in range(dim):
            out_c[r, a, b] = g_cov[q, a, b]
    for a in range(n_p):  # the copies add gain · shift (`arrays.pair_products`)
        for i2 in range(dim):
            out_m[r, i2] = out_m[r, i2] + g_gain[q, i2, pidx[a]] * (TWO_PI * grid[g, a])
    for p in pidx:
        out_m[r, p] = _wrap_point(out_m[r, p])


@njit(cache=True)
def _update_feature(lw, m, c, counts, t_lw, t_m, t_c, log_floor, v, f, pidx, max_components, log_prune, md2,
                    consts):
    """Feature f's `Belief.update` from viewpoint v, then `Belief.reduced`; t_* are the table arrays
    (C, V, F, L, …), log_floor the log of the feature's false-positive floor (−inf: no floor term).

    The product's weights come first (floor part, then every pair's copies; the copies below
    NEGLIGIBLE_COPY of the heaviest dropped), then the reduction's prune and order; only the components
    that survive the prune get their means and covariances (`_component`)."""
    n_c, k_max, dim, n_p = lw.shape[0], lw.shape[1], m.shape[2], pidx.shape[0]
    n_l = t_lw.shape[3]
    n_q = k_max * n_l
    rows = n_c * n_q  # class c's pairs in rows c·Q + …
    q_inv, q_d, q_inv_d = np.empty((rows, dim, dim)), np.empty((rows, dim)), np.empty((rows, dim))
    q_base, q_maha, q_n = np.empty(rows), np.empty(rows), np.empty(rows, dtype=np.int64)
    n_max = 0
    for cls in range(n_c):
        n_max = max(n_max, _pair_setups(m, c, cls, counts[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], q_base,
                                        q_maha, q_n, q_inv, q_d, q_inv_d, cls * n_q, lw, False)[0])
    grid, largest = shift_grid(n_p, n_max)
    n_s = grid.shape[0]
    size = k_max * (1 + n_l * n_s)
    p_lw = np.empty((n_c, size))
    code, code_g = np.empty((n_c, size), dtype=np.int64), np.empty((n_c, size), dtype=np.int64)
    p_n = np.empty(n_c, dtype=np.int64)
    totals = np.empty(n_c)
    for cls in range(n_c):
        n, j = counts[cls], 0
        if np.isfinite(log_floor):
            for k in range(n):
                p_lw[cls, j] = lw[cls, k] + log_floor
                code[cls, j] = -1 - k
                j += 1
        start = j
        o = cls * n_q
        for k in range(n):
            for lc in range(n_l):
                q = k * n_l + lc
                nq = q_n[o + q]
                if nq < 0:
                    continue
                w = lw[cls, k] + t_lw[cls, v, f, lc]
                for g in range(n_s):
                    if largest[g] > nq:
                        continue
                    p_lw[cls, j] = w + _copy_log_q(q_inv, q_inv_d, o + q, pidx, grid, g, q_base[o + q], q_maha[o + q])
                    code[cls, j], code_g[cls, j] = q, g
                    j += 1
        # drop the shifted copies below NEGLIGIBLE_COPY of the heaviest product component
        top = -np.inf
        for i in range(start, j):
            top = max(top, p_lw[cls, i])
        kept = start
        for i in range(start, j):
            if code_g[cls, i] == 0 or not p_lw[cls, i] < top + consts[2]:
                p_lw[cls, kept] = p_lw[cls, i]
                code[cls, kept], code_g[cls, kept] = code[cls, i], code_g[cls, i]
                kept += 1
        if kept == 0:
            raise ValueError("a likelihood with zero floor and no components annihilates the belief")
        p_n[cls] = kept
        totals[cls] = _lse(p_lw[cls], kept)
    log_total = _log_sum(totals, n_c)
    if not np.isfinite(log_total):
        raise ValueError("a belief needs a positive total weight")
    width = max_components
    for cls in range(n_c):
        totals[cls] = totals[cls] + -log_total
        for i in range(p_n[cls]):
            p_lw[cls, i] = p_lw[cls, i] + -log_total
        if not np.isfinite(totals[cls]):
            width = max(width, p_n[cls])
    o_lw = np.empty((n_c, width))
    o_m = np.zeros((n_c, width, dim))
    o_c = np.zeros((n_c, width, dim, dim))
    for cls in range(n_c):
        for i in range(width):
            o_lw[cls, i] = -np.inf
            for a in range(dim):
                o_c[cls, i, a, a] = 1.0
    o_n = np.empty(n_c, dtype=np.int64)
    done = np.empty(n_q, dtype=np.bool_)
    g_gain, g_mean, g_cov = np.empty((n_q, dim, dim)), np.empty((n_q, dim)), np.empty((n_q, dim, dim))
    idx = np.empty(size, dtype=np.int64)
    for cls in range(n_c):
        for q in range(n_q):
            done[q] = False
        n, total = p_n[cls], totals[cls]
        if not np.isfinite(total):  # `GaussianMixture.reduced` returns such a mixture as it is
            c_m, c_c = o_m[cls], o_c[cls]
            for i in range(n):
                o_lw[cls, i] = p_lw[cls, i]
                _component(i, cls, code, code_g, m, c, n_l, q_inv, q_d, cls * n_q, pidx, grid, done, g_gain, g_mean,
                           g_cov, c_m, c_c, i)
            o_n[cls] = n
            continue
        kept = _kept_in_order(p_lw[cls], n, total, log_prune, consts[0], idx)
        k = kept.shape[0]
        s_lw, s_m, s_c = np.empty(k), np.empty((k, dim)), np.empty((k, dim, dim))
        for i in range(k):
            src = kept[i]
            s_lw[i] = p_lw[cls, src]
            _component(src, cls, code, code_g, m, c, n_l, q_inv, q_d, cls * n_q, pidx, grid, done, g_gain, g_mean,
                       g_cov, s_m, s_c, i)
        adjust = total - _lse(s_lw, k)
        for i in range(k):
            s_lw[i] = s_lw[i] + adjust
        o_n[cls] = _merge(s_lw, s_m, s_c, k, max_components, md2, pidx, o_lw[cls], o_m[cls], o_c[cls], consts[0])
    _normalize_classes(o_lw, o_n, totals)
    return o_lw, o_m, o_c, o_n, totals


@njit(cache=True)
def gmm_update(lw, m, c, counts, totals, t_lw, t_m, t_c, log_floor, viewpoint, features, pidx, max_components,
               log_prune, merge_distance2, consts):
    """`GmmEstimator.update`: multiply in each detected feature's likelihood (features (N,) int, in
    order) and reduce after each → the new belief (log-weights, means, covariances, counts, log class
    totals (C,)). t_* are the table arrays (C, V, F, L, …), log_floor (F,) the log floors; totals are
    the input's log class totals; log_prune = log(prune_below); merge_distance2 = merge_distance²;
    consts = `constants()`."""
    for f in features:
        lw, m, c, counts, totals = _update_feature(lw, m, c, counts, t_lw, t_m, t_c, log_floor[f], viewpoint, f, pidx,
                                                   max_components, log_prune, merge_distance2, consts)
    return lw, m, c, counts, totals


# ---- the planner ------------------------------------------------------------------------------------
@njit(cache=True)
def _evidence(lw, cls, n, t_lw, v, f, pidx, grid, largest, q_base, q_maha, q_n, q_inv, q_inv_d, o):
    """Class cls's share Σ_k Σ_l Σ_copies w_k·w_l·N of the Gaussian part of P(f detected from v), over the
    pairs `_pair_setups` set up in rows o + … of q_* (their copies in grid order), as log Σ exp in one pass."""
    n_l, n_p = t_lw.shape[3], pidx.shape[0]
    top, total = -np.inf, 0.0  # log Σ exp(terms) = top + log(total)
    for k in range(n):
        for lc in range(n_l):
            q = o + k * n_l + lc
            nq = q_n[q]
            if nq < 0:
                continue
            w = lw[cls, k] + t_lw[cls, v, f, lc]
            for g in range(grid.shape[0]):
                if largest[g] > nq:
                    if n_p == 1:  # one periodic dim: the grid's copies come in increasing |k|
                        break
                    continue
                x = w + _copy_log_q(q_inv, q_inv_d, q, pidx, grid, g, q_base[q], q_maha[q])
                if x > top:
                    total = total * np.exp(top - x) + 1.0
                    top = x
                elif x > top - _NEGLIGIBLE_TERM:  # below: < e⁻⁸⁰ of the sum, no exp needed
                    total += np.exp(x - top)
    return np.exp(top + np.log(total)) if total > 0.0 else 0.0


@njit(cache=True)
def detection_probabilities(lw, m, c, counts, t_lw, t_m, t_c, floor, pidx, consts):
    """`gmm_entropy.predicted_detection_probability`: P(f detected from v) (V, F) of a normalized belief."""
    n_c, dim = lw.shape[0], m.shape[2]
    n_v, n_f, n_l = t_lw.shape[1], t_lw.shape[2], t_lw.shape[3]
    floor_scale = np.exp(_lse(lw.ravel(), lw.size))
    prob = np.empty((n_v, n_f))
    n_q = lw.shape[1] * n_l
    q_base, q_maha, q_n = np.empty(n_q), np.empty(n_q), np.empty(n_q, dtype=np.int64)
    q_inv, q_d, q_inv_d = np.empty((n_q, dim, dim)), np.empty((n_q, dim)), np.empty((n_q, dim))
    for v in range(n_v):
        for f in range(n_f):
            gaussian = 0.0
            for cls in range(n_c):
                gaussian += _pair_setups(m, c, cls, counts[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], q_base,
                                         q_maha, q_n, q_inv, q_d, q_inv_d, 0, lw, True)[1]
            prob[v, f] = floor[f] * floor_scale + gaussian
    return prob


@njit(cache=True)
def _select(keys, n, cap, out):
    """Indices (ascending) of the cap largest keys[:n], ties to the lower index (`arrays.top_indices`);
    returns how many (min(n, cap))."""
    kept = 0
    for i in range(n):  # out[:kept] by decreasing key, ties in index order
        if kept == cap and not keys[i] > keys[out[kept - 1]]:
            continue
        j = kept if kept < cap else cap - 1
        while j > 0 and keys[out[j - 1]] < keys[i]:
            out[j] = out[j - 1]
            j -= 1
        out[j] = i
        kept = min(kept + 1, cap)
    for i in range(1, kept):  # back to index order
        j, item = i, out[i]
        while j > 0 and out[j - 1] > item:
            out[j] = out[j - 1]
            j -= 1
        out[j] = item
    return kept


@njit(cache=True)
def _feature_product(s_lw, s_m, s_c, s_n, cls, v, f, t_lw, log_floor, pidx, cap, tie_scale, q_base, q_maha, q_n,
                     q_inv, q_d, q_inv_d, o, grid, largest, cand, keys, code, code_g, chosen, x_lw, x_m, x_c, x_n):
    """Eq. 5 for feature f and class cls, truncated: the cap heaviest of the floor part and of every product
    copy of the mixture s_*[cls] (pairs set up in rows o + … of q_* by `_pair_setups`) into x_*[cls] (s_* may
    be x_*).

    Candidates in the reference's order: floor part k (code −1 − k), then copy g of pair q = k·L + l
    (code q); cand, keys, code, code_g hold them, chosen (cap,) the selection."""
    n_l, n_p, dim = t_lw.shape[3], pidx.shape[0], s_m.shape[2]
    n = s_n[cls]
    j = 0
    if np.isfinite(log_floor[f]):
        for k in range(n):
            cand[j] = s_lw[cls, k] + log_floor[f]
            code[j] = -1 - k
            j += 1
    for k in range(n):
        for lc in range(n_l):
            q = o + k * n_l + lc
            nq = q_n[q]
            if nq < 0:
                continue
            w = s_lw[cls, k] + t_lw[cls, v, f, lc]
            for g in range(grid.shape[0]):
                if largest[g] > nq:
                    if n_p == 1:
                        break
                    continue
                cand[j] = w + _copy_log_q(q_inv, q_inv_d, q, pidx, grid, g, q_base[q], q_maha[q])
                code[j], code_g[j] = q - o, g
                j += 1
    for i in range(j):
        keys[i] = _tie_key(cand[i], tie_scale)
    kept = _select(keys, j, cap, chosen)
    y_lw, y_m, y_c = np.empty(kept), np.empty((kept, dim)), np.empty((kept, dim, dim))
    dd, gain = np.empty(dim), np.empty((1, dim, dim))
    for i in range(kept):
        e = code[chosen[i]]
        y_lw[i] = cand[chosen[i]]
        if e < 0:
            for a in range(dim):
                y_m[i, a] = s_m[cls, -1 - e, a]
                for b in range(dim):
                    y_c[i, a, b] = s_c[cls, -1 - e, a, b]
            continue
        q, g = o + e, code_g[chosen[i]]
        k = e // n_l
        for a in range(dim):
            dd[a] = q_d[q, a]
        for a in range(n_p):
            dd[pidx[a]] = dd[pidx[a]] + TWO_PI * grid[g, a]
        _gain_cov(s_c, cls, k, q_inv, q, gain, 0, y_c, i)  # `_posterior` without views
        for a in range(dim):
            u = gain[0, a, 0] * dd[0]
            for b in range(1, dim):
                u = u + gain[0, a, b] * dd[b]
            y_m[i, a] = s_m[cls, k, a] + u
        for p in pidx:
            y_m[i, p] = _wrap_point(y_m[i, p])
    for i in range(kept):
        x_lw[cls, i] = y_lw[i]
        for a in range(dim):
            x_m[cls, i, a] = y_m[i, a]
            for b in range(dim):
                x_c[cls, i, a, b] = y_c[i, a, b]
    x_n[cls] = kept


@njit(cache=True)
def _estimated_entropy(lw, m, c, counts, t_lw, t_m, t_c, log_floor, v, detected, pidx, cap, consts, first, grid,
                       largest, x_lw, x_m, x_c, x_n):
    """Eq. 5 then the mixed-state merged upper bound of candidate v (t_* are the table's arrays, detected
    (F,) its estimated observation). first = the pair arrays of `_pair_setups` on the belief for every
    feature from v (rows (f·C + c)·Q + …, Q = K·L): the first detected feature's product reuses them; x_* is work space
    (C, max(cap, K), …) for the estimated posterior."""
    n_c, k_max, dim, n_p = lw.shape[0], lw.shape[1], m.shape[2], pidx.shape[0]
    n_f, n_l = t_lw.shape[2], t_lw.shape[3]
    p_base, p_maha, p_n, p_inv, p_d, p_inv_d = first
    p_q = k_max * n_l
    width = x_lw.shape[1]
    grid_n = largest[grid.shape[0] - 1]
    size = max(width, k_max) * (1 + n_l * grid.shape[0])
    cand, keys = np.empty(size), np.empty(size)
    code, code_g = np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64)
    chosen = np.empty(cap, dtype=np.int64)
    n_q = width * n_l
    q_base, q_maha, q_n = np.empty(n_q), np.empty(n_q), np.empty(n_q, dtype=np.int64)
    q_inv, q_d, q_inv_d = np.empty((n_q, dim, dim)), np.empty((n_q, dim)), np.empty((n_q, dim))
    multiplied = False
    for f in range(n_f):
        if not detected[f]:
            continue
        for cls in range(n_c):
            if not multiplied:  # the state is still the belief: its pairs are set up
                _feature_product(lw, m, c, counts, cls, v, f, t_lw, log_floor, pidx, cap, consts[0], p_base, p_maha,
                                 p_n, p_inv, p_d, p_inv_d, (f * n_c + cls) * p_q, grid, largest, cand, keys, code,
                                 code_g, chosen, x_lw, x_m, x_c, x_n)
                continue
            n_max = _pair_setups(x_m, x_c, cls, x_n[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], q_base, q_maha, q_n,
                                 q_inv, q_d, q_inv_d, 0, x_lw, False)[0]
            if n_max > grid_n:
                grid_n = n_max
                grid, largest = shift_grid(n_p, grid_n)
                size = width * (1 + n_l * grid.shape[0])
                cand, keys = np.empty(size), np.empty(size)
                code, code_g = np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64)
            _feature_product(x_lw, x_m, x_c, x_n, cls, v, f, t_lw, log_floor, pidx, cap, consts[0], q_base, q_maha,
                             q_n, q_inv, q_d, q_inv_d, 0, grid, largest, cand, keys, code, code_g, chosen, x_lw, x_m,
                             x_c, x_n)
        multiplied = True
    totals, h = np.empty(n_c), np.empty(n_c)
    mean, cov, inv = np.empty(dim), np.empty((dim, dim)), np.empty((dim, dim))
    for cls in range(n_c):
        if multiplied:
            totals[cls] = _moments(x_lw[cls], x_m[cls], x_c[cls], x_n[cls], pidx, mean, cov)
        else:
            totals[cls] = _moments(lw[cls], m[cls], c[cls], counts[cls], pidx, mean, cov)
        h[cls] = 0.5 * (dim * _LOG_2PI_E + _inv_logdet(cov, inv))
    log_total = _lse(totals, n_c)
    class_term, mixed = 0.0, 0.0
    for cls in range(n_c):
        p = np.exp(totals[cls] - log_total)
        if p > 0:
            class_term += p * np.log(p)
        mixed += p * h[cls]
    return -class_term + mixed


@njit(cache=True)
def planner_scores(lw, m, c, counts, t_lw, t_m, t_c, floor, log_floor, pidx, cap, consts):
    """`EntropyPlanner.scores` with the merged upper bound: (H(class) + Σ P(c)·h_c of each candidate's
    estimated posterior (V,), estimated observations (V, F) bool); floor (F,) and its log.

    Viewpoint by viewpoint: the pairs of the belief with every feature's likelihood are set up once, for
    the detection probabilities (as `detection_probabilities`) and the first detected feature's product."""
    n_c, k_max, dim, n_p = lw.shape[0], lw.shape[1], m.shape[2], pidx.shape[0]
    n_v, n_f, n_l = t_lw.shape[1], t_lw.shape[2], t_lw.shape[3]
    floor_scale = np.exp(_lse(lw.ravel(), lw.size))
    n_q = k_max * n_l
    rows = n_f * n_c * n_q  # the pairs of feature f, class c in rows (f·C + c)·Q + …
    p_base, p_maha, p_n = np.empty(rows), np.empty(rows), np.empty(rows, dtype=np.int64)
    p_inv, p_d, p_inv_d = np.empty((rows, dim, dim)), np.empty((rows, dim)), np.empty((rows, dim))
    first = (p_base, p_maha, p_n, p_inv, p_d, p_inv_d)
    grid_n = 2 if n_p == 1 else 1
    grid, largest = shift_grid(n_p, grid_n)
    width = max(cap, k_max)
    x_lw, x_m, x_c = np.empty((n_c, width)), np.empty((n_c, width, dim)), np.empty((n_c, width, dim, dim))
    x_n = np.empty(n_c, dtype=np.int64)
    detected = np.empty((n_v, n_f), dtype=np.bool_)
    scores = np.empty(n_v)
    for v in range(n_v):
        for f in range(n_f):
            gaussian = 0.0
            for cls in range(n_c):
                o = (f * n_c + cls) * n_q
                n_max, share = _pair_setups(m, c, cls, counts[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], p_base,
                                            p_maha, p_n, p_inv, p_d, p_inv_d, o, lw, True)
                if n_max > grid_n:
                    grid_n = n_max
                    grid, largest = shift_grid(n_p, grid_n)
                gaussian += share
            detected[v, f] = floor[f] * floor_scale + gaussian >= 0.5
        scores[v] = _estimated_entropy(lw, m, c, counts, t_lw, t_m, t_c, log_floor, v, detected[v], pidx, cap,
                                       consts, first, grid, largest, x_lw, x_m, x_c, x_n)
    return scores, detected


# ---- point estimate ---------------------------------------------------------------------------------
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


# ---- compilation ------------------------------------------------------------------------------------
def constants() -> np.ndarray:
    """The reference's tunable constants, passed to the kernels as an argument (a cached kernel would keep
    a module constant it was compiled with): [arrays.TIE_SCALE, arrays.WRAP_LOG, log arrays.NEGLIGIBLE_COPY]."""
    return np.array([arrays.TIE_SCALE, arrays.WRAP_LOG, np.log(arrays.NEGLIGIBLE_COPY)])


def _all_kernels() -> tuple:
    """These kernels and those of `kernels_expected`, `kernels_negative`, `kernels_information` (imported on
    first use: they import this module)."""
    from avp_cli import kernels_expected, kernels_information, kernels_negative

    return (gmm_update, planner_scores, detection_probabilities, merged_moments, mode, *kernels_expected.KERNELS,
            *kernels_negative.KERNELS, *kernels_information.KERNELS)


def __getattr__(name: str):
    if name == "KERNELS":  # every compiled kernel, `_all_kernels`
        return _all_kernels()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def tiny_problem() -> tuple:
    """A belief and a likelihood table with every argument type the kernels take, on tiny inputs (warm-ups):
    (lw, m, c, counts, t_lw, t_m, t_c, floor, pidx), one class of 2 components in D = 2 (the second periodic),
    2 viewpoints × 1 feature × 1 component."""
    dim, n_c, k, n_v, n_f, n_l = 2, 1, 2, 2, 1, 1
    c = np.zeros((n_c, k, dim, dim))
    c[...] = np.eye(dim)
    t_c = np.zeros((n_c, n_v, n_f, n_l, dim, dim))
    t_c[...] = np.eye(dim)
    return (np.log(np.full((n_c, k), 0.5)), np.zeros((n_c, k, dim)), c, np.full(n_c, k, dtype=np.int64),
            np.zeros((n_c, n_v, n_f, n_l)), np.zeros((n_c, n_v, n_f, n_l, dim)), t_c, np.full(n_f, 0.05),
            np.array([1], dtype=np.int64))


def warm_up() -> dict[str, int]:
    """Compile (or load from numba's cache) every kernel for the argument types the backend passes, on tiny
    inputs, also those of `kernels_expected`, `kernels_negative` and `kernels_information`; returns {kernel:
    cache hits} (0 when it was compiled here). Call before forking workers."""
    from avp_cli import kernels_expected, kernels_information, kernels_negative  # built on these helpers

    lw, m, c, counts, t_lw, t_m, t_c, floor, pidx = tiny_problem()
    n_c = len(counts)
    consts = constants()
    gmm_update(lw, m, c, counts, np.zeros(n_c), t_lw, t_m, t_c, np.log(floor), 0, np.zeros(1, dtype=np.int64),
               pidx, 4, np.log(1e-4), 0.25, consts)
    planner_scores(lw, m, c, counts, t_lw, t_m, t_c, floor, np.log(floor), pidx, 4, consts)
    detection_probabilities(lw, m, c, counts, t_lw, t_m, t_c, floor, pidx, consts)
    merged_moments(lw, m, c, counts, pidx)
    mode(lw[0].copy(), m[0].copy(), c[0].copy(), pidx, 100, 1e-9, 8, consts)
    for module in (kernels_expected, kernels_negative, kernels_information):
        module.warm_up()
    return {kernel.__name__: sum(kernel.stats.cache_hits.values()) for kernel in _all_kernels()}
