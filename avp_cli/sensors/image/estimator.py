"""The Gaussian-mixture estimator of the image experiment: a `Belief` updated by every SIFT match of a view.

Each match of a view (`sensor.ImageSensor.likelihoods`: per class λ_t + a scaled mixture over the world
state) is multiplied in (eq. 1, the positive-only naive Bayes of eq. 4), the belief reduced after each
product (`filter.*` of the config), as `avp_cli.filtering.estimators.GmmEstimator` does with the synthetic table.

Two backends compute the same belief (to rounding; the discrete choices compare rounded values, so the same
components survive): ``numpy`` runs `Belief.update` + `Belief.reduced` on the `FeatureLikelihood` rows;
``numba`` runs the synthetic estimator's compiled kernel (`avp_cli.kernels.gmm_update`) on padded arrays,
the view's matches laid out as the kernel's likelihood table with one viewpoint and one "feature" per match
(t_lw (C, 1, n, L), t_m (C, 1, n, L, 3), t_c (C, 1, n, L, 3, 3), log floor (n,) = log λ_t: the image
likelihood has the table's form, a floor shared by the classes plus a scaled mixture per class).
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.arrays import wrap_point
from avp_cli.core.frames import components_to_world
from avp_cli.filtering import backend as gmm_backend
from avp_cli.filtering.backend import BeliefArrays
from avp_cli.filtering.belief import Belief
from avp_cli.filtering.estimators.base import GmmShell

PERIODIC = np.array([False, False, True])


class ImageGmmEstimator(GmmShell):
    """Belief + the image sensor's likelihoods + reduction settings.

    Args: belief (one mixture per class, the config's class order); sensor (`ImageSensor`); max_components,
    prune_below, merge_distance (see `GaussianMixture.reduced`); criterion: the entropy bound of `entropy()`;
    point: the reported pose, the merged mean (eq. 9) or the mode of the most probable class
    (`estimator.point`, as `avp_cli.filtering.estimators.GmmEstimator`); backend: ``numpy`` or ``numba`` (module
    docstring); the other form of the belief is built when asked for.
    """

    def __init__(
        self,
        belief: Belief,
        sensor,
        max_components: int,
        prune_below: float,
        merge_distance: float,
        criterion: str = "merged_upper_bound",
        point: str = "mean",
        backend: str = "numpy",
    ):
        super().__init__(belief, (max_components, prune_below, merge_distance), criterion, point, backend)
        self.sensor = sensor

    def update(self, viewpoint: int, observation) -> None:
        """Multiply in the likelihood of each match of `observation` (`sensor.Observation`) seen from
        viewpoint index `viewpoint`, reducing after each product."""
        pose = self.sensor.viewpoints[viewpoint]
        if self.backend == "numba":
            if len(observation):
                o = observation
                self._arrays = kernel_update(
                    self.arrays,
                    self.sensor.model.likelihoods,
                    self.sensor.camera,
                    pose,
                    o.type,
                    o.u,
                    o.v,
                    o.size,
                    self.reduction,
                )
                self._belief = None
            return
        for row in self.sensor.likelihoods(observation, pose):
            belief, _ = self.belief.update(row)
            self.belief = belief.reduced(*self.reduction)

    def padded(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The belief as log-weights (C, K), means (C, K, 3), covariances (C, K, 3, 3), −inf pads."""
        if self.backend == "numba":
            a = self.arrays
            return a.log_weights, a.means, a.covariances
        from avp_cli.planning.gmm_entropy import padded

        return padded(self.belief)


def kernel_update(
    state: BeliefArrays,
    types,
    camera,
    camera_pose: np.ndarray,
    match_type,
    u,
    v,
    size,
    reduction: tuple[int, float, float],
) -> BeliefArrays:
    """`ImageGmmEstimator.update` on the numba kernel: n ≥ 1 matches (types (n,), pixel u, v (n,), size (n,)
    px) seen by `camera` from `camera_pose` (3,), with the likelihoods of `types` (`TypeLikelihoods`), laid
    out as a table of one viewpoint and n features (module docstring), multiplied in in order, reduced after
    each (reduction = (max_components, prune_below, merge_distance))."""
    floor, lw, m, s = types.match_components(camera, match_type, u, v, size)
    mw, sw = components_to_world(m, s, np.asarray(camera_pose, dtype=float))  # (n, C, L, 3), (n, C, L, 3, 3)
    t_lw = np.ascontiguousarray(np.moveaxis(lw, 0, 1)[:, None], dtype=float)  # (C, 1, n, L)
    t_m = np.ascontiguousarray(wrap_point(np.moveaxis(mw, 0, 1), PERIODIC)[:, None], dtype=float)
    t_c = np.ascontiguousarray(np.moveaxis(sw, 0, 1)[:, None], dtype=float)
    with np.errstate(divide="ignore"):
        log_floor = np.log(np.asarray(floor, dtype=float))
    features = np.arange(len(floor), dtype=np.int64)
    return gmm_backend.kernel_update(state, t_lw, t_m, t_c, log_floor, 0, features, reduction)
