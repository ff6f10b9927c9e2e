"""Rigid motions of the plane between the world frame and a camera's frame, for states and for Gaussian
mixtures over the synthetic state (x m, y m, θ rad).

A camera pose is (cx, cy, h): position (m) and heading (rad). Its frame has the origin at the camera and +x
along the heading; a world state q = (x, y, θ) has the camera-frame coordinates

    q' = (R(−h)(p − c), θ − h mod 2π).

The inverse map q = T(h) q' + (c, h) is affine with the block rotation T(h) = diag(R(h), 1), so a Gaussian
N(μ', Σ') in the camera frame is *exactly* the Gaussian N(T μ' + (c, h), T Σ' Tᵀ) in the world frame; a
wrapped angular component stays a wrapped Gaussian (the 2π-copies move together), its mean shifted by h and
wrapped into [0, 2π). A scaled mixture keeps its weights: the map has unit Jacobian.
"""

from __future__ import annotations

import numpy as np

from avp_cli.mixture import GaussianMixture

TWO_PI = 2.0 * np.pi


def to_camera_frame(states: np.ndarray, viewpoints: np.ndarray) -> np.ndarray:
    """(N, V, 3) states (N, 3) in the frame of each camera pose (V, 3): p' = R(−h)(p − c), θ' = θ − h
    (wrapped).
    """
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


def to_world_frame(
    means: np.ndarray, covs: np.ndarray, viewpoints: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame components (L, 3), (L, 3, 3) moved to each camera pose (V, 3): (V, L, 3), (V, L, 3, 3);
    angular means wrapped to [0, 2π), covariances symmetrized."""
    ch, sh = np.cos(viewpoints[:, 2]), np.sin(viewpoints[:, 2])
    T = np.zeros((len(viewpoints), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1], T[:, 2, 2] = ch, -sh, sh, ch, 1.0
    m = np.einsum("vij,lj->vli", T, means)
    m[..., :2] += viewpoints[:, None, :2]
    m[..., 2] = np.mod(m[..., 2] + viewpoints[:, None, 2], TWO_PI)
    c = np.einsum("vij,ljk,vmk->vlim", T, covs, T)
    return m, 0.5 * (c + np.swapaxes(c, -1, -2))


def mixture_at_pose(mixture: GaussianMixture, pose) -> GaussianMixture:
    """A camera-frame mixture over (x, y, θ) (weights kept) as seen in the world from camera ``pose`` (3,)."""
    if mixture.dim != 3 or mixture.periodic.tolist() != [False, False, True]:
        raise ValueError("mixture_at_pose needs a mixture over (x, y, θ) with θ periodic")
    m, c = to_world_frame(mixture.means, mixture.covariances, np.asarray(pose, dtype=float)[None, :])
    return GaussianMixture.from_log_weights(mixture.log_weights, m[0], c[0], mixture.periodic)
