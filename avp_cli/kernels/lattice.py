"""The expected-entropy criterion's lattice products: G_T = G_{T∖f} × g_f, each truncated to `cap`.

`_gaussian_product` (the general path) and `_pose_product` (D = 3, at most one periodic dim, as scalars, each
pair set up where it is used: the same operations in the same order as the general path, so the same bits)
multiply a mixture by one feature's likelihood with the 2π-copies each pair needs (`pairs._copy_logs`), leave
out the copies below e^−`_SKIP` of the heaviest before them (`_skip_light`), select the `cap` heaviest by a
linear-time partition (`_top`: the same tie-robust choice as `planner._select`, on the copies within
e^`_SELECT_WINDOW` of the heaviest first), and rescale the kept ones to the whole product's mass (`_rescale`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import LOG_2PI, TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.matrices import _gain_cov, _gain_cov3
from avp_cli.kernels.pairs import _copy_logs, _pose_pair
from avp_cli.kernels.scalars import _copies_per_side, _copy_log1, _copy_shift, _tie_key, _wrap_point

_SKIP = 60.0  # a product's copies below e^−_SKIP of its heaviest are left out
_SELECT_WINDOW = 16.0  # a product's selection partitions the copies within e^16 of its heaviest first


@njit(cache=True)
def _top(keys, n, cap, out, spare, low):
    """`planner._select` (the indices, ascending, of the cap largest keys[:n], ties to the lower index; returns
    how many) in linear time: the cap-th largest key by a quickselect on spare (work space), then one pass.
    The quickselect runs on the keys above low when at least cap are (the cap-th largest is among them)."""
    if n <= cap:
        for i in range(n):
            out[i] = i
        return n
    m = 0
    for i in range(n):
        if keys[i] > low:
            spare[m] = keys[i]
            m += 1
    if m < cap:
        for i in range(n):
            spare[i] = keys[i]
        m = n
    lo, hi, target = 0, m - 1, cap - 1  # spare[target] once spare[lo..hi] is partitioned decreasingly
    while lo < hi:
        a, b, c = spare[lo], spare[(lo + hi) // 2], spare[hi]
        pivot = max(min(a, b), min(max(a, b), c))  # the median of three
        i, j = lo, hi
        while i <= j:
            while spare[i] > pivot:
                i += 1
            while spare[j] < pivot:
                j -= 1
            if i <= j:
                spare[i], spare[j] = spare[j], spare[i]
                i += 1
                j -= 1
        if target <= j:
            hi = j
        elif target >= i:
            lo = i
        else:
            break
    threshold = spare[target]
    ties = cap
    for i in range(n):
        if keys[i] > threshold:
            ties -= 1
    kept = 0
    for i in range(n):
        if keys[i] > threshold or (keys[i] == threshold and ties > 0):
            if not keys[i] > threshold:
                ties -= 1
            out[kept] = i
            kept += 1
    return kept


@njit(cache=True, inline="always")
def _push_copies(n, w, base, maha, xp, lam, row, tie_scale, cand, keys, code, code_g, j, top):
    """Append the copies g = 0 … 2n of one pair with one periodic dim (`_copy_log1`, the grid's order) that lie
    within e^−`_SKIP` of the heaviest so far to cand, keys (tie keys), code (= row) and code_g (= g) from slot
    j; returns (j, top) after them."""
    for g in range(2 * n + 1):
        x = _copy_log1(w, base, maha, xp, lam, _copy_shift(g))
        if x > top - _SKIP:
            cand[j], keys[j], code[j], code_g[j] = x, _tie_key(x, tie_scale), row, g
            top = max(top, x)
            j += 1
    return j, top


@njit(cache=True)
def _gaussian_product(s, cls, v, f, t_lw, pidx, cap, tie_scale, pairs, o, grid, largest, work, dd, gain, x):
    """`expected_entropy.times_gaussian_part` for class cls: the mixture s = (lw, m, c, n)[cls] × the scaled
    mixture g_f of P(f | q, cls, v) (no floor part; pairs set up in rows o + … of `pairs` by `_pair_setups`), the
    cap heaviest product copies (tie-robust, as `_feature_product`) rescaled to the whole product's mass, into
    x = (lw, m, c, n)[cls] (x must not be s). work = (cand, keys, code, code_g, chosen, spare) (`_candidates`), dd
    (D,), gain (1, D, D) are work space.

    A copy below e⁻⁶⁰ of the heaviest one before it is left out: whether the reference keeps it or not, its
    share of the product's mass and moments is below 10⁻²³ (far below rounding)."""
    s_lw, s_m, s_c, s_n = s
    x_lw, x_m, x_c, x_n = x
    cand, keys, code, code_g, chosen, spare = work
    q_d, q_inv = pairs[4], pairs[3]
    n_l, n_p, dim = t_lw.shape[3], pidx.shape[0], s_m.shape[2]
    j = _copy_logs(s_lw, cls, s_n[cls], -np.inf, t_lw, v, f, pidx, grid, largest, pairs, o, cand, code, code_g)
    j, top = _skip_light(cand, keys, code, code_g, j, tie_scale)
    kept = _top(keys, j, cap, chosen, spare, _tie_key(top - _SELECT_WINDOW, tie_scale))
    gap = _rescale(cand, j, chosen, kept, top, spare)  # the kept components carry the whole product's mass
    xc = x_c[cls]
    for i in range(kept):
        e = code[chosen[i]]
        q, g = o + e, code_g[chosen[i]]
        k = e // n_l
        x_lw[cls, i] = cand[chosen[i]] + gap
        for a in range(dim):
            dd[a] = q_d[q, a]
        for a in range(n_p):
            dd[pidx[a]] = dd[pidx[a]] + TWO_PI * grid[g, a]
        _gain_cov(s_c, cls, k, q_inv, q, gain, 0, xc, i)
        for a in range(dim):
            u = gain[0, a, 0] * dd[0]
            for b in range(1, dim):
                u = u + gain[0, a, b] * dd[b]
            x_m[cls, i, a] = s_m[cls, k, a] + u
        for p in pidx:
            x_m[cls, i, p] = _wrap_point(x_m[cls, i, p])
    x_n[cls] = kept


@njit(cache=True, inline="always")
def _skip_light(cand, keys, code, code_g, j, tie_scale):
    """Keep, in order, the candidates cand[:j] (with code, code_g) that lie within e^−`_SKIP` of the heaviest
    before them, their tie keys into keys; returns (how many, the heaviest)."""
    top = -np.inf
    kept = 0
    for i in range(j):
        x = cand[i]
        if x > top - _SKIP:
            cand[kept], keys[kept], code[kept], code_g[kept] = x, _tie_key(x, tie_scale), code[i], code_g[i]
            top = max(top, x)
            kept += 1
    return kept, top


@njit(cache=True)
def _pose_product(s, cls, v, f, t_lw, t_m, t_c, p, cap, tie_scale, wrap_log, work, x):
    """`_gaussian_product` for the pose (D = 3, periodic dim p, −1 for none) with each pair set up where it is
    used: its log-overlap terms for the copies' weights, its inverse again only for the cap kept copies. The
    same operations as `pairs._pair_setups`' and `matrices._gain_cov`'s scalar code and `_gaussian_product`,
    in the same order (the same bits), without storing the pairs (code = k·L + l). Returns −1, or, when the
    work space cannot hold the copies, a pair's copies per side (x not written)."""
    s_lw, s_m, s_c, s_n = s
    x_lw, x_m, x_c, x_n = x
    cand, keys, code, code_g, chosen, spare = work
    n_l = t_lw.shape[3]
    n = s_n[cls]
    base0 = 3 * LOG_2PI
    j = 0
    top = -np.inf
    for k in range(n):
        for lc in range(n_l):
            if not np.isfinite(t_lw[cls, v, f, lc]):
                continue
            i00, i01, i02, i11, i12, i22, det, d0, d1, d2 = _pose_pair(s_c, s_m, cls, k, t_c, t_m, v, f, lc, p)
            x0 = i00 * d0 + i01 * d1 + i02 * d2
            x1 = i01 * d0 + i11 * d1 + i12 * d2
            x2 = i02 * d0 + i12 * d1 + i22 * d2
            base = -0.5 * (base0 + np.log(det))
            maha = d0 * x0 + d1 * x1 + d2 * x2
            w = s_lw[cls, k] + t_lw[cls, v, f, lc]
            if p < 0:
                y = w + (base - 0.5 * (maha + 0.0 + 0.0))
                if j == cand.shape[0]:
                    return 0
                if y > top - _SKIP:
                    cand[j], keys[j], code[j], code_g[j] = y, _tie_key(y, tie_scale), k * n_l + lc, 0
                    top = max(top, y)
                    j += 1
                continue
            lam = i00 if p == 0 else (i11 if p == 1 else i22)
            xp = x0 if p == 0 else (x1 if p == 1 else x2)
            copies = _copies_per_side(np.sqrt(xp * xp), lam, wrap_log)
            if j + 2 * copies + 1 > cand.shape[0]:  # no room: the caller grows the work space and calls again
                return copies
            j, top = _push_copies(
                copies, w, base, maha, xp, lam, k * n_l + lc, tie_scale, cand, keys, code, code_g, j, top
            )
    kept = _top(keys, j, cap, chosen, spare, _tie_key(top - _SELECT_WINDOW, tie_scale))
    gap = _rescale(cand, j, chosen, kept, top, spare)
    for r in range(kept):
        e_ = code[chosen[r]]
        k, lc, g = e_ // n_l, e_ % n_l, code_g[chosen[r]]
        x_lw[cls, r] = cand[chosen[r]] + gap
        kk = _copy_shift(g)
        a1, b1, c1 = s_c[cls, k, 0, 0], s_c[cls, k, 0, 1], s_c[cls, k, 0, 2]
        e1, f1, i1 = s_c[cls, k, 1, 1], s_c[cls, k, 1, 2], s_c[cls, k, 2, 2]
        v00, v01, v02, v11, v12, v22, _, d0, d1, d2 = _pose_pair(s_c, s_m, cls, k, t_c, t_m, v, f, lc, p)
        if p == 0:
            d0 = d0 + TWO_PI * kk
        elif p == 1:
            d1 = d1 + TWO_PI * kk
        elif p == 2:
            d2 = d2 + TWO_PI * kk
        c10, c20, c21 = s_c[cls, k, 1, 0], s_c[cls, k, 2, 0], s_c[cls, k, 2, 1]
        g00, g01, g02, g10, g11, g12, g20, g21, g22, s00, s01, s02, s11, s12, s22 = _gain_cov3(  # inv symmetric
            a1, b1, c1, c10, e1, f1, c20, c21, i1, v00, v01, v02, v01, v11, v12, v02, v12, v22
        )
        x_c[cls, r, 0, 0], x_c[cls, r, 0, 1], x_c[cls, r, 0, 2] = s00, s01, s02
        x_c[cls, r, 1, 0], x_c[cls, r, 1, 1], x_c[cls, r, 1, 2] = s01, s11, s12
        x_c[cls, r, 2, 0], x_c[cls, r, 2, 1], x_c[cls, r, 2, 2] = s02, s12, s22
        x_m[cls, r, 0] = s_m[cls, k, 0] + (g00 * d0 + g01 * d1 + g02 * d2)
        x_m[cls, r, 1] = s_m[cls, k, 1] + (g10 * d0 + g11 * d1 + g12 * d2)
        x_m[cls, r, 2] = s_m[cls, k, 2] + (g20 * d0 + g21 * d1 + g22 * d2)
        if p >= 0:
            x_m[cls, r, p] = _wrap_point(x_m[cls, r, p])
    x_n[cls] = kept
    return -1


@njit(cache=True)
def _rescale(cand, j, chosen, kept, top, spare):
    """The log-factor that gives the kept candidates chosen[:kept] of cand[:j] (largest top) the mass of all:
    0 when all are kept or the mass is not finite (spare (j,) is work space)."""
    if kept == j or not np.isfinite(top):
        return 0.0
    total = 0.0
    for i in range(j):
        spare[i] = np.exp(cand[i] - top)
        total += spare[i]
    part = 0.0
    for i in range(kept):
        part += spare[chosen[i]]
    gap = np.log(total) - np.log(part)
    return gap if np.isfinite(gap) else 0.0


key_cache_on_sources(globals(), __file__)
