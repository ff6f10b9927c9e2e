"""The kernels' scalar helpers against the numpy reference they stand in for: the symmetric 3×3 inverse
(`arrays.inv_logdet`, to the bit), the copies per side (`arrays.copies_per_side`), a copy's shift (the order
of `arrays.shift_grid`) and log term (the general `pairs._copy_log`), the pose gain and covariance (matrix
products) and the in-place symmetrisation (`arrays.symmetrize`)."""

from __future__ import annotations

import numpy as np
import pytest

from avp_cli.core import arrays
from avp_cli.kernels import matrices, pairs, scalars


def _spd(rng, d=3, scale=1.0):
    a = rng.normal(size=(d, d)) * scale
    return a @ a.T + 0.1 * scale**2 * np.eye(d)


@pytest.mark.parametrize("seed", range(20))
def test_sym3_inverse_is_the_references_cofactor_inverse(seed):
    s = _spd(np.random.default_rng(seed), scale=10.0 ** (seed % 5 - 2))
    inv, logdet = arrays.inv_logdet(s)
    v00, v01, v02, v11, v12, v22, det = matrices._sym3_inverse(s[0, 0], s[0, 1], s[0, 2], s[1, 1], s[1, 2], s[2, 2])
    got = np.array([[v00, v01, v02], [v01, v11, v12], [v02, v12, v22]])
    np.testing.assert_array_equal(got, inv)  # the same operations: the same bits
    assert np.log(det) == logdet
    np.testing.assert_allclose(got, np.linalg.inv(s), rtol=1e-9, atol=0)
    np.testing.assert_allclose(det, np.linalg.det(s), rtol=1e-12)


def test_copies_per_side_is_the_references():
    for beta in (0.0, 0.3, 1.0, 4.0, 25.0, 300.0):
        for lam in (1e-3, 0.05, 0.5, 2.0, 40.0):
            want = arrays.copies_per_side(np.array([lam]), np.array([beta]))
            assert scalars._copies_per_side(beta, lam, arrays.WRAP_LOG) == want, (beta, lam)


def test_copy_shift_follows_the_shift_grid():
    grid = arrays.shift_grid(np.array([True]), 5) / arrays.TWO_PI
    assert [scalars._copy_shift(g) for g in range(len(grid))] == [int(round(k)) for k in grid[:, 0]]
    assert [scalars._copy_shift(g) for g in range(5)] == [0, -1, 1, -2, 2]


@pytest.mark.parametrize("p", [0, 1, 2])
def test_copy_log1_is_the_general_copy_log(p):
    rng = np.random.default_rng(p)
    inv = np.linalg.inv(_spd(rng, scale=0.4))
    d = rng.normal(size=3)
    inv_d = inv @ d
    maha = float(d @ inv_d)
    pidx = np.array([p], dtype=np.int64)
    grid, _ = pairs.shift_grid(1, 4)
    for g in range(grid.shape[0]):
        want = 0.7 + pairs._copy_log(inv, inv_d, pidx, grid, g, -1.3, maha)
        got = scalars._copy_log1(0.7, -1.3, maha, inv_d[p], inv[p, p], scalars._copy_shift(g))
        np.testing.assert_allclose(got, want, rtol=1e-14)
        # and the log density itself: the copy's difference d + 2πk along p
        dk = d.copy()
        dk[p] += arrays.TWO_PI * scalars._copy_shift(g)
        np.testing.assert_allclose(got, 0.7 - 1.3 - 0.5 * dk @ inv @ dk, rtol=1e-12)


@pytest.mark.parametrize("seed", range(10))
def test_gain_cov3_is_the_matrix_products(seed):
    rng = np.random.default_rng(100 + seed)
    c1, c2 = _spd(rng), _spd(rng)
    inv = np.linalg.inv(c1 + c2)
    out = matrices._gain_cov3(*c1.ravel(), *inv.ravel())
    gain = c1 @ inv
    cov = c1 - gain @ c1
    cov = 0.5 * (cov + cov.T)
    np.testing.assert_allclose(np.reshape(out[:9], (3, 3)), gain, rtol=1e-12, atol=1e-14)
    want = [cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2], cov[2, 2]]
    np.testing.assert_allclose(out[9:], want, rtol=1e-10, atol=1e-13)
    # the product's covariance is c1 (c1 + c2)⁻¹ c2
    np.testing.assert_allclose(cov, c1 @ inv @ c2, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("d", [1, 2, 3, 5])
def test_symmetrize_is_the_references(d):
    x = np.random.default_rng(d).normal(size=(d, d))
    want = arrays.symmetrize(x)
    matrices._symmetrize(x)
    np.testing.assert_array_equal(x, want)
