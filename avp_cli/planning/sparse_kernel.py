"""The sparse criterion's hot loop compiled: the posterior entropy of the belief × one predicted match, per row,
with the most probable class's probability and angular variance (for the stop rule).

`posterior_entropies` is `SparseExpectedEntropyCriterion.posterior_stats`'s numpy reference (which stays the
readable definition and the tests' oracle) as scalar numba code for the pose (x, y, θ), θ periodic: per row and
class the pair evidences with their 2π-copies (eq. 8), the `cap` heaviest products carrying the whole product's
mass, the floor's share of the belief, then eq. 9 + eq. 11 per class and the mixed-state entropy. It agrees with
the reference to ~1e-12 (tests/planning/test_sparse_expected_entropy.py). `@njit(cache=True)`, no fastmath (−inf pads),
no parallel; one module so that numba's cache follows its source.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import LOG_2PI, TWO_PI, WRAP_LOG

LOG_2PI_E = LOG_2PI + 1.0


@njit(cache=True)
def posterior_entropies(lw, m, c, log_floor, llw, lm, lc, cap, wrap_log):
    """`SparseExpectedEntropyCriterion.posterior_stats` for rows r: belief lw (C, K), m (C, K, 3), c (C, K,
    3, 3) (−inf pads; θ = dim 2 periodic); the match's log floor (R,) and world-frame likelihood components
    llw (R, C, L), lm (R, C, L, 3), lc (R, C, L, 3, 3). Each pair keeps the 2π-copies its own width needs
    (`arrays.copies_per_side`; the numpy reference takes the batch's largest number, the extra copies
    weigh below e^−wrap_log of the pair's nearest). Returns (R,) ×3: the entropies (nats), the most probable
    class's probability and that class's merged angular variance (rad²)."""
    n_r, n_c, n_l = llw.shape
    n_k = lw.shape[1]
    n_pair = n_k * n_l
    out = np.empty(n_r)
    p_best = np.empty(n_r)
    var_best = np.empty(n_r)
    var_c = np.empty(n_c)
    p_inv = np.empty((n_pair, 3, 3))
    p_d = np.empty((n_pair, 3))
    top_w = np.empty(cap)
    top_q = np.empty(cap, dtype=np.int64)
    top_s = np.empty(cap)
    n_comp = n_k + cap
    c_lw = np.empty((n_c, n_comp))
    c_m = np.empty((n_c, n_comp, 3))
    c_c = np.empty((n_c, n_comp, 3, 3))
    c_n = np.empty(n_c, dtype=np.int64)
    totals = np.empty(n_c)
    ent = np.empty(n_c)
    gain, cov = np.empty((3, 3)), np.empty((3, 3))
    for r in range(n_r):
        for cls in range(n_c):
            j = 0  # the floor's share of the belief first
            if np.isfinite(log_floor[r]):
                for k in range(n_k):
                    if np.isfinite(lw[cls, k]):
                        c_lw[cls, j] = lw[cls, k] + log_floor[r]
                        c_m[cls, j] = m[cls, k]
                        c_c[cls, j] = c[cls, k]
                        j += 1
            n_top = 0
            a_top, a_sum = -np.inf, 0.0  # log Σ exp over every product component: a_top + log(a_sum)
            for k in range(n_k):
                if not np.isfinite(lw[cls, k]):
                    continue
                for li in range(n_l):
                    w0 = lw[cls, k] + llw[r, cls, li]
                    if not np.isfinite(w0):
                        continue
                    q = k * n_l + li
                    s = c[cls, k] + lc[r, cls, li]
                    a, b, cc, e, f, i = s[0, 0], s[0, 1], s[0, 2], s[1, 1], s[1, 2], s[2, 2]
                    A, B, C = e * i - f * f, cc * f - b * i, b * f - cc * e
                    E, F, II = a * i - cc * cc, b * cc - a * f, a * e - b * b
                    det = a * A + b * B + cc * C
                    inv = p_inv[q]
                    inv[0, 0], inv[0, 1], inv[0, 2] = A / det, B / det, C / det
                    inv[1, 0], inv[1, 1], inv[1, 2] = B / det, E / det, F / det
                    inv[2, 0], inv[2, 1], inv[2, 2] = C / det, F / det, II / det
                    d = p_d[q]
                    for x in range(3):
                        d[x] = lm[r, cls, li, x] - m[cls, k, x]
                    d[2] = d[2] - TWO_PI * np.rint(d[2] * (1.0 / TWO_PI))
                    x0 = inv[0, 0] * d[0] + inv[0, 1] * d[1] + inv[0, 2] * d[2]
                    x1 = inv[1, 0] * d[0] + inv[1, 1] * d[1] + inv[1, 2] * d[2]
                    x2 = inv[2, 0] * d[0] + inv[2, 1] * d[1] + inv[2, 2] * d[2]
                    maha = d[0] * x0 + d[1] * x1 + d[2] * x2
                    base = w0 - 0.5 * (3.0 * LOG_2PI + np.log(det))
                    lam = inv[2, 2]
                    beta = abs(x2)
                    t = (beta + np.sqrt(beta * beta + 2.0 * lam * wrap_log)) / lam
                    copies = max(0, int(np.ceil(t / TWO_PI - 1.0)))
                    for g in range(2 * copies + 1):
                        kk = (g + 1) // 2
                        if g % 2 == 1:
                            kk = -kk
                        ka = TWO_PI * kk
                        val = base - 0.5 * (maha + 2.0 * ka * x2 + lam * ka * ka)
                        if val > a_top:
                            a_sum = a_sum * np.exp(a_top - val) + 1.0
                            a_top = val
                        else:
                            a_sum += np.exp(val - a_top)
                        if n_top < cap:  # keep the `cap` heaviest, sorted decreasing
                            pos = n_top
                            n_top += 1
                        elif val > top_w[cap - 1]:
                            pos = cap - 1
                        else:
                            continue
                        while pos > 0 and top_w[pos - 1] < val:
                            top_w[pos], top_q[pos], top_s[pos] = top_w[pos - 1], top_q[pos - 1], top_s[pos - 1]
                            pos -= 1
                        top_w[pos], top_q[pos], top_s[pos] = val, q, ka
            if n_top:  # the kept products carry the whole product's mass
                k_top, k_sum = top_w[0], 0.0
                for x in range(n_top):
                    k_sum += np.exp(top_w[x] - k_top)
                gap = (a_top + np.log(a_sum)) - (k_top + np.log(k_sum))
                for x in range(n_top):
                    q = top_q[x]
                    k = q // n_l
                    dd = (p_d[q, 0], p_d[q, 1], p_d[q, 2] + top_s[x])
                    for y in range(3):  # eq. 8: gain Σ₁(Σ₁+Σ₂)⁻¹, mean μ₁ + gain·(d + shift), Σ₁ − gain Σ₁
                        for z in range(3):
                            gain[y, z] = (
                                c[cls, k, y, 0] * p_inv[q, 0, z]
                                + c[cls, k, y, 1] * p_inv[q, 1, z]
                                + c[cls, k, y, 2] * p_inv[q, 2, z]
                            )
                    for y in range(3):
                        c_m[cls, j, y] = m[cls, k, y] + gain[y, 0] * dd[0] + gain[y, 1] * dd[1] + gain[y, 2] * dd[2]
                        for z in range(3):
                            cov[y, z] = c[cls, k, y, z] - (
                                gain[y, 0] * c[cls, k, 0, z]
                                + gain[y, 1] * c[cls, k, 1, z]
                                + gain[y, 2] * c[cls, k, 2, z]
                            )
                    th = c_m[cls, j, 2] - TWO_PI * np.floor(c_m[cls, j, 2] * (1.0 / TWO_PI))
                    c_m[cls, j, 2] = 0.0 if th >= TWO_PI else th
                    for y in range(3):
                        for z in range(3):
                            c_c[cls, j, y, z] = 0.5 * (cov[y, z] + cov[z, y])
                    c_lw[cls, j] = top_w[x] + gap
                    j += 1
            c_n[cls] = j
        for cls in range(n_c):  # eq. 9 and eq. 11 per class, θ about the weighted circular mean
            n = c_n[cls]
            top = -np.inf
            for x in range(n):
                top = max(top, c_lw[cls, x])
            if not np.isfinite(top):
                totals[cls], ent[cls], var_c[cls] = -np.inf, 0.0, np.inf
                continue
            ssum, sn, cs = 0.0, 0.0, 0.0
            for x in range(n):
                w = np.exp(c_lw[cls, x] - top)
                ssum += w
                sn += w * np.sin(c_m[cls, x, 2])
                cs += w * np.cos(c_m[cls, x, 2])
            totals[cls] = top + np.log(ssum)
            ref = np.arctan2(sn, cs)
            mu = np.zeros(3)
            dev = np.empty((n, 3))
            wn = np.empty(n)
            for x in range(n):
                wn[x] = np.exp(c_lw[cls, x] - totals[cls])
                dev[x, 0], dev[x, 1] = c_m[cls, x, 0], c_m[cls, x, 1]
                dth = c_m[cls, x, 2] - ref
                dev[x, 2] = dth - TWO_PI * np.rint(dth * (1.0 / TWO_PI))
                for y in range(3):
                    mu[y] += wn[x] * dev[x, y]
            cov[:] = 0.0
            for x in range(n):
                for y in range(3):
                    for z in range(3):
                        cov[y, z] += wn[x] * ((dev[x, y] - mu[y]) * (dev[x, z] - mu[z]) + c_c[cls, x, y, z])
            a, b, cc, e, f, i = (
                cov[0, 0],
                0.5 * (cov[0, 1] + cov[1, 0]),
                0.5 * (cov[0, 2] + cov[2, 0]),
                cov[1, 1],
                0.5 * (cov[1, 2] + cov[2, 1]),
                cov[2, 2],
            )
            det = a * (e * i - f * f) + b * (cc * f - b * i) + cc * (b * f - cc * e)
            ent[cls] = 0.5 * (3.0 * LOG_2PI_E + np.log(det))
            var_c[cls] = i
        top = -np.inf
        for cls in range(n_c):
            top = max(top, totals[cls])
        ssum = 0.0
        for cls in range(n_c):
            ssum += np.exp(totals[cls] - top)
        h = 0.0
        p_best[r], var_best[r] = -1.0, np.inf
        for cls in range(n_c):
            p = np.exp(totals[cls] - top) / ssum
            if p > 0:
                h += p * (ent[cls] - np.log(p))
            if p > p_best[r]:
                p_best[r], var_best[r] = p, var_c[cls]
        out[r] = h
    return out, p_best, var_best


def warm_up() -> None:
    """Compile (or load from numba's disk cache) `posterior_entropies` on tiny inputs of the types it gets."""
    eye = np.broadcast_to(np.eye(3), (1, 1, 1, 1, 3, 3)).copy()
    posterior_entropies(
        np.zeros((1, 1)),
        np.zeros((1, 1, 3)),
        eye[0, 0].copy(),
        np.zeros(1),
        np.zeros((1, 1, 1)),
        np.zeros((1, 1, 1, 3)),
        eye[0].copy(),
        2,
        WRAP_LOG,
    )
