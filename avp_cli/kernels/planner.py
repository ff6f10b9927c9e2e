"""The paper's planner scores: `detection_probabilities` (P(f | a) of every viewpoint and feature, eq. 2) and
`planner_scores` (`planning.gmm_entropy`: the estimated observation Ô(a), its posterior truncated to the `cap`
heaviest components (`_select`, ties to the lower index), and H(class) + Σ_c P(c)·h_c with the merged upper
bound, eq. 5, 12).

Each belief × likelihood pair is set up once per viewpoint (`pairs._pair_setups`): the detection probabilities
and the first detected feature's product share it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.estimates import _moments
from avp_cli.kernels.matrices import _gain_cov, _inv_logdet
from avp_cli.kernels.pairs import _copy_log_q, _pair_setups, shift_grid
from avp_cli.kernels.scalars import _LOG_2PI_E, _lse, _tie_key, _wrap_point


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
                gaussian += _pair_setups(
                    m,
                    c,
                    cls,
                    counts[cls],
                    t_lw,
                    t_m,
                    t_c,
                    v,
                    f,
                    pidx,
                    consts[1],
                    q_base,
                    q_maha,
                    q_n,
                    q_inv,
                    q_d,
                    q_inv_d,
                    0,
                    lw,
                    True,
                )[1]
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
def _feature_product(
    s_lw,
    s_m,
    s_c,
    s_n,
    cls,
    v,
    f,
    t_lw,
    log_floor,
    pidx,
    cap,
    tie_scale,
    q_base,
    q_maha,
    q_n,
    q_inv,
    q_d,
    q_inv_d,
    o,
    grid,
    largest,
    cand,
    keys,
    code,
    code_g,
    chosen,
    x_lw,
    x_m,
    x_c,
    x_n,
):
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
def _estimated_entropy(
    lw,
    m,
    c,
    counts,
    t_lw,
    t_m,
    t_c,
    log_floor,
    v,
    detected,
    pidx,
    cap,
    consts,
    first,
    grid,
    largest,
    x_lw,
    x_m,
    x_c,
    x_n,
):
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
                _feature_product(
                    lw,
                    m,
                    c,
                    counts,
                    cls,
                    v,
                    f,
                    t_lw,
                    log_floor,
                    pidx,
                    cap,
                    consts[0],
                    p_base,
                    p_maha,
                    p_n,
                    p_inv,
                    p_d,
                    p_inv_d,
                    (f * n_c + cls) * p_q,
                    grid,
                    largest,
                    cand,
                    keys,
                    code,
                    code_g,
                    chosen,
                    x_lw,
                    x_m,
                    x_c,
                    x_n,
                )
                continue
            n_max = _pair_setups(
                x_m,
                x_c,
                cls,
                x_n[cls],
                t_lw,
                t_m,
                t_c,
                v,
                f,
                pidx,
                consts[1],
                q_base,
                q_maha,
                q_n,
                q_inv,
                q_d,
                q_inv_d,
                0,
                x_lw,
                False,
            )[0]
            if n_max > grid_n:
                grid_n = n_max
                grid, largest = shift_grid(n_p, grid_n)
                size = width * (1 + n_l * grid.shape[0])
                cand, keys = np.empty(size), np.empty(size)
                code, code_g = np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64)
            _feature_product(
                x_lw,
                x_m,
                x_c,
                x_n,
                cls,
                v,
                f,
                t_lw,
                log_floor,
                pidx,
                cap,
                consts[0],
                q_base,
                q_maha,
                q_n,
                q_inv,
                q_d,
                q_inv_d,
                0,
                grid,
                largest,
                cand,
                keys,
                code,
                code_g,
                chosen,
                x_lw,
                x_m,
                x_c,
                x_n,
            )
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
    """`GmmEntropyCriterion.estimated` (`planning.gmm_entropy`) with the merged upper bound: (H(class) +
    Σ P(c)·h_c of each candidate's estimated posterior (V,), estimated observations (V, F) bool); floor (F,)
    and its log.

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
                n_max, share = _pair_setups(
                    m,
                    c,
                    cls,
                    counts[cls],
                    t_lw,
                    t_m,
                    t_c,
                    v,
                    f,
                    pidx,
                    consts[1],
                    p_base,
                    p_maha,
                    p_n,
                    p_inv,
                    p_d,
                    p_inv_d,
                    o,
                    lw,
                    True,
                )
                if n_max > grid_n:
                    grid_n = n_max
                    grid, largest = shift_grid(n_p, grid_n)
                gaussian += share
            detected[v, f] = floor[f] * floor_scale + gaussian >= 0.5
        scores[v] = _estimated_entropy(
            lw,
            m,
            c,
            counts,
            t_lw,
            t_m,
            t_c,
            log_floor,
            v,
            detected[v],
            pidx,
            cap,
            consts,
            first,
            grid,
            largest,
            x_lw,
            x_m,
            x_c,
            x_n,
        )
    return scores, detected


key_cache_on_sources(globals(), __file__)
