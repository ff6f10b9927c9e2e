"""Scalar helpers every kernel inlines: angle wrapping, tie keys, row copies, sums in numpy's order.

`_wrap_angle` / `_wrap_point` wrap to (−π, π] / [0, 2π) as `arrays.wrap_angle` / `wrap_point`; `_tie_key`
is `arrays.tie_key` (the rounded value every discrete choice compares); `_pairwise` and `_psum` sum in numpy's
pairwise order (blocks of ≤ 128 with 8 accumulators), `_lse` and `_log_sum` are log Σ exp as
`arrays.logsumexp` and `belief._log_sum`; `_descending` orders keys decreasingly, ties in index order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from avp_cli.core.arrays import LOG_2PI, TWO_PI
from avp_cli.kernels.cache import key_cache_on_sources

_INV_2PI = 1.0 / TWO_PI
_LOG_2PI_E = LOG_2PI + 1.0
_NEGLIGIBLE_TERM = 80.0  # terms below e⁻⁸⁰ of a sum's largest are skipped (far below rounding)


@njit(cache=True, inline="always")
def _wrap_angle(a):
    return a - TWO_PI * np.rint(a * _INV_2PI)


@njit(cache=True, inline="always")
def _wrap_point(a):
    a = a - TWO_PI * np.floor(a * _INV_2PI)
    return 0.0 if a >= TWO_PI else a


@njit(cache=True, inline="always")
def _copies_per_side(beta, lam, wrap_log):
    """`arrays.copies_per_side`: the 2π-copies per side a wrapped sum needs, for β = |Σ⁻¹d| over its periodic
    dims and precision λ along them (copies beyond t = (β + √(β² + 2λ·wrap_log))/λ are negligible)."""
    t = (beta + np.sqrt(beta * beta + 2.0 * lam * wrap_log)) / lam
    return max(0, int(np.ceil(t / TWO_PI - 1.0)))


@njit(cache=True, inline="always")
def _copy_shift(g):
    """The multiple k of 2π of copy g of one periodic dim in the grid's order 0, −1, +1, −2, … (`shift_grid`)."""
    k = (g + 1) // 2
    if g % 2 == 1:
        k = -k
    return k


@njit(cache=True, inline="always")
def _copy_log1(w, base, maha, xp, lam, k):
    """w + log N of the copy shifted by 2πk of a pair with one periodic dim p: base − ½(dᵀΣ⁻¹d + 2·(Σ⁻¹d)_p·2πk
    + (Σ⁻¹)_pp·(2πk)²), with maha = dᵀΣ⁻¹d, xp = (Σ⁻¹d)_p, lam = (Σ⁻¹)_pp (`pairs._copy_log`'s terms)."""
    ka = TWO_PI * k
    return w + (base - 0.5 * (maha + 2.0 * (xp * ka) + lam * (ka * (TWO_PI * k))))


@njit(cache=True, inline="always")
def _tie_key(x, scale):
    return np.rint(x * scale)


@njit(cache=True, inline="always")
def _copy1(src, dst):
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True, inline="always")
def _term(v, shift, expo):
    return np.exp(v - shift) if expo else v


@njit(cache=True, inline="always")
def _block(x, lo, n, shift, expo):
    """numpy's pairwise sum of a block of n ≤ 128 terms x[lo:lo+n] (8 accumulators)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += _term(x[i], shift, expo)
        return res
    r0, r1 = _term(x[lo], shift, expo), _term(x[lo + 1], shift, expo)
    r2, r3 = _term(x[lo + 2], shift, expo), _term(x[lo + 3], shift, expo)
    r4, r5 = _term(x[lo + 4], shift, expo), _term(x[lo + 5], shift, expo)
    r6, r7 = _term(x[lo + 6], shift, expo), _term(x[lo + 7], shift, expo)
    i = 8
    while i < n - n % 8:
        r0 += _term(x[lo + i], shift, expo)
        r1 += _term(x[lo + i + 1], shift, expo)
        r2 += _term(x[lo + i + 2], shift, expo)
        r3 += _term(x[lo + i + 3], shift, expo)
        r4 += _term(x[lo + i + 4], shift, expo)
        r5 += _term(x[lo + i + 5], shift, expo)
        r6 += _term(x[lo + i + 6], shift, expo)
        r7 += _term(x[lo + i + 7], shift, expo)
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += _term(x[lo + i], shift, expo)
        i += 1
    return res


@njit(cache=True)
def _pairwise(x, n, shift, expo):
    """Σ x[:n] (Σ exp(x[:n] − shift) when expo) in numpy's pairwise order (np.sum along a contiguous axis):
    blocks of ≤ 128, halves (rounded to multiples of 8) added as numpy's recursion adds them (here with an
    explicit stack)."""
    if n <= 128:
        return _block(x, 0, n, shift, expo)
    lo_s, n_s, state = np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64)
    values = np.empty(64)
    top, n_values = 0, 0
    lo_s[0], n_s[0], state[0] = 0, n, 0
    while top >= 0:
        lo, size = lo_s[top], n_s[top]
        half = size // 2
        half -= half % 8
        if size <= 128:
            values[n_values] = _block(x, lo, size, shift, expo)
            n_values += 1
            top -= 1
        elif state[top] == 0:
            state[top] = 1
            top += 1
            lo_s[top], n_s[top], state[top] = lo, half, 0
        elif state[top] == 1:
            state[top] = 2
            top += 1
            lo_s[top], n_s[top], state[top] = lo + half, size - half, 0
        else:
            values[n_values - 2] = values[n_values - 2] + values[n_values - 1]
            n_values -= 1
            top -= 1
    return values[0]


@njit(cache=True)
def _descending(keys, n):
    """Indices (n,) sorting keys[:n] decreasingly, ties in index order (a stable insertion sort: n is small)."""
    order = np.arange(n)
    for i in range(1, n):
        j, item = i, order[i]
        while j > 0 and keys[order[j - 1]] < keys[item]:
            order[j] = order[j - 1]
            j -= 1
        order[j] = item
    return order


@njit(cache=True)
def _psum(x, n):
    return _pairwise(x, n, 0.0, False)


@njit(cache=True)
def _lse(x, n):
    """log Σ exp(x[:n]) as `arrays.logsumexp`: −inf when empty or all −inf."""
    mx = -np.inf
    for i in range(n):
        if x[i] > mx:
            mx = x[i]
    if not np.isfinite(mx):
        mx = 0.0
    return np.log(_pairwise(x, n, mx, True)) + mx


@njit(cache=True)
def _log_sum(v, n):
    """log Σ exp(v[:n]) of a few class totals as `belief._log_sum` (sequential)."""
    top = -np.inf
    for i in range(n):
        top = max(top, v[i])
    if not np.isfinite(top):
        return top
    s = 0.0
    for i in range(n):
        s += np.exp(v[i] - top)
    return top + np.log(s)


key_cache_on_sources(globals(), __file__)
