"""The table-top sensor's face visibility against hand geometry: a box on the table seen from chosen cameras."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from helpers import ROOT

from avp_cli.sensors import kinds
from avp_cli.sensors.tabletop.geometry import TabletopSensor, solid

BASE = yaml.safe_load((ROOT / "configs" / "tabletop.yaml").read_text())


def box_sensor(aperture=(60, 45), max_range=2.0, incidence=60) -> tuple[TabletopSensor, list[str]]:
    """A 0.2 × 0.1 × 0.1 m box resting on its bottom or on face 1 (+y), cameras at 1 m on rings of 15° and 65°,
    12 per ring (viewpoint 3 at azimuth 90°), looking at the origin."""
    data = copy.deepcopy(BASE)
    data["objects"] = [
        {"name": "box", "box": {"size_m": [0.2, 0.1, 0.1]}, "faces": {0: ["dot"]}, "rests_on": ["bottom", 1]}
    ]
    data["viewpoints"]["hemisphere"] = {"radius_m": 1.0, "elevations_deg": [15, 65], "per_ring": 12}
    data["camera"] = {"aperture_deg": list(aperture), "max_range": max_range, "max_incidence_deg": incidence}
    cfg = kinds.KINDS["tabletop"].validated(data, "t.yaml")
    return TabletopSensor.from_config(cfg), list(solid(cfg.objects[0]).labels)


def seen(sensor, labels, h, state, viewpoint) -> set[str]:
    faces = sensor.faces_visible(h, np.array([state], dtype=float))[0, viewpoint]
    return {labels[s] for s in np.flatnonzero(faces)}


AZ0_LOW, AZ90_LOW, AZ0_HIGH = 0, 3, 12  # (azimuth, elevation) (0°, 15°), (90°, 15°), (0°, 65°)


def test_a_box_on_its_bottom_shows_the_face_towards_a_low_camera_and_its_top_to_a_high_one():
    """Camera (0°, 15°) at (0.966, 0, 0.259): face 0 (+x, centre (0.1, 0, 0.05)) at 13.6° incidence; the top
    (centre (0, 0, 0.1)) at 80.7° > 60°; faces 1, 3 edge-on (90°), face 2 turned away. Camera (0°, 65°) at
    (0.423, 0, 0.906): the top at 27.6°, face 0 at 69.4° > 60°. Turned by yaw 90°, face 0 points at +y."""
    sensor, labels = box_sensor()
    at_rest = [0.0, 0.0, 0.0, 0.0]
    assert seen(sensor, labels, 0, at_rest, AZ0_LOW) == {"0"}
    assert seen(sensor, labels, 0, at_rest, AZ90_LOW) == {"1"}
    assert seen(sensor, labels, 0, at_rest, AZ0_HIGH) == {"top"}
    assert seen(sensor, labels, 0, [0.0, 0.0, 0.0, np.pi / 2], AZ90_LOW) == {"0"}
    assert seen(sensor, labels, 0, [0.0, 0.0, 0.0, np.pi], AZ0_LOW) == {"2"}


def test_a_box_resting_on_face_1_turns_its_top_sideways_and_never_shows_the_resting_face():
    """On face 1 (+y down) the box's −y face (3) is up, its top faces +x, its face 2 (−x) faces +y and face 0
    faces −y; the centre is 0.05 m above the table."""
    sensor, labels = box_sensor()
    hyp = sensor.hypotheses[1]
    assert hyp.centre_height == pytest.approx(0.05)
    np.testing.assert_allclose(hyp.normals[labels.index("top")], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(hyp.normals[labels.index("1")], [0, 0, -1], atol=1e-12)
    at_rest = [0.0, 0.0, 0.0, 0.0]
    assert seen(sensor, labels, 1, at_rest, AZ0_LOW) == {"top"}
    assert seen(sensor, labels, 1, at_rest, AZ90_LOW) == {"2"}
    assert seen(sensor, labels, 1, at_rest, AZ0_HIGH) == {"3"}
    wide = TabletopSensor.from_config(kinds.KINDS["tabletop"].validated(BASE, "t.yaml"))
    states = np.random.default_rng(0).uniform([-0.2, -0.2, -0.05, 0], [0.2, 0.2, 0.05, 2 * np.pi], (200, 4))
    for h, hyp in enumerate(wide.hypotheses):  # the resting face from any viewpoint, any pose: never
        assert not wide.faces_visible(h, states)[..., hyp.resting].any()


def test_the_frustum_and_the_range_hide_a_face_that_faces_the_camera():
    """The box at (0, 0.8): from (0.966, 0, 0.259) looking at the origin, face 0's centre (0.1, 0.8, 0.05) is at
    bearing atan(0.8 / 0.890) = 41.9° from the axis (outside ±30°, inside ±50°) at 43° incidence, face 3's
    (0, 0.75, 0.05) at atan(0.75 / 0.987) = 37.2° at 52.8° incidence (−y faces the camera on the +x side). At the
    origin face 0 is 0.891 m from the camera: outside a 0.85 m range."""
    far = [0.0, 0.8, 0.0, 0.0]
    sensor, labels = box_sensor(aperture=(60, 45))
    assert seen(sensor, labels, 0, far, AZ0_LOW) == set()
    sensor, labels = box_sensor(aperture=(100, 45))
    assert seen(sensor, labels, 0, far, AZ0_LOW) == {"0", "3"}
    sensor, labels = box_sensor(max_range=0.85)
    assert seen(sensor, labels, 0, [0.0, 0.0, 0.0, 0.0], AZ0_LOW) == set()
    sensor, labels = box_sensor(max_range=0.9)
    assert seen(sensor, labels, 0, [0.0, 0.0, 0.0, 0.0], AZ0_LOW) == {"0"}
