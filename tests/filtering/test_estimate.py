"""The reported pose (`estimator.point`): the posterior mean against a grid integral of Bayes' rule, the
mode as the paper reports it, and the config key's validation."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.config.schema import Config
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering.backend import BACKENDS
from avp_cli.filtering.belief import Belief, FeatureLikelihood
from avp_cli.planning.methods import Method

PERIODIC = np.array([False, False, True])


def _belief_after_one_detection() -> tuple[Belief, FeatureLikelihood]:
    """A broad prior (x-y std 1 m, θ std 44°) times one scaled two-lobe likelihood over its floor."""
    prior = GaussianMixture([1.0], [[0.0, 0.0, np.pi]], [np.diag([1.0, 1.0, 0.6])], PERIODIC)
    lobes = GaussianMixture(
        [0.5, 0.3],
        [[0.8, -0.2, 0.3], [-0.6, 0.9, 4.0]],
        [[[0.3, 0.05, 0.02], [0.05, 0.4, 0.0], [0.02, 0.0, 0.5]], np.diag([0.2, 0.3, 0.8])],
        PERIODIC,
    )
    lik = FeatureLikelihood(0.05, lobes)
    belief, _ = Belief([prior]).update([lik])
    return belief, lik


def test_the_merged_mean_is_the_posterior_mean_of_a_grid_integral():
    """Bayes' rule on a 0.125 m × 0.125 m × 4° grid (prior density × floor + lobes, normalized; the
    rectangle rule is spectrally accurate on these smooth, decaying or periodic integrands): its mean equals
    the merged mean of the product mixture (eq. 9; θ about that mean, the posterior's mass beyond ±180° of
    it being negligible)."""
    belief, lik = _belief_after_one_detection()
    prior = GaussianMixture([1.0], [[0.0, 0.0, np.pi]], [np.diag([1.0, 1.0, 0.6])], PERIODIC)
    xs = np.arange(-5.0, 5.0, 0.125)
    ts = np.deg2rad(np.arange(0.0, 360.0, 4.0))
    X, Y, T = np.meshgrid(xs, xs, ts, indexing="ij")
    g = np.column_stack([X.ravel(), Y.ravel(), T.ravel()])
    w = prior.pdf(g) * lik.probability(g)
    w /= w.sum()
    means, _ = belief.merged()
    about = (g[:, 2] - means[0][2] + np.pi) % (2 * np.pi) - np.pi  # θ − merged θ, wrapped to [−π, π)
    np.testing.assert_allclose(means[0][:2], [w @ g[:, 0], w @ g[:, 1]], atol=1e-4)
    assert abs(w @ about) < np.deg2rad(0.05)


@pytest.mark.parametrize("backend", BACKENDS)
def test_point_mean_reports_the_merged_mean_and_mode_the_maximum(tiny_two_objects, backend):
    """After a few detections: `point: mean` gives the merged mean of the most probable class, `point: mode`
    the maximum of its mixture, which differ; the two estimators hold the same belief."""
    setup = tiny_two_objects.setup()
    setup.backend = backend
    ests = {}
    for point in ("mean", "mode"):
        setup.config = setup.config.model_copy(
            update={"estimator": setup.config.estimator.model_copy(update={"point": point})}
        )
        est = setup.estimator(Method("gmm", "random"))
        assert est.point == point
        for v, det in ((0, [True, False, True, False]), (4, [False, True, False, False]), (7, [True] * 4)):
            est.update(v, np.array(det))
        ests[point] = est
    c = int(np.argmax(ests["mean"].class_probabilities))
    means, _ = ests["mean"].merged()
    cm, mean = ests["mean"].pose_estimate()
    cd, mode = ests["mode"].pose_estimate()
    assert cm == cd == c
    np.testing.assert_array_equal(mean, means[c])
    np.testing.assert_allclose(mode, ests["mode"].belief.mixtures[c].mode(), atol=1e-6)
    assert np.abs(mean - mode).max() > 1e-3
    np.testing.assert_array_equal(ests["mean"].class_probabilities, ests["mode"].class_probabilities)


def test_the_particle_estimator_reports_its_weighted_mean(tiny_two_objects):
    setup = tiny_two_objects.setup()
    setup.config = setup.config.model_copy(
        update={"estimator": setup.config.estimator.model_copy(update={"point": "mean", "count": 500})}
    )
    est = setup.estimator(Method("particles", "random"), np.random.default_rng(3))
    est.update(2, np.array([True, True, False, False]))
    c, pose = est.pose_estimate()
    np.testing.assert_array_equal(pose, est.merged()[0][c])


def test_new_configs_report_the_mean_and_the_paper_config_the_mode():
    from conftest import ROOT

    assert load_config(ROOT / "configs" / "octagon.yaml").estimator.point == "mode"
    for name in ("octagon_camera", "octagon_circle", "two_objects"):
        assert load_config(ROOT / "configs" / f"{name}.yaml").estimator.point == "mean"


def test_an_unknown_point_estimate_stops_with_its_key_path_and_writes_nothing(tmp_path):
    from conftest import ROOT

    d = yaml.safe_load((ROOT / "configs" / "octagon_camera.yaml").read_text())
    d = copy.deepcopy(d)
    d["estimator"] = {"point": "median"}
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(d))
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(app, ["run-trials", str(cfg), "--out", str(out), "--trials", "1"])
    assert result.exit_code == 2, result.output
    assert f"{cfg}: estimator.point: " in result.stderr
    assert "'mean'" in result.stderr and "'mode'" in result.stderr
    assert list(tmp_path.iterdir()) == [cfg]
    with pytest.raises(ValueError):
        Config.model_validate(d)
