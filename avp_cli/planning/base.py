"""The two parts of a viewpoint strategy: a criterion that scores every candidate, and a chooser.

A criterion knows the estimator's representation and computes one number per candidate viewpoint, lower
is better (an expected entropy in nats, or minus an information gain). A chooser turns scores into the
next viewpoint (greedy argmin plus a revisit penalty) or, for the random baseline, draws one without a
criterion. `avp_cli.planning.methods` names every criterion once and builds the pairs.

The contract is explicit: a criterion is a `Criterion` (it declares `stop_aware` and `provides_outcomes`),
reads the estimator through one of the views below (what it reads, typed), and a strategy declares
`stop_aware`; whether a criterion's factory builds a chooser of its own is its registry entry's `own_chooser`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from avp_cli.filtering.backend import BeliefArrays
    from avp_cli.filtering.belief import Belief
    from avp_cli.models.likelihood import LikelihoodTable


# ------------------------------------------------------------------------------------------------ estimator views


class EstimatorView(Protocol):
    """What any criterion over a likelihood table may read of an estimator (`avp_cli.filtering.estimators`)."""

    kind: str  # "gmm" or "particles": which of the views below it also is
    table: LikelihoodTable  # the likelihood table over the candidates (C, V, F, …)

    def sample(self, n: int | None, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(classes (S,), states (S, D), log-weights (S,)) drawn from the belief."""
        ...


class GmmView(EstimatorView, Protocol):
    """A Gaussian-mixture estimator (kind "gmm"): its belief in either form and the backend computing on it."""

    backend: str  # "numpy" or "numba" (`avp_cli.filtering.backend`)

    @property
    def belief(self) -> Belief: ...

    @property
    def arrays(self) -> BeliefArrays: ...


class ParticleView(EstimatorView, Protocol):
    """A particle estimator (kind "particles"): weighted particles and its kernel density."""

    particles: np.ndarray  # (C, N, D)
    log_weights: np.ndarray  # (C, N) joint log-weights, Σ exp = 1
    periodic: np.ndarray  # (D,) bool

    def kde_indices(self, c: int) -> tuple[np.ndarray, np.ndarray]:
        """(particle indices (M,), normalized log-weights (M,)) of class c's kernel density points."""
        ...

    def kde_bandwidth(self, c: int, n_points: int) -> np.ndarray:
        """(D, D) kernel bandwidth of class c for `n_points` points."""
        ...


class PaddedView(Protocol):
    """The image experiment's estimator (`avp_cli.sensors.image.estimator`): its belief as padded arrays."""

    def padded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Log-weights (C, K), means (C, K, D), covariances (C, K, D, D); −inf pads."""
        ...


# ------------------------------------------------------------------------------------------------ criteria


class Criterion:
    """Scores every candidate viewpoint from the current estimate; subclasses declare what else they offer.

    Attributes:
        name: the registry's name ("merged_upper_bound", "mutual_information", …).
        stop_aware: whether the scores depend on the trial's stop rule; then `for_stop` gives the copy that
            scores for one rule, and a trial runs once per threshold (`avp_cli.run.trials`).
        provides_outcomes: whether `outcomes(estimator)` gives every candidate's enumerated detection
            outcomes and their probabilities (`EnumeratedOutcomes`), which the two-step lookahead branches on.
    """

    name: str
    stop_aware: bool = False
    provides_outcomes: bool = False

    def scores(self, estimator: Any, rng: np.random.Generator) -> np.ndarray:
        """(V,) score of each candidate viewpoint in nats, lower is better; `rng` for Monte Carlo criteria;
        `estimator` is read through the view its class names (`GmmView`, `ParticleView`, `PaddedView`)."""
        raise NotImplementedError(f"{type(self).__name__} does not define scores")

    def for_stop(self, class_probability: float, angular_std_rad: float) -> Criterion:
        """A copy scoring for that stop rule (class probability, merged angular std in rad); only when
        `stop_aware`."""
        raise TypeError(f"criterion {self.name} does not depend on the stop rule (its stop_aware is false)")


class DeterministicCriterion(Protocol):
    """A criterion that draws nothing: its scores need no `rng` (None is allowed)."""

    name: str

    def scores(self, estimator: Any, rng: np.random.Generator | None = None) -> np.ndarray:
        """(V,) score of each candidate viewpoint in nats, lower is better."""
        ...


class EnumeratedOutcomes(Protocol):
    """What the lookahead reads of `outcomes` (V candidates, O outcomes, F features;
    `avp_cli.planning.expected_entropy.Outcomes`)."""

    @property
    def detected(self) -> np.ndarray:
        """(V, O, F) bool: the detections of each outcome."""
        ...

    @property
    def probability(self) -> np.ndarray:
        """(V, O) P(o | a), summing to 1 over o."""
        ...

    @property
    def expected(self) -> np.ndarray:
        """(V,) the criterion's score: Σ_o P(o) h(o) in nats."""
        ...


class OutcomeModel(Protocol):
    """A criterion with `provides_outcomes`: the outcomes of every candidate."""

    def outcomes(self, estimator: Any) -> EnumeratedOutcomes:
        """Every candidate's enumerated outcomes, their probabilities and posterior entropy bounds."""
        ...


# ------------------------------------------------------------------------------------------------ strategies


class Strategy(Protocol):
    """Chooses the next viewpoint from the current estimate."""

    name: str  # the strategy ("random", "planned", "oracle")
    criterion_name: str  # the registry name of the criterion it ranks by ("random" for none)
    stop_aware: bool  # whether its choices depend on the trial's stop rule (then `for_stop`)
    knows_truth: bool  # whether it reads the trial's truth (the oracle of headroom studies; then `for_truth`)

    def for_stop(self, class_probability: float, angular_std_rad: float) -> Strategy:
        """This strategy choosing for that stop rule (only when `stop_aware`)."""
        ...

    def for_truth(self, probabilities: np.ndarray) -> Strategy:
        """This strategy for a trial whose true detection probabilities are `probabilities` (V, F) (only when
        `knows_truth`)."""
        ...

    def choose(self, estimator: Any, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        """Next viewpoint index, given the estimator, visits (V,) per viewpoint so far and the current one."""
        ...


class Chooser:
    """A `Strategy` whose choices do not depend on the stop rule unless a subclass says so (`stop_aware`)."""

    name: str

    @property
    def stop_aware(self) -> bool:
        """Whether the choices depend on the trial's stop rule (then a trial runs per threshold)."""
        return False

    def for_stop(self, class_probability: float, angular_std_rad: float) -> Chooser:
        """This chooser choosing for that stop rule; only when `stop_aware`."""
        raise TypeError(f"the {self.name} chooser does not depend on the stop rule (its stop_aware is false)")

    knows_truth = False  # a chooser reads only the estimate, unless it is the oracle

    def for_truth(self, probabilities: np.ndarray) -> Chooser:
        """This chooser for a trial of that truth; only when `knows_truth`."""
        raise TypeError(f"the {self.name} chooser does not read the truth (its knows_truth is false)")
