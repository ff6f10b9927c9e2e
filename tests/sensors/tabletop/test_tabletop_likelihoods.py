"""The table-top likelihoods: a fit moved in azimuth against a fit made directly at that azimuth and against
the true detection probability; the class × stable pose posterior against brute-force Bayes."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from helpers import ROOT

from avp_cli.core.mixture import GaussianMixture
from avp_cli.planning.methods import Method
from avp_cli.sensors import kinds
from avp_cli.sensors.tabletop.geometry import TabletopSensor
from avp_cli.sensors.tabletop.training import (
    PERIODIC,
    camera_frame_samples,
    fit_feature,
    ring_camera,
    to_viewpoint,
    train_tabletop,
)

BASE = yaml.safe_load((ROOT / "configs" / "tabletop.yaml").read_text())


def small_config(**likelihood):
    """One box (on its bottom or on face 1) with a dot on face 0 and a cross on its top, two rings of 12."""
    data = copy.deepcopy(BASE)
    box = {"size_m": [0.2, 0.1, 0.1]}
    data["objects"] = [{"name": "box", "box": box, "faces": {0: ["dot"], "top": ["cross"]}, "rests_on": ["bottom", 1]}]
    data["viewpoints"]["hemisphere"] = {"radius_m": 1.0, "elevations_deg": [20, 60], "per_ring": 12}
    data["likelihood"] = {"samples": 6000, "max_components": 3, **likelihood}
    return kinds.KINDS["tabletop"].validated(data, "small.yaml")


def test_a_fit_moved_in_azimuth_is_the_fit_made_at_that_azimuth():
    """The ring's fit at azimuth 0 moved to 90° (`to_viewpoint`) against EM run directly on the same states
    turned by 90° about the vertical, seen from the camera at 90° (the sensor sees the same: checked), with the
    same seeds: the two mixtures agree at any state (EM and k-means++ are equivariant under the turn; 90° moves
    the yaw working point by exactly 18 bins)."""
    cfg = small_config()
    sensor = TabletopSensor.from_config(cfg)
    q = camera_frame_samples(cfg, np.random.default_rng(7), 6000)
    phi = np.pi / 2
    c, s = np.cos(phi), np.sin(phi)
    world = np.column_stack(
        [c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1], q[:, 2], np.mod(q[:, 3] + phi, 2 * np.pi)]
    )
    # the dot on face 0 from 20°; the cross on the top turned sideways (the box on face 1) from 20°, and upright
    # from 60° (seen whatever the yaw)
    for h, ring, f in ((0, 0, 0), (1, 0, 1), (0, 1, 1)):
        cam0 = ring_camera(cfg, ring)
        cam90 = np.array([-cam0[1], cam0[0], cam0[2]])  # turned by 90°
        shown = sensor.visible_from(h, q, cam0)[:, f]
        assert shown.mean() > 0.1
        np.testing.assert_array_equal(sensor.visible_from(h, world, cam90)[:, f], shown)
        moved = fit_feature(q, shown, 3, (1.0, 1.5), 11, np.random.default_rng(3))
        direct = fit_feature(world, shown, 3, (1.0, 1.5), 11, np.random.default_rng(3))
        m, S = to_viewpoint(moved.means, moved.covariances, np.zeros(2), np.array([phi]))
        probe = np.random.default_rng(5).uniform([-0.3, -0.3, -0.05, 0], [0.3, 0.3, 0.05, 2 * np.pi], (500, 4))
        a = GaussianMixture(moved.amplitudes, m[0], S[0], PERIODIC)
        b = GaussianMixture(direct.amplitudes, direct.means, direct.covariances, PERIODIC)
        scale = moved.amplitudes.sum() / a.weights.sum()
        np.testing.assert_allclose(
            scale * a.pdf(probe), direct.amplitudes.sum() / b.weights.sum() * b.pdf(probe), rtol=1e-5, atol=1e-8
        )


@pytest.mark.slow
def test_the_trained_table_at_every_azimuth_is_close_to_the_true_detection_probability():
    """Monte Carlo truth over the trial region: at every viewpoint of both rings (the fits moved to 12
    azimuths each) the mean |P_model − P_true| of each likelihood stays within 0.15 and is the same on every
    azimuth of a ring up to the sampling noise (the region is a square, the training disc is round)."""
    cfg = small_config()
    table = train_tabletop(cfg)
    sensor = TabletopSensor.from_config(cfg)
    region = cfg.trials.true_pose_region
    states = np.random.default_rng(9).uniform(
        [*(region[k][0] for k in "xyz"), 0.0], [*(region[k][1] for k in "xyz"), 2 * np.pi], (4000, 4)
    )
    for h in range(2):
        truth = sensor.detection_probability_of(h, states)  # (N, V, F)
        error = np.abs(table.probabilities(h, states) - truth).mean(axis=0)  # (V, F)
        assert error.max() <= 0.15, error
        for ring in range(2):
            on_ring = error[sensor.ring == ring]
            assert (on_ring.max(axis=0) - on_ring.min(axis=0)).max() <= 0.03


@pytest.mark.parametrize("negative", [False, True], ids=["detections-only", "with-non-detections"])
def test_the_stable_pose_posterior_is_brute_force_bayes(negative):
    """One view's update of the GMM belief over class × stable pose against Bayes by Monte Carlo: p(h | z) ∝
    p(h) E_{q ~ prior}[Π_f P(z_f | q, h, v)] with 400 000 prior samples — the paper's update multiplies in the
    detected features only, with ``negative_information`` also 1 − P for each feature not detected — for each
    observation of the two features from two viewpoints."""
    cfg = small_config()
    cfg = cfg.model_copy(update={"filter": cfg.filter.model_copy(update={"negative_information": negative})})
    table = train_tabletop(cfg)
    setup = kinds.KINDS["tabletop"].setup(cfg, table, "numpy")
    q = cfg.prior_mixture().sample(400_000, np.random.default_rng(1))
    for v in (0, 14):
        probs = [table.probabilities(h, q, viewpoints=[v])[:, 0, :] for h in range(2)]  # (N, F) each
        for detected in ([True, False], [False, True], [True, True]):  # the dot, the cross (not stripe, ring)
            z = np.array([*detected, False, False])
            est = setup.estimator(Method("gmm", "planned"))
            est.update(v, z)
            missed = (lambda p: 1.0 - p) if negative else (lambda p: 1.0)
            evidence = np.array([np.prod(np.where(z, p, missed(p)), axis=1).mean() for p in probs])
            np.testing.assert_allclose(est.class_probabilities, evidence / evidence.sum(), atol=5e-3)
