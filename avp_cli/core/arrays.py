"""Batched array operations on Gaussian mixtures over ℝᵐ × Sⁿ: the layer under `GaussianMixture`.

A mixture here is three arrays: log-weights (..., K), means (..., K, D), covariances (..., K, D, D),
plus a periodic mask (D,) bool marking the angular dimensions (radians, period 2π). Leading batch
dimensions broadcast, so the planner can multiply all candidate viewpoints × features × component
pairs in one expression; padding components carry a −inf log-weight. Periodic dimensions are
*wrapped* Gaussians: a component stands for Σ_k N(x + 2πk; μ, Σ) restricted to [0, 2π); the sums over
the copies k keep as many as the width needs (`copies_per_side`), so they are exact for any variance.
The compiled kernels (`avp_cli.kernels`) mirror these functions; these stay the reference.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np

TWO_PI = 2.0 * np.pi
LOG_2PI = np.log(TWO_PI)
#: The 2π-copies a wrapped-Gaussian sum leaves out add up to less than this share of its copy at the
#: nearest alignment (see `copies_per_side`).
WRAP_TOLERANCE = 1e-16
#: Each left-out copy is below e^−WRAP_LOG of that copy; the factor 64 covers the sum over the tails.
WRAP_LOG = float(np.log(64.0 / WRAP_TOLERANCE))
#: A shifted copy in a product is dropped when its weight is below this share of the heaviest component's.
NEGLIGIBLE_COPY = 1e-12
#: Orders and choices among log-weights or squared distances compare them rounded to 1/TIE_SCALE, ties
#: going to the lower index: values equal up to rounding noise (e.g. the mirror images of a symmetric
#: prior, whose last bits depend on the libm) then give the same choices on every backend.
TIE_SCALE = 1e9


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angle(s) in radians wrapped to [-π, π] (rint is an order of magnitude faster than np.mod)."""
    a = np.asarray(a, dtype=float)
    return a - TWO_PI * np.rint(a * (1.0 / TWO_PI))


def wrap_diff(d: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Differences (..., D) with periodic dimensions wrapped to [-π, π) (a new array)."""
    d = np.array(d, dtype=float)
    pidx = np.flatnonzero(periodic)
    if pidx.size:
        d[..., pidx] = wrap_angle(d[..., pidx])
    return d


def wrap_point(x: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Points (..., D) with periodic dimensions wrapped to [0, 2π) (in place when x is a float array)."""
    x = np.asarray(x, dtype=float)
    pidx = np.flatnonzero(periodic)
    if pidx.size:
        a = x[..., pidx]
        a = a - TWO_PI * np.floor(a * (1.0 / TWO_PI))
        a[a >= TWO_PI] = 0.0  # a = -tiny rounds to 2π
        x[..., pidx] = a
    return x


def logsumexp(a: np.ndarray, axis=None, keepdims: bool = False) -> np.ndarray:
    """log Σ exp(a) along `axis`, stable, −inf for an all −inf slice (scipy's is slow on small arrays)."""
    a = np.asarray(a, dtype=float)
    m = np.max(a, axis=axis, keepdims=True) if a.size else np.array(-np.inf)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out if keepdims else (np.squeeze(out, axis=axis) if axis is not None else out.reshape(()))[()]


def tie_key(x: np.ndarray) -> np.ndarray:
    """x (...) rounded to the grid 1/TIE_SCALE (as floats): the sort key of tie-robust orders."""
    return np.rint(np.asarray(x, dtype=float) * TIE_SCALE)


def descending_order(x: np.ndarray) -> np.ndarray:
    """Indices (N,) sorting x (N,) by decreasing `tie_key`, ties (after rounding) in index order."""
    return np.argsort(-tie_key(x), kind="stable")


def top_indices(x: np.ndarray, k: int) -> np.ndarray:
    """Indices (..., k), ascending, of the k largest of x (..., N) along the last axis by `tie_key`, ties
    after rounding going to the lower index: a deterministic, tie-robust `argpartition`."""
    return np.sort(np.argsort(-tie_key(x), axis=-1, kind="stable")[..., :k], axis=-1)


def nearest(d2: np.ndarray) -> np.ndarray:
    """Row index (N,) of the smallest `tie_key` in each column of d2 (G, N), the first on ties."""
    return np.argmin(tie_key(d2), axis=0)


def shift_grid(periodic: np.ndarray, n: int) -> np.ndarray:
    """(S, D) array of 2π-shifts: every combination of {-n..n}·2π over the periodic dimensions, ordered by
    the sum of |multiples| (zero first), ties in lexicographic order (-1 before +1)."""
    return _cached_shift_grid(tuple(bool(p) for p in periodic), n)


@functools.lru_cache(maxsize=64)
def _cached_shift_grid(periodic: tuple[bool, ...], n: int) -> np.ndarray:
    idx = np.flatnonzero(periodic)
    combos = list(itertools.product(range(-n, n + 1), repeat=len(idx)))
    ks = np.array(combos, dtype=np.int64).reshape(len(combos), len(idx))
    shifts = np.zeros((len(ks), len(periodic)))
    if len(idx):
        shifts[:, idx] = TWO_PI * ks.astype(float)
    shifts = shifts[np.argsort(np.abs(ks).sum(axis=1), kind="stable")]
    shifts.setflags(write=False)
    return shifts


def wrap_precision(cov: np.ndarray, inv: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """λ (...) ≤ the smallest eigenvalue of the periodic block (Σ⁻¹)_PP of inverses inv (..., D, D) of
    covariances cov: exact for one periodic dim, 1/trace Σ_PP for more ((Σ⁻¹)_PP⁻¹ ≤ Σ_PP)."""
    pidx = np.flatnonzero(periodic)
    if pidx.size == 1:
        return inv[..., pidx[0], pidx[0]]
    return 1.0 / np.trace(cov[..., pidx[:, None], pidx], axis1=-2, axis2=-1)


def copies_per_side(lam: np.ndarray, beta: np.ndarray) -> int:
    """How many 2π-shifts n per periodic dimension (copies k ∈ {−n..n}^P) the sums
    Σ_k exp(−½ (d + 2πk)ᵀ Σ⁻¹ (d + 2πk)) of a batch need, the largest over it; λ (...) from
    `wrap_precision`, β (...) = |(Σ⁻¹ d)_P| with the periodic dims of d wrapped to [−π, π].

    Copy k's exponent exceeds copy 0's by at least ½(λt² − 2βt), t = 2π|k|: n is the least integer with
    that ≥ WRAP_LOG at t = 2π(n + 1), so every left-out copy is below e^−WRAP_LOG of copy 0 and (one
    periodic dim) all of them together below WRAP_TOLERANCE of it.
    """
    t = (beta + np.sqrt(beta * beta + 2.0 * lam * WRAP_LOG)) / lam
    return int(max(0.0, np.max(np.ceil(t / TWO_PI - 1.0), initial=0.0)))


def batch_copies(cov, inv, inv_d, periodic) -> int:
    """`copies_per_side` of covariances cov (..., D, D), inverses inv and inv_d = Σ⁻¹ d (..., D)."""
    pidx = np.flatnonzero(periodic)
    if pidx.size == 0:
        return 0
    b = inv_d[..., pidx]
    return copies_per_side(wrap_precision(cov, inv, periodic), np.sqrt((b * b).sum(-1)))


def inv_logdet(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse (..., D, D) and log-determinant (...) of symmetric positive-definite matrices (..., D, D).

    Cofactors for D ≤ 3, LAPACK above. `kernels.matrices._inv_logdet` / `_sym3_inverse` repeat these
    cofactors in the same order on one matrix as scalars (what the compiled kernels inline); this batched
    form stays the reference and the tests' oracle.
    """
    d = s.shape[-1]
    if d == 1:
        return 1.0 / s, np.log(s[..., 0, 0])
    if d == 2:
        a, b, c = s[..., 0, 0], s[..., 0, 1], s[..., 1, 1]
        det = a * c - b * b
        inv = np.stack([np.stack([c, -b], -1), np.stack([-b, a], -1)], -2) / det[..., None, None]
        return inv, np.log(det)
    if d == 3:
        # Cofactors of a symmetric 3×3 matrix: several times faster than batched LAPACK for small matrices.
        a, b, c, _, e, f, _, _, i = np.moveaxis(s.reshape(*s.shape[:-2], 9), -1, 0)
        A = e * i - f * f
        B = c * f - b * i
        C = b * f - c * e
        E = a * i - c * c
        F = b * c - a * f
        I = a * e - b * b
        det = a * A + b * B + c * C
        inv = np.stack([A, B, C, B, E, F, C, F, I], -1) / det[..., None]
        return inv.reshape(s.shape), np.log(det)
    sign, logdet = np.linalg.slogdet(s)
    return np.linalg.inv(s), logdet


def symmetrize(c: np.ndarray) -> np.ndarray:
    """½(C + Cᵀ) of matrices (..., D, D)."""
    return 0.5 * (c + np.swapaxes(c, -1, -2))


def log_gaussian_overlap(m1: np.ndarray, c1: np.ndarray, m2: np.ndarray, c2: np.ndarray, periodic: np.ndarray):
    """log Σ_shifts N(m1; m2 + shift, c1 + c2) for broadcastable (..., D) means and (..., D, D) covariances.

    This is log ∫ N(x; m1, c1) N(x; m2, c2) dx for wrapped Gaussians (periodic dims), every copy that
    matters summed (`copies_per_side`).
    """
    d = wrap_diff(m1 - m2, periodic)
    s = c1 + c2
    inv, logdet = inv_logdet(s)
    shifts = shift_grid(periodic, batch_copies(s, inv, matvec(inv, d), periodic))
    ds = d[..., None, :] + shifts  # (..., S, D)
    maha = np.einsum("...sd,...de,...se->...s", ds, inv, ds)
    return logsumexp(-0.5 * maha, axis=-1) - 0.5 * (m1.shape[-1] * LOG_2PI + logdet)


def matvec(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix–vector product (..., D, D) × (..., D) → (..., D), unrolled over D (small D is fast)."""
    out = a[..., :, 0] * v[..., None, 0]
    for j in range(1, v.shape[-1]):
        out = out + a[..., :, j] * v[..., None, j]
    return out


def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched matrix product (..., D, D) × (..., D, D), unrolled over D."""
    out = a[..., :, 0, None] * b[..., None, 0, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j, None] * b[..., None, j, :]
    return out


def pair_evidence(m1, c1, m2, c2, periodic):
    """log N(μ₂ + shift; μ₁, Σ₁ + Σ₂) for aligned pairs of components and their 2π-shifted copies.

    Args: means (..., D), covariances (..., D, D) of the two factors of each pair (any common batch
    shape); periodic (D,) bool. Returns (log-overlap (..., S), (Σ₁+Σ₂)⁻¹ (..., D, D), aligned
    difference μ₂ − μ₁ (..., D), shifts (S, D)). The S = (2n+1)^P copies (P periodic dims) are the second
    factor aligned to the nearest 2π-copy of the first, then shifted by `shift_grid(periodic, n)` with n
    from `copies_per_side` for the batch; index 0 is the nearest. Summed over the copies this is
    ∫ N_wrapped(x; μ₁, Σ₁) N_wrapped(x; μ₂, Σ₂) dx, to WRAP_TOLERANCE.
    """
    pidx = np.flatnonzero(periodic)
    d = m2 - m1
    d[..., pidx] = wrap_angle(d[..., pidx])
    s = c1 + c2
    inv, logdet = inv_logdet(s)
    inv_d = matvec(inv, d)
    maha = (d * inv_d).sum(-1)[..., None]
    shifts = shift_grid(periodic, batch_copies(s, inv, inv_d, periodic))
    if pidx.size:
        ks = shifts[:, pidx]  # (S, P)
        sub = inv[..., pidx[:, None], pidx]  # (..., P, P)
        cross = (inv_d[..., pidx, None] * ks.T).sum(-2)  # (..., S): shiftᵀ Σ⁻¹ d
        quad = (sub[..., None, :, :] * (ks[:, :, None] * ks[:, None, :])).sum((-1, -2))  # shiftᵀ Σ⁻¹ shift
        maha = maha + 2.0 * cross + quad
    return -0.5 * (m1.shape[-1] * LOG_2PI + logdet)[..., None] - 0.5 * maha, inv, d, shifts


def pair_posterior(m1, c1, inv, d, periodic):
    """Mean (..., D) and covariance (..., D, D) of N(μ₁, Σ₁)·N(μ₁ + d, Σ₂) given inv = (Σ₁+Σ₂)⁻¹ (eq. 8).

    Args: m1 (..., D), c1 (..., D, D), inv (..., D, D), d (..., D) (as returned by `pair_evidence`,
    plus a 2π-shift for a copy); periodic (D,) bool. The mean's periodic dims are wrapped to [0, 2π).
    """
    gain = matmul(c1, inv)
    mean = wrap_point(m1 + matvec(gain, d), periodic)
    return mean, symmetrize(c1 - matmul(gain, c1))


def pair_products(lw1, m1, c1, lw2, m2, c2, periodic):
    """Products of aligned pairs of components (eq. 8), with every 2π-shifted copy (see `pair_evidence`).

    Args: log-weights (...), means (..., D), covariances (..., D, D) of both factors (broadcastable);
    periodic (D,) bool. Returns log-weights (..., S), means (..., S, D), covariances (..., D, D)
    (shared by the copies), shifts (S, D).
    """
    log_n, inv, d, shifts = pair_evidence(m1, c1, m2, c2, periodic)
    pidx = np.flatnonzero(periodic)
    ks = shifts[:, pidx]  # (S, P)
    gain = matmul(c1, inv)
    mean = (m1 + matvec(gain, d))[..., None, :]  # the nearest alignment; the copies add gain · shift
    for j, p in enumerate(pidx):
        mean = mean + gain[..., None, :, p] * ks[:, j, None]
    return (lw1 + lw2)[..., None] + log_n, wrap_point(mean, periodic), symmetrize(c1 - matmul(gain, c1)), shifts


def product(lw1, m1, c1, lw2, m2, c2, periodic):
    """Componentwise product of two mixtures (eq. 7–8), batched over leading dimensions.

    Args: log-weights (..., K1) and (..., K2), means (..., K, D), covariances (..., K, D, D);
    periodic (D,) bool. Returns log-weights (..., K1·K2·S), means (..., K1·K2·S, D), covariances of the
    product, pairs in row-major (i, j) order, each with its S shifted copies (see `pair_products`), and
    the number of copies S (the first of each pair's copies is its nearest alignment).
    """
    lw, mean, cov, _ = pair_products(
        lw1[..., :, None],
        m1[..., :, None, :],
        c1[..., :, None, :, :],
        lw2[..., None, :],
        m2[..., None, :, :],
        c2[..., None, :, :, :],
        periodic,
    )
    n_s, dim = lw.shape[-1], m1.shape[-1]
    batch = lw.shape[:-3]
    k = lw.shape[-3] * lw.shape[-2] * n_s
    cov = np.broadcast_to(cov[..., None, :, :], (*cov.shape[:-2], n_s, dim, dim))
    return lw.reshape(*batch, k), mean.reshape(*batch, k, dim), cov.reshape(*batch, k, dim, dim), n_s


def moments_about(lw, m, c, periodic, ref):
    """Total log-weight, mean and covariance (eq. 9) of mixtures (..., K), periodic dims about `ref` (..., D).

    Deviations in periodic dims are taken as wrap(μ_k − ref), i.e. eq. 9 in the frame unwrapped at `ref`.
    """
    total = logsumexp(lw, axis=-1)
    w = np.exp(lw - total[..., None])[..., None, :]  # (..., 1, K); exp(−inf) = 0 for padding
    d = wrap_diff(m - ref[..., None, :], periodic)
    shift = (w @ d)[..., 0, :]
    dev = d - shift[..., None, :]
    cov = (w * np.swapaxes(dev, -1, -2)) @ dev  # Σ_k w_k dev_k dev_kᵀ
    if c is not None:
        dim = c.shape[-1]
        cov = cov + (w @ c.reshape(*c.shape[:-2], dim * dim))[..., 0, :].reshape(*c.shape[:-3], dim, dim)
    return total, wrap_point(ref + shift, periodic), symmetrize(cov)


def circular_reference(lw, m, periodic):
    """A reference point (..., D) for moments of mixtures lw (..., K), m (..., K, D): the weighted
    circular mean (mean resultant direction) in periodic dims, 0 elsewhere."""
    ref = np.zeros(m.shape[:-2] + m.shape[-1:])
    pidx = np.flatnonzero(periodic)
    if pidx.size:
        w = np.exp(lw - np.max(lw, axis=-1, keepdims=True))[..., None, :]
        ang = m[..., pidx]
        ref[..., pidx] = np.arctan2((w @ np.sin(ang))[..., 0, :], (w @ np.cos(ang))[..., 0, :])
    return ref


def merged_moments(lw, m, c, periodic):
    """Batched eq. 9: (total log-weight (...), mean (..., D), covariance (..., D, D)) of mixtures (..., K).

    With c None the components are points (weighted samples, particles).
    """
    return moments_about(lw, m, c, periodic, circular_reference(lw, m, periodic))


def merge_groups(
    lw: np.ndarray, m: np.ndarray, c: np.ndarray, periodic: np.ndarray, group: np.ndarray, leaders: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge components into groups moment-preservingly (eq. 9), periodic dims about each leader.

    Args: one mixture lw (K,), m (K, D), c (K, D, D); periodic (D,) bool; group (K,) int, the group of
    each component; leaders (G,) int, the component leading each group (no member outweighs its
    leader). Returns the merged mixture: log-weights (G,), means (G, D), covariances (G, D, D).
    """
    g, dim = leaders.size, m.shape[1]
    onehot = group[None, :] == np.arange(g)[:, None]  # (G, K)
    # No member outweighs its leader (leaders are taken in weight order): exp(lw − lw_leader) ≤ 1, no underflow.
    rel = np.where(onehot, np.exp(lw - lw[leaders][group])[None, :], 0.0)
    sums = rel.sum(axis=1)
    total = lw[leaders] + np.log(sums)
    w = rel / sums[:, None]  # (G, K), rows sum to 1
    d = wrap_diff(m - m[leaders][group], periodic)
    shift = w @ d  # (G, D)
    dev = d - shift[group]
    second = c + dev[:, :, None] * dev[:, None, :]
    cov = (w @ second.reshape(-1, dim * dim)).reshape(g, dim, dim)
    return total, wrap_point(m[leaders] + shift, periodic), symmetrize(cov)
