"""The paper's estimator: a Gaussian-mixture `Belief` updated by the trained scaled-mixture likelihoods."""

from __future__ import annotations

import numpy as np

from avp_cli.filtering.backend import BeliefForms, gmm_non_detection, gmm_update, merged, pose_estimate
from avp_cli.filtering.belief import Belief, FeatureLikelihood
from avp_cli.filtering.update import detection_update, feature_likelihoods, non_detection
from avp_cli.models.likelihood import LikelihoodTable

#: The pose a point estimate reports: the posterior mean or the paper's mode.
POINTS = ("mean", "mode")


class GmmEstimator(BeliefForms):
    """Belief + likelihood table + reduction settings (`filter.*` of the config).

    Args:
        belief: the prior belief (one mixture per class, in the table's class order).
        table: trained likelihoods.
        max_components, prune_below, merge_distance: see `GaussianMixture.reduced`.
        criterion: entropy bound of `entropy()` (a name of `avp_cli.core.entropy.BATCHED_CRITERIA`).
        cache: a dict shared by the estimators of one table, holding its per-(viewpoint, feature) likelihoods.
        backend: `numpy` (the `Belief` operations) or `numba` (the compiled kernels on `BeliefArrays`), see
            `avp_cli.filtering.backend`; the other form of the belief is built when asked for.
        negative_information: also multiply in 1 − P for every feature not detected (`avp_cli.filtering.negative`).
        point: the pose `pose_estimate` reports, ``mean`` (merged mean, eq. 9) or ``mode`` (the paper's).
    """

    kind = "gmm"

    def __init__(
        self,
        belief: Belief,
        table: LikelihoodTable,
        max_components: int,
        prune_below: float,
        merge_distance: float,
        criterion: str = "merged_upper_bound",
        cache: dict | None = None,
        backend: str = "numpy",
        negative_information: bool = False,
        point: str = "mode",
    ):
        if point not in POINTS:
            raise ValueError(f"unknown point estimate {point!r}; known: {', '.join(POINTS)}")
        self.point = point
        self.backend = backend
        self.belief = belief
        self.table = table
        self.reduction = (max_components, prune_below, merge_distance)
        self.criterion = criterion
        self.negative_information = negative_information
        self._likelihoods: dict[tuple[int, int], list[FeatureLikelihood]] = {} if cache is None else cache

    def likelihoods(self, viewpoint: int, feature: int) -> list[FeatureLikelihood]:
        """P(f | q, c, a) for every class c, as scaled mixtures over the false-positive floor (cached)."""
        key = (viewpoint, feature)
        if key not in self._likelihoods:
            self._likelihoods[key] = feature_likelihoods(self.table, viewpoint, feature)
        return self._likelihoods[key]

    def update(self, viewpoint: int, detected: np.ndarray) -> None:
        """Multiply in the likelihood of each detected feature (eq. 4), reducing after each product.

        Reducing between features keeps every product at (max_components × (1 + 3L)) components
        instead of letting them multiply. With `negative_information`, each feature not detected then
        multiplies in 1 − P (moment-matched, `avp_cli.filtering.update.non_detection`), reduced likewise; on
        the numba backend both loops are compiled kernels (`avp_cli.kernels`, `avp_cli.kernels.negative`).
        """
        if self.backend == "numba":
            if np.any(detected):
                self.arrays = gmm_update(self.arrays, self.table, viewpoint, detected, self.reduction, "numba")
            if self.negative_information:
                self.arrays = gmm_non_detection(self.arrays, self.table, viewpoint, detected, self.reduction, "numba")
            return
        self.belief = detection_update(self.belief, self.likelihoods, viewpoint, detected, self.reduction)
        if self.negative_information:
            self.belief = non_detection(self.belief, self.likelihoods, viewpoint, detected, self.reduction)

    @property
    def class_probabilities(self) -> np.ndarray:
        if self.backend == "numba":
            return self.arrays.class_probabilities
        return self.belief.class_probabilities

    def merged(self) -> tuple[np.ndarray, np.ndarray]:
        if self.backend == "numba":
            return merged(self.arrays, "numba")
        return self.belief.merged()

    def pose_estimate(self) -> tuple[int, np.ndarray]:
        """(most probable class, its pose (D,)): merged mean (eq. 9) or mode of its mixture, by `point`.

        The mean is the least-squares estimate under the belief; the mode jumps between the lobes of a
        broad posterior and lands further from the truth on average (docs/estimate.md).
        """
        if self.point == "mean":
            c = int(np.argmax(self.class_probabilities))
            return c, self.merged()[0][c]
        if self.backend == "numba":
            return pose_estimate(self.arrays, "numba")
        return self.belief.pose_estimate()

    def entropy(self) -> float:
        return self.belief.entropy(self.criterion)

    def sample(self, n: int | None, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n states of the joint belief → (classes (n,), poses (n, D), log-weights (n,), equal).

        Class counts are multinomial in the class probabilities, poses `GaussianMixture.sample` of each
        class's normalized mixture; n None means 200.
        """
        belief = self.belief
        n = 200 if n is None else n
        counts = rng.multinomial(n, belief.class_probabilities)
        states = [gm.normalized().sample(int(k), rng) for gm, k in zip(belief.mixtures, counts, strict=True) if k]
        classes = np.repeat(np.arange(belief.n_classes), counts)
        return classes, np.concatenate(states), np.full(n, -np.log(n))

    def posterior(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per class its normalized mixture: (weights (K,), means (K, D), covariances (K, D, D))."""
        return [(gm.normalized().weights, gm.means, gm.covariances) for gm in self.belief.mixtures]
