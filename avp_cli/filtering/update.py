"""The numpy reference of one filter step on a `Belief` (the test oracle of the compiled kernels):
multiply in the likelihood of each detected feature (eq. 4, products eq. 7–8), reducing after each product
(eq. 9, `Belief.reduced`), and optionally 1 − P for each feature not detected (`avp_cli.filtering.negative`).
`GmmEstimator` and `avp_cli.filtering.backend`'s numpy path both run it."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering.belief import Belief, FeatureLikelihood
from avp_cli.filtering.negative import non_detection_update
from avp_cli.models.likelihood import LikelihoodTable

#: (viewpoint, feature) → one likelihood per class
Likelihoods = Callable[[int, int], list[FeatureLikelihood]]


def feature_likelihoods(table: LikelihoodTable, viewpoint: int, feature: int) -> list[FeatureLikelihood]:
    """P(f | q, c, a) for every class c of `table`, as scaled mixtures over the false-positive floor (pads
    dropped)."""
    out = []
    for c in range(len(table.objects)):
        lw = table.log_weights[c, viewpoint, feature]
        keep = np.isfinite(lw)
        gm = GaussianMixture.from_log_weights(
            lw[keep],
            table.means[c, viewpoint, feature][keep],
            table.covariances[c, viewpoint, feature][keep],
            table.periodic,
        )
        out.append(FeatureLikelihood(float(table.floor[feature]), gm))
    return out


def detection_update(
    belief: Belief, likelihoods: Likelihoods, viewpoint: int, detected: np.ndarray, reduction: tuple[int, float, float]
) -> Belief:
    """`belief` × the likelihood of each detected feature (detected (F,) bool) from `viewpoint`, in feature
    order, reduced after each (reduction = (max_components, prune_below, merge_distance))."""
    for f in np.flatnonzero(detected):
        belief, _ = belief.update(likelihoods(viewpoint, int(f)))
        belief = belief.reduced(*reduction)
    return belief


def non_detection(
    belief: Belief, likelihoods: Likelihoods, viewpoint: int, detected: np.ndarray, reduction: tuple[int, float, float]
) -> Belief:
    """`belief` × (1 − P) of each feature *not* detected from `viewpoint` (moment-matched,
    `non_detection_update`), in feature order, reduced after each."""
    for f in np.flatnonzero(~np.asarray(detected, dtype=bool)):
        belief = non_detection_update(belief, likelihoods(viewpoint, int(f))).reduced(*reduction)
    return belief
