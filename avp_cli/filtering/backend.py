"""One filter step, the planner's scores, merged moments and the mode on either backend.

`numba` runs the compiled kernels of `avp_cli.kernels`; `numpy` runs the reference implementation
(`GmmEstimator.update`: `Belief.update` + `GaussianMixture.reduced`; `planning.gmm_entropy`;
`arrays.merged_moments`; `GaussianMixture.mode`). Both take and return a `BeliefArrays` (the belief as
padded arrays) and agree to rounding (≤ 1e-12); what the kernels do not cover (the entropy bounds other
than the merged upper bound in `planning.gmm_entropy.planner_scores`) runs on numpy with a one-line note (a
`BackendNote` warning, once per message).
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from avp_cli.core.arrays import merged_moments
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering import negative as negative_moments
from avp_cli.filtering.belief import Belief
from avp_cli.filtering.update import detection_update, feature_likelihoods, non_detection
from avp_cli.models.likelihood import LikelihoodTable

BACKENDS = ("numba", "numpy")


class BackendNote(UserWarning):
    """A computation asked of the numba backend runs on numpy instead."""


def note(message: str) -> None:
    warnings.warn(message, BackendNote, stacklevel=3)


@dataclass(frozen=True)
class BeliefArrays:
    """A normalized belief as padded arrays; components 0..counts[c]−1 of class c are used.

    log_weights (C, K) joint log P(class, φ) weights (−inf pads), means (C, K, D) (periodic dims in
    [0, 2π)), covariances (C, K, D, D) (identity pads), counts (C,) int64, log_totals (C,) the classes'
    log total weights, periodic (D,) bool, names (C,).
    """

    log_weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    counts: np.ndarray
    log_totals: np.ndarray
    periodic: np.ndarray
    names: tuple[str, ...]

    @classmethod
    def from_belief(cls, belief: Belief) -> BeliefArrays:
        counts = np.array([gm.n_components for gm in belief.mixtures], dtype=np.int64)
        dim, n_c, k = belief.mixtures[0].dim, belief.n_classes, max(1, int(counts.max()))
        lw = np.full((n_c, k), -np.inf)
        m = np.zeros((n_c, k, dim))
        c = np.zeros((n_c, k, dim, dim))
        c[:] = np.eye(dim)
        for i, gm in enumerate(belief.mixtures):
            n = gm.n_components
            lw[i, :n], m[i, :n], c[i, :n] = gm.log_weights, gm.means, gm.covariances
        totals = np.array([gm.log_total_weight for gm in belief.mixtures])
        return cls(lw, m, c, counts, totals, belief.periodic.copy(), belief.names)

    def to_belief(self) -> Belief:
        return Belief([self.mixture(i) for i in range(len(self.names))], self.names)

    def mixture(self, c: int) -> GaussianMixture:
        """Class c's mixture (its weights are joint class × pose weights)."""
        n = int(self.counts[c])
        return GaussianMixture.from_log_weights(
            self.log_weights[c, :n], self.means[c, :n], self.covariances[c, :n], self.periodic
        )

    @property
    def class_probabilities(self) -> np.ndarray:
        """(C,) P(class), as `Belief.class_probabilities` (a copy of the cached array)."""
        return self._class_probabilities.copy()

    @functools.cached_property
    def _class_probabilities(self) -> np.ndarray:
        lt = [float(v) for v in self.log_totals]
        top = max(lt)
        log_sum = top + math.log(sum(math.exp(v - top) for v in lt))
        return np.exp(self.log_totals - log_sum)

    @functools.cached_property
    def pidx(self) -> np.ndarray:
        """(P,) int64 indices of the periodic dims, as the kernels take them."""
        return np.flatnonzero(self.periodic).astype(np.int64)


class BeliefForms:
    """An estimator's belief held as a `Belief` or as `BeliefArrays`, whichever was set last; the other form is
    built on demand (the numba backend works on the arrays, the numpy reference on the `Belief`)."""

    _belief: Belief | None = None
    _arrays: BeliefArrays | None = None

    @property
    def belief(self) -> Belief:
        if self._belief is None:
            assert self._arrays is not None  # one of the two forms is always set
            self._belief = self._arrays.to_belief()
        return self._belief

    @belief.setter
    def belief(self, belief: Belief) -> None:
        self._belief, self._arrays = belief, None

    @property
    def arrays(self) -> BeliefArrays:
        """The belief as padded arrays (the numba backend's own form)."""
        if self._arrays is None:
            assert self._belief is not None  # one of the two forms is always set
            self._arrays = BeliefArrays.from_belief(self._belief)
        return self._arrays

    @arrays.setter
    def arrays(self, arrays: BeliefArrays) -> None:
        self._belief, self._arrays = None, arrays


@dataclass(frozen=True)
class _Table:
    """A `LikelihoodTable`'s arrays as the kernels take them (C-contiguous, writable, float64)."""

    log_weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    floor: np.ndarray
    log_floor: np.ndarray
    pidx: np.ndarray


_TABLES: dict[int, tuple[LikelihoodTable, _Table]] = {}


def kernel_table(table: LikelihoodTable) -> _Table:
    """The kernels' view of `table`, built once per table (the entry keeps the table alive, so its id
    cannot be reused; at most 8 are kept)."""
    hit = _TABLES.get(id(table))
    if hit is not None and hit[0] is table:
        return hit[1]
    pidx = np.flatnonzero(table.periodic).astype(np.int64)
    with np.errstate(divide="ignore"):
        log_floor = np.log(table.floor)
    arrays = _Table(
        log_weights=np.array(table.log_weights, dtype=float, order="C"),
        means=np.array(table.means, dtype=float, order="C"),
        covariances=np.array(table.covariances, dtype=float, order="C"),
        floor=np.array(table.floor, dtype=float),
        log_floor=np.array(log_floor, dtype=float),
        pidx=pidx,
    )
    if len(_TABLES) >= 8:
        _TABLES.pop(next(iter(_TABLES)))
    _TABLES[id(table)] = (table, arrays)
    return arrays


def check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")


def belief_args(state: BeliefArrays) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return (
        np.ascontiguousarray(state.log_weights, dtype=float),
        np.ascontiguousarray(state.means, dtype=float),
        np.ascontiguousarray(state.covariances, dtype=float),
        np.ascontiguousarray(state.counts, dtype=np.int64),
    )


_A = np.ndarray
ScoringArgs = tuple[_A, _A, _A, _A, _A, _A, _A, _A, _A, _A]  # `scoring_args`: the belief's 4 arrays, the table's 6


def scoring_args(state: BeliefArrays, table: LikelihoodTable) -> ScoringArgs:
    """The belief and the whole table as the planning kernels take them (`kernels.planner_scores`,
    `kernels.expected.expected_entropy`): `belief_args`, then the table's log-weights, means, covariances,
    floor, log floor and periodic dimensions."""
    t = kernel_table(table)
    return (*belief_args(state), t.log_weights, t.means, t.covariances, t.floor, t.log_floor, t.pidx)


def gmm_update(
    state: BeliefArrays,
    table: LikelihoodTable,
    viewpoint: int,
    detected: np.ndarray,
    reduction: tuple[int, float, float],
    backend: str = "numba",
) -> BeliefArrays:
    """The belief after multiplying in the likelihood of each detected feature (detected (F,) bool) seen
    from `viewpoint`, reduced after each product (reduction = (max_components, prune_below,
    merge_distance), see `GaussianMixture.reduced`): `GmmEstimator.update`."""
    check_backend(backend)
    features = np.flatnonzero(detected).astype(np.int64)
    if features.size == 0:
        return state
    if backend == "numpy":
        likelihoods = functools.partial(feature_likelihoods, table)
        return BeliefArrays.from_belief(
            detection_update(state.to_belief(), likelihoods, viewpoint, detected, reduction)
        )
    t = kernel_table(table)
    return kernel_update(state, t.log_weights, t.means, t.covariances, t.log_floor, viewpoint, features, reduction)


def reduction_args(reduction: tuple[int, float, float]) -> tuple[int, float, float]:
    """(max_components, prune_below, merge_distance) as the kernels take them: (cap, log prune level or −inf
    for none, squared merge distance)."""
    max_components, prune_below, merge_distance = reduction
    log_prune = float(np.log(prune_below)) if prune_below > 0 else -np.inf
    return int(max_components), log_prune, float(merge_distance**2)


def kernel_update(
    state: BeliefArrays,
    t_lw: np.ndarray,
    t_m: np.ndarray,
    t_c: np.ndarray,
    log_floor: np.ndarray,
    viewpoint: int,
    features: np.ndarray,
    reduction: tuple[int, float, float],
) -> BeliefArrays:
    """`avp_cli.kernels.gmm_update` of `state` with the likelihoods of `features` (int64) from `viewpoint` of a
    table in the kernel's layout (log-weights (C, V, F, L), means (C, V, F, L, D), covariances
    (C, V, F, L, D, D), log floor (F,); C-contiguous float64), reduced after each product."""
    from avp_cli import kernels

    lw, m, c, counts, totals = kernels.gmm_update(
        *belief_args(state),
        np.ascontiguousarray(state.log_totals, dtype=float),
        t_lw,
        t_m,
        t_c,
        log_floor,
        int(viewpoint),
        features,
        state.pidx,
        *reduction_args(reduction),
        kernels.constants(),
    )
    return BeliefArrays(lw, m, c, counts, totals, state.periodic, state.names)


def gmm_non_detection(
    state, table, viewpoint: int, detected: np.ndarray, reduction: tuple[int, float, float], backend: str = "numba"
):
    """The `BeliefArrays` after multiplying in 1 − P for every feature *not* detected (detected (F,) bool)
    from `viewpoint`, reduced after each (reduction = (max_components, prune_below, merge_distance)):
    `GmmEstimator.update`'s negative information, on numpy (`avp_cli.filtering.update.non_detection`) or
    with the compiled kernel (`avp_cli.kernels.negative.gmm_non_detection`)."""
    missed = np.flatnonzero(~np.asarray(detected, dtype=bool)).astype(np.int64)
    if missed.size == 0:
        return state
    check_backend(backend)
    if backend == "numpy":
        likelihoods = functools.partial(feature_likelihoods, table)
        return BeliefArrays.from_belief(non_detection(state.to_belief(), likelihoods, viewpoint, detected, reduction))
    from avp_cli import kernels
    from avp_cli.kernels import negative

    t = kernel_table(table)
    lw, m, c, counts, totals = negative.gmm_non_detection(
        *belief_args(state),
        np.ascontiguousarray(state.log_totals, dtype=float),
        t.log_weights,
        t.means,
        t.covariances,
        t.floor,
        int(viewpoint),
        missed,
        t.pidx,
        *reduction_args(reduction),
        kernels.constants(),
        negative_moments.MIN_MASS_RATIO,
    )
    return BeliefArrays(lw, m, c, counts, totals, state.periodic, state.names)


def merged(state: BeliefArrays, backend: str = "numba") -> tuple[np.ndarray, np.ndarray]:
    """Per-class merged mean (C, D) and covariance (C, D, D) (eq. 9), as `Belief.merged`."""
    check_backend(backend)
    if backend == "numpy":
        out = [
            merged_moments(gm.log_weights, gm.means, gm.covariances, gm.periodic)
            for gm in map(state.mixture, range(len(state.names)))
        ]
        return np.array([o[1] for o in out]), np.array([o[2] for o in out])
    from avp_cli import kernels

    _, means, covs = kernels.merged_moments(*belief_args(state), state.pidx)
    return means, covs


def mode(
    state: BeliefArrays, c: int, backend: str = "numba", iterations: int = 100, tol: float = 1e-9, starts: int = 8
) -> np.ndarray:
    """The global maximum (D,) of class c's mixture (see `GaussianMixture.mode`)."""
    check_backend(backend)
    if backend == "numpy":
        return state.mixture(c).mode(iterations, tol, starts)
    from avp_cli import kernels

    lw, m, cov, counts = belief_args(state)
    n = int(counts[c])
    return kernels.mode(
        lw[c, :n].copy(),
        m[c, :n].copy(),
        cov[c, :n].copy(),
        state.pidx,
        int(iterations),
        float(tol),
        int(starts),
        kernels.constants(),
    )


def pose_estimate(state: BeliefArrays, backend: str = "numba") -> tuple[int, np.ndarray]:
    """(most probable class, mode (D,) of its mixture), as `Belief.pose_estimate`."""
    c = int(np.argmax(state.class_probabilities))
    return c, mode(state, c, backend)
