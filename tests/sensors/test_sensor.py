"""Visibility geometry of the synthetic prism sensor against hand computations."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ROOT

from avp_cli.config.load import load_config
from avp_cli.core.frames import relative_poses
from avp_cli.sensors.base import FeatureSensor
from avp_cli.sensors.synthetic.sensor import SyntheticSensor

R = 0.3
APOTHEM = R * np.cos(np.pi / 8)


def one_camera(aperture_deg=90.0, max_range=4.5, max_incidence_deg=70.0) -> SyntheticSensor:
    """A camera at the origin looking along +x; an octagon whose face k alone carries feature k."""
    return SyntheticSensor(
        viewpoints=np.array([[0.0, 0.0, 0.0]]),
        feature_names=[f"f{k}" for k in range(8)],
        detection_probability=np.full(8, 0.9),
        false_positive_probability=np.full(8, 0.05),
        face_features=[np.eye(8, dtype=bool)],
        apothems=np.array([APOTHEM]),
        half_aperture=np.deg2rad(aperture_deg) / 2,
        max_range=max_range,
        max_incidence=np.deg2rad(max_incidence_deg),
    )


def pose_with_face0_at(point, normal_angle):
    """The object pose (x, y, θ) whose face 0 has its centre at `point` and its outward normal along
    `normal_angle`.
    """
    n = np.array([np.cos(normal_angle), np.sin(normal_angle)])
    return np.array([*(np.asarray(point) - APOTHEM * n), normal_angle])


def test_face_seen_head_on_and_the_back_face_not():
    s = one_camera()
    vis = s.visible(0, np.array([[2.0, 0.0, np.pi]]))[0, 0]  # face 0's normal points at the camera
    assert vis[0] and not vis[4]
    # at 70° incidence exactly the faces ±1 (45° off) are seen, ±2 (90° off) are not
    assert vis[1] and vis[7] and not vis[2] and not vis[6]


@pytest.mark.parametrize(("delta_deg", "seen"), [(69.9, True), (-69.9, True), (70.1, False), (-70.1, False)])
def test_incidence_limit(delta_deg, seen):
    # face centre on the optical axis at 2 m; the direction to the camera is exactly π, so incidence = |δ|
    q = pose_with_face0_at([2.0, 0.0], np.pi + np.deg2rad(delta_deg))
    assert one_camera().visible(0, q[None])[0, 0, 0] == seen


@pytest.mark.parametrize(("bearing_deg", "seen"), [(44.9, True), (-44.9, True), (45.1, False), (-45.1, False)])
def test_cone_edge(bearing_deg, seen):
    b = np.deg2rad(bearing_deg)
    point = 2.0 * np.array([np.cos(b), np.sin(b)])
    q = pose_with_face0_at(point, b + np.pi)  # facing the camera head-on
    assert one_camera().visible(0, q[None])[0, 0, 0] == seen


@pytest.mark.parametrize(("distance", "seen"), [(4.49, True), (4.51, False)])
def test_range_limit(distance, seen):
    q = pose_with_face0_at([distance, 0.0], np.pi)
    assert one_camera().visible(0, q[None])[0, 0, 0] == seen


def test_object_behind_the_camera_is_not_seen():
    q = pose_with_face0_at([-2.0, 0.0], 0.0)  # facing the camera, but behind it
    assert not one_camera().visible(0, q[None]).any()


def test_feature_on_several_faces_is_visible_when_any_is():
    cfg = load_config(ROOT / "configs" / "octagon.yaml")
    s = SyntheticSensor.from_config(cfg)
    assert isinstance(s, FeatureSensor)
    red, cross = cfg.feature_names.index("red"), cfg.feature_names.index("cross")
    # viewpoint 0 sits at (2.5, 0): with θ = −2π·5/8, face 5 (red only) points along +x, at the camera; its
    # neighbours 4 and 6 (45° off) carry green/point, the cross (face 2) points away
    q = np.array([[0.0, 0.0, -2 * np.pi * 5 / 8]])
    vis = s.visible(0, q)[0, 0]
    assert vis[red] and not vis[cross]
    q2 = np.array([[0.0, 0.0, -2 * np.pi * 2 / 8]])  # face 2: red and cross
    vis2 = s.visible(0, q2)[0, 0]
    assert vis2[red] and vis2[cross]


def test_visibility_is_rotation_invariant_over_the_ring():
    """Rotating the object by one ring step about the centre moves its visibility to the next viewpoint."""
    s = SyntheticSensor.from_config(load_config(ROOT / "configs" / "octagon.yaml"))
    rng = np.random.default_rng(0)
    q = np.column_stack([rng.uniform(-2, 2, (500, 2)), rng.uniform(0, 2 * np.pi, 500)])
    a = 2 * np.pi / 10
    rot = np.column_stack(
        [np.cos(a) * q[:, 0] - np.sin(a) * q[:, 1], np.sin(a) * q[:, 0] + np.cos(a) * q[:, 1], q[:, 2] + a]
    )
    v0, v1 = s.visible(0, q), s.visible(0, rot)
    # allow a handful of flips exactly at a boundary (rounding)
    assert (v0 != np.roll(v1, -1, axis=1)).mean() < 1e-3
    assert 0.1 < v0.mean() < 0.9


def test_detection_probability_and_observations_match_the_detector_rates():
    s = one_camera()
    q = pose_with_face0_at([2.0, 0.0], np.pi)
    p = s.detection_probability_of(0, q[None])[0, 0]
    np.testing.assert_allclose(p, [0.9, 0.9, 0.05, 0.05, 0.05, 0.05, 0.05, 0.9])
    rng = np.random.default_rng(1)
    obs = np.array([s.observe(0, q, 0, rng) for _ in range(4000)])  # 4000 simulated views
    np.testing.assert_allclose(obs.mean(axis=0), p, atol=0.02)


def test_large_batches_are_chunked_consistently():
    s = SyntheticSensor.from_config(load_config(ROOT / "configs" / "octagon.yaml"))
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(-2, 2, (20000, 2)), rng.uniform(0, 2 * np.pi, 20000)])
    np.testing.assert_array_equal(s.visible(0, q)[-100:], s.visible(0, q[-100:]))


def test_paired_cameras_and_camera_frame_poses_see_what_the_ring_sees():
    """visible_from(states, camera poses) is visible() at those viewpoints, bit for bit; the same states in
    each camera's frame (camera at the origin looking along +x) agree up to rounding at the boundaries."""
    sensor = SyntheticSensor.from_config(load_config(ROOT / "configs" / "octagon.yaml"))
    rng = np.random.default_rng(9)
    q = np.column_stack([rng.uniform(-2, 2, (4000, 2)), rng.uniform(0, 2 * np.pi, 4000)])
    cams = sensor.viewpoints[rng.integers(10, size=4000)]
    rel = relative_poses(q, cams)
    world = sensor.visible_from(0, q, cams)
    assert (sensor.visible_from(0, rel, np.zeros(3)) != world).mean() < 1e-3  # rounding at the boundaries
    v = 3
    np.testing.assert_array_equal(sensor.visible_from(0, q, sensor.viewpoints[v]), sensor.visible(0, q)[:, v])
