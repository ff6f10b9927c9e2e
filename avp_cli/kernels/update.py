"""The filter step: `gmm_update` is `Belief.update` + `GaussianMixture.reduced` for each detected feature
(eq. 1–9, as `GmmEstimator.update` on numpy).

Per feature: every belief × likelihood pair with its 2π-copies (`pairs._pair_setups`), the products' joint
normalisation (`_normalize_products`), per class the prune to the components above `log_prune` of the class
total in tie-robust order (`_kept_in_order`), the posteriors of only the kept components (`_component`) and
the gated merge of close components with the cap (`_merge`, `Belief.reduced`), then the reduced classes'
joint normalisation (`_normalize_classes`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.matrices import _gain_cov, _inv_logdet
from avp_cli.kernels.pairs import _copy_component, _copy_logs, _pair_arrays, _pair_setups, shift_grid
from avp_cli.kernels.scalars import _descending, _log_sum, _lse, _psum, _tie_key, _wrap_angle, _wrap_point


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


@njit(cache=True, inline="always")
def _normalize_products(p_lw, p_n, totals, max_components):
    """Normalize the products of all classes jointly before their reduction: `totals` (C,) holds their log
    masses on entry and the normalized log class totals on return, the log-weights p_lw (C, K) are shifted in
    place. Returns the reduction's width: max_components, or a class's count where its total underflows."""
    n_c = p_n.shape[0]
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
    return width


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
def _component(i, cls, code, code_g, m, c, n_l, pairs, o, pidx, grid, done, posteriors, out_m, out_c, r):
    """Mean and covariance of product component i of class cls into out_m[r] (D,), out_c[r] (D, D): the
    belief's component k (code −1 − k, the floor part) or copy code_g of pair q = k·L + l (code q, eq. 8;
    set up in row o + q of `pairs`; the pair's gain, unwrapped mean and covariance computed once, in
    posteriors = (gain, mean, cov)[q], done[q] set)."""
    dim, n_p = m.shape[2], pidx.shape[0]
    q_inv, q_d = pairs[3], pairs[4]
    g_gain, g_mean, g_cov = posteriors
    e = code[cls, i]
    if e < 0:
        _copy_component(m, c, cls, -1 - e, out_m, out_c, r)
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
def _update_feature(lw, m, c, counts, t_lw, t_m, t_c, log_floor, v, f, pidx, max_components, log_prune, md2, consts):
    """Feature f's `Belief.update` from viewpoint v, then `Belief.reduced`; t_* are the table arrays
    (C, V, F, L, …), log_floor the log of the feature's false-positive floor (−inf: no floor term).

    The product's weights come first (floor part, then every pair's copies, `_copy_logs`; the copies below
    NEGLIGIBLE_COPY of the heaviest dropped), then the reduction's prune and order; only the components
    that survive the prune get their means and covariances (`_component`)."""
    n_c, k_max, dim, n_p = lw.shape[0], lw.shape[1], m.shape[2], pidx.shape[0]
    n_l = t_lw.shape[3]
    n_q = k_max * n_l
    pairs = _pair_arrays(n_c * n_q, dim)  # class c's pairs in rows c·Q + …
    n_max = 0
    for cls in range(n_c):
        copies = _pair_setups(
            m, c, cls, counts[cls], t_lw, t_m, t_c, v, f, pidx, consts[1], pairs, cls * n_q, lw, False
        )
        n_max = max(n_max, copies[0])
    grid, largest = shift_grid(n_p, n_max)
    size = k_max * (1 + n_l * grid.shape[0])
    p_lw = np.empty((n_c, size))
    code, code_g = np.empty((n_c, size), dtype=np.int64), np.empty((n_c, size), dtype=np.int64)
    p_n = np.empty(n_c, dtype=np.int64)
    totals = np.empty(n_c)
    for cls in range(n_c):
        o, row_lw, row_code, row_g = cls * n_q, p_lw[cls], code[cls], code_g[cls]
        j = _copy_logs(
            lw, cls, counts[cls], log_floor, t_lw, v, f, pidx, grid, largest, pairs, o, row_lw, row_code, row_g
        )
        start = counts[cls] if np.isfinite(log_floor) else 0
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
    width = _normalize_products(p_lw, p_n, totals, max_components)
    o_lw, o_m, o_c = _padded(n_c, width, dim)
    o_n = np.empty(n_c, dtype=np.int64)
    done = np.empty(n_q, dtype=np.bool_)
    posteriors = (np.empty((n_q, dim, dim)), np.empty((n_q, dim)), np.empty((n_q, dim, dim)))
    idx = np.empty(size, dtype=np.int64)
    for cls in range(n_c):
        for q in range(n_q):
            done[q] = False
        n, total = p_n[cls], totals[cls]
        o = cls * n_q
        if not np.isfinite(total):  # `GaussianMixture.reduced` returns such a mixture as it is
            c_m, c_c = o_m[cls], o_c[cls]
            for i in range(n):
                o_lw[cls, i] = p_lw[cls, i]
                _component(i, cls, code, code_g, m, c, n_l, pairs, o, pidx, grid, done, posteriors, c_m, c_c, i)
            o_n[cls] = n
            continue
        kept = _kept_in_order(p_lw[cls], n, total, log_prune, consts[0], idx)
        k = kept.shape[0]
        s_lw, s_m, s_c = np.empty(k), np.empty((k, dim)), np.empty((k, dim, dim))
        for i in range(k):
            s_lw[i] = p_lw[cls, kept[i]]
            _component(kept[i], cls, code, code_g, m, c, n_l, pairs, o, pidx, grid, done, posteriors, s_m, s_c, i)
        o_n[cls] = _rescaled_merge(
            s_lw, s_m, s_c, k, total, max_components, md2, pidx, o_lw[cls], o_m[cls], o_c[cls], consts[0]
        )
    _normalize_classes(o_lw, o_n, totals)
    return o_lw, o_m, o_c, o_n, totals


@njit(cache=True, inline="always")
def _padded(n_c, width, dim):
    """The reduced belief's arrays (C, width, …) before it is written: log-weights −inf, means 0,
    covariances the identity."""
    o_lw = np.full((n_c, width), -np.inf)
    o_m = np.zeros((n_c, width, dim))
    o_c = np.zeros((n_c, width, dim, dim))
    for cls in range(n_c):
        for i in range(width):
            for a in range(dim):
                o_c[cls, i, a, a] = 1.0
    return o_lw, o_m, o_c


@njit(cache=True, inline="always")
def _rescaled_merge(s_lw, s_m, s_c, k, total, max_components, md2, pidx, o_lw, o_m, o_c, tie_scale):
    """`_merge` of the k pruned components s_* after rescaling their log-weights to the class total `total`
    (`GaussianMixture.reduced`); returns the number of groups."""
    adjust = total - _lse(s_lw, k)
    for i in range(k):
        s_lw[i] = s_lw[i] + adjust
    return _merge(s_lw, s_m, s_c, k, max_components, md2, pidx, o_lw, o_m, o_c, tie_scale)


@njit(cache=True)
def gmm_update(
    lw,
    m,
    c,
    counts,
    totals,
    t_lw,
    t_m,
    t_c,
    log_floor,
    viewpoint,
    features,
    pidx,
    max_components,
    log_prune,
    merge_distance2,
    consts,
):
    """`GmmEstimator.update`: multiply in each detected feature's likelihood (features (N,) int, in
    order) and reduce after each → the new belief (log-weights, means, covariances, counts, log class
    totals (C,)). t_* are the table arrays (C, V, F, L, …), log_floor (F,) the log floors; totals are
    the input's log class totals; log_prune = log(prune_below); merge_distance2 = merge_distance²;
    consts = `constants()`."""
    for f in features:
        lw, m, c, counts, totals = _update_feature(
            lw,
            m,
            c,
            counts,
            t_lw,
            t_m,
            t_c,
            log_floor[f],
            viewpoint,
            f,
            pidx,
            max_components,
            log_prune,
            merge_distance2,
            consts,
        )
    return lw, m, c, counts, totals


key_cache_on_sources(globals(), __file__)
