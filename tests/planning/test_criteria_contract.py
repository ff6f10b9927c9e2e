"""The criterion contract: a criterion is a `Criterion` declaring what it needs, the registry entry says whether
its factory builds a chooser of its own, and the choosers, the lookahead, the run checks and the trial loop
read those declarations (no probing for optional attributes)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from avp_cli.core.entropy import BATCHED_CRITERIA
from avp_cli.errors import UserError
from avp_cli.filtering.estimators.particles import CRITERIA as PARTICLE_ENTROPIES
from avp_cli.planning import methods
from avp_cli.planning.base import Chooser, Criterion
from avp_cli.planning.choosers import GreedyChooser, RandomChooser
from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion
from avp_cli.planning.lookahead import LookaheadChooser
from avp_cli.planning.methods import ESTIMATORS, Entry, Method, build_strategy
from avp_cli.planning.particle_entropy import BOUNDS, ParticleEntropyCriterion
from avp_cli.run.trials import run_trial_thresholds
from avp_cli.sensors import kinds

TABLE_CRITERIA = [
    (e, c)
    for e, kind in ESTIMATORS.items()
    for c, entry in kind.criteria.items()
    if not entry.own_chooser and c != "sparse_expected_entropy"
]  # the image one needs an image setup


@pytest.mark.parametrize(("estimator", "name"), TABLE_CRITERIA)
def test_every_registered_criterion_is_a_criterion_declaring_its_needs(tiny_two_objects, estimator, name):
    setup = tiny_two_objects.setup()
    cfg = setup.config
    setup = dataclasses.replace(
        setup, config=cfg.model_copy(update={"estimator": cfg.estimator.model_copy(update={"count": 100})})
    )  # few particles: the scores are only checked for shape
    strategy = build_strategy(setup, Method(estimator, "planned", name))
    criterion = strategy.criterion
    assert isinstance(strategy, GreedyChooser) and isinstance(criterion, Criterion)
    assert criterion.name == name == strategy.criterion_name
    stop_aware = name == "stop_expected_entropy"  # its scores weigh the chance of stopping by the rule
    assert criterion.stop_aware is stop_aware and strategy.stop_aware is stop_aware
    assert criterion.provides_outcomes is (name == "expected_entropy")
    if stop_aware:
        criterion = criterion.for_stop(0.95, np.deg2rad(17.5))
    scores = criterion.scores(
        setup.estimator(Method(estimator, "planned", name), np.random.default_rng(0)), np.random.default_rng(1)
    )
    assert scores.shape == (setup.config.n_viewpoints,) and np.isfinite(scores).all()


def test_the_entry_not_a_list_says_which_criterion_chooses_by_itself(tiny_two_objects, monkeypatch):
    assert methods.own_choosers() == ("lookahead_expected_entropy",)
    assert not hasattr(methods, "OWN_CHOOSERS")
    setup = tiny_two_objects.setup()
    lookahead = build_strategy(setup, Method("gmm", "planned", "lookahead_expected_entropy"))
    assert isinstance(lookahead, LookaheadChooser) and lookahead.stop_aware is False
    assert lookahead.outcome_model is lookahead.criterion  # the inner criterion provides its outcomes
    own = RandomChooser(setup.config.n_viewpoints)
    monkeypatch.setitem(ESTIMATORS["gmm"].criteria, "toy_own", Entry(lambda setup: own, own_chooser=True))
    assert methods.own_choosers() == ("lookahead_expected_entropy", "toy_own")
    assert build_strategy(setup, Method("gmm", "planned", "toy_own")) is own
    cfg = setup.config
    coarse = cfg.model_copy(update={"planner": cfg.planner.model_copy(update={"search": "coarse_to_fine"})})
    with pytest.raises(UserError) as err:
        kinds.check_run(coarse, [Method("gmm", "planned", "toy_own")], None, "toy.yaml")
    assert str(err.value) == (
        "toy.yaml: planner.search coarse_to_fine applies to the greedy criteria over the "
        "likelihood table, not to --planner toy_own (use planner.search: exhaustive)"
    )


class _NotACriterion:
    name = "loose"

    def scores(self, estimator, rng):
        return np.zeros(estimator.table.n_viewpoints)


def test_a_factory_that_returns_no_criterion_is_refused_by_name(tiny_two_objects, monkeypatch):
    monkeypatch.setitem(ESTIMATORS["gmm"].criteria, "loose", Entry(lambda setup: _NotACriterion()))
    with pytest.raises(TypeError) as err:
        build_strategy(tiny_two_objects.setup(), Method("gmm", "planned", "loose"))
    assert str(err.value) == (
        "the factory of criterion 'loose' of estimator 'gmm' returned a _NotACriterion, not "
        "an avp_cli.planning.base.Criterion"
    )


def test_what_does_not_depend_on_the_stop_rule_refuses_for_stop():
    with pytest.raises(TypeError) as err:
        ExpectedEntropyCriterion().for_stop(0.9, 0.1)
    assert str(err.value) == "criterion expected_entropy does not depend on the stop rule (its stop_aware is false)"
    with pytest.raises(TypeError) as err:
        RandomChooser(4).for_stop(0.9, 0.1)
    assert str(err.value) == "the random chooser does not depend on the stop rule (its stop_aware is false)"
    assert issubclass(GreedyChooser, Chooser) and issubclass(LookaheadChooser, Chooser)


class _ThresholdShift(Criterion):
    """A stop-aware toy: the scores rank the viewpoints from an offset set by the threshold (in degrees)."""

    name = "threshold_shift"
    stop_aware = True

    def __init__(self, made_for: list, offset: int = 0):
        self.made_for, self.offset = made_for, offset

    def for_stop(self, class_probability: float, angular_std_rad: float) -> _ThresholdShift:
        self.made_for.append(round(float(np.rad2deg(angular_std_rad)), 9))
        return _ThresholdShift(self.made_for, int(round(np.rad2deg(angular_std_rad))))

    def scores(self, estimator, rng):
        n = estimator.table.n_viewpoints
        return ((np.arange(n) - self.offset) % n).astype(float)


def test_a_stop_aware_criterion_added_by_one_registry_line_runs_once_per_threshold(tiny_two_objects, monkeypatch):
    made_for: list = []
    monkeypatch.setitem(ESTIMATORS["gmm"].criteria, "threshold_shift", Entry(lambda setup: _ThresholdShift(made_for)))
    setup = tiny_two_objects.setup(stop={"class_probability": 0.5})
    method = Method("gmm", "planned", "threshold_shift")
    assert build_strategy(setup, method).stop_aware is True
    thresholds = [1.0, 3.0]  # below any reachable spread: each run takes every view
    together = run_trial_thresholds(setup, 2, method, thresholds)
    assert made_for == thresholds
    assert together[0].sequence[1:] != together[1].sequence[1:]
    for t, outcome in zip(thresholds, together, strict=True):
        alone = run_trial_thresholds(setup, 2, method, [t])[0]
        assert alone.sequence == outcome.sequence and outcome.planner == "threshold_shift"


def test_the_entropy_bounds_are_named_once():
    assert ESTIMATORS["particles"].bounds == BOUNDS == PARTICLE_ENTROPIES
    assert ESTIMATORS["gmm"].bounds == tuple(BATCHED_CRITERIA)
    assert [ParticleEntropyCriterion(b).name for b in BOUNDS] == list(BOUNDS)
    with pytest.raises(ValueError) as err:
        ParticleEntropyCriterion("huber_upper_bound")
    assert str(err.value) == "unknown particle entropy bound 'huber_upper_bound'; known: merged_upper_bound, parzen"
