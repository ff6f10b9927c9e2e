"""A cylinder with physical features, its synthetic keypoints from a pinhole camera and the likelihoods fitted
from 36 training views: the image likelihoods' reference model."""

from __future__ import annotations

import functools

import numpy as np

from avp_cli.sensors.image.likelihoods import TypeLikelihoods, canonical, fit_densities
from avp_cli.sensors.image.render import PinholeCamera, relative_pose

R, F, H_CAM = 0.04, 600.0, 0.06


CAM = PinholeCamera(640, 480, F, height_m=H_CAM, pitch=np.deg2rad(5.0))


MIN_STD = np.array([np.deg2rad(3.0), 0.001, 0.05])


def make_features(n=60, seed=0):
    """Physical features on a cylinder: azimuth ψ, height z, physical size σ (m)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0, 2 * np.pi, n), rng.uniform(0.02, 0.09, n), rng.uniform(0.002, 0.006, n)


def observe(features, rel_pose):
    """Synthetic keypoints (index, u, v, size) of the features facing the camera at relative pose (x', y', θ')."""
    psi, z, sigma = features
    x, y, th = rel_pose
    px, py = x + R * np.cos(psi + th), y + R * np.sin(psi + th)
    normal = np.stack([np.cos(psi + th), np.sin(psi + th)], 1)
    to_cam = -np.stack([px, py], 1) / np.hypot(px, py)[:, None]
    seen = (normal * to_cam).sum(1) > 0.35
    uv, depth = CAM.project(np.stack([px, py, z], 1))
    idx = np.flatnonzero(seen)
    return idx, uv[idx, 0], uv[idx, 1], F * sigma[idx] / depth[idx]


def training_keypoints(feats):
    """z (M, 3) and physical feature (M,) of the features' keypoints in 36 training views at 0.4 m."""
    rows = []
    for az in np.deg2rad(np.arange(0, 360, 10.0)):
        idx, u, v, s = observe(feats, relative_pose(az, 0.4))
        rows.append(np.column_stack([np.full(len(idx), az), idx, CAM.bearing(u, v), s]))
    t = np.concatenate(rows)
    return canonical(t[:, 0], 0.4, t[:, 2], t[:, 3], F), t[:, 1].astype(int)


@functools.cache
def fitted(per_type):
    """ρ per type, fitted from 36 training views at 0.4 m; types of `per_type` physical features each."""
    feats = make_features()
    z, feature = training_keypoints(feats)
    T = len(feats[0]) // per_type
    lw, m, c, counts, info = fit_densities(
        z, np.zeros(len(z), int), feature // per_type, feature, T, np.array([36]), MIN_STD, 3, seed=0
    )
    assert (info["em_fits"] > 0) == (per_type > 1)
    lik = TypeLikelihoods(
        lw, m, c, detection=np.full(T, 0.8), clutter=np.full(T, 0.01), counts=counts, clutter_density=1.0 / (640 * 3.0)
    )
    return feats, lik, per_type
