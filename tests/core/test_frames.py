"""Camera ↔ world frames (`avp_cli.core.frames`): the rigid motion of states and the exact transform of Gaussian
mixtures, across the 0/2π cut, against pointwise evaluation and a grid integral."""

from __future__ import annotations

import numpy as np
import pytest

from avp_cli.core.frames import (
    camera_to_world,
    components_to_world,
    mixture_to_world,
    relative_poses,
    to_camera_frame,
    to_world_frame,
    world_to_camera,
)
from avp_cli.core.mixture import GaussianMixture

PERIODIC = np.array([False, False, True])


def camera_mixture() -> GaussianMixture:
    """Two scaled components in the camera frame, one straddling θ' = 0 and correlated with y'."""
    means = np.array([[2.4, 0.3, 0.2], [2.0, -0.5, 5.9]])
    covs = np.array(
        [
            [[0.30, 0.05, 0.02], [0.05, 0.20, 0.08], [0.02, 0.08, 0.25]],
            [[0.15, -0.03, 0.0], [-0.03, 0.25, -0.05], [0.0, -0.05, 0.40]],
        ]
    )
    return GaussianMixture(np.array([0.6, 0.25]), means, covs, PERIODIC)


def wrapped_pdf(gm: GaussianMixture, q: np.ndarray) -> np.ndarray:
    """An independent reference: Σ_k w_k Σ_{s=−1..1} N(q + 2πs e_θ; μ_k, Σ_k) with the θ difference first
    wrapped to [−π, π) (scipy's multivariate normal)."""
    from scipy.stats import multivariate_normal

    out = np.zeros(len(q))
    for w, m, c in zip(gm.weights, gm.means, gm.covariances, strict=True):
        d = q - m
        d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
        for s in (-2 * np.pi, 0.0, 2 * np.pi):
            out += w * multivariate_normal(np.zeros(3), c).pdf(d + [0.0, 0.0, s])
    return out


def test_states_in_the_camera_frame_by_hand():
    # camera at (1, 2) looking along +y (heading 90°): a point 3 m ahead is at x' = 3; one 1 m to its
    # right (towards +x in the world) is at y' = −1; θ' = θ − 90°
    pose = np.array([[1.0, 2.0, np.pi / 2]])
    states = np.array([[1.0, 5.0, np.pi / 2], [2.0, 5.0, 0.0]])
    got = to_camera_frame(states, pose)[:, 0]
    np.testing.assert_allclose(got, [[3.0, 0.0, 0.0], [3.0, -1.0, 1.5 * np.pi]], atol=1e-12)
    np.testing.assert_allclose(relative_poses(states, np.repeat(pose, 2, axis=0)), got, atol=0)


def test_camera_states_in_the_world_frame_by_hand():
    # the same camera (1, 2, 90°): 3 m ahead is (1, 5); 1 m to its right as well is (2, 5); θ = θ' + 90°,
    # wrapped (270° + 90° = 0)
    pose = np.array([1.0, 2.0, np.pi / 2])
    got = camera_to_world(np.array([[3.0, 0.0, 0.0], [3.0, -1.0, 1.5 * np.pi]]), pose)
    np.testing.assert_allclose(got, [[1.0, 5.0, np.pi / 2], [2.0, 5.0, 0.0]], atol=1e-12)
    # heading 0.3 rad: p = c + R(0.3) p' with R(h) = [[cos h, −sin h], [sin h, cos h]] written out
    c, s = np.cos(0.3), np.sin(0.3)
    cam = np.array([[2.0, 0.5, 1.0], [-1.0, 1.5, 6.0]])
    want = [
        [-1.0 + 2.0 * c - 0.5 * s, 0.5 + 2.0 * s + 0.5 * c, 1.3],
        [-1.0 - 1.0 * c - 1.5 * s, 0.5 - 1.0 * s + 1.5 * c, 6.3 - 2 * np.pi],
    ]
    np.testing.assert_allclose(camera_to_world(cam, [-1.0, 0.5, 0.3]), want, atol=1e-12)


@pytest.mark.parametrize("heading", [0.3, np.pi / 2, 2.0, 4.0, 6.1, -0.7])
def test_camera_to_world_inverts_world_to_camera(heading):
    """Both ways round, for (..., 3) batches; the same map as the batched and the mixture forms (a mean
    moves as a state does)."""
    rng = np.random.default_rng(4)
    pose = np.array([0.7, -1.2, heading])
    q = np.column_stack([rng.uniform(-3, 3, (12, 2)), rng.uniform(0, 2 * np.pi, 12)]).reshape(3, 4, 3)
    np.testing.assert_allclose(world_to_camera(camera_to_world(q, pose), pose), q, atol=1e-12)
    np.testing.assert_allclose(camera_to_world(world_to_camera(q, pose), pose), q, atol=1e-12)
    flat = q.reshape(-1, 3)
    np.testing.assert_allclose(world_to_camera(flat, pose), to_camera_frame(flat, pose[None])[:, 0], atol=1e-12)
    means, _ = components_to_world(flat, np.broadcast_to(np.eye(3), (12, 3, 3)), pose)
    np.testing.assert_allclose(camera_to_world(flat, pose), means, atol=1e-12)


def test_world_pdf_is_the_camera_pdf_at_the_relative_pose():
    """P_world(q) = P_cam(q') pointwise (unit Jacobian), for poses whose heading moves θ across 0/2π."""
    gm = camera_mixture()
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(-2, 4, 4000), rng.uniform(-3, 3, 4000), rng.uniform(0, 2 * np.pi, 4000)])
    for pose in ([0.5, -1.0, 6.2], [-2.5, 0.0, 0.0], [2.5, 1.0, 3.5]):
        world = mixture_to_world(gm, pose)
        cam = to_camera_frame(q, np.array([pose]))[:, 0]
        np.testing.assert_allclose(world.pdf(q), gm.pdf(cam), rtol=1e-9, atol=1e-15)
        assert np.all((world.means[:, 2] >= 0) & (world.means[:, 2] < 2 * np.pi))


def test_transform_is_exact_across_the_cut_grid_integral():
    """Moved to heading 6.2 rad, the component at θ' = 0.2 lands at 0.117 rad and the one at 5.9 at 5.817:
    the world mixture integrates over ℝ² × [0, 2π) to its total weight (a grid integral), its θ marginal
    is continuous across the cut and equals the camera marginal shifted by the heading."""
    gm = camera_mixture()
    pose = np.array([0.5, -1.0, 6.2])
    world = mixture_to_world(gm, pose)
    np.testing.assert_allclose(np.sort(world.means[:, 2]), np.sort(np.mod([0.2 + 6.2, 5.9 + 6.2], 2 * np.pi)))
    h, n_t = 0.2, 120  # the midpoint rule converges faster than any power of h on a Gaussian
    ht = 2 * np.pi / n_t
    x = np.arange(-4.0, 6.0, h) + h / 2
    y = np.arange(-5.0, 4.0, h) + h / 2
    t = (np.arange(n_t) + 0.5) * ht
    X, Y, T = np.meshgrid(x, y, t, indexing="ij")  # 50 × 45 × 120
    q = np.column_stack([X.ravel(), Y.ravel(), T.ravel()])
    marg = wrapped_pdf(world, q).reshape(X.shape).sum(axis=(0, 1)) * h * h  # (n_t,) the θ marginal
    assert marg.sum() * ht == pytest.approx(gm.total_weight, rel=1e-3)
    # continuity at the cut: the slices just above 0 and just below 2π differ as much as neighbours do
    steps = np.abs(np.diff(np.concatenate([marg, marg[:1]])))
    assert steps[-1] <= 1.5 * np.median(steps) + 1e-12
    # the θ marginal of the world mixture is the camera one shifted by the heading
    cam_t = np.mod(t - pose[2], 2 * np.pi)
    cam_marg = np.zeros(len(t))
    for w, m, c in zip(gm.weights, gm.means, gm.covariances, strict=True):
        d = (cam_t - m[2] + np.pi) % (2 * np.pi) - np.pi
        cam_marg += w * np.exp(-0.5 * d**2 / c[2, 2]) / np.sqrt(2 * np.pi * c[2, 2])
    np.testing.assert_allclose(marg, cam_marg, rtol=2e-3, atol=1e-6)


def test_to_world_frame_batches_poses_like_one_at_a_time():
    gm = camera_mixture()
    poses = np.array([[2.5, 0.0, np.pi], [0.0, 2.5, 1.5 * np.pi], [-1.0, -1.0, 0.3]])
    m, c = to_world_frame(gm.means, gm.covariances, poses)
    for v, pose in enumerate(poses):
        one = mixture_to_world(gm, pose)
        np.testing.assert_allclose(m[v], one.means, atol=1e-12)
        np.testing.assert_allclose(c[v], one.covariances, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(c[v]) > 0)
