"""Compiled (numba) kernels of the Monte Carlo mutual-information criterion on sampled states.

`sample_probabilities` is `planning.mutual_information.sample_probabilities` (P(f | q_s, c_s, a) of every
sampled state, viewpoint and feature: floor + the scaled wrapped mixture, `likelihood.feature_probabilities`),
`enumerated_information` is `detection_mutual_information`'s enumeration of all 2^F detection vectors (the
mutual information H(O) − E_q H(O | q), or the detections-only filter's expected entropy reduction). The
states are drawn by the estimator on numpy with the same rng calls on both backends; only these sums are
compiled, so both backends agree to rounding (≤ 1e-12). Each state × likelihood component keeps the
2π-copies its own width needs (`arrays.copies_per_side`; numpy takes the largest of a block, the extra
copies there are below WRAP_TOLERANCE). The outcome vectors are enumerated in numpy's order (bit f of o is
feature f), each outcome's probability a product built by doubling over the features (no exp per outcome).

Same rules and the same cache stamp as the other kernels (`cache.key_cache_on_sources`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import LOG_2PI, TWO_PI, WRAP_LOG
from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.matrices import _inv_logdet
from avp_cli.kernels.pairs import shift_grid
from avp_cli.kernels.scalars import _copies_per_side, _lse, _wrap_angle

_NEGLIGIBLE = 80.0  # a component below e⁻⁸⁰ of the floor at a state is skipped (far below rounding)


@njit(cache=True, inline="always")
def _wrapped_one(maha, y, lam, q, wrap_log):
    """Σ_k exp(−½(maha + 2·2πk·y + (2πk)²·λ)) over the copies k ∈ {−n..n} one periodic dim needs
    (`arrays.copies_per_side`, λ = (Σ⁻¹)_pp, β = |y| = |(Σ⁻¹d)_p|), q = exp(−½(2π)²λ): copy ±k is copy 0
    times exp(∓2πk·y)·q^(k²), built by products (one exp more than copy 0's for any n; direct exps where
    the products could overflow)."""
    e0 = np.exp(-0.5 * maha)
    beta = abs(y)
    if not beta > np.pi * lam - wrap_log / TWO_PI:  # then n = 0 (t ≤ 2π in `copies_per_side`)
        return e0
    n = _copies_per_side(beta, lam, wrap_log)
    total = e0
    if TWO_PI * n * beta > 600.0:
        for k in range(1, n + 1):
            ka = TWO_PI * k
            quad = ka * ka * lam
            total += np.exp(-0.5 * (maha - 2.0 * ka * y + quad)) + np.exp(-0.5 * (maha + 2.0 * ka * y + quad))
        return total
    up = np.exp(TWO_PI * y)  # copy −k's factor exp(+2πk·y) is up^k, copy +k's is up^−k
    down = 1.0 / up
    up_k, down_k, q_k, q_odd = 1.0, 1.0, 1.0, q  # q^(k²) = Π_{j ≤ k} q^(2j − 1)
    for _ in range(n):
        up_k *= up
        down_k *= down
        q_k *= q_odd
        q_odd *= q * q
        total += e0 * q_k * (up_k + down_k)
    return total


@njit(cache=True)
def _pose_probabilities(classes, states, t_m, inv, scale, lam, wq, cut, valid, floor, p0, wrap_log, out):
    """`sample_probabilities` for D = 3 with one periodic dim p0: the same operations as the general loop,
    the component's terms held in scalars while its class's states stream past, summed per (state, v, f)
    over the components in order."""
    n_s = states.shape[0]
    n_c, n_v, n_f, n_l = t_m.shape[0], t_m.shape[1], t_m.shape[2], t_m.shape[3]
    acc = np.empty(n_s)
    for v in range(n_v):
        for f in range(n_f):
            for s in range(n_s):
                acc[s] = 0.0
            for c in range(n_c):
                for lc in range(n_l):
                    r = ((c * n_v + v) * n_f + f) * n_l + lc
                    if not valid[r]:
                        continue
                    m0, m1, m2 = t_m[c, v, f, lc, 0], t_m[c, v, f, lc, 1], t_m[c, v, f, lc, 2]
                    i00, i01, i02 = inv[r, 0, 0], inv[r, 0, 1], inv[r, 0, 2]
                    i10, i11, i12 = inv[r, 1, 0], inv[r, 1, 1], inv[r, 1, 2]
                    i20, i21, i22 = inv[r, 2, 0], inv[r, 2, 1], inv[r, 2, 2]
                    q_r, lam_r, cut_r, scale_r = wq[r], lam[r], cut[r], scale[r]
                    for s in range(n_s):
                        if classes[s] != c:
                            continue
                        d0, d1, d2 = states[s, 0] - m0, states[s, 1] - m1, states[s, 2] - m2
                        if p0 == 0:
                            d0 = _wrap_angle(d0)
                        elif p0 == 1:
                            d1 = _wrap_angle(d1)
                        else:
                            d2 = _wrap_angle(d2)
                        y0 = i00 * d0 + i01 * d1 + i02 * d2
                        y1 = i10 * d0 + i11 * d1 + i12 * d2
                        y2 = i20 * d0 + i21 * d1 + i22 * d2
                        maha = 0.0
                        maha += d0 * y0
                        maha += d1 * y1
                        maha += d2 * y2
                        y = y0 if p0 == 0 else (y1 if p0 == 1 else y2)
                        if maha - y * y / lam_r > cut_r:
                            continue
                        acc[s] += scale_r * _wrapped_one(maha, y, lam_r, q_r, wrap_log)
            for s in range(n_s):
                out[s, v, f] = floor[f] + acc[s]


@njit(cache=True)
def sample_probabilities(classes, states, t_lw, t_m, t_c, floor, pidx, wrap_log):
    """(S, V, F) P(f detected | states[s] (S, D), class classes[s] (S,) int, viewpoint v): floor (F,) plus
    Σ_l w_l N_wrapped(x; μ_l, Σ_l) over the table's components t_* (C, V, F, L, …) (−inf pads skipped).

    The components' inverses, weights × normalizers and wrap precisions (`arrays.wrap_precision`) are set up
    once, in flat rows r = ((c·V + v)·F + f)·L + l; a component whose every copy lies below e⁻⁸⁰ of the
    floor at x (its exponent bounded below by the Mahalanobis distance of x's non-periodic part, one
    periodic dim) is skipped."""
    n_s, dim = states.shape
    n_c, n_v, n_f, n_l = t_lw.shape
    n_p = pidx.shape[0]
    rows = n_c * n_v * n_f * n_l
    inv = np.empty((rows, dim, dim))
    scale, lam, cut, wq = np.zeros(rows), np.zeros(rows), np.zeros(rows), np.zeros(rows)
    valid = np.zeros(rows, dtype=np.bool_)
    work = np.empty((dim, dim))
    for c in range(n_c):
        for v in range(n_v):
            for f in range(n_f):
                for lc in range(n_l):
                    r = ((c * n_v + v) * n_f + f) * n_l + lc
                    if not np.isfinite(t_lw[c, v, f, lc]):
                        continue
                    valid[r] = True
                    logdet = _inv_logdet(t_c[c, v, f, lc], work)
                    for i in range(dim):
                        for j in range(dim):
                            inv[r, i, j] = work[i, j]
                    scale[r] = np.exp(t_lw[c, v, f, lc] - 0.5 * (dim * LOG_2PI + logdet))
                    if n_p == 1:
                        lam[r] = work[pidx[0], pidx[0]]
                        wq[r] = np.exp(-0.5 * TWO_PI * TWO_PI * lam[r])
                    elif n_p > 1:
                        trace = 0.0
                        for p in pidx:
                            trace += t_c[c, v, f, lc, p, p]
                        lam[r] = 1.0 / trace
                    # skip when ½·min exponent > 80 + log(scale / floor): every copy < e⁻⁸⁰ of the floor
                    cut[r] = 2.0 * (_NEGLIGIBLE + np.log(scale[r]) - np.log(max(floor[f], 1e-300)))
    grid_n = 2 if n_p == 1 else 1
    grid, largest = shift_grid(n_p, grid_n)
    p0 = pidx[0] if n_p == 1 else -1
    d, inv_d = np.empty(dim), np.empty(dim)
    out = np.empty((n_s, n_v, n_f))
    if dim == 3 and n_p == 1:  # the pose (x, y, θ): component by component over its class's states, as scalars
        _pose_probabilities(classes, states, t_m, inv, scale, lam, wq, cut, valid, floor, p0, wrap_log, out)
        return out
    for s in range(n_s):
        c = classes[s]
        for v in range(n_v):
            for f in range(n_f):
                acc = 0.0
                r0 = ((c * n_v + v) * n_f + f) * n_l
                for r in range(r0, r0 + n_l):
                    if not valid[r]:
                        continue
                    lc = r - r0
                    for i in range(dim):
                        d[i] = states[s, i] - t_m[c, v, f, lc, i]
                    for p in pidx:
                        d[p] = _wrap_angle(d[p])
                    maha = 0.0
                    for i in range(dim):  # Σ⁻¹d and dᵀΣ⁻¹d, summed over j in order
                        u = inv[r, i, 0] * d[0]
                        for j in range(1, dim):
                            u = u + inv[r, i, j] * d[j]
                        inv_d[i] = u
                    for i in range(dim):
                        maha += d[i] * inv_d[i]
                    if n_p == 1:
                        y = inv_d[p0]
                        if maha - y * y / lam[r] > cut[r]:
                            continue
                        acc += scale[r] * _wrapped_one(maha, y, lam[r], wq[r], wrap_log)
                        continue
                    n = 0
                    if n_p:
                        beta = 0.0
                        for p in pidx:
                            beta += inv_d[p] * inv_d[p]
                        n = _copies_per_side(np.sqrt(beta), lam[r], wrap_log)
                    if n > grid_n:
                        grid_n = n
                        grid, largest = shift_grid(n_p, grid_n)
                    g_sum = 0.0
                    for g in range(grid.shape[0]):
                        if largest[g] > n:
                            continue
                        cross, quad = 0.0, 0.0
                        for a in range(n_p):
                            ka = TWO_PI * grid[g, a]
                            cross += inv_d[pidx[a]] * ka
                            for b in range(n_p):
                                quad += inv[r, pidx[a], pidx[b]] * (ka * (TWO_PI * grid[g, b]))
                        g_sum += np.exp(-0.5 * (maha + 2.0 * cross + quad))
                    acc += g_sum * scale[r]
                out[s, v, f] = floor[f] + acc
    return out


@njit(cache=True, inline="always")
def _outcomes(p, lp, s, v, full, det, a):
    """For every outcome o (bit f set: feature f detected) of sample s from viewpoint v: full[o] =
    Π_f p^o_f (1 − p)^(1 − o_f), det[o] = Π_{f ∈ o} p_f and a[o] = Σ_{f ∈ o} log p_f, by doubling over
    the features (products, no exp)."""
    full[0], det[0], a[0] = 1.0, 1.0, 0.0
    size = 1
    for f in range(p.shape[2]):
        pf, lf = p[s, v, f], lp[s, v, f]
        for o in range(size):
            full[o + size] = full[o] * pf
            full[o] = full[o] * (1.0 - pf)
            det[o + size] = det[o] * pf
            a[o + size] = a[o] + lf
        size *= 2


@njit(cache=True)
def enumerated_information(p, lp, lq, w, negative_information):
    """`detection_mutual_information` enumerated over all 2^F outcomes → (V,) nats, for p (S, V, F) clipped
    to [ε, 1 − ε], lp = log p, lq = log(1 − p) and normalized weights w (S,): with `negative_information`
    I(q; O(a)) = H(O) − E_q H(O | q) (clipped at 0), else H(S) − Σ_o P(o | a) H(π_o^det) of the
    detections-only filter, H(π_o^det) = log Z_o − Σ_s u_s log u_s / Z_o with u_s = w_s Π_{f ∈ o} p_sf."""
    n_s, n_v, n_f = p.shape
    n_o = 1 << n_f
    out = np.empty(n_v)
    full, det, a = np.empty(n_o), np.empty(n_o), np.empty(n_o)
    marginal, z, t = np.empty(n_o), np.empty(n_o), np.empty(n_o)
    log_w = np.log(np.maximum(w, 1e-300))
    prior_h = _entropy(log_w.copy())
    for v in range(n_v):
        conditional = 0.0
        for o in range(n_o):
            marginal[o], z[o], t[o] = 0.0, 0.0, 0.0
        for s in range(n_s):
            _outcomes(p, lp, s, v, full, det, a)
            for o in range(n_o):
                marginal[o] += w[s] * full[o]
            if negative_information:
                h = 0.0
                for f in range(n_f):
                    h += -(p[s, v, f] * lp[s, v, f] + (1.0 - p[s, v, f]) * lq[s, v, f])
                conditional += w[s] * h
            else:
                for o in range(n_o):
                    u = w[s] * det[o]
                    z[o] += u
                    t[o] += u * (log_w[s] + a[o])
        if negative_information:
            h_obs = 0.0
            for o in range(n_o):
                if marginal[o] > 0:
                    h_obs -= marginal[o] * np.log(marginal[o])
            out[v] = max(h_obs - conditional, 0.0)
        else:
            gain = 0.0
            for o in range(n_o):
                gain += marginal[o] * (np.log(z[o]) - t[o] / z[o])
            out[v] = prior_h - gain
    return out


@njit(cache=True)
def _entropy(x):
    """Entropy (nats) of the weights exp(x) (S,) normalized (`mutual_information._sample_entropy`); x is
    overwritten."""
    n = x.shape[0]
    total = _lse(x, n)
    h = 0.0
    for s in range(n):
        x[s] = x[s] - total
        h -= np.exp(x[s]) * x[s]
    return h


KERNELS = (sample_probabilities, enumerated_information)


key_cache_on_sources(globals(), __file__)


def warm_up() -> dict[str, int]:
    """Compile (or load from numba's cache) both kernels for the argument types the criterion passes; returns
    {kernel: cache hits}."""

    dim, n_c, n_v, n_f, n_l = 2, 1, 2, 2, 1
    t_c = np.zeros((n_c, n_v, n_f, n_l, dim, dim))
    t_c[...] = np.eye(dim)
    p = sample_probabilities(
        np.zeros(3, dtype=np.int64),
        np.zeros((3, dim)),
        np.zeros((n_c, n_v, n_f, n_l)),
        np.zeros((n_c, n_v, n_f, n_l, dim)),
        t_c,
        np.full(n_f, 0.05),
        np.array([1], dtype=np.int64),
        WRAP_LOG,
    )
    p = np.clip(p, 1e-12, 1 - 1e-12)
    for negative in (True, False):
        enumerated_information(p, np.log(p), np.log1p(-p), np.full(3, 1 / 3), negative)
    return {kernel.py_func.__name__: sum(kernel.stats.cache_hits.values()) for kernel in KERNELS}
