"""The trial loop: the stop rule, the paired design, one pass over thresholds, and the methods it runs —
checked against the recorded steps and hand-built references, not only against itself."""

from __future__ import annotations

import numpy as np
import pytest

from avp_cli.planning import methods
from avp_cli.planning.base import Criterion
from avp_cli.planning.methods import ESTIMATORS, Entry, Method
from avp_cli.run.records import rows
from avp_cli.run.trials import run_trial, run_trial_thresholds


def _rows(setup, *args, **kw):
    """(results row, steps rows) of `run_trial`."""
    return rows(setup.config, run_trial(setup, *args, **kw))


def test_stop_rule_threshold_and_max_views(tiny_two_objects):
    setup = tiny_two_objects.setup(stop={"class_probability": 0.5})
    row, steps = _rows(setup, 0, Method("gmm", "planned"), 360.0, record_steps=True)
    assert (row["views"], row["stopped_by"]) == (1, "threshold")  # any spread is below 360°
    row, steps = _rows(setup, 0, Method("gmm", "planned"), 0.01, record_steps=True)
    assert (row["views"], row["stopped_by"]) == (6, "max_views")
    assert [s["step"] for s in steps] == [1, 2, 3, 4, 5, 6]


@pytest.mark.parametrize("trial", [0, 1, 2, 3])
def test_the_trial_stops_at_the_first_confident_step_below_the_threshold(tiny_two_objects, trial):
    """Against the recorded steps of one long run: for thresholds 10–45° the trial stops at the first step
    whose most probable class has probability ≥ class_probability and whose angular std ≤ the threshold."""
    q = 0.6
    setup = tiny_two_objects.setup(max_views=12, stop={"class_probability": q})
    method = Method("gmm", "planned")
    full = run_trial(setup, trial, method, 1e-6, record_steps=True)  # never stops before max_views
    assert full.stopped_by == "max_views" and len(full.steps) == 12
    confident = [s.class_probabilities.max() >= q for s in full.steps]
    std_deg = [np.rad2deg(s.std[2]) for s in full.steps]
    stopped = 0
    for threshold in (10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0):
        first = next((i + 1 for i in range(12) if confident[i] and std_deg[i] <= threshold), None)
        got = run_trial(setup, trial, method, threshold)
        if first is None:
            assert (len(got.sequence), got.stopped_by) == (12, "max_views")
        else:
            assert (len(got.sequence), got.stopped_by) == (first, "threshold")
            assert got.sequence == full.sequence[:first]
            stopped += 1
    assert stopped >= 1  # some threshold did stop the loop early


def test_class_probability_gates_the_stop(tiny_two_objects):
    setup = tiny_two_objects.setup(stop={"class_probability": 1.0})  # two classes: never certain
    row, _ = _rows(setup, 1, Method("gmm", "random"), 360.0)
    assert (row["views"], row["stopped_by"]) == (6, "max_views")


def test_paired_truth_and_viewpoint_sequence_start(tiny_two_objects):
    setup = tiny_two_objects.setup()
    rs = [_rows(setup, 4, Method("gmm", s), t)[0] for s in ("random", "planned") for t in (17.5, 27.5)]
    keys = ("true_object", "true_x", "true_y", "true_theta_deg")
    assert len({tuple(r[k] for k in keys) for r in rs}) == 1
    assert len({r["viewpoint_sequence"].split("-")[0] for r in rs}) == 1
    other = _rows(setup, 5, Method("gmm", "random"), 17.5)[0]
    assert other["true_x"] != rs[0]["true_x"]


@pytest.mark.parametrize("strategy", ["random", "planned"])
def test_one_pass_over_thresholds_equals_separate_runs(tiny_two_objects, strategy):
    setup = tiny_two_objects.setup(stop={"class_probability": 0.5})
    thresholds = [60.0, 10.0, 30.0]
    method = Method("gmm", strategy)
    together = [rows(setup.config, o) for o in run_trial_thresholds(setup, 3, method, thresholds, True)]
    timing = ("step_ms_median", "step_ms_max", "step_ms")
    for threshold, (row, steps) in zip(thresholds, together, strict=True):
        alone, alone_steps = _rows(setup, 3, method, threshold, record_steps=True)
        assert {k: v for k, v in row.items() if k not in timing} == {k: v for k, v in alone.items() if k not in timing}
        assert [{k: v for k, v in s.items() if k != "step_ms"} for s in steps] == [
            {k: v for k, v in s.items() if k != "step_ms"} for s in alone_steps
        ]
    assert len({row["views"] for row, _ in together}) > 1  # the thresholds did stop at different steps


class _ThresholdChooser:
    """A chooser whose step depends on the stop threshold it was made for (as a stop-aware criterion's)."""

    name, criterion_name, stop_aware, knows_truth = "planned", "threshold_steps", True, False

    def __init__(self, n_viewpoints: int, made_for: list, threshold_rad: float | None = None):
        self.n, self.made_for, self.threshold = n_viewpoints, made_for, threshold_rad

    def for_stop(self, class_probability: float, angular_std_rad: float):
        self.made_for.append(angular_std_rad)
        return _ThresholdChooser(self.n, self.made_for, angular_std_rad)

    def choose(self, estimator, visits, current, rng):
        return (current + 1 + int(round(np.rad2deg(self.threshold))) % (self.n - 1)) % self.n


def test_a_stop_aware_strategy_runs_once_per_threshold_from_the_trials_stream(tiny_two_objects, monkeypatch):
    setup = tiny_two_objects.setup(stop={"class_probability": 0.5})
    made_for = []
    monkeypatch.setattr(setup, "strategy", lambda method: _ThresholdChooser(setup.config.n_viewpoints, made_for))
    thresholds = [1.0, 2.0]  # below any reachable spread: each run goes to max_views, stepping by 2 or 3
    method = Method("gmm", "planned")
    together = run_trial_thresholds(setup, 4, method, thresholds)
    assert np.allclose(np.rad2deg(made_for), thresholds)
    first, n = together[0].sequence[0], setup.config.n_viewpoints
    for t, outcome in zip(thresholds, together, strict=True):
        step = 1 + int(t) % (n - 1)
        assert outcome.sequence == tuple((first + i * step) % n for i in range(len(outcome.sequence)))
        alone = run_trial_thresholds(setup, 4, method, [t])[0]
        assert (alone.sequence, alone.est_object, alone.est_pose.tolist(), alone.true_pose.tolist()) == (
            outcome.sequence,
            outcome.est_object,
            outcome.est_pose.tolist(),
            outcome.true_pose.tolist(),
        )
    assert (
        together[0].sequence != together[1].sequence
        and together[0].true_pose.tolist() == together[1].true_pose.tolist()
    )


def test_recorded_steps_replay_through_a_fresh_estimator(tiny_two_objects):
    """The steps' class probabilities and means are those of an estimator fed the recorded observations."""
    setup = tiny_two_objects.setup()
    method = Method("gmm", "planned")
    out = run_trial(setup, 2, method, 1e-6, record_steps=True)
    est = setup.estimator(method)
    for s in out.steps:
        est.update(s.viewpoint, s.detected)
        np.testing.assert_array_equal(est.class_probabilities, s.class_probabilities)
        best = int(np.argmax(s.class_probabilities))
        np.testing.assert_array_equal(est.merged()[0][best], s.mean)


# ------------------------------------------------------------------------------------------------ methods


def test_random_and_planned_methods_are_normalized():
    assert Method("gmm", "random") == Method("gmm", "random", "random") == Method("gmm", "random", "parzen")
    assert Method("gmm", "planned") == Method("gmm", "planned", "merged_upper_bound")
    assert hash(Method("gmm", "random")) == hash(Method("gmm", "random", "random"))


def test_expand_runs_each_estimator_with_the_criteria_it_supports():
    got = methods.expand(["gmm", "particles"], ["random", "planned"], ["parzen", "mutual_information"])
    assert got == [
        Method("gmm", "random"),
        Method("gmm", "planned", "mutual_information"),
        Method("particles", "random"),
        Method("particles", "planned", "parzen"),
        Method("particles", "planned", "mutual_information"),
    ]
    with pytest.raises(ValueError, match=r"planner 'parzen' is not available for estimator gmm \(known: "):
        methods.expand(["gmm"], ["planned"], ["parzen"])
    with pytest.raises(ValueError, match=r"unknown estimator 'kalman' \(known: gmm, particles\)"):
        methods.expand(["kalman"], ["random"], ["merged_upper_bound"])


class _LowestIndex(Criterion):
    """A toy criterion: scores each viewpoint by its index (with the revisit penalty it sweeps the ring)."""

    name = "toy_next"

    def scores(self, estimator, rng):
        return np.arange(estimator.table.n_viewpoints, dtype=float)


def test_a_criterion_added_by_one_registry_line_runs_in_trials(tiny_two_objects, monkeypatch):
    monkeypatch.setitem(ESTIMATORS["gmm"].criteria, "toy_next", Entry(lambda setup: _LowestIndex()))
    assert "toy_next" in methods.criterion_names()
    setup = tiny_two_objects.setup()
    out = run_trial(setup, 0, Method("gmm", "planned", "toy_next"), 1e-6)
    # the greedy rule by hand: argmin(index + penalty × visits)
    start = out.sequence[0]
    visits = np.zeros(setup.config.viewpoints.ring.count)
    visits[start] += 1
    expected = [start]
    for _ in range(len(out.sequence) - 1):
        nxt = int(np.argmin(np.arange(visits.size) + setup.config.planner.revisit_penalty * visits))
        expected.append(nxt)
        visits[nxt] += 1
    assert list(out.sequence) == expected and out.planner == "toy_next"
