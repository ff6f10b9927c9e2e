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
from avp_cli.kernels.pairs import (
    _candidates,
    _copy_component,
    _copy_logs,
    _pair_arrays,
    _pair_setups,
    _room,
    shift_grid,
)
from avp_cli.kernels.scalars import _LOG_2PI_E, _lse, _tie_key, _wrap_point


@njit(cache=True)
def detection_probabilities(lw, m, c, counts, t_lw, t_m, t_c, floor, pidx, consts):
    """`gmm_entropy.predicted_detection_probability`: P(f detected from v) (V, F) of a normalized belief."""
    n_c, dim = lw.shape[0], m.shape[2]
    n_v, n_f, n_l = t_lw.shape[1], t_lw.shape[2], t_lw.shape[3]
    floor_scale = np.exp(_lse(lw.ravel(), lw.size))
    prob = np.empty((n_v, n_f))
    pairs = _pair_arrays(lw.shape[1] * n_l, dim)
    for v in range(n_v):
        for f in range(n_f):
            gaussian = 0.0
            for cls in range(n_c):
                gaussian += _pair_setups(
                    m, c, cls, counts[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], pairs, 0, lw, True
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
def _feature_product(s, cls, v, f, t_lw, log_floor, pidx, cap, tie_scale, pairs, o, grid, largest, work, x):
    """Eq. 5 for feature f and class cls, truncated: the cap heaviest of the floor part and of every product
    copy of the mixture s = (lw, m, c, n)[cls] (pairs set up in rows o + … of `pairs` by `_pair_setups`) into
    x = (lw, m, c, n)[cls] (s may be x).

    Candidates in the reference's order (`_copy_logs`): floor part k (code −1 − k), then copy g of pair
    q = k·L + l (code q); work = (cand, keys, code, code_g, chosen, _) (`_candidates`) holds them and the
    selection."""
    s_lw, s_m, s_c, s_n = s
    x_lw, x_m, x_c, x_n = x
    cand, keys, code, code_g, chosen, _ = work
    q_inv, q_d = pairs[3], pairs[4]
    n_l, n_p, dim = t_lw.shape[3], pidx.shape[0], s_m.shape[2]
    j = _copy_logs(s_lw, cls, s_n[cls], log_floor[f], t_lw, v, f, pidx, grid, largest, pairs, o, cand, code, code_g)
    for i in range(j):
        keys[i] = _tie_key(cand[i], tie_scale)
    kept = _select(keys, j, cap, chosen)
    y_lw, y_m, y_c = np.empty(kept), np.empty((kept, dim)), np.empty((kept, dim, dim))
    dd, gain = np.empty(dim), np.empty((1, dim, dim))
    for i in range(kept):
        e = code[chosen[i]]
        y_lw[i] = cand[chosen[i]]
        if e < 0:
            _copy_component(s_m, s_c, cls, -1 - e, y_m, y_c, i)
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
def _estimated_entropy(belief, t_lw, t_m, t_c, log_floor, v, detected, pidx, cap, consts, first, grid, largest, x):
    """Eq. 5 then the mixed-state merged upper bound of candidate v of belief = (lw, m, c, counts) (t_* are the
    table's arrays, detected (F,) its estimated observation). first = the pairs of `_pair_setups` on the
    belief for every feature from v (rows (f·C + c)·Q + …, Q = K·L): the first detected feature's product
    reuses them; x = (lw, m, c, n) (C, max(cap, K), …) is work space for the estimated posterior."""
    lw, m, c, counts = belief
    x_lw, x_m, x_c, x_n = x
    n_c, k_max, dim, n_p = lw.shape[0], lw.shape[1], m.shape[2], pidx.shape[0]
    n_f, n_l = t_lw.shape[2], t_lw.shape[3]
    p_q = k_max * n_l
    width = x_lw.shape[1]
    grid_n = largest[grid.shape[0] - 1]
    work = _candidates(max(width, k_max) * (1 + n_l * grid.shape[0]), np.empty(cap, dtype=np.int64))
    pairs = _pair_arrays(width * n_l, dim)
    multiplied = False
    for f in range(n_f):
        if not detected[f]:
            continue
        for cls in range(n_c):
            if not multiplied:  # the state is still the belief: its pairs are set up
                o = (f * n_c + cls) * p_q
                _feature_product(
                    belief, cls, v, f, t_lw, log_floor, pidx, cap, consts[0], first, o, grid, largest, work, x
                )
                continue
            n_max = _pair_setups(x_m, x_c, cls, x_n[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], pairs, 0, x_lw, False)[
                0
            ]
            grid_n, grid, largest, work = _room(n_max, grid_n, grid, largest, n_p, width * n_l, width, work)
            _feature_product(x, cls, v, f, t_lw, log_floor, pidx, cap, consts[0], pairs, 0, grid, largest, work, x)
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
    first = _pair_arrays(n_f * n_c * n_q, dim)  # the pairs of feature f, class c in rows (f·C + c)·Q + …
    grid_n = 2 if n_p == 1 else 1
    grid, largest = shift_grid(n_p, grid_n)
    width = max(cap, k_max)
    x = (
        np.empty((n_c, width)),
        np.empty((n_c, width, dim)),
        np.empty((n_c, width, dim, dim)),
        np.empty(n_c, dtype=np.int64),
    )
    belief = (lw, m, c, counts)
    detected = np.empty((n_v, n_f), dtype=np.bool_)
    scores = np.empty(n_v)
    for v in range(n_v):
        for f in range(n_f):
            gaussian = 0.0
            for cls in range(n_c):
                o = (f * n_c + cls) * n_q
                n_max, share = _pair_setups(
                    m, c, cls, counts[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], first, o, lw, True
                )
                if n_max > grid_n:
                    grid_n = n_max
                    grid, largest = shift_grid(n_p, grid_n)
                gaussian += share
            detected[v, f] = floor[f] * floor_scale + gaussian >= 0.5
        scores[v] = _estimated_entropy(
            belief, t_lw, t_m, t_c, log_floor, v, detected[v], pidx, cap, consts, first, grid, largest, x
        )
    return scores, detected


key_cache_on_sources(globals(), __file__)
