"""Belief × likelihood component pairs, the shared set-up of the update and of every planner score.

`_pair_setup` is the shift-independent part of `arrays.pair_evidence` for one pair ((c₁ + c₂)⁻¹, the aligned
difference, the log normaliser); `_copies` the 2π-copies its own width needs (`arrays.copies_per_side`);
`_copy_log` / `_copy_log_q` one copy's log evidence; `_pose_pair` the pose case (D = 3, at most one periodic
dim) as scalars; `_pair_setups` every pair of one feature at one viewpoint, into the flat arrays `_pair_arrays`
makes (a tuple `pairs` = (base, maha, n, inv, d, inv_d), addressed by row), with the class's evidence share of
eq. 2 on the way (`_evidence`); `_copy_logs` the log-weights of every copy of those pairs in the reference's
order (the candidates of every product); `shift_grid` the lattice of 2π shifts over the periodic dims in
`arrays`' order (0, −1, +1, −2, …).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import LOG_2PI, TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.matrices import _inv_logdet, _quad, _sym3_inverse
from avp_cli.kernels.scalars import _NEGLIGIBLE_TERM, _copies_per_side, _copy_log1, _copy_shift, _wrap_angle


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
    return _copies_per_side(np.sqrt(beta), lam, wrap_log)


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
    i00, i01, i02, i11, i12, i22, det = _sym3_inverse(a, b, cc, e, ff, ii)
    return i00, i01, i02, i11, i12, i22, det, d0, d1, d2


@njit(cache=True)
def _pair_arrays(rows, dim):
    """Room for `rows` pairs in D = dim: the tuple `pairs` = (base, maha, n (rows,), inv (rows, D, D), d,
    inv_d (rows, D)) that `_pair_setups` fills."""
    return (
        np.empty(rows),
        np.empty(rows),
        np.empty(rows, dtype=np.int64),
        np.empty((rows, dim, dim)),
        np.empty((rows, dim)),
        np.empty((rows, dim)),
    )


@njit(cache=True, inline="always")
def _copy_component(m, c, cls, k, out_m, out_c, r):
    """Component k of class cls of m (C, K, D), c (C, K, D, D) into out_m[r], out_c[r] (a product's floor part)."""
    for a in range(m.shape[2]):
        out_m[r, a] = m[cls, k, a]
        for b in range(m.shape[2]):
            out_c[r, a, b] = c[cls, k, a, b]


@njit(cache=True)
def _candidates(size, chosen):
    """Work space of a product's candidates: the tuple `work` = (cand, keys (size,), code, code_g (size,) int,
    chosen (the selection, kept as given), spare (size,))."""
    return (
        np.empty(size),
        np.empty(size),
        np.empty(size, dtype=np.int64),
        np.empty(size, dtype=np.int64),
        chosen,
        np.empty(size),
    )


@njit(cache=True)
def _copy_logs(lw, cls, n, log_floor, t_lw, v, f, pidx, grid, largest, pairs, o, out, code, code_g):
    """The log-weights of a product's components in the reference's order into out, returns how many: with
    a finite log_floor first the floor part w_k + log_floor of component k < n of class cls (weights lw; code
    −1 − k), then w_k + w_l + log N of every copy of the pairs set up in rows o + … of `pairs` (likelihood
    component l of the table's (cls, v, f); k, l, then the grid's order; code = k·L + l, code_g = the copy's
    grid row)."""
    q_base, q_maha, q_n, q_inv, _, q_inv_d = pairs
    n_l, n_p = t_lw.shape[3], pidx.shape[0]
    j = 0
    if np.isfinite(log_floor):
        for k in range(n):
            out[j] = lw[cls, k] + log_floor
            code[j] = -1 - k
            j += 1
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
                out[j] = w + _copy_log_q(q_inv, q_inv_d, q, pidx, grid, g, q_base[q], q_maha[q])
                code[j], code_g[j] = q - o, g
                j += 1
    return j


@njit(cache=True, inline="always")
def _room(copies, grid_n, grid, largest, n_p, n_pairs, width, work):
    """The shift grid and the products' work space (`_candidates`) for pairs that need `copies` 2π-copies per
    side: grown when `copies` exceeds the grid's `grid_n` (room for `width` + `n_pairs` × the grid's shifts),
    else as given. Returns (grid_n, grid, largest, work)."""
    if copies > grid_n:
        grid_n = copies
        grid, largest = shift_grid(n_p, grid_n)
        size = width + n_pairs * grid.shape[0]
        if size > work[0].shape[0]:
            work = _candidates(size, work[4])
    return grid_n, grid, largest, work


@njit(cache=True)
def _evidence(lw, cls, n, t_lw, v, f, pidx, grid, largest, pairs, o):
    """Class cls's share Σ_k Σ_l Σ_copies w_k·w_l·N of the Gaussian part of P(f detected from v), over the
    pairs `_pair_setups` set up in rows o + … of `pairs` (their copies in grid order, `_copy_logs`), as
    log Σ exp in one pass."""
    size = n * t_lw.shape[3] * grid.shape[0]
    x, code = np.empty(size), np.empty(size, dtype=np.int64)
    j = _copy_logs(lw, cls, n, -np.inf, t_lw, v, f, pidx, grid, largest, pairs, o, x, code, code)  # codes unused
    top, total = -np.inf, 0.0  # log Σ exp = top + log(total)
    for i in range(j):
        total, top = _accumulate(total, top, x[i])
    return np.exp(top + np.log(total)) if total > 0.0 else 0.0


@njit(cache=True, inline="always")
def _accumulate(total, top, x):
    """One term x of a one-pass log Σ exp = top + log(total): returns (total, top) after it (terms below e⁻⁸⁰
    of the largest so far are skipped: no exp needed)."""
    if x > top:
        return total * np.exp(top - x) + 1.0, x
    if x > top - _NEGLIGIBLE_TERM:
        return total + np.exp(x - top), top
    return total, top


@njit(cache=True)
def _pair_setups(m, c, cls, n, t_lw, t_m, t_c, v, f, pidx, wrap_log, pairs, o, lw, evidence):
    """`_pair_setup` of every pair (component k < n of class cls of m (C, K, D), c (C, K, D, D); likelihood
    component l of the table's (cls, v, f)) into row o + q, q = k·L + l, of `pairs` = (q_base, q_maha, q_n (Q,),
    q_inv (Q, D, D), q_d, q_inv_d (Q, D)); q_n = −1 where l is padding. Returns (the largest copies per side, with
    `evidence` the class's share of P(f detected from v) as `_evidence` of these pairs with weights lw, else 0).

    D = 3 with at most one periodic dim (the pose x, y, θ) runs as straight scalar code, the same
    operations in the same order as the general path (so the same bits), without its loops and views."""
    dim, n_l, n_p = m.shape[2], t_lw.shape[3], pidx.shape[0]
    q_base, q_maha, q_n, q_inv, q_d, q_inv_d = pairs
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
                    copies = _copies_per_side(np.sqrt(xp * xp), lam, wrap_log)
                q_n[q] = copies
                n_max = max(n_max, copies)
                if evidence:  # `_evidence`'s terms of this pair, copies in the grid's order 0, −1, +1, −2, …
                    w = lw[cls, k] + t_lw[cls, v, f, lc]
                    for g in range(2 * copies + 1):
                        total, top = _accumulate(total, top, _copy_log1(w, base, maha, xp, lam, _copy_shift(g)))
        if not evidence:
            return n_max, 0.0
        return n_max, (np.exp(top + np.log(total)) if total > 0.0 else 0.0)
    work = np.empty((dim, dim))
    for k in range(n):
        for lc in range(n_l):
            q = o + k * n_l + lc
            q_n[q] = -1
            if np.isfinite(t_lw[cls, v, f, lc]):
                q_base[q], q_maha[q], q_n[q] = _pair_setup(
                    m[cls, k],
                    c[cls, k],
                    t_m[cls, v, f, lc],
                    t_c[cls, v, f, lc],
                    pidx,
                    q_inv[q],
                    q_d[q],
                    q_inv_d[q],
                    work,
                    wrap_log,
                )
                n_max = max(n_max, q_n[q])
    if not evidence:
        return n_max, 0.0
    grid, largest = shift_grid(n_p, n_max)
    return n_max, _evidence(lw, cls, n, t_lw, v, f, pidx, grid, largest, pairs, o)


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


key_cache_on_sources(globals(), __file__)
