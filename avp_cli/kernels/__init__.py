"""Compiled (numba) kernels of one filter step and of the planners' scores, over padded arrays (imports `core`
only, besides its own modules).

Each kernel mirrors a numpy reference, which stays the readable definition and the tests' oracle:
`gmm_update` is `Belief.update` + `GaussianMixture.reduced` for each detected feature (eq. 1–9, as
`GmmEstimator.update`), `planner_scores` is `planning.gmm_entropy` (predicted detection probabilities,
estimated posteriors with the `cap` truncation, H(class) + Σ P(c)·h_c with the merged upper bound,
eq. 2, 5, 12), `merged_moments` is `arrays.merged_moments` (eq. 9), `mode` is `GaussianMixture.mode`;
`expected.expected_entropy`, `negative.gmm_non_detection` and `information`'s sums mirror the
expected-entropy criterion, the non-detection update and the mutual-information criterion (`particles`, the
particle filter's step, moments, mode, Parzen entropy and the mixture sampling of the peers, says its own
rules). They agree to rounding (≤ 1e-12): sums run in numpy's order where that order is fixed (pairwise sums),
but numpy's SIMD exp/log and BLAS products differ from libm in the last bits, so every discrete choice compares
rounded values (`arrays.tie_key`) exactly as the reference does.

Modules, each built on the ones before it: `scalars` (wrapping, tie keys, sums in numpy's order), `matrices`
(small inverses, the component product's posterior), `pairs` (belief × likelihood pairs and their 2π-copies),
`estimates` (merged moments, mode), `update` (the filter step), `planner` (the paper's criterion), `lattice`
and `expected` (the expected-entropy criterion), `negative` (the non-detection update), `information` (mutual
information on sampled states), `particles` (the sampling-based peers); `cache` keys numba's disk cache on all
of their sources. A new module ends with `key_cache_on_sources(globals(), __file__)` after its kernels (the
tests check every module's stamp).

Arrays: a belief is log-weights (C, K), means (C, K, D), covariances (C, K, D, D) and counts (C,)
(components 0..counts[c]−1 of class c are used, the rest is padding); the likelihoods are the
`LikelihoodTable` arrays; periodic dims come as their indices pidx (P,). Each wrapped sum keeps the
2π-copies its own width needs (`arrays.copies_per_side`, per pair or component where numpy takes the
largest number of a batch: the extra copies there are below WRAP_TOLERANCE).

`@njit(cache=True)`; no fastmath (the −inf pads need IEEE semantics), no parallel (results must not
depend on the worker count). The reference's tunable constants come in as an argument (`constants()`),
not as globals, which a cached kernel would keep. `warm_up` compiles or loads every kernel. The small
helpers are inlined (`inline="always"`: no array reference counting per call), which is what makes the
kernels fast; the per-pair quantities live in flat arrays addressed by row (no array views in the hot
loops; passed as one tuple, `pairs._pair_arrays`, as are a product's work space, `pairs._candidates`, and a
mixture, (log-weights, means, covariances, counts)), and the pose case (D = 3, at most one periodic dim) runs
as straight scalar code doing the general path's operations in the same order, so with the same bits.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from avp_cli.kernels.estimates import merged_moments, mode
from avp_cli.kernels.pairs import shift_grid
from avp_cli.kernels.planner import detection_probabilities, planner_scores
from avp_cli.kernels.update import gmm_update
from avp_cli.kernels.warm import constants, tiny_problem, update_arguments

__all__ = [
    "constants",
    "detection_probabilities",
    "gmm_update",
    "merged_moments",
    "mode",
    "planner_scores",
    "shift_grid",
    "tiny_problem",
    "warm_up",
    "GROUPS",
]


def _group_kernels() -> dict[str, tuple]:
    """The kernels of each group (`GROUPS`), imported on first use as the criteria and filters that need them
    do."""
    from avp_cli.kernels import expected, information, negative, particles

    return {
        "update": (gmm_update,),
        "estimates": (merged_moments, mode),
        "planner": (planner_scores,),
        "expected": expected.KERNELS,
        "negative": negative.KERNELS,
        "information": information.KERNELS,
        "particles": particles.KERNELS,
        "tests": (detection_probabilities,),
    }


#: The groups of kernels a run compiles only when its methods call them (`planning.methods.kernel_groups`):
#: the GMM filter's update and estimates, the paper's criterion, the expected-entropy criterion, the
#: non-detection update, mutual information, the particle peers; "tests" is a kernel only the tests call.
GROUPS = ("update", "estimates", "planner", "expected", "negative", "information", "particles", "tests")


def _all_kernels() -> tuple:
    """Every compiled kernel, group by group."""
    return tuple(k for group in _group_kernels().values() for k in group)


def __getattr__(name: str):
    if name == "KERNELS":  # every compiled kernel, `_all_kernels`
        return _all_kernels()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _warm(group: str) -> None:
    """Call the kernels of `group` on tiny inputs (compiling them, or loading them from numba's cache)."""
    from avp_cli.kernels import expected, information, negative, particles

    lw, m, c, counts, t_lw, t_m, t_c, floor, pidx = tiny_problem()
    consts = constants()
    if group == "update":
        gmm_update(*update_arguments(True), consts)
    elif group == "estimates":
        merged_moments(lw, m, c, counts, pidx)
        mode(lw[0].copy(), m[0].copy(), c[0].copy(), pidx, 100, 1e-9, 8, consts)
    elif group == "planner":
        planner_scores(lw, m, c, counts, t_lw, t_m, t_c, floor, np.log(floor), pidx, 4, consts)
    elif group == "tests":
        detection_probabilities(lw, m, c, counts, t_lw, t_m, t_c, floor, pidx, consts)
    else:
        {"expected": expected, "negative": negative, "information": information, "particles": particles}[
            group
        ].warm_up()


def warm_up(groups: Iterable[str] | None = None) -> dict[str, int]:
    """Compile (or load from numba's cache) the kernels of `groups` (`GROUPS`; default all) for the argument
    types the backend passes, on tiny inputs; returns {kernel: cache hits} of those kernels (0 when it was
    compiled here). Call before forking workers. A cold compile of all takes ≈ 130 CPU-s, of the paper's
    path (update, estimates, planner) ≈ 48 (docs/performance.md)."""
    chosen = GROUPS if groups is None else tuple(g for g in GROUPS if g in set(groups))
    unknown = set(groups or ()) - set(GROUPS)
    if unknown:
        raise ValueError(f"unknown kernel groups {sorted(unknown)} (known: {', '.join(GROUPS)})")
    for group in chosen:
        _warm(group)
    of = _group_kernels()
    return {k.py_func.__name__: sum(k.stats.cache_hits.values()) for g in chosen for k in of[g]}
