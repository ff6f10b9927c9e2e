"""Expected entropy: the paper's entropy bound averaged over the detection outcomes of each candidate.

The paper's criterion (`gmm_entropy`) scores a candidate a by the entropy bound of one estimated posterior,
that of the observation Ô(a) of the features predicted with probability ≥ 0.5. This criterion takes the
expectation over the outcomes instead:

    score(a) = Σ_o P(o | a) · h(p(q | o, a)),    P(o | a) = ∫ p(q) Π_f P(f | q, a)^{o_f} (1 − P(f | q, a))^{1−o_f} dq

with h the mixed-state entropy bound (eq. 12 per class, `avp_cli.entropy.mixed_state_entropy`) of the
posterior *the filter will hold*: the belief × the detected features' likelihoods (eq. 5), and, when the
filter uses negative information, × 1 − P of the missed ones as well (`avp_cli.negative`), so that
criterion and filter agree.

Enumeration. Per candidate the features whose predicted probability lies in (ε, 1 − ε) are enumerated, the
`max_features` most uncertain of them (largest binary entropy): 2^n outcomes. The others are fixed at their
most probable outcome, as the paper fixes all of them (the detected ones multiply in, the missed ones carry
no update); `Outcomes.truncation` bounds the probability that a fixed feature comes out otherwise (union
bound Σ min(p_f, 1 − p_f)), so the score is off by at most that times the spread of the entropies. With
nothing enumerated (ε ≥ ½) the score is the paper's.

Computation, batched over candidates × outcomes. The detection posteriors of every subset U of the
enumerated features form a lattice: node U is its parent U ∖ {last feature} × that feature's likelihood,
truncated to the `cap` heaviest components as in `gmm_entropy.estimated_posteriors` (n rounds, one per
subset size). Without negative information the node U is the posterior of the outcome "exactly U
detected", and P(o) follows from the nodes' masses M(U) = ∫ p Π_{f∈U} P_f by Möbius inversion,
P(o) = Σ_{U ⊇ o} (−1)^{|U|−|o|} M(U) / M(∅) (negative values from the truncation are clipped to 0). With
negative information each node is then multiplied by 1 − P of each enumerated feature it lacks (moment
matched, n more rounds), and P(o) is the final posterior's mass, normalized over the outcomes.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from avp_cli.entropy import BATCHED_CRITERIA, mixed_state_entropy
from avp_cli.mixture import _pair_evidence, _pair_posterior, _shift_grid, logsumexp
from avp_cli.negative import non_detection_moments
from avp_cli.planning.gmm_entropy import estimated_posteriors, padded, predicted_detection_probability

_EPS = 1e-12


@dataclass(frozen=True)
class Outcomes:
    """The enumerated outcomes of every candidate viewpoint (V candidates, O = 2^n outcomes, F features)."""

    features: np.ndarray  # (V, n) enumerated feature indices, −1 where a candidate has fewer
    detected: np.ndarray  # (V, O, F) bool: the detections of each outcome (fixed features at their value)
    probability: np.ndarray  # (V, O) P(o | a), summing to 1 over o (0 for outcomes of missing slots)
    entropy: np.ndarray  # (V, O) entropy bound (nats) of the filter's posterior after o
    truncation: np.ndarray  # (V,) bound on the probability that a fixed feature differs from its value

    @property
    def expected(self) -> np.ndarray:
        """(V,) Σ_o P(o) h(o) in nats."""
        return np.where(self.probability > 0, self.probability * self.entropy, 0.0).sum(-1)


def binary_entropy(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, _EPS, 1.0 - _EPS)
    return -(p * np.log(p) + (1.0 - p) * np.log1p(-p))


@functools.lru_cache(maxsize=16)
def subset_tables(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Subsets of n slots as bit masks 0..2^n − 1: (highest bit (2^n,), size (2^n,), Möbius matrix
    μ[o, U] = (−1)^{|U|−|o|} for o ⊆ U, else 0 (2^n, 2^n)); the highest bit of ∅ is −1."""
    idx = np.arange(2**n)
    top = np.array([int(i).bit_length() - 1 for i in idx])
    size = np.array([int(i).bit_count() for i in idx])
    inside = (idx[:, None] & idx[None, :]) == idx[:, None]
    mobius = np.where(inside, (-1.0) ** (size[None, :] - size[:, None]), 0.0)
    for a in (top, size, mobius):
        a.setflags(write=False)
    return top, size, mobius


def times_feature(x_lw, x_m, x_c, table, a, f, cap: int, pair_terms=None):
    """Mixtures x (A, C, M, …) times P(f_i | q, c, a_i) for each row i, each class truncated to the `cap`
    heaviest components (the product of eq. 7–8 with the floor and every 2π copy).

    Args: padded mixtures (A, C, M), (A, C, M, D), (A, C, M, D, D); a, f (A,) viewpoint and feature of each
    row; pair_terms: the rows' (log-overlaps, inverses, differences) with the likelihood components when
    already known (as `predicted_detection_probability` returns them for the belief).
    Returns padded arrays (A, C, keep, …), keep = min(cap, M·(1 + L·S)).
    """
    periodic = table.periodic
    shifts = _shift_grid(periodic, 1)
    n_s = shifts.shape[0]
    l_lw = np.swapaxes(table.log_weights[:, a, f], 0, 1)  # (A, C, L)
    if pair_terms is None:
        l_m = np.swapaxes(table.means[:, a, f], 0, 1)
        l_c = np.swapaxes(table.covariances[:, a, f], 0, 1)
        pair_terms = _pair_evidence(x_m[..., :, None, :], x_c[..., :, None, :, :], l_m[..., None, :, :],
                                    l_c[..., None, :, :, :], periodic)  # fmt: skip
    log_n, inv, d = pair_terms  # (A, C, M, L, S), (A, C, M, L, D, D), (A, C, M, L, D)
    n_m, n_l = x_lw.shape[-1], l_lw.shape[-1]
    prod_lw = x_lw[..., :, None, None] + l_lw[..., None, :, None] + log_n
    with np.errstate(divide="ignore"):
        floor_lw = x_lw + np.log(table.floor[f])[:, None, None]
    all_lw = np.concatenate([floor_lw, prod_lw.reshape(*x_lw.shape[:2], -1)], axis=-1)
    keep = min(cap, all_lw.shape[-1])
    top = np.argpartition(-all_lw, keep - 1, axis=-1)[..., :keep]  # (A, C, keep)
    new_lw = np.take_along_axis(all_lw, top, axis=-1)
    if keep < all_lw.shape[-1]:  # the kept components carry the whole product's mass (its evidence, eq. 2)
        gap = logsumexp(all_lw, axis=-1) - logsumexp(new_lw, axis=-1)
        new_lw = new_lw + np.where(np.isfinite(gap), gap, 0.0)[..., None]
    is_prod = top >= n_m
    p = np.where(is_prod, top - n_m, 0)
    kk = np.where(is_prod, p // (n_l * n_s), top)
    ll, ss = (p // n_s) % n_l, p % n_s
    ai = np.arange(len(a))[:, None, None]
    ci = np.arange(x_lw.shape[1])[None, :, None]
    m1, c1 = x_m[ai, ci, kk], x_c[ai, ci, kk]
    mean, cov = _pair_posterior(m1, c1, inv[ai, ci, kk, ll], d[ai, ci, kk, ll] + shifts[ss], periodic)
    return new_lw, np.where(is_prod[..., None], mean, m1), np.where(is_prod[..., None, None], cov, c1)


def _padded_to(lw, m, c, k):
    """Pad (…, M) mixtures to k components (−inf weights, identity covariances)."""
    extra = k - lw.shape[-1]
    if extra <= 0:
        return lw, m, c
    dim = m.shape[-1]
    return (np.concatenate([lw, np.full((*lw.shape[:-1], extra), -np.inf)], -1),
            np.concatenate([m, np.zeros((*m.shape[:-2], extra, dim))], -2),
            np.concatenate([c, np.broadcast_to(np.eye(dim), (*c.shape[:-3], extra, dim, dim))], -3))  # fmt: skip


class ExpectedEntropyCriterion:
    """Σ_o P(o | a) h(posterior after o) for every candidate (see the module docstring).

    Args:
        negative_information: whether the filter multiplies in the missed features (the estimator's setting).
        bound: entropy bound per class (a name of `avp_cli.entropy.BATCHED_CRITERIA`; the paper's eq. 12 by
            default).
        cap: components kept per class after each product (as the paper's criterion).
        max_features: most features enumerated per candidate (2^max_features outcomes).
        epsilon: features predicted with probability ≤ ε or ≥ 1 − ε are fixed, not enumerated.
    """

    name = "expected_entropy"

    def __init__(self, negative_information: bool = False, bound: str = "merged_upper_bound", cap: int = 20,
                 max_features: int = 6, epsilon: float = 1e-3):  # fmt: skip
        if bound not in BATCHED_CRITERIA:
            raise ValueError(f"unknown entropy bound {bound!r}; known: {', '.join(BATCHED_CRITERIA)}")
        if max_features < 1 or not 0 <= epsilon < 0.5 + 1e-12:
            raise ValueError(f"need max_features ≥ 1 and 0 ≤ epsilon ≤ ½ (got {max_features}, {epsilon})")
        self.negative_information = negative_information
        self.bound = bound
        self.cap = cap
        self.max_features = max_features
        self.epsilon = epsilon

    def scores(self, estimator, rng: np.random.Generator | None = None) -> np.ndarray:
        return self.outcomes(estimator).expected

    def outcomes(self, estimator) -> Outcomes:
        """Every candidate's enumerated outcomes, their probabilities and posterior entropy bounds."""
        lw, m, c = padded(estimator.belief)
        table = estimator.table
        n_v, n_f = table.n_viewpoints, table.floor.size
        prob, pairs = predicted_detection_probability(lw, m, c, table)  # (V, F)
        uncertain = (prob > self.epsilon) & (prob < 1.0 - self.epsilon)
        rank = np.where(uncertain, binary_entropy(prob), -1.0)
        n = int(min(self.max_features, uncertain.sum(1).max(initial=0)))
        order = np.argsort(-rank, axis=1, kind="stable")[:, :n]  # (V, n) most uncertain first
        features = np.where(np.take_along_axis(rank, order, 1) >= 0, order, -1)
        enumerated = np.zeros((n_v, n_f), dtype=bool)
        rows, slots = np.nonzero(features >= 0)
        enumerated[rows, features[rows, slots]] = True
        fixed_detected = (prob >= 0.5) & ~enumerated
        truncation = np.where(enumerated, 0.0, np.minimum(prob, 1.0 - prob)).sum(1)

        # the root of each candidate's lattice: the belief × its fixed detected features (the paper's Ô(a))
        k = max(lw.shape[-1], self.cap)
        root = _padded_to(*estimated_posteriors(lw, m, c, table, fixed_detected, self.cap, pairs), k)
        reuse = ~fixed_detected.any(1)  # candidates whose root is still the belief: its pair terms apply
        n_o = 2**n
        state = [np.repeat(x[:, None], n_o, axis=1) for x in root]  # (V, O, C, k, …)
        valid = np.zeros((n_v, n_o), dtype=bool)
        valid[:, 0] = True
        bits = np.arange(n_o)
        top_bit, sizes, mobius = subset_tables(n)
        for r in range(1, n + 1):  # round r: the subsets of r features, each from its parent
            nodes = bits[sizes == r]
            v, b = (x.ravel() for x in np.meshgrid(np.arange(n_v), nodes, indexing="ij"))
            f = features[v, top_bit[b]]
            parent = b ^ (1 << top_bit[b])
            ok = (f >= 0) & valid[v, parent]
            v, b, f, parent = v[ok], b[ok], f[ok], parent[ok]
            valid[v, b] = True
            if v.size == 0:
                continue
            x = [s[v, parent] for s in state]
            terms = None
            if r == 1 and reuse[v].all():
                terms = tuple(np.swapaxes(p[:, v, f], 0, 1) for p in pairs)
                x = [a[:, :, : lw.shape[-1]] for a in x]  # the belief's own components, as the pair terms
            new = _padded_to(*times_feature(*x, table, v, f, self.cap, terms), k)
            for s, value in zip(state, new, strict=True):
                s[v, b] = value
        if self.negative_information:
            for j in range(n):  # multiply 1 − P of slot j into every node that lacks it
                nodes = bits[(bits >> j) & 1 == 0]
                v, b = (x.ravel() for x in np.meshgrid(np.arange(n_v), nodes, indexing="ij"))
                ok = valid[v, b] & (features[v, j] >= 0)
                v, b = v[ok], b[ok]
                if v.size == 0:
                    continue
                f = features[v, j]
                x_lw, x_m, x_c = (s[v, b] for s in state)
                state[0][v, b], state[1][v, b], state[2][v, b] = non_detection_moments(
                    x_lw, x_m, x_c, table.floor[f][:, None], np.swapaxes(table.log_weights[:, v, f], 0, 1),
                    np.swapaxes(table.means[:, v, f], 0, 1), np.swapaxes(table.covariances[:, v, f], 0, 1),
                    table.periodic)  # fmt: skip
        class_mass = logsumexp(state[0], axis=-1)  # (V, O, C)
        with np.errstate(invalid="ignore", divide="ignore"):
            h = BATCHED_CRITERIA[self.bound](*state, table.periodic)  # (V, O, C)
            entropy = mixed_state_entropy(class_mass, h)  # (V, O)
        mass = np.where(valid, np.exp(logsumexp(class_mass, axis=-1)), 0.0)  # (V, O)
        if self.negative_information:
            probability = mass
        else:
            probability = np.clip(mass @ mobius.T, 0.0, None)
        probability = probability / probability.sum(1, keepdims=True)
        detected = np.repeat(fixed_detected[:, None], n_o, axis=1)
        for j in range(n):
            has = ((bits >> j) & 1).astype(bool)[None, :] & (features[:, j] >= 0)[:, None]  # (V, O)
            vv, oo = np.nonzero(has)
            detected[vv, oo, features[vv, j]] = True
        return Outcomes(features, detected, probability, np.where(probability > 0, entropy, 0.0), truncation)
