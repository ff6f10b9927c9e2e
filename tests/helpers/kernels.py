"""Generated problems for the kernels against numpy: a belief, a likelihood table and an observation over
D = 1…4 dims with any periodic mask, and the comparison of two beliefs' arrays."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering import backend as B
from avp_cli.filtering.belief import Belief
from avp_cli.models.likelihood import LikelihoodTable

TOL = dict(rtol=1e-12, atol=1e-12)


def assert_same_belief(a: B.BeliefArrays, b: B.BeliefArrays) -> None:
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_allclose(a.log_totals, b.log_totals, **TOL)
    for c, n in enumerate(b.counts):
        np.testing.assert_allclose(a.log_weights[c, :n], b.log_weights[c, :n], **TOL)
        np.testing.assert_allclose(a.means[c, :n], b.means[c, :n], **TOL)
        np.testing.assert_allclose(a.covariances[c, :n], b.covariances[c, :n], **TOL)


def spd(rng, dim, low, high):
    q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
    return (q * rng.uniform(low, high, dim)) @ q.T


@st.composite
def problems(draw):
    """A belief, a likelihood table and an observation over D = 1…4 dims with any periodic mask."""
    dim = draw(st.integers(1, 4))
    periodic = np.array(draw(st.lists(st.booleans(), min_size=dim, max_size=dim)))
    # at most two periodic dims: the numpy reference holds (2n + 1)^P copies of every pair at once, and four
    # wide periodic dims in the planner's products can ask it for tens of GB
    periodic[np.flatnonzero(periodic)[2:]] = False
    seed = draw(st.integers(0, 2**32 - 1))
    n_c, n_v, n_f, n_l = (draw(st.integers(1, n)) for n in (2, 3, 3, 3))
    rng = np.random.default_rng(seed)

    def means(shape):
        x = rng.uniform(-1.0, 1.0, (*shape, dim))
        cut = rng.uniform(-0.3, 0.3, shape)[..., None]  # angles near the 0/2π cut
        return np.where(periodic, np.mod(np.where(rng.random((*shape, 1)) < 0.5, cut, x * np.pi), 2 * np.pi), x)

    k = draw(st.integers(1, 12))
    counts = rng.integers(1, k + 1, n_c)
    counts[0] = k
    lw = np.full((n_c, k), -np.inf)
    for c in range(n_c):
        lw[c, : counts[c]] = np.log(10.0 ** rng.uniform(-300, 0, counts[c]))
    m = means((n_c, k))
    # with one periodic dim some components up to 10 rad wide (copies grow as (2n + 1)^P with P periodic dims)
    wide = 1.0 + 99.0 * periodic * (periodic.sum() == 1) * (rng.random((n_c, k, dim)) < 0.2)
    cov = np.array([[spd(rng, dim, 0.02, 1.5) for _ in range(k)] for _ in range(n_c)])
    cov = cov * np.sqrt(wide[..., :, None] * wide[..., None, :])
    mixtures = [
        GaussianMixture.from_log_weights(lw[c, : counts[c]], m[c, : counts[c]], cov[c, : counts[c]], periodic)
        for c in range(n_c)
    ]
    belief = B.BeliefArrays.from_belief(Belief(mixtures, [str(c) for c in range(n_c)]))
    t_lw = np.log(rng.uniform(0.05, 1.0, (n_c, n_v, n_f, n_l)) * 0.5)
    t_lw[rng.random(t_lw.shape) < 0.25] = -np.inf  # padding and features an object does not carry
    t_cov = np.array([spd(rng, dim, 0.05, 3.0) for _ in range(t_lw.size)]).reshape(*t_lw.shape, dim, dim)
    t_wide = 1.0 + 24.0 * periodic * (periodic.sum() == 1) * (rng.random((*t_lw.shape, dim)) < 0.2)
    t_cov = t_cov * np.sqrt(t_wide[..., :, None] * t_wide[..., None, :])
    table = LikelihoodTable(
        tuple(map(str, range(n_c))),
        tuple(map(str, range(n_f))),
        rng.uniform(0.0, 0.2, n_f) * (rng.random(n_f) < 0.8),
        t_lw,
        means(t_lw.shape),
        t_cov,
        periodic,
    )
    detected = rng.random(n_f) < 0.7
    reduction = (int(rng.integers(1, 8)), float(rng.choice([0.0, 1e-4, 1e-2])), float(rng.uniform(0.2, 2.0)))
    return belief, table, int(rng.integers(n_v)), detected, reduction, int(rng.integers(1, 30))


def assert_same_trials(runs: dict, atol: float) -> None:
    """`runs` (backend → the `run_trial_thresholds` results of the same trials) agree on both backends: the same
    sequences, stops and objects, poses and stds within `atol`; and the trials took views (≥ 2 per trial)."""
    views = 0
    for a, b in zip(runs["numpy"], runs["numba"], strict=True):
        for x, y in zip(a, b, strict=True):
            assert x.sequence == y.sequence and x.stopped_by == y.stopped_by and x.est_object == y.est_object
            np.testing.assert_allclose(x.est_pose, y.est_pose, rtol=0, atol=atol)
            np.testing.assert_allclose(x.est_std, y.est_std, rtol=0, atol=atol)
            views += len(x.sequence)
    assert views >= 2 * len(runs["numpy"])
