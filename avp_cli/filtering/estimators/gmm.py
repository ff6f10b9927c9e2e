"""The paper's estimator: a Gaussian-mixture `Belief` updated by the trained scaled-mixture likelihoods."""

from __future__ import annotations

import numpy as np

from avp_cli.filtering.backend import gmm_non_detection, gmm_update
from avp_cli.filtering.belief import Belief, FeatureLikelihood
from avp_cli.filtering.estimators.base import GmmShell
from avp_cli.filtering.update import detection_update, feature_likelihoods, non_detection
from avp_cli.models.likelihood import LikelihoodTable


class GmmEstimator(GmmShell):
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
        super().__init__(belief, (max_components, prune_below, merge_distance), criterion, point, backend)
        self.table = table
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
