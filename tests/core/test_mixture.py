"""GaussianMixture against references that do not share its code: scipy.stats, grids, Monte Carlo."""

import numpy as np
import pytest
from helpers.wrapped import fourier_wrapped_normal, periodic_grid
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from avp_cli import GaussianMixture

TWO_PI = 2 * np.pi


def ref_pdf(x, weights, means, covs, periodic, n_wrap=8):
    """Independent reference: Σ_k w_k Σ_shifts N(x + shift; μ_k, Σ_k) with scipy, many shifts."""
    x = np.atleast_2d(x)
    pidx = np.flatnonzero(periodic)
    grids = np.meshgrid(*[np.arange(-n_wrap, n_wrap + 1)] * len(pidx), indexing="ij")
    shifts = np.zeros((grids[0].size if pidx.size else 1, len(periodic)))
    for j, g in zip(pidx, grids, strict=True):
        shifts[:, j] = TWO_PI * g.ravel()
    out = np.zeros(len(x))
    for w, m, c in zip(weights, means, covs, strict=True):
        for s in shifts:
            out += w * stats.multivariate_normal(m, c).pdf(x + s).reshape(len(x))
    return out


def gm1(weights, means, stds, periodic):
    return GaussianMixture(weights, np.array(means)[:, None], (np.array(stds) ** 2)[:, None, None], [periodic])


def test_pdf_matches_scipy_linear():
    rng = np.random.default_rng(1)
    w = np.array([0.2, 1.3])
    m = rng.normal(size=(2, 3))
    a = rng.normal(size=(2, 3, 3))
    c = a @ a.transpose(0, 2, 1) + 0.5 * np.eye(3)
    gm = GaussianMixture(w, m, c)
    x = rng.normal(size=(50, 3))
    expected = w[0] * stats.multivariate_normal(m[0], c[0]).pdf(x) + w[1] * stats.multivariate_normal(m[1], c[1]).pdf(x)
    np.testing.assert_allclose(gm.pdf(x), expected, rtol=1e-10)
    np.testing.assert_allclose(gm.logpdf(x), np.log(expected), rtol=1e-10)


def test_wrapped_pdf_matches_many_shift_sum_and_integrates_to_one():
    p = np.array([False, True])
    w, m = np.array([1.0]), np.array([[0.0, np.deg2rad(350)]])
    c = np.array([[[1.0, 0.3], [0.3, 1.5**2]]])
    gm = GaussianMixture(w, m, c, p)
    x = np.column_stack([np.linspace(-2, 2, 41), np.linspace(0, TWO_PI, 41, endpoint=False)])
    np.testing.assert_allclose(gm.pdf(x), ref_pdf(x, w, m, c, p), rtol=1e-6)
    g1 = gm1([1.0], [np.deg2rad(350)], [1.5], True)
    total, _ = integrate.quad(lambda t: g1.pdf([[t]])[0], 0, TWO_PI, limit=200)
    assert total == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize(
    "ma, sa, mb, sb",
    [
        (350, 0.3, 10, 0.4),  # means straddling the cut
        (350, 2.0, 10, 1.5),  # wide components: the nearest copy alone is not enough
        (180, 0.5, 200, 0.2),
        (5, 1.0, 300, 0.3),
    ],
)
def test_periodic_product_is_pointwise_product_and_evidence_is_integral(ma, sa, mb, sb):
    a = gm1([0.7, 0.3], [np.deg2rad(ma), np.deg2rad(ma + 90)], [sa, 0.5], True)
    b = gm1([2.0], [np.deg2rad(mb)], [sb], True)
    prod = a.product(b)
    t = np.linspace(0, TWO_PI, 721)[:, None]
    ra = ref_pdf(t, a.weights, a.means, a.covariances, a.periodic)
    rb = ref_pdf(t, b.weights, b.means, b.covariances, b.periodic)
    np.testing.assert_allclose(prod.pdf(t), ra * rb, rtol=1e-10, atol=1e-12 * (ra * rb).max())  # NEGLIGIBLE_COPY
    evidence = integrate.trapezoid(ra * rb, t[:, 0])
    assert prod.total_weight == pytest.approx(evidence, rel=1e-10)


def test_naive_linear_product_across_the_cut_would_be_wrong():
    a = gm1([1.0], [np.deg2rad(350)], [0.1], True)
    b = gm1([1.0], [np.deg2rad(10)], [0.1], True)
    prod = a.product(b)
    # The product peaks at 0°, not at the arithmetic 180° of a naive linear product of the means.
    assert np.angle(np.exp(1j * prod.mode()[0])) == pytest.approx(0.0, abs=1e-9)
    # Its weight is ∫ N·N = N(20°; 0, 2·0.1²), the overlap across the cut.
    assert prod.total_weight == pytest.approx(stats.norm(0, np.sqrt(0.02)).pdf(np.deg2rad(20)), rel=1e-9)


def test_product_3d_against_grid_integration():
    p = np.array([False, False, True])
    rng = np.random.default_rng(3)
    a = GaussianMixture(
        [0.6, 0.4], [[0.1, -0.2, 6.0], [0.5, 0.3, 0.5]], [np.diag([0.3, 0.2, 0.5]), np.diag([0.2, 0.4, 0.8])], p
    )
    b = GaussianMixture([1.5], [[0.3, 0.0, 0.2]], [np.array([[0.5, 0.1, 0], [0.1, 0.4, 0.05], [0, 0.05, 1.2]])], p)
    prod = a.product(b)
    xs = np.linspace(-3, 3, 61)
    ts = np.linspace(0, TWO_PI, 60, endpoint=False)
    g = np.stack(np.meshgrid(xs, xs, ts, indexing="ij"), -1).reshape(-1, 3)
    f = ref_pdf(g, a.weights, a.means, a.covariances, p, 3) * ref_pdf(g, b.weights, b.means, b.covariances, p, 3)
    cell = (xs[1] - xs[0]) ** 2 * (ts[1] - ts[0])
    assert prod.total_weight == pytest.approx(f.sum() * cell, rel=1e-3)
    x = np.column_stack([rng.uniform(-1, 1, (30, 2)), rng.uniform(0, TWO_PI, 30)])
    np.testing.assert_allclose(
        prod.pdf(x),
        ref_pdf(x, a.weights, a.means, a.covariances, p, 3) * ref_pdf(x, b.weights, b.means, b.covariances, p, 3),
        rtol=1e-6,
    )


def test_merge_is_circular():
    gm = gm1([1.0, 1.0], [np.deg2rad(350), np.deg2rad(10)], [0.1, 0.1], True)
    m = gm.merged()
    assert m.means[0, 0] == pytest.approx(0.0, abs=1e-12) or m.means[0, 0] == pytest.approx(TWO_PI, abs=1e-12)
    assert m.covariances[0, 0, 0] == pytest.approx(0.01 + np.deg2rad(10) ** 2)
    assert m.total_weight == pytest.approx(2.0)


def test_merge_matches_eq9_by_hand():
    w = np.array([0.2, 0.5, 0.3])
    mu = np.array([[0.0, 1.0], [2.0, -1.0], [1.0, 0.5]])
    cov = np.array([np.eye(2) * 0.5, np.diag([1.0, 2.0]), [[1.0, 0.2], [0.2, 0.3]]])
    m = GaussianMixture(w, mu, cov).merged()
    wn = w / w.sum()
    mean = (wn[:, None] * mu).sum(0)
    expected = sum(wn[k] * (cov[k] + np.outer(mu[k] - mean, mu[k] - mean)) for k in range(3))
    np.testing.assert_allclose(m.means[0], mean)
    np.testing.assert_allclose(m.covariances[0], expected)


def test_sample_moments_match_merged():
    p = np.array([False, True])
    gm = GaussianMixture([0.3, 0.7], [[0.0, 0.2], [1.0, 6.0]], [np.diag([0.2, 0.05]), np.diag([0.1, 0.02])], p)
    x = gm.sample(200_000, np.random.default_rng(5))
    assert x[:, 1].min() >= 0 and x[:, 1].max() < TWO_PI
    merged = gm.merged()
    assert x[:, 0].mean() == pytest.approx(merged.means[0, 0], abs=0.01)
    ang = np.angle(np.exp(1j * (x[:, 1] - merged.means[0, 1])))
    assert ang.mean() == pytest.approx(0.0, abs=0.01)
    assert np.var(ang) == pytest.approx(merged.covariances[0, 1, 1], rel=0.02)


def test_mode_against_grid():
    gm = gm1([0.45, 0.55], [np.deg2rad(20), np.deg2rad(300)], [0.4, 0.9], True)
    t = np.linspace(0, TWO_PI, 200_001)[:, None]
    best = t[np.argmax(ref_pdf(t, gm.weights, gm.means, gm.covariances, gm.periodic))][0]
    assert gm.mode()[0] == pytest.approx(best, abs=1e-4)
    lin = GaussianMixture([1.0, 1.2], [[0.0, 0.0], [3.0, 1.0]], [np.eye(2), np.diag([0.5, 2.0])])
    xs = np.linspace(-2, 5, 701)
    grid = np.stack(np.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    np.testing.assert_allclose(lin.mode(), grid[np.argmax(lin.pdf(grid))], atol=0.011)


@st.composite
def mixtures(draw, max_k=12, periodic=(False, False, True)):
    k = draw(st.integers(1, max_k))
    seed = draw(st.integers(0, 2**31))
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(k, 3, 3)) * draw(st.floats(0.05, 1.0))
    cov = a @ a.transpose(0, 2, 1) + 1e-3 * np.eye(3)
    means = np.column_stack([rng.uniform(-2, 2, (k, 2)), rng.uniform(0, TWO_PI, k)])
    w = rng.uniform(0.01, 1, k) * 10.0 ** draw(st.integers(-300, 2))
    return GaussianMixture(w, means, cov, np.array(periodic))


@given(mixtures())
@settings(max_examples=60, deadline=None)
def test_merge_preserves_weight_and_moments_invariant(gm):
    merged = gm.merged()
    assert merged.total_weight == pytest.approx(gm.total_weight, rel=1e-9)
    # Moments are preserved: merging a merge changes nothing, and both are finite.
    again = merged.merged()
    np.testing.assert_allclose(again.covariances, merged.covariances, rtol=1e-9, atol=1e-12)
    assert np.all(np.isfinite(merged.covariances))


@given(mixtures(max_k=40), st.integers(1, 10), st.floats(0.0, 3.0))
@settings(max_examples=80, deadline=None)
def test_reduced_respects_cap_and_keeps_total_weight(gm, cap, gate):
    r = gm.reduced(cap, prune_below=1e-3, merge_distance=gate)
    assert 1 <= r.n_components <= cap
    assert r.log_total_weight == pytest.approx(gm.log_total_weight, abs=1e-9)
    assert np.all(np.isfinite(r.means)) and np.all(np.isfinite(r.covariances))
    np.linalg.cholesky(r.covariances)


@given(mixtures(max_k=6), st.floats(0.0, TWO_PI))
@settings(max_examples=40, deadline=None)
def test_broad_likelihood_leaves_the_prior_nearly_unchanged(gm, angle):
    # A likelihood with σ = 1000 is nearly constant over the prior: the linear moments must not move.
    broad = GaussianMixture([1.0], [[0.0, 0.0, angle]], [np.diag([1e6, 1e6, 1e6])], gm.periodic)
    post = gm.product(broad).normalized()
    prior = gm.normalized()
    np.testing.assert_allclose(post.merged().means[0, :2], prior.merged().means[0, :2], atol=1e-4)
    np.testing.assert_allclose(
        post.merged().covariances[0, :2, :2], prior.merged().covariances[0, :2, :2], rtol=1e-3, atol=1e-5
    )


def test_tiny_weights_and_near_singular_covariances_stay_finite():
    p = np.array([False, False, True])
    cov = np.array([np.diag([1e-9, 1.0, 0.1]), np.eye(3)])
    gm = GaussianMixture([1e-300, 1e-300], [[0, 0, 0.1], [0.5, 0, 6.2]], cov, p)
    prod = gm.product(gm)
    for out in (prod, prod.reduced(2), gm.merged(), gm.normalized()):
        assert np.all(np.isfinite(out.log_weights)) and np.all(np.isfinite(out.covariances))
    assert np.isfinite(gm.logpdf([[0, 0, 0.1]])).all()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (
            dict(weights=[1.0], means=[[0.0, 0.0]], covariances=[[[1.0, 0.5], [0.4, 1.0]]]),
            "covariance 0 is not symmetric",
        ),
        (
            dict(weights=[1.0], means=[[0.0, 0.0]], covariances=[[[1.0, 2.0], [2.0, 1.0]]]),
            "covariance 0 is not positive definite",
        ),
        (
            dict(weights=[1.0, 1.0], means=[[0.0, 0.0]], covariances=[np.eye(2)]),
            "means must have shape (K, D) with K=2",
        ),
        (dict(weights=[1.0], means=[[0.0, 0.0]], covariances=[np.eye(3)]), "covariances must have shape (1, 2, 2)"),
        (dict(weights=[-1.0], means=[[0.0, 0.0]], covariances=[np.eye(2)]), "weights must be finite and non-negative"),
        (
            dict(weights=[1.0], means=[[0.0, 0.0]], covariances=[np.eye(2)], periodic=[True]),
            "periodic must have shape (2,)",
        ),
    ],
)
def test_bad_input_is_a_clear_value_error(kwargs, message):
    with pytest.raises(ValueError) as err:
        GaussianMixture(**kwargs)
    assert message in str(err.value)


def test_product_refuses_mismatched_periodic_masks():
    a = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)], [False, True])
    b = GaussianMixture([1.0], [[0.0, 0.0]], [np.eye(2)], [False, False])
    with pytest.raises(ValueError, match=r"periodic masks differ: \[False, True\] vs \[False, False\]"):
        a.product(b)


@given(mixtures(max_k=40, periodic=(False, False, False)), st.integers(1, 10), st.floats(0.0, 3.0))
@settings(max_examples=60, deadline=None)
def test_reduced_preserves_the_overall_mean_and_covariance(gm, cap, gate):
    # Every group merge is moment-preserving (eq. 9), so without pruning the whole mixture's first two
    # moments survive the reduction exactly (linear dimensions: no wrapping involved).
    r = gm.reduced(cap, prune_below=0.0, merge_distance=gate)
    np.testing.assert_allclose(r.merged().means, gm.merged().means, atol=1e-9)
    np.testing.assert_allclose(r.merged().covariances, gm.merged().covariances, rtol=1e-7, atol=1e-9)


# ---- wrapped sums exact for any width ------------------------------------------------------------------


def test_a_very_wide_wrapped_normal_is_uniform():
    t = np.linspace(0, TWO_PI, 37)
    np.testing.assert_allclose(gm1([1.0], [1.0], [100.0], True).pdf(t[:, None]), 1 / TWO_PI, rtol=1e-13)


@pytest.mark.parametrize("sigma", [0.3, 1.0, 2.0, 2.5, 3.0, 5.0, 10.0, 100.0])
def test_wrapped_pdf_against_the_fourier_series(sigma):
    t = np.linspace(0, TWO_PI, 73)
    # the series cancels down to ~1e-16 absolute in the tails of a narrow component
    np.testing.assert_allclose(
        gm1([1.0], [0.4], [sigma], True).pdf(t[:, None]), fourier_wrapped_normal(t, 0.4, sigma), rtol=1e-12, atol=1e-15
    )


@pytest.mark.parametrize("sigma", np.geomspace(0.01, 100.0, 9))
def test_wrapped_pdf_integrates_to_one(sigma):
    n = int(np.clip(2 ** np.ceil(np.log2(40 * TWO_PI / sigma)), 256, 65536))
    t = periodic_grid(n)
    total = gm1([1.0], [6.0], [sigma], True).pdf(t[:, None]).sum() * (TWO_PI / n)
    assert total == pytest.approx(1.0, abs=1e-12)


def test_huber_lower_bound_of_a_wide_component_is_at_most_log_2pi():
    from avp_cli.core import entropy

    gm = gm1([1.0], [2.0], [3.0], True)
    # one component: −log N_wrapped(μ; μ, 2σ²), here from the Fourier series
    assert entropy.huber_lower_bound(gm) == pytest.approx(
        -np.log(fourier_wrapped_normal(0.0, 0.0, 3.0 * np.sqrt(2))), rel=1e-12
    )
    t = periodic_grid(4096)
    p = fourier_wrapped_normal(t, 2.0, 3.0)
    true_entropy = -(p * np.log(p)).sum() * (TWO_PI / t.size)
    assert entropy.huber_lower_bound(gm) <= true_entropy <= np.log(TWO_PI)


def test_evidence_of_two_wide_factors_is_their_overlap():
    a, b = gm1([1.0], [0.3], [2.5], True), gm1([1.0], [2.0], [2.5], True)
    prod = a.product(b)
    t = periodic_grid(4096)
    fa, fb = fourier_wrapped_normal(t, 0.3, 2.5), fourier_wrapped_normal(t, 2.0, 2.5)
    assert prod.total_weight == pytest.approx((fa * fb).sum() * (TWO_PI / t.size), rel=1e-12)
    np.testing.assert_allclose(prod.pdf(t[::64, None]), (fa * fb)[::64], rtol=1e-11)


def test_wrapped_sums_with_a_correlated_linear_dimension():
    """θ wide and correlated with x: far along x the copies that matter are not the ones next to θ − μ."""
    p = np.array([False, True])
    c = np.array([[[1.0, 0.9 * 3.0], [0.9 * 3.0, 3.0**2]]])
    gm = GaussianMixture([1.0], [[0.0, 1.0]], c, p)
    x = np.column_stack([np.linspace(-4, 4, 33), np.linspace(0, TWO_PI, 33)])
    np.testing.assert_allclose(gm.pdf(x), ref_pdf(x, [1.0], gm.means, c, p, n_wrap=40), rtol=1e-11)
    xs, ts = np.linspace(-9, 9, 721), periodic_grid(256)
    g = np.stack(np.meshgrid(xs, ts, indexing="ij"), -1).reshape(-1, 2)
    total = gm.pdf(g).sum() * (xs[1] - xs[0]) * (TWO_PI / ts.size)
    assert total == pytest.approx(1.0, abs=1e-9)
