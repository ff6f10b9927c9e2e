"""Rigid planar transforms between the world frame and a camera's frame, for states and Gaussian mixtures.

A camera pose is (c_x, c_y, h): position (m) and heading (rad). A state q = (x, y, θ) in the world frame is
q' = (R(−h)(p − c), θ − h) in the camera frame (x' along the heading, y' to its left); the inverse is
q = (c + R(h)p', θ' + h). Under this map a Gaussian N(μ', Σ') in the camera frame is exactly the Gaussian
N(T μ' + (c, h), T Σ' Tᵀ) with T = blockdiag(R(h), 1): the angle is only shifted, so a wrapped Gaussian stays
a wrapped Gaussian with the same covariance in θ — its mean is shifted by h and wrapped to [0, 2π), which is
exact across the 0/2π cut (the wrapped density sums over 2π-copies anyway). Weights are unchanged (the map
preserves volume: |det T| = 1).

Batched forms for training: `to_camera_frame` (states × poses), `relative_poses` (paired states and poses) and
`to_world_frame` (components × poses, the table's (V, L, …) layout).
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.mixture import GaussianMixture

TWO_PI = 2.0 * np.pi


def _rotation(pose: np.ndarray) -> np.ndarray:
    """(..., 3, 3) blockdiag(R(h), 1) of poses (..., 3)."""
    h = np.asarray(pose, dtype=float)[..., 2]
    c, s = np.cos(h), np.sin(h)
    t = np.zeros((*h.shape, 3, 3))
    t[..., 0, 0], t[..., 0, 1], t[..., 1, 0], t[..., 1, 1], t[..., 2, 2] = c, -s, s, c, 1.0
    return t


def world_to_camera(states: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World states (..., 3) in the frame of one camera pose (3,) → (..., 3), θ' in [0, 2π)."""
    states = np.asarray(states, dtype=float)
    pose = np.asarray(pose, dtype=float)
    d = states[..., :2] - pose[:2]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.stack(
        [c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], np.mod(states[..., 2] - pose[2], TWO_PI)],
        axis=-1,
    )


def camera_to_world(states: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Camera-frame states (..., 3) of one camera pose (3,) in the world frame → (..., 3), θ in [0, 2π)."""
    states = np.asarray(states, dtype=float)
    pose = np.asarray(pose, dtype=float)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    x, y = states[..., 0], states[..., 1]
    return np.stack(
        [pose[0] + c * x - s * y, pose[1] + s * x + c * y, np.mod(states[..., 2] + pose[2], TWO_PI)], axis=-1
    )


def components_to_world(means: np.ndarray, covariances: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame components to the world frame of each camera pose.

    Args:
        means: (..., 3) camera-frame means; covariances: (..., 3, 3).
        poses: (3,) one camera pose, or (P, 3) several.
    Returns:
        means (..., 3) and covariances (..., 3, 3) for one pose; (P, ..., 3) and (P, ..., 3, 3) for P poses.
    """
    means = np.asarray(means, dtype=float)
    covariances = np.asarray(covariances, dtype=float)
    poses = np.asarray(poses, dtype=float)
    single = poses.ndim == 1
    poses = np.atleast_2d(poses)
    t = _rotation(poses)  # (P, 3, 3)
    extra = (None,) * (means.ndim - 1)
    tm = t[(slice(None), *extra)]  # (P, 1.., 3, 3)
    m = np.einsum("...ij,...j->...i", tm, means[None])
    m[..., :2] += poses[(slice(None), *extra, slice(0, 2))]
    m[..., 2] = np.mod(m[..., 2] + poses[(slice(None), *extra, 2)], TWO_PI)
    c = tm @ covariances[None] @ np.swapaxes(tm, -1, -2)
    c = 0.5 * (c + np.swapaxes(c, -1, -2))
    return (m[0], c[0]) if single else (m, c)


def mixture_to_world(mixture: GaussianMixture, pose: np.ndarray) -> GaussianMixture:
    """A (scaled) mixture over camera-frame (x', y', θ') as the same mixture over world (x, y, θ) for the
    camera pose (3,); weights unchanged."""
    if mixture.n_components == 0:
        return mixture
    m, c = components_to_world(mixture.means, mixture.covariances, pose)
    return GaussianMixture.from_log_weights(mixture.log_weights, m, c, mixture.periodic)


def to_camera_frame(states: np.ndarray, viewpoints: np.ndarray) -> np.ndarray:
    """(N, V, 3) states (N, 3) in the frame of each camera pose (V, 3): p' = R(−h)(p − c), θ' = θ − h
    (wrapped)."""
    d = states[:, None, :2] - viewpoints[None, :, :2]
    ch, sh = np.cos(viewpoints[:, 2]), np.sin(viewpoints[:, 2])
    x = ch * d[..., 0] + sh * d[..., 1]
    y = -sh * d[..., 0] + ch * d[..., 1]
    t = np.mod(states[:, None, 2] - viewpoints[None, :, 2], TWO_PI)
    return np.stack([x, y, t], axis=-1)


def relative_poses(states: np.ndarray, cameras: np.ndarray) -> np.ndarray:
    """(N, 3) each state (N, 3) in the frame of its own camera pose (N, 3) (paired, not all pairs)."""
    d = states[:, :2] - cameras[:, :2]
    ch, sh = np.cos(cameras[:, 2]), np.sin(cameras[:, 2])
    x = ch * d[:, 0] + sh * d[:, 1]
    y = -sh * d[:, 0] + ch * d[:, 1]
    return np.stack([x, y, np.mod(states[:, 2] - cameras[:, 2], TWO_PI)], axis=-1)


def to_world_frame(means: np.ndarray, covs: np.ndarray, viewpoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame components (L, 3), (L, 3, 3) moved to each camera pose (V, 3): (V, L, 3), (V, L, 3, 3);
    angular means wrapped to [0, 2π), covariances symmetrized (the likelihood table's layout; the same map as
    `components_to_world`, in the arithmetic the recorded regression trials were trained with)."""
    ch, sh = np.cos(viewpoints[:, 2]), np.sin(viewpoints[:, 2])
    T = np.zeros((len(viewpoints), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1], T[:, 2, 2] = ch, -sh, sh, ch, 1.0
    m = np.einsum("vij,lj->vli", T, means)
    m[..., :2] += viewpoints[:, None, :2]
    m[..., 2] = np.mod(m[..., 2] + viewpoints[:, None, 2], TWO_PI)
    c = np.einsum("vij,ljk,vmk->vlim", T, covs, T)
    return m, 0.5 * (c + np.swapaxes(c, -1, -2))
