"""The oracle strategy: its outcomes by hand, its probability of stopping against Monte Carlo draws of the true
sensor through the filter, its choice, and runs that only the GMM filter may make."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import ROOT
from helpers.planning import after_views
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.schema import Config
from avp_cli.planning.methods import Method, check, kernel_groups
from avp_cli.planning.oracle import OracleChooser
from avp_cli.run.trials import TrialSetup, run_trial_thresholds


def test_outcomes_enumerate_the_most_uncertain_features_with_the_true_probabilities():
    oracle = OracleChooser(angular_dim=2, max_features=2, epsilon=1e-3)
    p = np.array([0.9, 0.05, 0.5, 1 - 1e-6, 0.2])
    detected, probability = oracle.outcomes(p)
    # the two most uncertain (0.5, then 0.2) enumerated; the others at their more probable value
    want = {(True, False, a, True, b): (0.5 if a else 0.5) * (0.2 if b else 0.8) for a in (0, 1) for b in (0, 1)}
    got = {tuple(bool(x) for x in row): float(q) for row, q in zip(detected, probability, strict=True)}
    assert got.keys() == {tuple(bool(x) for x in k) for k in want}
    for k, q in want.items():
        assert got[tuple(bool(x) for x in k)] == pytest.approx(q, abs=1e-15)
    assert probability.sum() == pytest.approx(1.0, abs=1e-15)


@pytest.fixture(scope="module")
def two_steps_in(tiny_two_objects):
    """An oracle for trial 3 of the two-object config (stop rule 0.5 / 30°) and the filter after two views."""
    setup, truth, est = after_views(tiny_two_objects)
    strategy = setup.strategy(Method("gmm", "oracle"))
    oracle = strategy.for_stop(0.5, np.deg2rad(30.0)).for_truth(setup.true_detection_probabilities(truth))
    return oracle, est


def test_the_probability_of_stopping_is_that_of_the_true_sensor_through_the_filter(two_steps_in):
    oracle, est = two_steps_in
    stop, std = oracle.stop_probabilities(est)
    assert ((stop > 0.05) & (stop < 0.95)).sum() >= 3  # the check below sees stops and non-stops
    rng = np.random.default_rng(7)
    n = 600
    for a in np.flatnonzero((stop > 0.05) & (stop < 0.95))[:3]:
        draws = rng.random((n, oracle.probabilities.shape[1])) < oracle.probabilities[a]
        frequency = np.mean([oracle.after(est, a, d)[0] for d in draws])
        assert abs(frequency - stop[a]) <= 4 * np.sqrt(stop[a] * (1 - stop[a]) / n)


def test_the_oracle_takes_the_view_most_likely_to_stop_else_the_one_that_shrinks_the_angle_most(two_steps_in):
    oracle, est = two_steps_in
    stop, std = oracle.stop_probabilities(est)
    a = oracle.choose(est, np.zeros(len(stop)), 0, np.random.default_rng(0))
    assert stop[a] >= stop.max() - 1e-12 and std[a] == std[stop >= stop.max() - 1e-12].min()
    never = oracle.for_stop(0.5, np.deg2rad(0.01))  # no view can stop the trial: the smallest expected std
    stop, std = never.stop_probabilities(est)
    assert stop.max() == 0 and never.choose(est, np.zeros(len(stop)), 0, np.random.default_rng(0)) == np.argmin(std)


def test_oracle_trials_stop_sooner_than_random_ones_and_warm_only_the_filters_kernels(tiny_two_objects):
    setup = TrialSetup.build(Config.model_validate(tiny_two_objects.data), tiny_two_objects.table, backend="numba")
    thresholds = setup.config.trials.stop.angular_std_deg
    views = {
        s: np.mean([len(run_trial_thresholds(setup, t, Method("gmm", s), thresholds)[-1].sequence) for t in range(12)])
        for s in ("random", "oracle")
    }
    assert views["oracle"] < views["random"]
    assert kernel_groups([Method("gmm", "oracle")], negative_information=True) == ("update", "estimates", "negative")


def test_the_oracle_runs_on_the_gmm_filter_of_a_known_sensor_only(tiny_two_objects, tmp_path):
    with pytest.raises(ValueError, match="the oracle strategy runs on the gmm estimator"):
        check(Method("particles", "oracle"))
    t = tiny_two_objects
    args = ["run-trials", str(t.config_path), "--likelihoods", str(t.likelihoods), "--trials", "2"]
    result = CliRunner().invoke(
        app, [*args, "--estimator", "particles", "--strategy", "oracle", "--out", str(tmp_path / "x.csv")]
    )
    assert result.exit_code == 2 and list(tmp_path.iterdir()) == []
    assert result.stderr == (
        "error: the oracle strategy runs on the gmm estimator (its belief is copied per outcome), not 'particles'\n"
    )
    image = CliRunner().invoke(
        app,
        [
            "run-trials",
            str(ROOT / "configs" / "jam_tin.yaml"),
            "--strategy",
            "oracle",
            "--out",
            str(tmp_path / "y.csv"),
        ],
    )
    assert image.exit_code == 2 and list(tmp_path.iterdir()) == []
    assert image.stderr == (
        "error: the oracle strategy reads the sensor's true detection probabilities, which the image experiment's "
        "matches do not have (synthetic and table-top configs)\n"
    )
