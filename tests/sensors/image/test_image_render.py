"""The textured-tin renderer against hand-computed pinhole projections; the label seam; back-projection."""

from __future__ import annotations

import numpy as np
import pytest

from avp_cli.sensors.image.render import (
    Conditions,
    Light,
    PinholeCamera,
    Tin,
    relative_pose,
    render,
    surface_points,
)

F, W, H = 500.0, 400, 300


def hand_project(point_obj, rel_pose, cam_height, focal, width, height):
    """Pixel of an object-frame point for a level camera (pitch 0): u = c_u − f·Y/X, v = c_v − f·(Z − h)/X."""
    x, y, th = rel_pose
    px = x + np.cos(th) * point_obj[0] - np.sin(th) * point_obj[1]
    py = y + np.sin(th) * point_obj[0] + np.cos(th) * point_obj[1]
    return np.array([(width - 1) / 2 - focal * py / px, (height - 1) / 2 - focal * (point_obj[2] - cam_height) / px])


def dot_label(rows=200, cols=800, at=(100, 300), half=8):
    lab = np.zeros((rows, cols), np.float32)
    r, c = at
    lab[r - half : r + half + 1, c - half : c + half + 1] = 1.0
    return lab


def tin_with(label, seam=0.0):
    return Tin(
        radius=0.04,
        body_height=0.1,
        lid_height=0.01,
        lid_radius=0.042,
        label=label,
        label_bottom=0.02,
        label_top=0.08,
        seam=seam,
        body_grey=0.0,
        lid_grey=0.0,
    )


def bright_centroid(img, threshold=64):
    vv, uu = np.nonzero(img > threshold)
    w = img[vv, uu].astype(float)
    return np.array([(uu * w).sum() / w.sum(), (vv * w).sum() / w.sum()])


@pytest.mark.parametrize(("offset_deg", "bearing_deg", "seam_deg"), [(0.0, 0.0, 0.0), (35.0, 5.0, 40.0)])
def test_a_label_dot_appears_at_its_hand_projected_pixel(offset_deg, bearing_deg, seam_deg):
    tin = tin_with(dot_label(), np.deg2rad(seam_deg))
    # the dot's texel centre (row 100, column 300) → object azimuth ψ and height z by the label mapping
    psi = np.deg2rad(seam_deg) + (300 + 0.5) / 800 * 2 * np.pi
    z = 0.08 - (100 + 0.5) / 200 * 0.06
    # seen from `offset_deg` beside the dot's own azimuth, off the optical axis by `bearing_deg`
    pose = relative_pose(psi + np.deg2rad(offset_deg), 0.5, np.deg2rad(bearing_deg))
    cam = PinholeCamera(W, H, F, height_m=0.05, pitch=0.0)
    img = render(
        tin,
        cam,
        pose,
        Conditions(Light(0.0, 0.0, 1.0, 0.0), noise_std=0.0, backdrop_grey=0.0),
        np.random.default_rng(0),
    )
    want = hand_project([0.04 * np.cos(psi), 0.04 * np.sin(psi), z], pose, 0.05, F, W, H)
    assert np.allclose(bright_centroid(img), want, atol=0.25)


def test_the_label_seam_sits_at_its_configured_azimuth():
    lab = np.zeros((64, 512), np.float32)
    lab[:, 256:] = 1.0  # columns before the seam (the label's end) white, after it (its start) black
    seam = np.deg2rad(70.0)
    tin = tin_with(lab, seam)
    cam = PinholeCamera(W, H, F, height_m=0.05, pitch=0.0)
    # the camera at the seam's azimuth: the seam projects onto the centre column
    img = render(
        tin,
        cam,
        relative_pose(seam, 0.5),
        Conditions(Light(0.0, 0.0, 1.0, 0.0), noise_std=0.0),
        np.random.default_rng(0),
    ).astype(float)
    row = int(
        round(
            hand_project([0.04 * np.cos(seam), 0.04 * np.sin(seam), 0.05], relative_pose(seam, 0.5), 0.05, F, W, H)[1]
        )
    )
    cu = (W - 1) / 2
    # label columns increase to the viewer's right: white (end of the label) left of the seam, black right
    assert img[row, int(cu) - 4] > 200 and img[row, int(cu) + 5] < 60
    step = np.flatnonzero(np.diff(img[row, int(cu) - 10 : int(cu) + 11]) < -100)
    assert len(step) == 1 and abs(int(cu) - 10 + step[0] + 0.5 - cu) <= 1.0


def test_projection_and_back_projection_are_inverse_and_agree_with_the_hand_formula():
    tin = tin_with(dot_label())
    cam = PinholeCamera(W, H, F, height_m=0.05, pitch=0.0)
    pose = relative_pose(1.0, 0.45, 0.1)
    psi = 1.0 + np.linspace(-1.0, 1.0, 7)  # facing the camera
    pts = np.stack([0.04 * np.cos(psi), 0.04 * np.sin(psi), np.linspace(0.01, 0.09, 7)], 1)
    uv = np.array([hand_project(p, pose, 0.05, F, W, H) for p in pts])
    assert np.allclose(surface_points(tin, cam, pose, uv), pts, atol=1e-9)


def test_bearing_is_the_exact_horizontal_angle_for_a_pitched_camera():
    cam = PinholeCamera(W, H, F, height_m=0.2, pitch=np.deg2rad(20.0))
    rng = np.random.default_rng(3)
    pts = np.stack([rng.uniform(0.3, 1.0, 20), rng.uniform(-0.2, 0.2, 20), rng.uniform(0.0, 0.15, 20)], 1)
    uv, depth = cam.project(pts)
    assert np.all(depth > 0)
    assert np.allclose(cam.bearing(uv[:, 0], uv[:, 1]), np.arctan2(pts[:, 1], pts[:, 0]), atol=1e-12)
    # and the ray through the projected pixel passes through the point
    d = cam.rays(uv[:, 0], uv[:, 1])
    rel = pts - [0, 0, 0.2]
    cross = np.cross(d, rel)
    assert np.allclose(cross, 0.0, atol=1e-12)


def test_render_is_deterministic_for_a_seed_and_noise_differs_between_seeds():
    tin = tin_with(dot_label())
    cam = PinholeCamera(160, 120, 200.0, height_m=0.05)
    cond = Conditions(noise_std=5.0)
    a = render(tin, cam, relative_pose(0.0, 0.4), cond, np.random.default_rng(1))
    b = render(tin, cam, relative_pose(0.0, 0.4), cond, np.random.default_rng(1))
    c = render(tin, cam, relative_pose(0.0, 0.4), cond, np.random.default_rng(2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
