"""Offline likelihood training: wrap-around, calibration against Monte Carlo truth (over the sampling region
and over the trial region), determinism, and the `avp train-likelihoods` command (the file format is tested
in test_likelihood.py)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from helpers import ROOT
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.core.frames import to_world_frame
from avp_cli.sensors.synthetic.sensor import SyntheticSensor
from avp_cli.sensors.synthetic.training import fit_wrapped_mixture, train_likelihoods, working_point

BASE = yaml.safe_load((ROOT / "configs" / "octagon.yaml").read_text())


def small_config_dict():
    """The octagon with few samples; 'point' only on face 4, 'cross' on no face."""
    d = copy.deepcopy(BASE)
    d["camera"]["max_incidence_deg"] = 70
    d["likelihood"].update(
        samples=6000,
        max_components=3,
        region={"x": [-2, 2], "y": [-2, 2]},
        covariance_inflation=[1.0, 1.25, 1.5, 2.0, 2.5, 3.0],
    )
    d["objects"][0]["faces"] = {
        0: ["green"],
        1: ["green"],
        2: ["red"],
        3: ["green"],
        4: ["green", "point"],
        5: ["red"],
        6: ["green"],
        7: ["green"],
    }
    return d


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "small.yaml"
    path.write_text(yaml.safe_dump(small_config_dict()))
    cfg = load_config(path)
    return path, cfg, train_likelihoods(cfg)


def circ_dist(a, b):
    return np.abs((np.asarray(a) - b + np.pi) % (2 * np.pi) - np.pi)


def test_working_point_lies_in_the_gap():
    rng = np.random.default_rng(0)
    angles = np.mod(rng.uniform(-np.deg2rad(40), np.deg2rad(40), 5000), 2 * np.pi)
    assert circ_dist(working_point(angles), np.pi) < np.deg2rad(10)


def test_fit_straddling_the_cut_gives_a_component_at_zero():
    rng = np.random.default_rng(1)
    n = 4000
    X = np.column_stack(
        [
            rng.normal(0, 0.5, n),
            rng.normal(0, 0.5, n),
            np.mod(rng.uniform(-np.deg2rad(40), np.deg2rad(40), n), 2 * np.pi),
        ]
    )
    w, m, S, info = fit_wrapped_mixture(X, np.array([False, False, True]), 1, random_state=0)
    assert info["n_components"] == 1
    assert 0 <= m[0, 2] < 2 * np.pi
    assert circ_dist(m[0, 2], 0.0) < np.deg2rad(3)
    # a uniform block of 80° has std 80°/√12 ≈ 23.1°; a fit across the cut would give ~170°
    np.testing.assert_allclose(np.rad2deg(np.sqrt(S[0, 2, 2])), 80 / np.sqrt(12), rtol=0.1)


def test_trained_likelihood_is_continuous_across_the_cut(small):
    _, cfg, table = small
    point = cfg.feature_names.index("point")
    v = 5  # camera at (−2.5, 0) looking along +x: face 4 faces it when θ ≈ 0
    assert cfg.viewpoint_poses()[v, 2] == pytest.approx(0.0)
    gm = table.mixture(0, v, point)
    assert circ_dist(gm.merged().means[0, 2], 0.0) < np.deg2rad(15)  # moment-matched mean (eq. 9), near the cut
    eps = 1e-4
    p = table.probability(0, v, point, np.array([[0, 0, eps], [0, 0, 2 * np.pi - eps], [0, 0, 0], [0, 0, np.pi]]))
    np.testing.assert_allclose(p[0], p[1], rtol=1e-3)
    assert p[2] > p[3] + 0.4  # seen at θ ≈ 0, not at 180°
    assert p[3] == pytest.approx(cfg.false_positive_probability[point], abs=0.02)


def test_calibration_against_monte_carlo_truth(small):
    _, cfg, table = small
    sensor = SyntheticSensor.from_config(cfg)
    rng = np.random.default_rng(12345)  # independent of the training streams
    q = np.column_stack([rng.uniform(-2, 2, (3000, 2)), rng.uniform(0, 2 * np.pi, 3000)])
    vis = sensor.visible(0, q)
    truth = np.where(vis, sensor.detection_probability, sensor.false_positive_probability)
    P = table.probabilities(0, q)
    assert np.all(P >= table.floor - 1e-12) and np.all(P <= 1.0 + 1e-9)
    present = [cfg.feature_names.index(f) for f in ("red", "green", "point")]
    mae = np.abs(P - truth).mean(axis=0)[:, present]  # (V, 3)
    assert mae.max() < 0.4 and mae.mean() < 0.3
    # the figure stored in the file is an honest held-out estimate
    stored = np.array(
        [[e["calibration"]["mae"][v] for e in table.metadata["likelihoods"] if e["n_components"]] for v in range(10)]
    )
    np.testing.assert_allclose(stored, mae, atol=0.03)
    # informative: the likelihood is clearly higher where the feature is visible
    for f in present:
        gap = [P[vis[:, v, f], v, f].mean() - P[~vis[:, v, f], v, f].mean() for v in range(10)]
        assert min(gap) > 0.2
    assert table.metadata["worst"]["coverage_2sigma"] > 0.9


def test_trial_region_calibration_against_monte_carlo_truth(small):
    """The trial-region figures in the file are honest held-out estimates over trials.true_pose_region."""
    _, cfg, table = small
    sensor = SyntheticSensor.from_config(cfg)
    rng = np.random.default_rng(54321)  # independent of the training streams
    q = np.column_stack([rng.uniform(-0.5, 0.5, (3000, 2)), rng.uniform(0, 2 * np.pi, 3000)])
    truth = np.where(sensor.visible(0, q), sensor.detection_probability, sensor.false_positive_probability)
    mae = np.abs(table.probabilities(0, q) - truth).mean(axis=0)  # (V, F)
    fitted = [e for e in table.metadata["likelihoods"] if e["n_components"]]
    stored = np.array([e["trial_region"]["mae"] for e in fitted]).T
    np.testing.assert_allclose(stored, mae[:, [cfg.feature_names.index(e["feature"]) for e in fitted]], atol=0.03)
    assert table.metadata["worst"]["trial_region_mae"] == pytest.approx(stored.max())
    assert table.metadata["trial_region"] == {"x": [-0.5, 0.5], "y": [-0.5, 0.5]}
    for e in fitted:  # the camera-frame mixture moved to viewpoint 0 is the table's
        m, c = to_world_frame(
            np.array(e["camera_frame"]["means"]), np.array(e["camera_frame"]["covariances"]), sensor.viewpoints[:1]
        )
        f = cfg.feature_names.index(e["feature"])
        np.testing.assert_allclose(table.means[0, 0, f, : len(m[0])], m[0], atol=1e-12)


def test_feature_absent_from_object_is_the_floor(small):
    _, cfg, table = small
    cross = cfg.feature_names.index("cross")
    assert np.all(np.isneginf(table.log_weights[0, :, cross]))
    q = np.array([[0.1, -0.2, 1.0], [1.5, 1.5, 4.0]])
    np.testing.assert_allclose(table.probabilities(0, q)[:, :, cross], 0.05)
    assert table.mixture(0, 3, cross).n_components == 0


def test_probability_is_floor_plus_the_scaled_mixture(small):
    _, cfg, table = small
    rng = np.random.default_rng(7)
    q = np.column_stack([rng.uniform(-2, 2, (50, 2)), rng.uniform(0, 2 * np.pi, 50)])
    for v, f in [(0, 0), (3, 1), (7, 2)]:
        expected = table.floor[f] + table.mixture(0, v, f).pdf(q)
        np.testing.assert_allclose(table.probability(0, v, f, q), expected, rtol=1e-9, atol=1e-12)


def test_training_is_byte_identical_for_the_same_config(small, tmp_path):
    _, cfg, table = small
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    table.save(a)
    train_likelihoods(cfg).save(b)
    assert a.read_bytes() == b.read_bytes()
    other = cfg.model_copy(update={"seed": cfg.seed + 1})
    c = tmp_path / "c.npz"
    train_likelihoods(other).save(c)
    assert c.read_bytes() != a.read_bytes()


def test_cli_trains_writes_the_file_and_figures(small, tmp_path):
    path, _, _ = small
    out, plots = tmp_path / "lik" / "small.npz", tmp_path / "plots"
    result = CliRunner().invoke(app, ["train-likelihoods", str(path), "--out", str(out), "--plot", str(plots)])
    assert result.exit_code == 0, result.output
    assert out.exists()
    assert "30 likelihoods fitted" in result.stdout
    assert sorted(p.name for p in plots.iterdir()) == [
        "octagon_green.png",
        "octagon_green_fit.png",
        "octagon_point.png",
        "octagon_point_fit.png",
        "octagon_red.png",
        "octagon_red_fit.png",
    ]


def test_cli_help_mentions_the_options():
    result = CliRunner().invoke(app, ["train-likelihoods", "--help"])
    assert result.exit_code == 0
    for word in ("--out", "--plot", "CONFIG"):
        assert word in result.stdout


@pytest.mark.slow
def test_octagon_training_is_calibrated(tmp_path):
    cfg = load_config(ROOT / "configs" / "octagon.yaml")
    table = train_likelihoods(cfg)
    # With the EM covariances (the default), a visible sample falls inside the 2σ ellipsoid about as often
    # as a Gaussian sample does inside its own (chi-square, 3 dof: 73.9 %).
    assert table.metadata["worst"]["coverage_2sigma"] > 0.70
    assert table.metadata["worst"]["mae"] < 0.25
    assert all(e["n_components"] >= 1 for e in table.metadata["likelihoods"])


def test_an_object_never_seen_is_refused_before_anything_is_written(tmp_path):
    # a face is seen only within 0.01° of facing the camera: fewer than 30 of the 2000 pairs, for every feature
    d = small_config_dict()
    d["camera"]["max_incidence_deg"] = 0.01
    d["likelihood"]["samples"] = 2000
    cfg = tmp_path / "blind.yaml"
    cfg.write_text(yaml.safe_dump(d))
    before = sorted(tmp_path.iterdir())
    out = tmp_path / "blind.npz"
    result = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr.endswith(
        f"error: {cfg}: objects[0]: no feature of object 'octagon' is visible from any viewpoint often enough to "
        "fit a likelihood (placed in likelihood.region, with camera.max_range 4.5 m, aperture_deg 90, "
        "max_incidence_deg 0.01): trials could learn nothing of it\n"
    )
    assert "likelihoods fitted" not in result.stdout
    assert sorted(tmp_path.iterdir()) == before
    # the same count the refusal relies on, from the sensor itself
    sensor = SyntheticSensor.from_config(load_config(cfg))
    states = np.random.default_rng([d["seed"], 1, 0]).random((200, 3)) * [4, 4, 2 * np.pi] - [2, 2, 0]
    assert sensor.visible(0, states).sum(axis=(0, 1)).max() < 30


def test_an_object_without_features_is_refused_by_the_config_not_fitted_as_perfect(tmp_path):
    d = small_config_dict()
    d["objects"][0]["faces"] = {}
    cfg = tmp_path / "bare.yaml"
    cfg.write_text(yaml.safe_dump(d))
    result = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(tmp_path / "bare.npz")])
    assert result.exit_code == 2
    assert result.stderr == (
        f"error: {cfg}: objects[0].faces: object 'octagon' carries no feature, so no detection could tell anything "
        "about it; put at least one of red, green, point, cross on a face\n"
    )
    assert result.stdout == "" and sorted(tmp_path.iterdir()) == [cfg]
