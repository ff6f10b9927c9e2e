"""Compiled (numba) kernel of the non-detection update: every missed feature of one view, each reduced.

`gmm_non_detection` mirrors `GmmEstimator.update`'s negative-information loop on numpy, which stays the
reference: for each missed feature f, `negative.non_detection_update` (per-component moment matching of
N_k·(1 − P(f | q, a)), the module docstring of `avp_cli.filtering.negative` states the math) then `Belief.reduced`
(prune, tie-robust order, gated merge and cap, eq. 9) and the normalization of `Belief`. It is built from
the blocks of `avp_cli.kernels`: `_pair_setups` (each belief × likelihood pair with the 2π-copies its own width
needs), `_copy_log_q`, `_gain_cov` (gain Σ_k(Σ_k + S_l)⁻¹ and the product covariance, eq. 8), `_merge`
(the reduction's groups) and the sums in numpy's order, so both backends agree to rounding (≤ 1e-12) and
make the same discrete choices. Same rules as `avp_cli.kernels`: `@njit(cache=True)`, no fastmath, no
parallel, the tunable constants passed as arguments.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.matrices import _cholesky, _gain_cov, _symmetrize
from avp_cli.kernels.pairs import _copy_log_q, _pair_arrays, _pair_setups, shift_grid
from avp_cli.kernels.scalars import _lse, _wrap_point
from avp_cli.kernels.update import _kept_in_order, _normalize_classes, _normalize_products, _padded, _rescaled_merge


@njit(cache=True)
def _moment_match(m, c, cls, k, keep, t_lw, v, f, pidx, grid, largest, pairs, min_ratio, gain, pcov, mean, cov, low):
    """`negative.non_detection_moments` of component k of class cls (pairs set up in rows k·L + l of `pairs`): the
    moment-matched mean into mean (D,) and covariance into cov (D, D); returns log ρ_k (its log mass ratio).
    Its loop over the copies is `pairs._copy_logs`' without the component's weight, with the pair's gain set
    up per likelihood component."""
    dim, n_l, n_p = m.shape[2], t_lw.shape[3], pidx.shape[0]
    q_base, q_maha, q_n, q_inv, q_d, q_inv_d = pairs
    rho_sum = 0.0
    shift = np.zeros(dim)
    a_pcov, a_dd = np.zeros((dim, dim)), np.zeros((dim, dim))
    dd, delta = np.empty(dim), np.empty(dim)
    for lc in range(n_l):
        q = k * n_l + lc
        nq = q_n[q]
        if nq < 0:
            continue
        _gain_cov(c, cls, k, q_inv, q, gain, 0, pcov, 0)
        for g in range(grid.shape[0]):
            if largest[g] > nq:
                if n_p == 1:  # one periodic dim: the grid's copies come in increasing |k|
                    break
                continue
            alpha = np.exp(t_lw[cls, v, f, lc] + _copy_log_q(q_inv, q_inv_d, q, pidx, grid, g, q_base[q], q_maha[q]))
            for a in range(dim):
                dd[a] = q_d[q, a]
            for a in range(n_p):
                dd[pidx[a]] = dd[pidx[a]] + TWO_PI * grid[g, a]
            for a in range(dim):  # δ = gain (d + shift), `arrays.matvec`'s order
                u = gain[0, a, 0] * dd[0]
                for b in range(1, dim):
                    u = u + gain[0, a, b] * dd[b]
                delta[a] = u
            rho_sum += alpha
            for a in range(dim):
                shift[a] += alpha * delta[a]
                for b in range(dim):
                    a_pcov[a, b] += alpha * pcov[0, a, b]
                    a_dd[a, b] += alpha * delta[a] * delta[b]
    rho = keep - rho_sum
    ok = rho > min_ratio * keep
    safe = rho if ok else min_ratio * keep
    for a in range(dim):
        shift[a] = -shift[a] / safe
    for a in range(dim):
        for b in range(dim):
            cov[a, b] = (keep * c[cls, k, a, b] - a_pcov[a, b] - a_dd[a, b]) / safe - shift[a] * shift[b]
    _symmetrize(cov)
    if not (ok and _cholesky(cov, low)):  # indefinite after round-off, or a vanishing mass: keep the component's
        for a in range(dim):
            for b in range(dim):
                cov[a, b] = c[cls, k, a, b]
    for a in range(dim):
        mean[a] = m[cls, k, a] + shift[a] if ok else m[cls, k, a]
    for p in pidx:
        mean[p] = _wrap_point(mean[p])
    return np.log(safe)


@njit(cache=True)
def _reduce(p_lw, p_m, p_c, p_n, max_components, log_prune, md2, pidx, tie_scale):
    """`Belief(...).reduced(...)` of an unnormalized belief p_* (C, K, …) with p_n (C,) components: normalize,
    then per class `GaussianMixture.reduced` (prune with the heaviest kept, order by decreasing tie key,
    rescale, `_merge`), then normalize again → (log-weights, means, covariances, counts, log class totals)."""
    n_c, k_max, dim = p_lw.shape[0], p_lw.shape[1], p_m.shape[2]
    totals = np.empty(n_c)
    for cls in range(n_c):
        totals[cls] = _lse(p_lw[cls], p_n[cls])
    width = _normalize_products(p_lw, p_n, totals, max_components)
    o_lw, o_m, o_c = _padded(n_c, width, dim)
    o_n = np.empty(n_c, dtype=np.int64)
    idx = np.empty(k_max, dtype=np.int64)
    for cls in range(n_c):
        n, total = p_n[cls], totals[cls]
        if not np.isfinite(total):  # `GaussianMixture.reduced` returns such a mixture as it is
            for i in range(n):
                o_lw[cls, i] = p_lw[cls, i]
                for a in range(dim):
                    o_m[cls, i, a] = p_m[cls, i, a]
                    for b in range(dim):
                        o_c[cls, i, a, b] = p_c[cls, i, a, b]
            o_n[cls] = n
            continue
        kept = _kept_in_order(p_lw[cls], n, total, log_prune, tie_scale, idx)
        k = kept.shape[0]
        s_lw, s_m, s_c = np.empty(k), np.empty((k, dim)), np.empty((k, dim, dim))
        for i in range(k):
            src = kept[i]
            s_lw[i] = p_lw[cls, src]
            for a in range(dim):
                s_m[i, a] = p_m[cls, src, a]
                for b in range(dim):
                    s_c[i, a, b] = p_c[cls, src, a, b]
        o_n[cls] = _rescaled_merge(
            s_lw, s_m, s_c, k, total, max_components, md2, pidx, o_lw[cls], o_m[cls], o_c[cls], tie_scale
        )
    _normalize_classes(o_lw, o_n, totals)
    return o_lw, o_m, o_c, o_n, totals


@njit(cache=True)
def _non_detection_feature(lw, m, c, counts, t_lw, t_m, t_c, floor_f, v, f, pidx, consts, min_ratio):
    """The unnormalized belief × (1 − P(f | q, c, v)) of `negative.non_detection_update`, component by
    component (log-weights (C, K), means, covariances; the counts stay)."""
    n_c, k_max, dim, n_p = lw.shape[0], lw.shape[1], m.shape[2], pidx.shape[0]
    n_l = t_lw.shape[3]
    keep = 1.0 - floor_f
    n_q = k_max * n_l
    pairs = _pair_arrays(n_q, dim)
    p_lw = np.full((n_c, k_max), -np.inf)
    p_m, p_c = m.copy(), c.copy()
    gain, pcov = np.empty((1, dim, dim)), np.empty((1, dim, dim))
    low = np.empty((dim, dim))
    grid_n = 2 if n_p == 1 else 1
    grid, largest = shift_grid(n_p, grid_n)
    for cls in range(n_c):
        n = counts[cls]
        empty = True
        for lc in range(n_l):
            empty = empty and not np.isfinite(t_lw[cls, v, f, lc])
        if empty:  # P = floor everywhere: a constant factor
            scale = np.log(max(keep, min_ratio))
            for k in range(n):
                p_lw[cls, k] = lw[cls, k] + scale
            continue
        n_max = _pair_setups(m, c, cls, n, t_lw, t_m, t_c, v, f, pidx, consts[1], pairs, 0, lw, False)[0]
        if n_max > grid_n:
            grid_n = n_max
            grid, largest = shift_grid(n_p, grid_n)
        for k in range(n):
            mean, cov = p_m[cls, k], p_c[cls, k]
            log_rho = _moment_match(
                m, c, cls, k, keep, t_lw, v, f, pidx, grid, largest, pairs, min_ratio, gain, pcov, mean, cov, low
            )
            p_lw[cls, k] = lw[cls, k] + log_rho
    return p_lw, p_m, p_c


@njit(cache=True)
def gmm_non_detection(
    lw,
    m,
    c,
    counts,
    totals,
    t_lw,
    t_m,
    t_c,
    floor,
    viewpoint,
    features,
    pidx,
    max_components,
    log_prune,
    merge_distance2,
    consts,
    min_ratio,
):
    """`GmmEstimator.update`'s negative information: for each missed feature (features (N,) int, in order)
    the belief × (1 − P) (moment-matched, `negative.non_detection_update`), reduced and normalized → the new
    belief (log-weights, means, covariances, counts, log class totals (C,)). t_* are the table arrays
    (C, V, F, L, …), floor (F,) the false-positive floors; totals are the input's log class totals;
    log_prune = log(prune_below); merge_distance2 = merge_distance²; consts = `kernels.constants()`;
    min_ratio = `negative.MIN_MASS_RATIO`. Its arguments are `update.gmm_update`'s (the backend passes both the
    same belief, table and reduction; floors here, their logs there) and min_ratio."""
    for f in features:
        p_lw, p_m, p_c = _non_detection_feature(
            lw, m, c, counts, t_lw, t_m, t_c, floor[f], viewpoint, f, pidx, consts, min_ratio
        )
        lw, m, c, counts, totals = _reduce(
            p_lw, p_m, p_c, counts, max_components, log_prune, merge_distance2, pidx, consts[0]
        )
    return lw, m, c, counts, totals


KERNELS = (gmm_non_detection,)


key_cache_on_sources(globals(), __file__)


def warm_up() -> dict[str, int]:
    """Compile (or load from numba's cache) `gmm_non_detection` for the argument types the estimator passes;
    returns {kernel: cache hits}."""
    from avp_cli.kernels.warm import constants, update_arguments

    gmm_non_detection(*update_arguments(False), constants(), 1e-9)
    return {kernel.py_func.__name__: sum(kernel.stats.cache_hits.values()) for kernel in KERNELS}
