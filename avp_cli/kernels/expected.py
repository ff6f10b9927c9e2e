"""Compiled kernel of the expected-entropy criterion.

`expected_entropy` mirrors `planning.expected_entropy.ExpectedEntropyCriterion.outcomes` (the numpy
reference and the tests' oracle; its docstring states the math): per candidate viewpoint the predicted
detection probabilities (eq. 2), the enumerated features (the `max_features` most uncertain, ranked by the
tie-rounded binary entropy), the root G_∅ (the belief × the fixed detected features, the paper's eq. 5
truncated to `cap`), the lattice G_T = G_{T∖f} × g_f (`lattice`), then every outcome's mass and moments
(linear in the G_T) and its mixed-state entropy bound (eq. 9, 12), the detected-only posterior where the full
one has no proper moments. Scores agree with the reference to ≤ 1e-12 (tests); a rare outcome's entropy with
negative information is a cancellation of the signed sum (see the tests), its share P(o)·h(o) of the score
agrees to that. The pose's moment and deviation sums accumulate in scalars (`_pose_sums`).

Where the time goes on the octagon (10 candidates, 4 features enumerated: 15 lattice products each): ~12% the
detection probabilities (the pair setups the paper's criterion makes too), ~70% the lattice products (~9 µs
each: pair setups, copies, selection, rescaling and posteriors in about equal parts), the rest the moment sums
and the outcomes' entropies (×2–3 with negative information, every G_T in every outcome).

Long on purpose (≈ 460 lines): one compiled kernel with the helpers only it uses; the lattice products it
shares with nothing else already live in `lattice`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.kernels.cache import key_cache_on_sources
from avp_cli.kernels.lattice import _gaussian_product, _pose_product
from avp_cli.kernels.matrices import _cholesky, _inv_logdet, _symmetrize
from avp_cli.kernels.pairs import _candidates, _pair_arrays, _pair_setups, _room, shift_grid
from avp_cli.kernels.planner import _feature_product
from avp_cli.kernels.scalars import _LOG_2PI_E, _descending, _lse, _psum, _tie_key, _wrap_angle

_CLIP = 1e-12  # binary entropies of probabilities clipped to [_CLIP, 1 − _CLIP], as the reference


@njit(cache=True)
def _binary_entropy(p):
    p = min(max(p, _CLIP), 1.0 - _CLIP)
    return -(p * np.log(p) + (1.0 - p) * np.log1p(-p))


@njit(cache=True)
def _coefficients(phi, n, negative, coef):
    """`expected_entropy.outcome_coefficients` of one candidate with n enumerated slots (floors phi (n,)):
    coef[o, T] for o, T < 2^n, the slots' factors multiplied in slot order."""
    n_o = 1 << n
    for o in range(n_o):
        for t in range(n_o):
            x = 1.0
            for j in range(n):
                det, inc = (o >> j) & 1, (t >> j) & 1
                if det:
                    x *= 1.0 if inc else phi[j]
                elif inc:
                    x *= -1.0 if negative else 0.0
                else:
                    x *= 1.0 - phi[j] if negative else 1.0
            coef[o, t] = x


@njit(cache=True)
def _outcome_entropy(coef, o, n_t, w, g_m, g_n, sums, pidx, lin, scratch):
    """The mixed-state entropy bound (nats) of outcome o's posterior Σ_T coef[o, T] G_T (`outcome_moments`
    then `_mixed_entropy` of the reference), nan when a class has a negative mass, or a class with mass a
    covariance that is not positive definite; its class masses into mass (C,), the first of scratch =
    (mass, first, second, ref, cov, inv, low, dev, logm, terms, hc) (`_scratch`, work space).

    w (T, C, W) the G_T's linear weights; sums = (Σ w, Σ w μ, Σ w (Σ + μμᵀ), Σ w Σ, Σ w sin μ_p, Σ w cos μ_p)
    per (T, C); periodic dims about the posterior's circular mean, linear ones about 0."""
    n_c, dim, n_p = w.shape[1], g_m.shape[3], pidx.shape[0]
    s_w, s_m, s_mm, s_own, s_sin, s_cos = sums
    mass, first, second, ref, cov, inv, low, dev, logm, terms, hc = scratch
    for cls in range(n_c):
        tot = 0.0
        for a in range(dim):
            first[a] = 0.0
            for b in range(dim):
                second[a, b] = 0.0
        for p in range(n_p):
            sn, cs = 0.0, 0.0
            for t in range(n_t):
                sn += coef[o, t] * s_sin[t, cls, p]
                cs += coef[o, t] * s_cos[t, cls, p]
            ref[p] = np.arctan2(sn, cs)
        for t in range(n_t):
            x = coef[o, t]
            if x == 0.0:
                continue
            tot += x * s_w[t, cls]
            for a in lin:
                first[a] += x * s_m[t, cls, a]
                for b in lin:
                    second[a, b] += x * s_mm[t, cls, a, b]
            for a in pidx:
                for b in pidx:
                    second[a, b] += x * s_own[t, cls, a, b]
            for a in lin:
                for b in pidx:
                    second[a, b] += x * s_own[t, cls, a, b]
            if n_p == 1:  # the pose case: scalar sums over the components, then × coef
                p, r = pidx[0], ref[0]
                s1, s2 = 0.0, 0.0
                if lin.shape[0] == 2:  # D = 3: the sums in scalars (the same operations)
                    l0, l1 = lin[0], lin[1]
                    u0, u1 = 0.0, 0.0
                    for k in range(g_n[t, cls]):
                        d = _wrap_angle(g_m[t, cls, k, p] - r)
                        wd = w[t, cls, k] * d
                        s1 += wd
                        s2 += wd * d
                        u0 += wd * g_m[t, cls, k, l0]
                        u1 += wd * g_m[t, cls, k, l1]
                    dev[l0], dev[l1] = u0, u1
                else:
                    for b in lin:
                        dev[b] = 0.0
                    for k in range(g_n[t, cls]):
                        d = _wrap_angle(g_m[t, cls, k, p] - r)
                        wd = w[t, cls, k] * d
                        s1 += wd
                        s2 += wd * d
                        for b in lin:
                            dev[b] += wd * g_m[t, cls, k, b]
                first[p] += x * s1
                second[p, p] += x * s2
                for b in lin:
                    second[b, p] += x * dev[b]
            elif n_p:
                for k in range(g_n[t, cls]):
                    xw = x * w[t, cls, k]
                    for i in range(n_p):
                        dev[i] = _wrap_angle(g_m[t, cls, k, pidx[i]] - ref[i])
                    for i in range(n_p):
                        wdev = xw * dev[i]
                        first[pidx[i]] += wdev
                        for jj in range(n_p):
                            second[pidx[i], pidx[jj]] += wdev * dev[jj]
                        for b in lin:
                            second[b, pidx[i]] += wdev * g_m[t, cls, k, b]
        for a in pidx:  # the cross block (p, l) is the transpose of (l, p)
            for b in lin:
                second[a, b] = second[b, a]
        mass[cls] = tot
        if tot == 0.0:  # a class without mass (p = 0) has no moments
            continue
        for a in range(dim):
            for b in range(dim):
                cov[cls, a, b] = second[a, b] / tot - (first[a] / tot) * (first[b] / tot)
        _symmetrize(cov[cls])
    any_positive = False
    for cls in range(n_c):
        logm[cls] = np.log(mass[cls]) if mass[cls] > 0.0 else -np.inf
        if mass[cls] > 0.0:
            any_positive = True
            if not _cholesky(cov[cls], low):
                return np.nan
        elif not mass[cls] == 0.0:  # negative (or nan)
            return np.nan
    if not any_positive:
        return np.nan
    log_total = _lse(logm, n_c)
    for cls in range(n_c):
        p = np.exp(logm[cls] - log_total)
        terms[cls] = p * np.log(p) if p > 0.0 else 0.0
        hc[cls] = p * 0.5 * (dim * _LOG_2PI_E + _inv_logdet(cov[cls], inv)) if p > 0.0 else 0.0
    return -_psum(terms, n_c) + _psum(hc, n_c)


@njit(cache=True)
def _scratch(n_c, dim, n_p):
    """`_outcome_entropy`'s work space: (mass (C,), first (D,), second (D, D), ref (max(P, 1),), cov (C, D, D),
    inv, low (D, D), dev (D,), logm, terms, hc (C,))."""
    mass, first, second = np.empty(n_c), np.empty(dim), np.empty((dim, dim))
    ref, cov = np.empty(max(n_p, 1)), np.empty((n_c, dim, dim))
    inv, low, dev, logm = np.empty((dim, dim)), np.empty((dim, dim)), np.empty(dim), np.empty(n_c)
    return mass, first, second, ref, cov, inv, low, dev, logm, np.empty(n_c), np.empty(n_c)


@njit(cache=True)
def _pose_sums(g_lw, g_m, g_c, n, t, cls, p, l0, l1, w, sums):
    """`_moment_sums` of (T, class) = (t, cls) with n components for D = 3, periodic dim p, linear l0 < l1."""
    s_w, s_m, s_mm, s_own, s_sin, s_cos = sums
    sw, m0, m1, mm00, mm01, mm10, mm11 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    o0, o1, o2, sn, cs = 0.0, 0.0, 0.0, 0.0, 0.0
    for k in range(n):
        x = np.exp(g_lw[t, cls, k])
        w[t, cls, k] = x
        sw += x
        a0, a1 = g_m[t, cls, k, l0], g_m[t, cls, k, l1]
        m0 += x * a0
        mm00 += x * (g_c[t, cls, k, l0, l0] + a0 * a0)
        mm01 += x * (g_c[t, cls, k, l0, l1] + a0 * a1)
        m1 += x * a1
        mm10 += x * (g_c[t, cls, k, l1, l0] + a1 * a0)
        mm11 += x * (g_c[t, cls, k, l1, l1] + a1 * a1)
        o0 += x * g_c[t, cls, k, 0, p]
        o1 += x * g_c[t, cls, k, 1, p]
        o2 += x * g_c[t, cls, k, 2, p]
        sn += x * np.sin(g_m[t, cls, k, p])
        cs += x * np.cos(g_m[t, cls, k, p])
    s_w[t, cls] = sw
    s_m[t, cls, l0], s_m[t, cls, l1] = m0, m1
    s_mm[t, cls, l0, l0], s_mm[t, cls, l0, l1], s_mm[t, cls, l1, l0], s_mm[t, cls, l1, l1] = mm00, mm01, mm10, mm11
    s_own[t, cls, 0, p], s_own[t, cls, 1, p], s_own[t, cls, 2, p] = o0, o1, o2
    s_sin[t, cls, 0], s_cos[t, cls, 0] = sn, cs


@njit(cache=True)
def _moment_sums(g_lw, g_m, g_c, g_n, n_t, pidx, lin, w, sums):
    """The linear weights w (T, C, W) of the G_T and their sums per (T, C) that `_outcome_entropy` uses (Σ w μ
    and Σ w (Σ + μμᵀ) in the linear dims lin, Σ w Σ in the columns of the periodic ones)."""
    n_c, dim, n_p = g_lw.shape[1], g_m.shape[3], pidx.shape[0]
    s_w, s_m, s_mm, s_own, s_sin, s_cos = sums
    for t in range(n_t):
        for cls in range(n_c):
            s_w[t, cls] = 0.0
            for a in range(dim):
                s_m[t, cls, a] = 0.0
                for b in range(dim):
                    s_mm[t, cls, a, b] = 0.0
                    s_own[t, cls, a, b] = 0.0
            for p in range(n_p):
                s_sin[t, cls, p] = 0.0
                s_cos[t, cls, p] = 0.0
            if dim == 3 and n_p == 1:  # the pose: the sums below in scalars (the same operations)
                _pose_sums(g_lw, g_m, g_c, g_n[t, cls], t, cls, pidx[0], lin[0], lin[1], w, sums)
                continue
            for k in range(g_n[t, cls]):
                x = np.exp(g_lw[t, cls, k])
                w[t, cls, k] = x
                s_w[t, cls] += x
                for a in lin:
                    s_m[t, cls, a] += x * g_m[t, cls, k, a]
                    for b in lin:
                        s_mm[t, cls, a, b] += x * (g_c[t, cls, k, a, b] + g_m[t, cls, k, a] * g_m[t, cls, k, b])
                for a in range(dim):
                    for b in pidx:
                        s_own[t, cls, a, b] += x * g_c[t, cls, k, a, b]
                for p in range(n_p):
                    s_sin[t, cls, p] += x * np.sin(g_m[t, cls, k, pidx[p]])
                    s_cos[t, cls, p] += x * np.cos(g_m[t, cls, k, pidx[p]])


@njit(cache=True)
def expected_entropy(
    lw, m, c, counts, t_lw, t_m, t_c, floor, log_floor, pidx, cap, max_features, epsilon, negative, consts
):
    """`ExpectedEntropyCriterion.outcomes` of a normalized padded belief (t_* the table's arrays, floor (F,) and
    its log; negative: the filter multiplies in the missed features). With N = min(max_features, F):

    Returns prob (V, F) the predicted detection probabilities; features (V, N) the enumerated ones, most
    uncertain first, −1 pads; mass (V, 2^N) P(o | a) before normalization (clipped at 0; 0 for outcomes of
    empty slots); entropy (V, 2^N) the entropy bound (nats) of the filter's posterior after o (0 where the
    mass is 0); truncation (V,) the fixed features' bound Σ min(p, 1 − p)."""
    n_c, k_max, dim, n_p = lw.shape[0], lw.shape[1], m.shape[2], pidx.shape[0]
    n_v, n_f, n_l = t_lw.shape[1], t_lw.shape[2], t_lw.shape[3]
    tie_scale, wrap_log = consts[0], consts[1]
    pose = dim == 3 and n_p <= 1  # the lattice products as `_pose_product`
    pose_p = pidx[0] if n_p == 1 else -1
    floor_scale = np.exp(_lse(lw.ravel(), lw.size))
    n_max = min(max_features, n_f)
    n_out = 1 << n_max
    prob = np.empty((n_v, n_f))
    features = np.full((n_v, n_max), -1, dtype=np.int64)
    masses = np.zeros((n_v, n_out))
    entropy = np.zeros((n_v, n_out))
    truncation = np.zeros(n_v)

    n_q = k_max * n_l  # the belief's pairs with feature f, class c in rows (f·C + c)·Q + … (as `planner_scores`)
    first = _pair_arrays(n_f * n_c * n_q, dim)
    grid_n = 2 if n_p == 1 else 1
    grid, largest = shift_grid(n_p, grid_n)
    width = max(cap, k_max)
    n_r = width * n_l  # the pairs of a lattice product
    pairs = _pair_arrays(n_r, dim)
    work = _candidates(width * (1 + n_l * grid.shape[0]), np.empty(cap, dtype=np.int64))
    dd, gain = np.empty(dim), np.empty((1, dim, dim))

    g_lw = np.full((n_out, n_c, width), -np.inf)  # the lattice G_T, T a bit mask of the enumerated slots
    g_m, g_c = np.zeros((n_out, n_c, width, dim)), np.zeros((n_out, n_c, width, dim, dim))
    g_n = np.zeros((n_out, n_c), dtype=np.int64)
    w = np.zeros((n_out, n_c, width))
    sums = (
        np.empty((n_out, n_c)),
        np.empty((n_out, n_c, dim)),
        np.empty((n_out, n_c, dim, dim)),
        np.empty((n_out, n_c, dim, dim)),
        np.empty((n_out, n_c, n_p)),
        np.empty((n_out, n_c, n_p)),
    )
    coef_full, coef_det = np.empty((n_out, n_out)), np.empty((n_out, n_out))
    periodic = np.zeros(dim, dtype=np.bool_)
    for p in pidx:
        periodic[p] = True
    lin = np.empty(dim - n_p, dtype=np.int64)
    j = 0
    for a in range(dim):
        if not periodic[a]:
            lin[j] = a
            j += 1
    scratch = _scratch(n_c, dim, n_p)
    mass = scratch[0]
    belief = (lw, m, c, counts)
    rank, fixed_share, phi = np.empty(n_f), np.empty(n_f), np.empty(max(n_max, 1))
    fixed_detected, enumerated = np.empty(n_f, dtype=np.bool_), np.empty(n_f, dtype=np.bool_)

    for v in range(n_v):
        for f in range(n_f):  # eq. 2, the pairs kept for the first product of each feature
            gaussian = 0.0
            for cls in range(n_c):
                o = (f * n_c + cls) * n_q
                copies, share = _pair_setups(
                    m, c, cls, counts[cls], t_lw, t_m, t_c, v, f, pidx, wrap_log, first, o, lw, True
                )
                if copies > grid_n:
                    grid_n = copies
                    grid, largest = shift_grid(n_p, grid_n)
                gaussian += share
            prob[v, f] = floor[f] * floor_scale + gaussian
        size = width * (1 + n_l * grid.shape[0])
        if size > work[0].shape[0]:
            work = _candidates(size, work[4])

        count = 0  # the enumerated features: the most uncertain, by tie-rounded binary entropy
        for f in range(n_f):
            rank[f] = -1.0
            if epsilon < prob[v, f] < 1.0 - epsilon:
                rank[f] = _tie_key(_binary_entropy(prob[v, f]), tie_scale)
                count += 1
            enumerated[f] = False
        order = _descending(rank, n_f)
        n = min(n_max, count)
        for s in range(n):
            features[v, s] = order[s]
            enumerated[order[s]] = True
            phi[s] = floor[order[s]]
        for f in range(n_f):
            fixed_share[f] = 0.0 if enumerated[f] else min(prob[v, f], 1.0 - prob[v, f])
            fixed_detected[f] = prob[v, f] >= 0.5 and not enumerated[f]
        truncation[v] = _psum(fixed_share, n_f)

        root_is_belief = True  # G_∅: the belief × the fixed detected features, as the paper's eq. 5
        g0 = (g_lw[0], g_m[0], g_c[0], g_n[0])
        for f in range(n_f):
            if not fixed_detected[f]:
                continue
            for cls in range(n_c):
                if root_is_belief:
                    o = (f * n_c + cls) * n_q
                    _feature_product(
                        belief, cls, v, f, t_lw, log_floor, pidx, cap, tie_scale, first, o, grid, largest, work, g0
                    )
                    continue
                copies = _pair_setups(
                    g_m[0], g_c[0], cls, g_n[0, cls], t_lw, t_m, t_c, v, f, pidx, wrap_log, pairs, 0, g_lw[0], False
                )[0]
                grid_n, grid, largest, work = _room(copies, grid_n, grid, largest, n_p, n_r, width, work)
                _feature_product(
                    g0, cls, v, f, t_lw, log_floor, pidx, cap, tie_scale, pairs, 0, grid, largest, work, g0
                )
            root_is_belief = False
        if root_is_belief:
            for cls in range(n_c):
                g_n[0, cls] = counts[cls]
                for k in range(counts[cls]):
                    g_lw[0, cls, k] = lw[cls, k]
                    for a in range(dim):
                        g_m[0, cls, k, a] = m[cls, k, a]
                        for b in range(dim):
                            g_c[0, cls, k, a, b] = c[cls, k, a, b]

        n_t = 1 << n
        for t in range(1, n_t):  # G_T = G_{T∖f} × g_f, f the slot of T's highest bit (its parent comes first)
            top = 0
            while (t >> (top + 1)) > 0:
                top += 1
            parent, f = t ^ (1 << top), features[v, top]
            g_parent, g_t = (g_lw[parent], g_m[parent], g_c[parent], g_n[parent]), (g_lw[t], g_m[t], g_c[t], g_n[t])
            for cls in range(n_c):
                if parent == 0 and root_is_belief:  # the belief's pairs are set up
                    o = (f * n_c + cls) * n_q
                    _gaussian_product(
                        belief, cls, v, f, t_lw, pidx, cap, tie_scale, first, o, grid, largest, work, dd, gain, g_t
                    )
                    continue
                while pose:
                    copies = _pose_product(
                        g_parent, cls, v, f, t_lw, t_m, t_c, pose_p, cap, tie_scale, wrap_log, work, g_t
                    )
                    if copies < 0:
                        break
                    work = _candidates(max(2 * work[0].shape[0], n_r * (2 * copies + 1)), work[4])
                if pose:
                    continue
                copies = _pair_setups(
                    g_m[parent],
                    g_c[parent],
                    cls,
                    g_n[parent, cls],
                    t_lw,
                    t_m,
                    t_c,
                    v,
                    f,
                    pidx,
                    wrap_log,
                    pairs,
                    0,
                    g_lw[parent],
                    False,
                )[0]
                grid_n, grid, largest, work = _room(copies, grid_n, grid, largest, n_p, n_r, width, work)
                _gaussian_product(
                    g_parent, cls, v, f, t_lw, pidx, cap, tie_scale, pairs, 0, grid, largest, work, dd, gain, g_t
                )

        _moment_sums(g_lw, g_m, g_c, g_n, n_t, pidx, lin, w, sums)
        _coefficients(phi, n, True, coef_full)
        missing = False
        for o in range(n_t):  # the masses P(o | a) of the full posteriors; their entropies with negative information
            h = np.nan
            if negative:
                h = _outcome_entropy(coef_full, o, n_t, w, g_m, g_n, sums, pidx, lin, scratch)
                total = _psum(mass, n_c)
            else:
                total = 0.0
                for t in range(n_t):
                    for cls in range(n_c):
                        total += coef_full[o, t] * sums[0][t, cls]
            masses[v, o] = max(total, 0.0)
            entropy[v, o] = h
            missing = missing or (np.isnan(h) and masses[v, o] > 0.0)
        if missing:  # the detected-only posteriors (proper mixtures)
            _coefficients(phi, n, False, coef_det)
            for o in range(n_t):
                if np.isnan(entropy[v, o]) and masses[v, o] > 0.0:
                    entropy[v, o] = _outcome_entropy(coef_det, o, n_t, w, g_m, g_n, sums, pidx, lin, scratch)
        for o in range(n_t):
            if not masses[v, o] > 0.0:
                entropy[v, o] = 0.0
    return prob, features, masses, entropy, truncation


KERNELS = (expected_entropy,)


key_cache_on_sources(globals(), __file__)


def warm_up() -> dict[str, int]:
    """Compile (or load from numba's cache) these kernels on tiny inputs; returns {kernel: cache hits}."""
    from avp_cli.kernels.warm import constants, tiny_problem

    lw, m, c, counts, t_lw, t_m, t_c, floor, pidx = tiny_problem()
    for negative in (False, True):
        expected_entropy(
            lw, m, c, counts, t_lw, t_m, t_c, floor, np.log(floor), pidx, 4, 2, 1e-3, negative, constants()
        )
    return {kernel.py_func.__name__: sum(kernel.stats.cache_hits.values()) for kernel in KERNELS}
