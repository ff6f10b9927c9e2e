"""The mixed state q = (Ωᵢ, φ): one Gaussian mixture per object class over ℝᵐ × Sⁿ (section IV).

The class probabilities are the classes' shares of the total weight; a belief is kept normalized.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from avp_cli.core import entropy
from avp_cli.core.arrays import merged_moments
from avp_cli.core.mixture import GaussianMixture


@dataclass(frozen=True)
class FeatureLikelihood:
    """P(f detected | q) = floor + Σ_l w_l N(q; μ_l, Σ_l): a *scaled* mixture over a constant floor.

    `floor` is the false-positive probability (the share of the prior a detection keeps); the mixture's
    weights are scaled so that floor + mixture peaks near the detection probability. Not a density.
    """

    floor: float
    mixture: GaussianMixture

    def probability(self, x) -> np.ndarray:
        """P(f | q) at states x (N, D) → (N,)."""
        x = np.atleast_2d(x)
        if self.mixture.n_components == 0:
            return np.full(x.shape[0], self.floor)
        return self.floor + self.mixture.pdf(x)


class Belief:
    """One mixture per class; weights are joint P(class, φ) and sum to 1 over all classes.

    Args:
        mixtures: C mixtures (same dimension and periodic mask); their total weights are the
            (unnormalized) class probabilities.
        names: C class names (default "0", "1", …).
    """

    def __init__(self, mixtures: Sequence[GaussianMixture], names: Sequence[str] | None = None):
        if not mixtures:
            raise ValueError("a belief needs at least one class")
        for gm in mixtures[1:]:
            mixtures[0]._check_compatible(gm)
        log_total = _log_sum([gm.log_total_weight for gm in mixtures])
        if not np.isfinite(log_total):
            raise ValueError("a belief needs a positive total weight")
        self.mixtures = tuple(gm.scaled(-log_total) for gm in mixtures)
        lt = np.array([gm.log_total_weight for gm in self.mixtures])
        self._class_probabilities = np.exp(lt - _log_sum(lt))
        self.names = tuple(names) if names is not None else tuple(str(i) for i in range(len(mixtures)))
        if len(self.names) != len(self.mixtures):
            raise ValueError(f"{len(self.names)} names for {len(self.mixtures)} classes")

    @classmethod
    def uniform(cls, prior: GaussianMixture, names: Sequence[str]) -> Belief:
        """Every class with the same pose prior and equal class probability."""
        return cls([prior.normalized()] * len(names), names)

    @property
    def n_classes(self) -> int:
        return len(self.mixtures)

    @property
    def periodic(self) -> np.ndarray:
        return self.mixtures[0].periodic

    @property
    def class_probabilities(self) -> np.ndarray:
        """(C,) P(Ωᵢ | observations)."""
        return self._class_probabilities.copy()

    @property
    def most_probable_class(self) -> int:
        return int(np.argmax(self.class_probabilities))

    def update(self, likelihoods: Sequence[FeatureLikelihood]) -> tuple[Belief, float]:
        """Bayes' rule (eq. 1) with one feature likelihood per class; returns (posterior, log evidence (eq. 2))."""
        if len(likelihoods) != self.n_classes:
            raise ValueError(f"{len(likelihoods)} likelihoods for {self.n_classes} classes")
        new = []
        for gm, lik in zip(self.mixtures, likelihoods, strict=True):
            parts = gm.scaled(np.log(lik.floor)) if lik.floor > 0 else None
            if lik.mixture.n_components:
                prod = gm.product(lik.mixture)
                parts = prod if parts is None else parts.concatenated(prod)
            if parts is None:
                raise ValueError("a likelihood with zero floor and no components annihilates the belief")
            new.append(parts)
        log_evidence = _log_sum([gm.log_total_weight for gm in new])
        return Belief(new, self.names), log_evidence

    def reduced(self, max_components: int, prune_below: float, merge_distance: float) -> Belief:
        """Each class's mixture reduced (see `GaussianMixture.reduced`); class probabilities unchanged."""
        return Belief([gm.reduced(max_components, prune_below, merge_distance) for gm in self.mixtures], self.names)

    def merged(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-class merged mean (C, D) and covariance (C, D, D) of the normalized class mixtures (eq. 9)."""
        out = [merged_moments(gm.log_weights, gm.means, gm.covariances, gm.periodic) for gm in self.mixtures]
        return np.array([o[1] for o in out]), np.array([o[2] for o in out])

    def pose_estimate(self) -> tuple[int, np.ndarray]:
        """(most probable class, mode (D,) of its mixture)."""
        c = self.most_probable_class
        return c, self.mixtures[c].mode()

    def entropy(self, criterion: str = "merged_upper_bound") -> float:
        """Entropy bound (nats) of the mixed state: H(class) + Σ_c P(c)·h_c, h_c by `criterion` per class.

        With one class this is the paper's eq. 12. The class term and the P(c) weights make the
        criterion of several classes reward telling them apart (the paper's plain sum ignores them).
        """
        fn = entropy.BATCHED_CRITERIA[criterion]
        h = np.array([fn(gm.log_weights, gm.means, gm.covariances, gm.periodic) for gm in self.mixtures])
        with np.errstate(divide="ignore"):
            return float(entropy.mixed_state_entropy(np.log(self.class_probabilities), h))


def _log_sum(values) -> float:
    """log Σ exp(v) of a few class totals (plain floats: numpy's per-call cost dominates at this size)."""
    top = max(values)
    if not math.isfinite(top):
        return float(top)
    return top + math.log(sum(math.exp(v - top) for v in values))
