"""Likelihoods from views and scale: recovery of a known pose from synthetic keypoints through the existing
filter, the linearization against the exact change of variables, the camera↔world transforms."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.cylinder import CAM, MIN_STD, F, fitted, make_features, observe, training_keypoints

from avp_cli.core.frames import camera_to_world, components_to_world, mixture_to_world, world_to_camera
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering.belief import Belief
from avp_cli.sensors.image.likelihoods import calibrate, fit_densities
from avp_cli.sensors.image.render import relative_pose


@pytest.fixture(scope="module", params=[1, 2], ids=["one feature per type", "two features per type (EM)"])
def model(request):
    return fitted(request.param)


@pytest.mark.parametrize(("azimuth_deg", "distance", "bearing_deg"), [(23.0, 0.55, 4.0), (187.0, 0.47, -6.0)])
def test_the_filter_recovers_a_known_pose_from_synthetic_keypoints(model, azimuth_deg, distance, bearing_deg):
    feats, lik, per_type = model
    camera_pose = np.array([0.3, -0.2, 2.0])  # the camera somewhere in the world
    true_rel = relative_pose(np.deg2rad(azimuth_deg), distance, np.deg2rad(bearing_deg))
    truth = camera_to_world(true_rel, camera_pose)
    idx, u, v, s = observe(feats, true_rel)
    assert len(idx) >= 10
    # a broad prior: 8 components around the circle, ±5 cm about a point 4 cm off the truth
    prior = GaussianMixture(
        np.ones(8),
        np.column_stack([np.full(8, truth[0] + 0.03), np.full(8, truth[1] - 0.03), 2 * np.pi * np.arange(8) / 8]),
        np.broadcast_to(np.diag([0.05**2, 0.05**2, (2 * np.pi / 8) ** 2]), (8, 3, 3)),
        periodic=[False, False, True],
    )
    belief = Belief([prior], ["tin"])
    for row in lik.likelihoods(CAM, camera_pose, idx // per_type, u, v, s):  # one match at a time (eq. 4)
        belief, _ = belief.update(row)
        belief = belief.reduced(20, 1e-6, 0.1)
    _, est = belief.pose_estimate()
    sd = np.sqrt(np.diag(belief.merged()[1][0]))
    err = est - truth
    err[2] = (err[2] + np.pi) % (2 * np.pi) - np.pi
    # informative (millimetres and degrees, from a ±5 cm, uniform-angle prior) and consistent (within 3σ)
    assert sd[0] < 0.006 and sd[1] < 0.006 and sd[2] < np.deg2rad(5.0)
    assert np.all(np.abs(err) < 3 * sd), (err, sd)


def test_the_linearized_components_match_the_exact_change_of_variables():
    """L(q') − λ against (p/κ)·|∂ℓ/∂u|·ρ(z(q')) evaluated exactly, near the component means."""
    feats, lik, per_type = fitted(1)
    true_rel = relative_pose(np.deg2rad(50.0), 0.5, 0.05)
    idx, u, v, s = observe(feats, true_rel)
    idx = idx // per_type
    floor, lw, means, covs = lik.match_components(CAM, idx, u, v, s)
    rng = np.random.default_rng(5)
    for i in range(0, len(idx), 3):
        best = int(np.nanargmax(np.where(np.isfinite(lw[i, 0]), lw[i, 0], -np.inf)))
        gm = GaussianMixture.from_log_weights(
            lw[i, 0][[best]], means[i, 0][[best]], covs[i, 0][[best]], [False, False, True]
        )
        pts = np.vstack([means[i, 0, best], rng.multivariate_normal(means[i, 0, best], 0.05 * covs[i, 0, best], 20)])
        approx = gm.pdf(pts)
        # exact: z(q') for this observation, the fitted ρ component at z, times the Jacobians
        b = CAM.bearing(u[i], v[i])
        r, beta = np.hypot(pts[:, 0], pts[:, 1]), np.arctan2(pts[:, 1], pts[:, 0])
        z = np.stack([np.mod(beta + np.pi - pts[:, 2], 2 * np.pi), r * np.tan(b - beta), np.log(r * s[i] / F)], 1)
        rho = GaussianMixture.from_log_weights(
            lik.log_weights[0, idx[i]][[best]],
            lik.means[0, idx[i]][[best]],
            lik.covariances[0, idx[i]][[best]],
            [True, False, False],
        ).pdf(z)
        dldu = r / np.cos(b - beta) ** 2 * CAM.bearing_per_pixel(u[i], v[i])
        exact = lik.detection[idx[i]] / lik.clutter_density * dldu * rho
        assert np.isclose(approx[0], exact[0], rtol=1e-9)  # the expansion point: exact
        assert np.allclose(approx[1:], exact[1:], rtol=0.05), approx / exact  # within 0.22σ: first order


def test_expected_counts_sum_over_the_training_views_to_the_training_keypoints(model):
    _, lik, _ = model
    az = np.deg2rad(np.arange(0, 360, 10.0))
    total = lik.expected_counts(az, 0).sum(0)
    seen = lik.counts[0] > 0
    assert np.allclose(total[seen], lik.counts[0][seen], rtol=0.02)


def test_calibration_shrinks_towards_the_global_rates_by_hand():
    expected, hits, false = np.array([10.0, 0.0, 30.0]), np.array([2.0, 0.0, 3.0]), np.array([1.0, 4.0, 0.0])
    p, lam, info = calibrate(expected, hits, false, n_views=5, type_keypoints=np.array([1.0, 1.0, 2.0]), shrinkage=10)
    p_bar = 5 / 40
    assert np.allclose(p, [(2 + 10 * p_bar) / 20, p_bar, (3 + 10 * p_bar) / 40])
    lam_bar = 5 / 5 * np.array([0.25, 0.25, 0.5])
    assert np.allclose(lam, (false + 10 * lam_bar) / 15)
    assert info["false_matches_per_view"] == 1.0


# ---- frames ------------------------------------------------------------------------------------------------
def test_camera_to_world_is_exact_for_mixtures_across_the_cut():
    rng = np.random.default_rng(2)
    means = np.array([[0.5, 0.1, 0.05], [0.7, -0.2, 6.2]])  # θ' beside the 0/2π cut
    a = rng.normal(size=(2, 3, 3))
    covs = a @ np.swapaxes(a, 1, 2) * 0.02 + np.eye(3) * 0.01
    gm = GaussianMixture([0.3, 1.2], means, covs, periodic=[False, False, True])
    pose = np.array([1.0, -2.0, 6.1])  # a heading just below 2π: θ = θ' + h crosses the cut
    world = mixture_to_world(gm, pose)
    pts_cam = np.column_stack([rng.uniform(0.2, 1.0, 200), rng.uniform(-0.5, 0.5, 200), rng.uniform(0, 2 * np.pi, 200)])
    assert np.allclose(world.pdf(camera_to_world(pts_cam, pose)), gm.pdf(pts_cam), rtol=1e-10, atol=1e-300)
    assert np.allclose(world_to_camera(camera_to_world(pts_cam, pose), pose), pts_cam, atol=1e-12)
    assert np.isclose(world.total_weight, gm.total_weight)


def test_components_to_world_of_several_poses_equals_one_pose_at_a_time():
    rng = np.random.default_rng(4)
    means = rng.normal(size=(5, 2, 3))
    covs = np.broadcast_to(np.diag([0.1, 0.2, 0.3]), (5, 2, 3, 3)) + 0.0
    poses = rng.normal(size=(4, 3))
    m_all, c_all = components_to_world(means, covs, poses)
    for p in range(4):
        m, c = components_to_world(means, covs, poses[p])
        assert np.allclose(m_all[p], m) and np.allclose(c_all[p], c)


def test_the_kernel_update_equals_the_belief_update_with_every_match():
    """The numba path multiplies in the same likelihoods as `Belief.update` + `reduced`, match after match."""
    from avp_cli.filtering.backend import BeliefArrays
    from avp_cli.sensors.image.estimator import kernel_update

    feats, lik, _ = fitted(2)
    pose = np.array([0.5, -0.1, 2.8])  # camera pose in the world
    rel = relative_pose(np.deg2rad(57.0), 0.52, np.deg2rad(3.0))
    idx, u, v, s = observe(feats, rel)
    types = idx // 2
    prior = Belief(
        [
            GaussianMixture(
                np.array([0.6, 0.4]),
                np.array([[0.0, 0.0, 1.0], [0.02, 0.01, 4.0]]),
                np.array([np.diag([0.01, 0.01, 1.5])] * 2),
                np.array([False, False, True]),
            )
        ],
        ["tin"],
    )
    reduction = (8, 1e-4, 0.5)
    want = prior
    for row in lik.likelihoods(CAM, pose, types, u, v, s):
        want = want.update(row)[0].reduced(*reduction)
    got = kernel_update(BeliefArrays.from_belief(prior), lik, CAM, pose, types, u, v, s, reduction).to_belief()
    assert len(types) > 5 and got.mixtures[0].n_components == want.mixtures[0].n_components > 1
    for name in ("log_weights", "means", "covariances"):
        np.testing.assert_allclose(getattr(got.mixtures[0], name), getattr(want.mixtures[0], name), atol=1e-9)


@pytest.mark.slow
def test_the_fit_does_not_depend_on_the_workers():
    """The EM fits run in worker processes, each with its own seed: the same arrays as in one process."""
    from avp_cli.run.engines import map_tasks

    z, feature = training_keypoints(make_features())
    args = (z, np.zeros(len(z), int), feature // 3, feature, 20, np.array([36]), MIN_STD, 3)
    one = fit_densities(*args, seed=4, workers=1)
    two = fit_densities(*args, seed=4, workers=2, map_tasks=map_tasks)
    assert one[4]["em_fits"] >= 10
    for a, b in zip(one[:4], two[:4], strict=True):
        np.testing.assert_array_equal(a, b)
