"""The compiled particle filter, its criteria and the Gaussian-mixture sampling against the numpy reference
(filter steps with resampling on hand-made tables in D = 2 and the pose D = 3, the same rng stream), the Parzen
sums against a brute-force double loop, and whole trials of every peer on both backends."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.kernels import assert_same_trials
from scipy import stats

from avp_cli import Belief, GaussianMixture
from avp_cli.core.arrays import wrap_angle
from avp_cli.filtering import backend as B
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.filtering.estimators.particles import ParticleEstimator, parzen
from avp_cli.kernels import particles as kp
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.methods import Method
from avp_cli.planning.mutual_information import MutualInformationCriterion, gmm_sample
from avp_cli.planning.particle_entropy import ParticleEntropyCriterion
from avp_cli.run.trials import run_trial_thresholds

TOL = dict(rtol=1e-10, atol=1e-10)


@pytest.fixture(scope="module", autouse=True)
def compiled():
    kp.warm_up()


def _table(periodic, n_classes=2):
    """A random table: 3 viewpoints, 3 features, 2 components per cell (one cell empty), floors 0.05…0.15."""
    rng = np.random.default_rng(periodic.size)
    d = periodic.size
    lw = np.log(rng.uniform(0.2, 0.6, (n_classes, 3, 3, 2)))
    lw[0, 1, 2] = -np.inf
    means = rng.uniform(-1.5, 1.5, (n_classes, 3, 3, 2, d))
    means[..., periodic] = rng.uniform(0, 2 * np.pi, (n_classes, 3, 3, 2, int(periodic.sum())))
    a = rng.normal(0, 0.4, (n_classes, 3, 3, 2, d, d))
    covs = a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(d)
    return LikelihoodTable(
        objects=tuple(f"o{c}" for c in range(n_classes)),
        features=("f0", "f1", "f2"),
        floor=np.array([0.05, 0.1, 0.15]),
        log_weights=lw,
        means=means,
        covariances=covs,
        periodic=periodic,
    )


def _prior(periodic):
    d = periodic.size
    mean = np.where(periodic, 6.1, 0.0)  # the angle near the 0/2π cut
    return GaussianMixture([0.7, 0.3], [mean, mean + 0.8], [np.eye(d) * 0.5, np.eye(d) * 0.2], periodic)


HISTORY = [(0, [True, False, True]), (1, [True, True, False]), (2, [False, False, False]), (0, [True, True, True])]
MASKS = [np.array([False, True]), np.array([False, False, True])]  # (x, θ) and the pose (x, y, θ)


@pytest.mark.parametrize("periodic", MASKS, ids=["D2", "D3"])
@pytest.mark.parametrize("count", [300, 1500])  # 1500 > kde_points: the systematic subsample
def test_filter_steps_and_criteria_agree_with_numpy(periodic, count):
    table = _table(periodic)
    ests = {
        b: ParticleEstimator(
            _prior(periodic), table.objects, table, count, np.random.default_rng(7), resample_threshold=0.8, backend=b
        )
        for b in B.BACKENDS
    }
    a, b = ests["numpy"], ests["numba"]
    for viewpoint, detected in HISTORY:
        for est in ests.values():
            est.update(viewpoint, np.array(detected))
        np.testing.assert_allclose(b.log_weights, a.log_weights, **TOL)
        np.testing.assert_allclose(b.particles, a.particles, **TOL)
        assert b.resample_count == a.resample_count
        for x, y in zip(b.merged(), a.merged(), strict=True):
            np.testing.assert_allclose(x, y, **TOL)
        (ca, pa), (cb, pb) = a.pose_estimate(), b.pose_estimate()
        assert ca == cb
        np.testing.assert_allclose(pb, pa, **TOL)
        for criterion in ("merged_upper_bound", "parzen"):
            a.criterion = b.criterion = criterion
            assert b.entropy() == pytest.approx(a.entropy(), rel=1e-10)
            (ha, da), (hb, db) = (ParticleEntropyCriterion(criterion).estimated(e) for e in (a, b))
            assert np.array_equal(da, db)
            np.testing.assert_allclose(hb, ha, **TOL)
        ra, rb = np.random.default_rng(3), np.random.default_rng(3)
        mi = MutualInformationCriterion(None, negative_information=False)
        np.testing.assert_allclose(mi.information(b, rb), mi.information(a, ra), **TOL)
        assert ra.random() == rb.random()
    assert a.resample_count >= 2  # resampling and roughening were exercised


def test_compiled_gmm_sampling_draws_what_the_estimator_draws():
    """The same classes, states (to rounding) and rng state after as `GmmEstimator.sample`, for a belief of
    several components per class and a class of zero count."""
    periodic = MASKS[1]
    table = _table(periodic, n_classes=3)
    est = GmmEstimator(Belief.uniform(_prior(periodic), table.objects), table, 6, 1e-4, 0.5)
    est.update(0, np.array([True, False, True]))
    for n in (1, 5, 400):
        ra, rb = np.random.default_rng(n), np.random.default_rng(n)
        ca, xa, la = est.sample(n, ra)
        cb, xb, lb = gmm_sample(est, n, rb)
        assert np.array_equal(ca, cb) and np.array_equal(la, lb)
        np.testing.assert_allclose(xb, xa, rtol=0, atol=1e-12)
        assert ra.random() == rb.random()


def test_compiled_gmm_samples_follow_the_mixture():
    """Independent of the reference: mean and covariance of 40 000 compiled samples within 5 standard errors."""
    periodic = np.array([False, False])
    gm = GaussianMixture([0.25, 0.75], [[0.0, 1.0], [2.0, -1.0]], [np.diag([0.3, 0.2]), [[1.0, 0.5], [0.5, 0.8]]])
    est = GmmEstimator(Belief.uniform(gm, ["o"]), _table(periodic, 1), 6, 1e-4, 0.5)
    _, x, _ = gmm_sample(est, 40000, np.random.default_rng(0))
    mean = 0.25 * np.array([0.0, 1.0]) + 0.75 * np.array([2.0, -1.0])
    second = 0.25 * (np.diag([0.3, 0.2]) + np.outer([0, 1], [0, 1])) + 0.75 * (
        np.array([[1.0, 0.5], [0.5, 0.8]]) + np.outer([2, -1], [2, -1])
    )
    cov = second - np.outer(mean, mean)
    assert np.all(np.abs(x.mean(0) - mean) <= 5 * np.sqrt(np.diag(cov) / x.shape[0]))
    assert np.abs(np.cov(x.T) - cov).max() < 0.05


def test_compiled_parzen_entropy_against_a_double_loop():
    """h = −Σ_i w_i log Σ_j w_j N(wrap(x_i − x_j); 0, H) by scipy, point by point, for two weight sets."""
    rng = np.random.default_rng(1)
    periodic = np.array([False, True, False])
    x = np.column_stack([rng.normal(0, 1, 60), rng.uniform(0, 2 * np.pi, 60), rng.normal(0, 0.5, 60)])
    bw = np.array([[0.3, 0.05, 0.0], [0.05, 0.4, 0.1], [0.0, 0.1, 0.2]])
    lw = np.log(rng.uniform(0, 1, (2, 60)))
    lw[1, :10] = -np.inf  # zero weights
    got = parzen(x, lw, bw, periodic, "numba")
    want = []
    for row in lw:
        w = np.exp(row) / np.exp(row).sum()
        d = x[:, None, :] - x[None, :, :]
        d[..., 1] = wrap_angle(d[..., 1])
        k = stats.multivariate_normal(np.zeros(3), bw).pdf(d.reshape(-1, 3)).reshape(60, 60)
        want.append(-sum(w[i] * np.log(w @ k[:, i]) for i in range(60) if w[i] > 0))
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_compiled_systematic_indices_follow_the_weights():
    lw = np.log([0.5, 0.25, 0.125, 0.125])
    assert np.bincount(kp.systematic_indices(lw, 8, 0.5), minlength=4).tolist() == [4, 2, 1, 1]
    # a zero weight is never drawn, the last index bounds every draw
    lw = np.array([-np.inf, np.log(0.3), np.log(0.7), -np.inf])
    idx = kp.systematic_indices(lw, 1000, 0.999)
    assert set(idx.tolist()) == {1, 2} and np.bincount(idx, minlength=4)[1] == 300


PEERS = [
    Method("particles", "planned", "merged_upper_bound"),
    Method("particles", "planned", "parzen"),
    Method("particles", "planned", "mutual_information"),
    Method("particles", "random"),
]


@pytest.mark.slow
def test_trials_of_every_peer_are_the_same_on_both_backends(tiny_two_objects):
    """Same views, sequences, stops and estimates (to 1e-9) on both backends: the trial setup's backend reaches
    the particle estimator and its criteria, and the compiled peers draw the same random numbers."""
    runs = {}
    for backend in B.BACKENDS:
        setup = tiny_two_objects.setup()
        setup.backend = backend
        cfg = setup.config
        setup.config = cfg.model_copy(update={"estimator": cfg.estimator.model_copy(update={"count": 300})})
        assert setup.estimator(PEERS[0], np.random.default_rng(0)).backend == backend
        runs[backend] = [run_trial_thresholds(setup, t, m, [10.0, 30.0]) for t in range(4) for m in PEERS]
    assert_same_trials(runs, atol=1e-9)
