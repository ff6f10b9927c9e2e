"""The paper's criterion (section V) for the Gaussian-mixture estimator: the entropy bound of the estimated posterior.

For every candidate viewpoint a, the estimated observation Ô(a) holds the features whose predicted
detection probability ∫ P(f | q, a) p(q) dq (the evidence of a product, eq. 2) is ≥ 0.5; the estimated
posterior (eq. 5) multiplies those likelihoods into the belief; its entropy bound is the score that
`GreedyChooser` minimizes with the revisit penalty (eq. 13). All candidates × features × component pairs
are computed in batched array expressions; the estimated posteriors are not reduced, only truncated to
their `cap` heaviest components between the features of a multi-feature Ô(a).
"""

from __future__ import annotations

import numpy as np

from avp_cli.core.arrays import logsumexp, pair_evidence, pair_posterior, top_indices
from avp_cli.core.entropy import BATCHED_CRITERIA, mixed_state_entropy
from avp_cli.filtering.backend import BeliefArrays, check_backend, note, scoring_args
from avp_cli.filtering.belief import Belief
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.base import Criterion, GmmView


def padded(belief: Belief) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The class mixtures as arrays: log-weights (C, K), means (C, K, D), covariances (C, K, D, D); −inf pads."""
    k = max(gm.n_components for gm in belief.mixtures)
    dim = belief.mixtures[0].dim
    lw = np.full((belief.n_classes, k), -np.inf)
    m = np.zeros((belief.n_classes, k, dim))
    c = np.broadcast_to(np.eye(dim), (belief.n_classes, k, dim, dim)).copy()
    for i, gm in enumerate(belief.mixtures):
        n = gm.n_components
        lw[i, :n], m[i, :n], c[i, :n] = gm.log_weights, gm.means, gm.covariances
    return lw, m, c


def predicted_detection_probability(lw, m, c, table: LikelihoodTable):
    """P(f detected from a) = Σ_c ∫ P(f | q, c, a) p(q, c) dq for every viewpoint and feature (eq. 2).

    Args: the normalized belief as padded arrays (see `padded`).
    Returns (probabilities (V, F), pairs): `pairs` = (log-overlaps (C, V, F, K, L, S), inverses
    (C, V, F, K, L, D, D), aligned differences (C, V, F, K, L, D), 2π-shifts of the copies (S, D)) of every
    belief × likelihood component pair, which `estimated_posteriors` reuses for the first feature of each
    candidate.
    """
    log_n, inv, d, shifts = pair_evidence(
        m[:, None, None, :, None],
        c[:, None, None, :, None],
        table.means[:, :, :, None],
        table.covariances[:, :, :, None],
        table.periodic,
    )  # (C, V, F, K, L, S)
    pair = lw[:, None, None, :, None, None] + table.log_weights[:, :, :, None, :, None] + log_n
    gaussian_part = np.exp(logsumexp(pair.reshape(*pair.shape[:3], -1), axis=-1)).sum(axis=0)  # (V, F)
    return table.floor[None, :] * np.exp(logsumexp(lw)) + gaussian_part, (log_n, inv, d, shifts)


def estimated_posteriors(
    lw, m, c, table: LikelihoodTable, detected: np.ndarray, cap: int, pairs=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 5 for every candidate viewpoint: the belief × Π_{f ∈ Ô(a)} P(f | q, a), unnormalized.

    Args: the belief as padded arrays (C, K, …); detected (V, F) bool, the estimated observations;
    cap: components kept per class after each feature; pairs: the belief × likelihood pair terms of
    `predicted_detection_probability` (recomputed if None). The features of each Ô(a) are multiplied in
    rounds: round r multiplies the r-th detected feature of every candidate that has one.
    Returns padded arrays (V, C, M, …).
    """
    periodic = table.periodic
    n_v = detected.shape[0]
    s_lw = np.broadcast_to(lw, (n_v, *lw.shape)).copy()
    s_m = np.broadcast_to(m, (n_v, *m.shape)).copy()
    s_c = np.broadcast_to(c, (n_v, *c.shape)).copy()
    rank = np.cumsum(detected, axis=1) * detected  # (V, F): 1, 2, … for the detected features
    for r in range(1, int(rank.max(initial=0)) + 1):
        a, f = np.nonzero(rank == r)  # one feature per candidate that has an r-th one
        x_lw, x_m, x_c = s_lw[a], s_m[a], s_c[a]  # (A, C, M, …)
        l_lw = np.swapaxes(table.log_weights[:, a, f], 0, 1)  # (A, C, L)
        if r == 1 and pairs is not None:  # the state is still the belief: reuse its pair terms
            log_n, inv, d = (np.swapaxes(p[:, a, f], 0, 1) for p in pairs[:3])
            shifts = pairs[3]
        else:
            l_m = np.swapaxes(table.means[:, a, f], 0, 1)
            l_c = np.swapaxes(table.covariances[:, a, f], 0, 1)
            log_n, inv, d, shifts = pair_evidence(
                x_m[..., :, None, :], x_c[..., :, None, :, :], l_m[..., None, :, :], l_c[..., None, :, :, :], periodic
            )  # (A, C, M, L, S), (A, C, M, L, D, D), (A, C, M, L, D)
        n_m, n_l, n_s = x_lw.shape[-1], l_lw.shape[-1], shifts.shape[0]
        prod_lw = x_lw[..., :, None, None] + l_lw[..., None, :, None] + log_n
        with np.errstate(divide="ignore"):
            floor_lw = x_lw + np.log(table.floor[f])[:, None, None]
        all_lw = np.concatenate([floor_lw, prod_lw.reshape(*x_lw.shape[:2], -1)], axis=-1)
        keep = min(cap, all_lw.shape[-1])
        top = top_indices(all_lw, keep)  # (A, C, keep)
        new_lw = np.take_along_axis(all_lw, top, axis=-1)
        is_prod = top >= n_m
        p = np.where(is_prod, top - n_m, 0)
        kk = np.where(is_prod, p // (n_l * n_s), top)
        ll, ss = (p // n_s) % n_l, p % n_s
        ai = np.arange(a.size)[:, None, None]
        ci = np.arange(x_lw.shape[1])[None, :, None]
        m1, c1 = x_m[ai, ci, kk], x_c[ai, ci, kk]
        mean, cov = pair_posterior(m1, c1, inv[ai, ci, kk, ll], d[ai, ci, kk, ll] + shifts[ss], periodic)
        new_m = np.where(is_prod[..., None], mean, m1)
        new_c = np.where(is_prod[..., None, None], cov, c1)
        if keep > s_lw.shape[-1]:
            s_lw, s_m, s_c = pad_to(s_lw, s_m, s_c, keep)
        s_lw[a], s_m[a], s_c[a] = pad_to(new_lw, new_m, new_c, s_lw.shape[-1])
    return s_lw, s_m, s_c


def pad_to(lw: np.ndarray, m: np.ndarray, c: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad mixtures (..., M) to (..., k) components with −inf weights and identity covariances."""
    extra = k - lw.shape[-1]
    if extra <= 0:
        return lw, m, c
    dim = m.shape[-1]
    lw = np.concatenate([lw, np.full((*lw.shape[:-1], extra), -np.inf)], axis=-1)
    m = np.concatenate([m, np.zeros((*m.shape[:-2], extra, dim))], axis=-2)
    eye = np.broadcast_to(np.eye(dim), (*c.shape[:-3], extra, dim, dim))
    return lw, m, np.concatenate([c, eye], axis=-3)


def estimated_entropy(lw, m, c, periodic, bound: str) -> np.ndarray:
    """Mixed-state entropy of padded beliefs (..., C, M, …) → (...); each class's h_c by `bound` (eq. 12)."""
    return mixed_state_entropy(logsumexp(lw, axis=-1), BATCHED_CRITERIA[bound](lw, m, c, periodic))


def planner_scores(
    state: BeliefArrays,
    table: LikelihoodTable,
    cap: int,
    criterion: str = "merged_upper_bound",
    backend: str = "numba",
) -> tuple[np.ndarray, np.ndarray]:
    """`GmmEntropyCriterion.estimated` on either backend (the functions above, or
    `avp_cli.kernels.planner_scores`): (entropy bound (V,) of each candidate's estimated posterior, estimated
    observations (V, F) bool), components capped at `cap` per class between features."""
    check_backend(backend)
    if backend == "numba" and criterion != "merged_upper_bound":
        note(f"numba backend: no kernel for criterion {criterion!r}; its scores run on numpy")
        backend = "numpy"
    if backend == "numpy":
        lw, m, c = state.log_weights, state.means, state.covariances
        probability, pairs = predicted_detection_probability(lw, m, c, table)
        detected = probability >= 0.5
        post = estimated_posteriors(lw, m, c, table, detected, cap, pairs)
        return estimated_entropy(*post, table.periodic, criterion), detected
    from avp_cli import kernels

    return kernels.planner_scores(*scoring_args(state, table), int(cap), kernels.constants())


class GmmEntropyCriterion(Criterion):
    """The paper's score of every candidate: the entropy bound of its estimated posterior (eq. 5, 12).

    Args:
        bound: entropy bound per class (`merged_upper_bound` is the paper's eq. 12, `huber_upper_bound`,
            `huber_lower_bound`; see `avp_cli.core.entropy.BATCHED_CRITERIA`).
        cap: components kept per class between the features of one estimated observation.
        backend: `numpy` (the functions above) or `numba` (`avp_cli.kernels`), see `avp_cli.filtering.backend`.
    """

    def __init__(self, bound: str = "merged_upper_bound", cap: int = 40, backend: str = "numpy"):
        if bound not in BATCHED_CRITERIA:
            raise ValueError(f"unknown entropy bound {bound!r}; known: {', '.join(BATCHED_CRITERIA)}")
        self.name = bound
        self.cap = cap
        self.backend = backend

    def estimated(self, estimator: GmmView) -> tuple[np.ndarray, np.ndarray]:
        """(entropy bound (V,) of each candidate's estimated posterior, estimated observations (V, F))."""
        return planner_scores(estimator.arrays, estimator.table, self.cap, self.name, self.backend)

    def scores(self, estimator: GmmView, rng: np.random.Generator | None = None) -> np.ndarray:
        return self.estimated(estimator)[0]
