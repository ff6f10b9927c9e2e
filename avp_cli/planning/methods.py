"""The registry of methods: estimator kinds, the criteria each supports, the strategies — named once.

A method is (estimator, strategy, criterion): `random` is a chooser without criterion (its criterion is
"random"); `planned` is the greedy chooser (eq. 13) over a criterion of the estimator's kind. The CSV column
and the CLI flag keep their older name, ``planner`` / ``--planner`` (compatibility). The config
validation, `runner.prepare`, the trial loop, the CLI help texts and `bench --compare` read these tables,
so adding a criterion is one module (a `avp_cli.planning.base.Criterion`) plus one line in its estimator's
`criteria`:

    ESTIMATORS["gmm"].criteria["my_criterion"] = Entry(lambda setup: MyCriterion(setup.config.filter.max_components))

An entry's factory takes the trial setup (`avp_cli.run.trials.TrialSetup`: the resolved config, the likelihood
table and its caches) and returns a `Criterion` — or, for an entry with `own_chooser`, a whole `Strategy`, when
the criterion needs the choice's context (the two-step lookahead). What a criterion needs beyond that it
declares itself (`Criterion.stop_aware`, `Criterion.provides_outcomes`). Classes are imported inside the
factories, so that importing this module (as `config.py` does) costs little.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from avp_cli.core.entropy import BATCHED_CRITERIA
from avp_cli.filtering.estimators.particles import CRITERIA as PARTICLE_BOUNDS
from avp_cli.planning.base import Criterion

RANDOM = "random"
PLANNED = "planned"
ORACLE = "oracle"  # knows the truth (`avp_cli.planning.oracle`): headroom studies only, no robot could run it
STRATEGIES = (RANDOM, PLANNED, ORACLE)
PAPER_CRITERION = "merged_upper_bound"  # eq. 12


@dataclass(frozen=True)
class Method:
    """What a trial runs: an estimator, a strategy and, for `planned`, its criterion.

    The criterion of `random` is always "random" (of `oracle` "oracle") and that of `planned` defaults to the
    paper's, so `Method("gmm", "random")` equals `Method("gmm", "random", "random")`.
    """

    estimator: str
    strategy: str
    criterion: str = ""  # "" (or None): the strategy's default

    def __post_init__(self):
        criterion = self.strategy if self.strategy in (RANDOM, ORACLE) else (self.criterion or PAPER_CRITERION)
        object.__setattr__(self, "criterion", criterion)


# ------------------------------------------------------------------------------------------------ factories


def _gmm_estimator(setup, method: Method, rng: np.random.Generator):
    from avp_cli.filtering.belief import Belief
    from avp_cli.filtering.estimators import GmmEstimator

    cfg, f = setup.config, setup.config.filter
    belief = Belief.uniform(setup.prior, cfg.object_names)
    assert method.criterion is not None  # set by Method.__post_init__
    return GmmEstimator(
        belief,
        setup.table,
        f.max_components,
        f.prune_below,
        f.merge_distance,
        criterion=ESTIMATORS["gmm"].entropy_bound(method.criterion),
        cache=setup.likelihood_cache,
        backend=setup.backend,
        negative_information=f.negative_information,
        point=cfg.estimator.point,
    )


def _particle_estimator(setup, method: Method, rng: np.random.Generator):
    from avp_cli.filtering.estimators import ParticleEstimator

    cfg = setup.config
    assert method.criterion is not None  # set by Method.__post_init__
    return ParticleEstimator(
        setup.prior,
        cfg.object_names,
        setup.table,
        cfg.estimator.count,
        rng,
        criterion=ESTIMATORS["particles"].entropy_bound(method.criterion),
        point=cfg.estimator.point,
        backend=setup.backend,
    )


def _gmm_entropy(bound: str):
    def build(setup):
        from avp_cli.planning.gmm_entropy import GmmEntropyCriterion

        return GmmEntropyCriterion(bound, cap=setup.config.filter.max_components, backend=setup.backend)

    return build


def _particle_entropy(bound: str):
    def build(setup):
        from avp_cli.planning.particle_entropy import ParticleEntropyCriterion

        return ParticleEntropyCriterion(bound)

    return build


def _mutual_information(samples: Callable, negative_information: Callable):
    def build(setup):
        from avp_cli.planning.mutual_information import MutualInformationCriterion

        cfg = setup.config
        return MutualInformationCriterion(samples(cfg), negative_information=negative_information(cfg))

    return build


def _expected_entropy(setup):
    from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion

    cfg = setup.config
    return ExpectedEntropyCriterion(
        cfg.filter.negative_information,
        cap=cfg.filter.max_components,
        max_features=cfg.planner.enumerated_features,
        epsilon=cfg.planner.outcome_epsilon,
    )


def _stop_expected_entropy(setup):
    from avp_cli.planning.stop_probability import StopAwareExpectedEntropy

    return StopAwareExpectedEntropy(_expected_entropy(setup), int(np.flatnonzero(setup.config.periodic)[0]))


def _sparse_expected_entropy(setup):
    """The image experiment's criterion, built once per setup (`avp_cli.sensors.image.trials`, whose setup has
    no likelihood table: the sensor's model holds the type likelihoods)."""
    if setup.table is not None:
        raise ValueError(
            "sparse_expected_entropy plans over image feature types; it needs an image config "
            "(e.g. configs/jam_tin.yaml)"
        )
    return setup.sparse_criterion


def _lookahead(inner: Callable):
    """A chooser of its own: the two-step lookahead over the criterion `inner` builds."""

    def build(setup):
        from avp_cli.planning.choosers import StepCosts
        from avp_cli.planning.lookahead import LookaheadChooser

        cfg = setup.config
        costs = StepCosts(cfg.planner.revisit_penalty, cfg.planner.movement_cost, cfg.viewpoint_poses()[:, :2])
        criterion = inner(setup)
        outcomes = criterion if criterion.provides_outcomes else _expected_entropy(setup)
        return LookaheadChooser(criterion, outcomes, costs, cfg.planner.lookahead_candidates)

    return build


# ------------------------------------------------------------------------------------------------ the tables


@dataclass(frozen=True)
class Entry:
    """One criterion of an estimator: its factory and whether that builds a chooser of its own."""

    build: Callable  # (setup) -> Criterion, or the whole Strategy when `own_chooser`
    own_chooser: bool = False  # the factory builds the strategy (it chooses by itself: the lookahead)
    kernels: tuple[str, ...] = ()  # the groups of numba kernels it calls (`kernel_groups`)


@dataclass(frozen=True)
class EstimatorKind:
    """One estimator: its factory, the criteria it supports (first the paper's), and the entropy bounds
    its own `entropy()` can report (the criterion's bound when it is one of them, else the first)."""

    build: Callable  # (setup, method, rng) -> Estimator
    criteria: dict[str, Entry] = field(default_factory=dict)  # name -> its entry
    bounds: tuple[str, ...] = (PAPER_CRITERION,)
    kernels: tuple[str, ...] = ()  # the groups of numba kernels its filter calls (`avp_cli.kernels.GROUPS`)

    def entropy_bound(self, criterion: str) -> str:
        return criterion if criterion in self.bounds else self.bounds[0]


ESTIMATORS: dict[str, EstimatorKind] = {
    "gmm": EstimatorKind(
        _gmm_estimator,
        {
            "merged_upper_bound": Entry(_gmm_entropy("merged_upper_bound"), kernels=("planner",)),
            "huber_upper_bound": Entry(_gmm_entropy("huber_upper_bound")),  # numpy only (no kernel)
            "huber_lower_bound": Entry(_gmm_entropy("huber_lower_bound")),
            "mutual_information": Entry(
                _mutual_information(lambda cfg: cfg.planner.mc_samples, lambda cfg: cfg.filter.negative_information),
                kernels=("information", "particles"),
            ),
            "expected_entropy": Entry(_expected_entropy, kernels=("expected",)),
            "lookahead_expected_entropy": Entry(_lookahead(_expected_entropy), own_chooser=True, kernels=("expected",)),
            "stop_expected_entropy": Entry(_stop_expected_entropy, kernels=("expected",)),
            # image feature types (experiment B); its kernel is `planning.sparse_kernel`'s
            "sparse_expected_entropy": Entry(_sparse_expected_entropy, kernels=("sparse",)),
        },
        bounds=tuple(BATCHED_CRITERIA),
        kernels=("update", "estimates"),
    ),
    "particles": EstimatorKind(
        _particle_estimator,
        {
            "merged_upper_bound": Entry(_particle_entropy("merged_upper_bound"), kernels=("particles",)),
            "parzen": Entry(_particle_entropy("parzen"), kernels=("particles",)),
            # every particle, weighted; the particle filter never multiplies in non-detections
            "mutual_information": Entry(
                _mutual_information(lambda cfg: None, lambda cfg: False), kernels=("information", "particles")
            ),
        },
        bounds=PARTICLE_BOUNDS,
        kernels=("particles", "information"),  # its likelihoods of the sampled states: `sample_probabilities`
    ),
}


def estimator_names() -> tuple[str, ...]:
    return tuple(ESTIMATORS)


def criterion_names() -> tuple[str, ...]:
    """Every criterion of any estimator, in registry order (the paper's first)."""
    return tuple(dict.fromkeys(c for kind in ESTIMATORS.values() for c in kind.criteria))


def criteria_of(estimator: str) -> tuple[str, ...]:
    return tuple(ESTIMATORS[estimator].criteria)


def own_choosers() -> tuple[str, ...]:
    """The criteria of any estimator whose entry builds a chooser of its own (the lookahead), registry order."""
    return tuple(dict.fromkeys(c for kind in ESTIMATORS.values() for c, e in kind.criteria.items() if e.own_chooser))


def kernel_groups(methods: Sequence[Method], negative_information: bool) -> tuple[str, ...]:
    """The groups of numba kernels that trials of `methods` call on the numba backend (`avp_cli.kernels.GROUPS`,
    and "sparse" for the image criterion): each estimator's filter (with the non-detection update when the GMM
    filter uses negative information) and each planned method's criterion; `warm_kernels` compiles them."""
    groups: list[str] = []
    for m in methods:
        kind = ESTIMATORS[m.estimator]
        groups += kind.kernels
        if m.estimator == "gmm" and negative_information:
            groups.append("negative")
        if m.strategy == PLANNED:
            groups += kind.criteria[m.criterion].kernels
    return tuple(dict.fromkeys(groups))


def warm_kernels(groups: Sequence[str]) -> None:
    """Compile (or load from numba's cache) the kernel groups of `kernel_groups`: those of `avp_cli.kernels`,
    and "sparse", the image criterion's (`avp_cli.planning.sparse_kernel`)."""
    from avp_cli import kernels

    kernels.warm_up([g for g in groups if g != "sparse"])
    if "sparse" in groups:
        from avp_cli.planning import sparse_kernel

        sparse_kernel.warm_up()


def criteria_help() -> str:
    """Each criterion with the estimators that support it, for help texts: "merged_upper_bound (gmm, …), …"."""
    return ", ".join(
        f"{c} ({', '.join(e for e, k in ESTIMATORS.items() if c in k.criteria)})" for c in criterion_names()
    )


# ------------------------------------------------------------------------------------------------ lookups


def check(method: Method) -> None:
    """Raise ValueError, naming what is known, for an unknown estimator, strategy or criterion."""
    if method.estimator not in ESTIMATORS:
        raise ValueError(f"unknown estimator {method.estimator!r} (known: {', '.join(ESTIMATORS)})")
    if method.strategy not in STRATEGIES:
        raise ValueError(f"unknown strategy {method.strategy!r} (known: {', '.join(STRATEGIES)})")
    if method.strategy == ORACLE and method.estimator != "gmm":
        raise ValueError(
            f"the oracle strategy runs on the gmm estimator (its belief is copied per outcome), "
            f"not {method.estimator!r}"
        )
    if method.strategy == PLANNED and method.criterion not in ESTIMATORS[method.estimator].criteria:
        raise ValueError(
            f"planner {method.criterion!r} is not available for estimator {method.estimator!r} "
            f"(known: {', '.join(criteria_of(method.estimator))})"
        )


def expand(estimators: Sequence[str], strategies: Sequence[str], criteria: Sequence[str]) -> list[Method]:
    """Every valid (estimator, strategy, criterion): random once per estimator, planned with each given
    criterion the estimator supports. Raises ValueError for an unknown name or a criterion no given estimator
    supports (the message says "planner", the name of the CLI flag)."""
    for e in estimators:
        check(Method(e, RANDOM))
    for s in strategies:
        if s not in STRATEGIES:
            raise ValueError(f"unknown strategy {s!r} (known: {', '.join(STRATEGIES)})")
    for p in criteria:
        if not any(p in ESTIMATORS[e].criteria for e in estimators):
            known = sorted({q for e in estimators for q in ESTIMATORS[e].criteria})
            raise ValueError(
                f"planner {p!r} is not available for estimator {', '.join(estimators)} (known: {', '.join(known)})"
            )
    out = []
    for e in estimators:
        for s in strategies:
            if s in (RANDOM, ORACLE):
                check(Method(e, s))
                out.append(Method(e, s))
            else:
                out += [Method(e, s, p) for p in criteria if p in ESTIMATORS[e].criteria]
    return out


def build_estimator(setup, method: Method, rng: np.random.Generator):
    """A fresh estimator of `method` at the prior; `rng` drives a sampling estimator."""
    check(method)
    return ESTIMATORS[method.estimator].build(setup, method, rng)


def build_strategy(setup, method: Method):
    """The viewpoint strategy of `method`: the random chooser, or the greedy chooser over its criterion
    with the config's revisit penalty, movement cost and search."""
    from avp_cli.planning.choosers import GreedyChooser, RandomChooser
    from avp_cli.planning.search import build_search

    check(method)
    cfg = setup.config
    if method.strategy == RANDOM:
        return RandomChooser(cfg.n_viewpoints)
    if method.strategy == ORACLE:
        from avp_cli.planning.oracle import OracleChooser

        p = cfg.planner
        return OracleChooser(int(np.flatnonzero(cfg.periodic)[0]), p.enumerated_features, p.outcome_epsilon)
    assert method.criterion is not None  # set by Method.__post_init__
    entry = ESTIMATORS[method.estimator].criteria[method.criterion]
    criterion = entry.build(setup)
    if entry.own_chooser:  # its factory built the chooser (the lookahead)
        return criterion
    if not isinstance(criterion, Criterion):
        raise TypeError(
            f"the factory of criterion {method.criterion!r} of estimator {method.estimator!r} returned a "
            f"{type(criterion).__name__}, not an avp_cli.planning.base.Criterion"
        )
    p = cfg.planner
    search = build_search(p.search, cfg.n_viewpoints, p.search_cells, p.search_refine)
    return GreedyChooser(criterion, p.revisit_penalty, p.movement_cost, cfg.viewpoint_poses()[:, :2], search)
