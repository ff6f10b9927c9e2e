"""Camera-frame likelihoods: the transformed fit against a direct per-viewpoint fit (within sampling error),
the factored densities against the mixture they stand for, materialization at other poses, a camera that
looks away, and the fidelity warning of a coarse fit."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from helpers import ROOT
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.schema import Config
from avp_cli.core.frames import to_world_frame
from avp_cli.core.mixture import GaussianMixture
from avp_cli.models.fitting import aspect_components, aspect_densities, fit_viewpoint_feature
from avp_cli.sensors.synthetic.sensor import SyntheticSensor
from avp_cli.sensors.synthetic.training import train_likelihoods

BASE = yaml.safe_load((ROOT / "configs" / "octagon.yaml").read_text())
PERIODIC = np.array([False, False, True])


def config(**likelihood) -> Config:
    d = copy.deepcopy(BASE)
    d["likelihood"].update(likelihood)
    return Config.model_validate(d)


def camera_poses(rng, n) -> np.ndarray:
    """(n, 3) object poses in a camera's frame: 2.5 ± 0.8 m ahead, ±0.8 m aside, θ' uniform."""
    return np.column_stack([rng.normal(2.5, 0.8, n), rng.normal(0.0, 0.8, n), rng.uniform(0, 2 * np.pi, n)])


def to_world(rel: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Camera-frame poses (n, 3) as world states seen from camera ``pose`` (the inverse rigid motion)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    x = pose[0] + c * rel[:, 0] - s * rel[:, 1]
    y = pose[1] + s * rel[:, 0] + c * rel[:, 1]
    return np.column_stack([x, y, np.mod(rel[:, 2] + pose[2], 2 * np.pi)])


def scaled(fit) -> GaussianMixture:
    return GaussianMixture(fit.amplitudes, fit.means, fit.covariances, PERIODIC)


def test_the_moved_camera_frame_fit_equals_a_direct_fit_at_the_viewpoint_within_sampling_error():
    """Statistical test. A: the fit of camera-frame samples, moved to the pose v = (0.7 m, −1.2 m, 338°)
    (angles cross 0/2π). B, B′: fits of world-frame samples drawn for v alone (the same distribution mapped
    into the world, visibility from the world sensor at v), seeds differing. The mean |ĝ_A − ĝ_B| over
    held-out world states must stay within 1.5 × the seed-to-seed difference |ĝ_B − ĝ_B′| + 0.005 (EM with
    2 components, 20 000 pairs each); a move with the heading 10° off is more than 3 tolerances away."""
    cfg = config()
    pose = np.array([0.7, -1.2, np.deg2rad(338.0)])
    sensor = SyntheticSensor.from_config(cfg)
    world_sensor = SyntheticSensor(**{**sensor.__dict__, "viewpoints": pose[None, :]})
    f = cfg.feature_names.index("red")
    n = 20_000

    def fit(states, visible, seed):
        return fit_viewpoint_feature(states, visible, PERIODIC, 2, (1.0,), seed, np.random.default_rng(seed))

    rel = camera_poses(np.random.default_rng(1), n)
    a = scaled(fit(rel, sensor.visible_from(0, rel, np.zeros(3))[:, f], 11))
    fits_b = []
    for seed in (2, 3):
        states = to_world(camera_poses(np.random.default_rng(seed), n), pose)
        fits_b.append(scaled(fit(states, world_sensor.visible(0, states)[:, 0, f], 10 + seed)))
    test = to_world(camera_poses(np.random.default_rng(4), 5000), pose)

    def moved(gm, p):
        m, c = to_world_frame(gm.means, gm.covariances, p[None, :])
        return GaussianMixture(gm.weights, m[0], c[0], PERIODIC)

    g_a = moved(a, pose).pdf(test)
    g_b, g_b2 = (gm.pdf(test) for gm in fits_b)
    noise = np.abs(g_b - g_b2).mean()
    tolerance = 1.5 * noise + 0.005  # measured: noise ≈ 0.008, |A − B| ≈ 0.006–0.009
    assert np.abs(g_a - g_b).mean() <= tolerance
    assert np.abs(g_a - g_b2).mean() <= tolerance
    wrong = moved(a, pose + [0.0, 0.0, np.deg2rad(10.0)]).pdf(test)
    assert np.abs(wrong - g_b).mean() > 3 * tolerance


def test_factored_densities_are_the_pdf_of_the_mixture_they_stand_for():
    rng = np.random.default_rng(5)
    mu, cov = np.array([2.3, 0.4]), np.array([[0.9, 0.2], [0.2, 1.4]])
    mean_aspect, var_aspect = np.array([0.1, 2.0, 6.1]), np.array([0.05, 0.4, 1.2])
    means, covs = aspect_components(mu, cov, mean_aspect, var_aspect)
    x = np.column_stack([rng.normal(2.3, 1.2, 3000), rng.normal(0.4, 1.2, 3000), rng.uniform(0, 2 * np.pi, 3000)])
    want = np.exp(GaussianMixture(np.ones(3), means, covs, PERIODIC).component_logpdf(x))
    np.testing.assert_allclose(aspect_densities(x, mu, cov, mean_aspect, var_aspect), want, rtol=1e-4, atol=1e-12)
    # conditional on the position, the angular variance is the aspect's: Σθθ − Σθxy Σxy⁻¹ Σxyθ
    cond = covs[:, 2, 2] - np.einsum("ki,ij,kj->k", covs[:, 2, :2], np.linalg.inv(cov), covs[:, :2, 2])
    np.testing.assert_allclose(cond, var_aspect, rtol=1e-12)


@pytest.fixture(scope="module")
def small_camera():
    cfg = config(frame="camera", samples=8000, max_components=4)
    return cfg, train_likelihoods(cfg)


def test_a_table_materializes_at_any_poses(small_camera):
    """The ring's table moved to the 72 poses of a circle of the same radius is the circle's trained table:
    both draw the same cameras along the same circle, and the fit does not depend on the candidates."""
    cfg, table = small_camera
    d = copy.deepcopy(BASE)
    d["viewpoints"] = {"circle": {"count": 72, "radius": 2.5}}
    d["likelihood"].update(frame="camera", samples=8000, max_components=4)
    circle = Config.model_validate(d)
    trained = train_likelihoods(circle)
    moved = table.at_poses(circle.viewpoint_poses())
    np.testing.assert_array_equal(np.isfinite(moved.log_weights), np.isfinite(trained.log_weights))
    keep = np.isfinite(trained.log_weights)
    np.testing.assert_allclose(moved.log_weights[keep], trained.log_weights[keep], rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved.means, trained.means, rtol=0, atol=1e-12)
    np.testing.assert_allclose(moved.covariances, trained.covariances, rtol=0, atol=1e-12)
    same = table.at_poses(cfg.viewpoint_poses())
    np.testing.assert_allclose(same.means, table.means, rtol=0, atol=1e-12)


def test_camera_frame_training_is_calibrated_where_the_trials_happen(small_camera):
    cfg, table = small_camera
    sensor = SyntheticSensor.from_config(cfg)
    rng = np.random.default_rng(77)  # independent of the training streams
    q = np.column_stack([rng.uniform(-0.5, 0.5, (2000, 2)), rng.uniform(0, 2 * np.pi, 2000)])
    truth = sensor.detection_probability_of(0, q)
    mae = np.abs(table.probabilities(0, q) - truth).mean(axis=0)  # (V, F)
    stored = np.array([e["trial_region"]["mae"] for e in table.metadata["likelihoods"]]).T
    np.testing.assert_allclose(stored, mae, atol=0.02)
    assert mae.max() < 0.2
    assert table.metadata["frame"] == "camera"
    assert table.metadata["worst"]["trial_region_mae"] == pytest.approx(stored.max())


def test_a_camera_looking_away_expects_no_detection():
    """Listed poses: one camera looks at the region, one stands beside it looking away; from the second the
    predicted detection probability of every feature stays at the false-positive floor."""
    d = copy.deepcopy(BASE)
    d["viewpoints"] = {"poses": [{"x": 2.5, "y": 0.0, "heading_deg": 180}, {"x": 2.5, "y": 0.5, "heading_deg": 0}]}
    d["likelihood"].update(frame="camera", samples=8000, max_components=4)
    cfg = Config.model_validate(d)
    table = train_likelihoods(cfg)
    sensor = SyntheticSensor.from_config(cfg)
    rng = np.random.default_rng(8)
    q = np.column_stack([rng.uniform(-0.5, 0.5, (3000, 2)), rng.uniform(0, 2 * np.pi, 3000)])
    assert not sensor.visible(0, q)[:, 1].any()
    p = table.probabilities(0, q)
    assert np.max(p[:, 1] - table.floor) < 0.02
    towards = np.abs(p[:, 0] - sensor.detection_probability_of(0, q)[:, 0]).mean(axis=0)
    assert towards.max() < 0.2


def test_a_coarse_fit_warns_naming_the_feature_and_the_keys(tmp_path):
    """One component for a feature on four faces: its trial-region MAE exceeds 0.15 and the command says so
    on stderr (the file is still written)."""
    d = copy.deepcopy(BASE)
    d["objects"][0]["faces"] = {0: ["green"], 2: ["green"], 4: ["green"], 6: ["green"], 1: ["red"]}
    d["likelihood"].update(frame="camera", samples=6000, max_components=1)
    path = tmp_path / "coarse.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / "coarse.npz"
    result = CliRunner().invoke(app, ["train-likelihoods", str(path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.exists()
    lines = [line for line in result.stderr.splitlines() if line.startswith("warning: likelihood octagon/green")]
    assert len(lines) == 1
    assert "trials.true_pose_region" in lines[0]
    for key in ("likelihood.max_components (now 1)", "likelihood.samples", "likelihood.position_std"):
        assert key in lines[0]
    from avp_cli.models.likelihood import LikelihoodTable

    meta = LikelihoodTable.load(out).metadata
    assert meta["warnings"] == [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    green = next(e for e in meta["likelihoods"] if e["feature"] == "green")
    assert max(green["trial_region"]["mae"]) > 0.15
