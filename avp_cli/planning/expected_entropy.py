"""Expected entropy: the paper's entropy bound averaged over the detection outcomes of each candidate.

The paper's criterion (`gmm_entropy`) scores a candidate a by the entropy bound of one estimated posterior,
that of the observation Ô(a) of the features predicted with probability ≥ 0.5. This criterion takes the
expectation over the outcomes instead:

    score(a) = Σ_o P(o | a) · h(p(q | o, a)),    P(o | a) = ∫ p(q) Π_f P(f | q, a)^{o_f} (1 − P(f | q, a))^{1−o_f} dq

with h the mixed-state entropy bound (eq. 12 per class: the Gaussian of the merged moments, eq. 9) of the
posterior *the filter will hold*: the belief × the detected features' likelihoods (eq. 5), and, when the
filter uses negative information, × 1 − P of the missed ones too (`avp_cli.filtering.negative`), so that criterion
and filter agree.

Enumeration. Per candidate the features whose predicted probability lies in (ε, 1 − ε) are enumerated, the
`max_features` most uncertain of them (largest binary entropy): 2^n outcomes. The others are fixed at their
most probable outcome, as the paper fixes all of them (detected ones multiply in, missed ones carry no
update); `Outcomes.truncation` bounds the probability that a fixed feature comes out otherwise (union
bound Σ min(p_f, 1 − p_f)), so the score is off by at most that times the spread of the entropies. With
nothing enumerated (ε = ½) the score is the paper's.

Computation, batched over candidates × outcomes. With P_f = φ_f + g_f (floor + scaled mixture), every
posterior is a signed sum of the products G_T = root × Π_{f∈T} g_f over the subsets T of the enumerated
features (the root: the belief × the fixed detected features, the paper's Ô(a)):

    root × Π_{f∈o} P_f                     = Σ_{T⊆o} Π_{f∈o∖T} φ_f · G_T                        (detected o)
    root × Π_{f∈o} P_f Π_{f∉o} (1 − P_f)   = Σ_T Π_{o∖T} φ_f Π_{T∖o} (−1) Π_{∁(o∪T)} (1 − φ_f) · G_T

The G_T form a lattice (G_T = G_{T∖f} × g_f, f the last feature of T), each truncated to its `cap` heaviest
components with their weights rescaled to the whole product's mass (n rounds, one per subset size). Mass
and moments are linear in the density, so every outcome's mass, mean and covariance (about its own
circular mean, as `mixture.merged_moments`) follow from the G_T's components exactly: P(o) is the mass of
the full (signed) posterior, normalized over the outcomes; h(o) from the detected-only or the full
posterior's moments. The only approximation is the truncation inside each G_T; a full posterior that it
leaves with a non-positive mass or covariance (rare outcomes only) falls back to the detected-only one.
It is not small. Measured on the octagon's 60 recorded steps (the bench's), with the root at 20
components: lattice products kept to 100 or 160 components instead of 20 move a step's scores by up to
0.45 nats (median 0.17; the candidates' scores spread by a median 0.47) and change the best candidate on
13 of 60 steps; with negative information (signed sums) on 41 of 60 (spread 0.18 nats). Fewer than 20
change it more (10: 34 of 60, 45 with negative information).
The choices (the ranking of the features, each G_T's components) compare tie-rounded values (`tie_key`),
so that the numba backend (`avp_cli.kernels.expected`, the same computation compiled) makes the same ones.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from avp_cli.core.arrays import logsumexp, pair_evidence, pair_posterior, tie_key, top_indices, wrap_angle
from avp_cli.core.entropy import class_entropy, gaussian_entropy
from avp_cli.filtering.backend import BACKENDS
from avp_cli.planning.base import Criterion, GmmView
from avp_cli.planning.gmm_entropy import estimated_posteriors, pad_to, padded, predicted_detection_probability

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
        return (self.probability * self.entropy).sum(-1)


def binary_entropy(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, _EPS, 1.0 - _EPS)
    return -(p * np.log(p) + (1.0 - p) * np.log1p(-p))


@functools.lru_cache(maxsize=16)
def subset_bits(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Subsets of n slots as bit masks 0..2^n − 1: (membership (2^n, n) bool, highest bit (2^n,) with −1
    for ∅, size (2^n,))."""
    idx = np.arange(2**n)
    member = ((idx[:, None] >> np.arange(n)) & 1).astype(bool)
    top = np.array([int(i).bit_length() - 1 for i in idx])
    size = member.sum(1)
    for a in (member, top, size):
        a.setflags(write=False)
    return member, top, size


def outcome_coefficients(floors: np.ndarray, valid: np.ndarray, negative: bool) -> np.ndarray:
    """(V, O, T) coefficient of G_T in the posterior of outcome o (see the module docstring).

    Args: floors (V, n) false-positive floors φ of the enumerated slots; valid (V, n) whether a slot holds a
    feature; negative: the full posterior (× 1 − P of the missed) rather than the detected-only one.
    Per slot the factor is, for (o_j, T_j) = (0,0), (1,0), (0,1), (1,1): (1 − φ, φ, −1, 1) with negative
    information, (1, φ, 0, 1) without; a slot without feature allows only (0, 0), with factor 1.
    """
    n = floors.shape[1]
    member, _, _ = subset_bits(n)
    o = member[None, :, None, :]  # (1, O, 1, n)
    t = member[None, None, :, :]  # (1, 1, T, n)
    phi = floors[:, None, None, :]
    absent = 1.0 - phi if negative else 1.0
    factor = np.where(o, np.where(t, 1.0, phi), np.where(t, -1.0 if negative else 0.0, absent))
    factor = np.where(valid[:, None, None, :], factor, np.where(o | t, 0.0, 1.0))
    return factor.prod(-1)


def times_gaussian_part(
    x_lw, x_m, x_c, table, a, f, cap: int, pair_terms=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mixtures x (A, C, M, …) times the scaled mixture g of P(f_i | q, c, a_i) (the floor left out), for each
    row i; each class truncated to its `cap` heaviest components, rescaled to the whole product's mass.

    Args: padded mixtures (A, C, M), (A, C, M, D), (A, C, M, D, D); a, f (A,) viewpoint and feature of each
    row; pair_terms: the rows' (log-overlaps, inverses, differences, shifts) with the likelihood components when
    already known (as `predicted_detection_probability` returns them for the belief).
    Returns padded arrays (A, C, keep, …), keep = min(cap, M·L·S).
    """
    periodic = table.periodic
    l_lw = np.swapaxes(table.log_weights[:, a, f], 0, 1)  # (A, C, L)
    if pair_terms is None:
        l_m = np.swapaxes(table.means[:, a, f], 0, 1)
        l_c = np.swapaxes(table.covariances[:, a, f], 0, 1)
        pair_terms = pair_evidence(
            x_m[..., :, None, :], x_c[..., :, None, :, :], l_m[..., None, :, :], l_c[..., None, :, :, :], periodic
        )
    log_n, inv, d, shifts = pair_terms  # (A, C, M, L, S), (A, C, M, L, D, D), (A, C, M, L, D), (S, D)
    n_s = shifts.shape[0]
    n_l = l_lw.shape[-1]
    all_lw = (x_lw[..., :, None, None] + l_lw[..., None, :, None] + log_n).reshape(*x_lw.shape[:2], -1)
    keep = min(cap, all_lw.shape[-1])
    top = top_indices(all_lw, keep)  # (A, C, keep), tie-robust as the kernels' selection
    new_lw = np.take_along_axis(all_lw, top, axis=-1)
    if keep < all_lw.shape[-1]:  # the kept components carry the whole product's mass
        with np.errstate(invalid="ignore"):  # −inf − (−inf) for a class without mass: no rescaling
            gap = logsumexp(all_lw, axis=-1) - logsumexp(new_lw, axis=-1)
        new_lw = new_lw + np.where(np.isfinite(gap), gap, 0.0)[..., None]
    kk, ll, ss = top // (n_l * n_s), (top // n_s) % n_l, top % n_s
    ai = np.arange(len(a))[:, None, None]
    ci = np.arange(x_lw.shape[1])[None, :, None]
    mean, cov = pair_posterior(
        x_m[ai, ci, kk], x_c[ai, ci, kk], inv[ai, ci, kk, ll], d[ai, ci, kk, ll] + shifts[ss], periodic
    )
    return new_lw, mean, cov


def outcome_moments(coef, w, m, c, periodic):
    """Mass and covariance of every outcome's posterior Σ_T coef[o, T] G_T, per class.

    Args: coef (V, O, T); the G_T as weights (V, T, C, M) (linear scale, 0 for pads), means (V, T, C, M, D),
    covariances (V, T, C, M, D, D). Periodic dims are taken about each posterior's circular reference (the
    weighted circular mean of the component means, as `mixture.merged_moments`), linear ones about 0.
    Returns mass (V, O, C), covariance (V, O, C, D, D).
    """
    pidx = np.flatnonzero(periodic)
    lin = np.setdiff1d(np.arange(m.shape[-1]), pidx)
    per_t = np.einsum("vtcm,vtcmde->vtcde", w, c + m[..., :, None] * m[..., None, :])  # about 0, per G_T
    mass = np.einsum("vot,vtc->voc", coef, w.sum(-1))
    first = np.einsum("vot,vtcd->vocd", coef, np.einsum("vtcm,vtcmd->vtcd", w, m))
    second = np.einsum("vot,vtcde->vocde", coef, per_t)
    if pidx.size:
        ang = m[..., pidx]  # (V, T, C, M, P)
        ref = np.arctan2(
            np.einsum("vot,vtcp->vocp", coef, np.einsum("vtcm,vtcmp->vtcp", w, np.sin(ang))),
            np.einsum("vot,vtcp->vocp", coef, np.einsum("vtcm,vtcmp->vtcp", w, np.cos(ang))),
        )
        dev = wrap_angle(ang[:, None] - ref[:, :, None, :, None, :])  # (V, O, T, C, M, P) about each reference
        wdev = (coef[..., None, None] * w[:, None])[..., None] * dev  # coef · w · dev
        first[..., pidx] = wdev.sum((2, 4))
        own = np.einsum("vot,vtcde->vocde", coef, np.einsum("vtcm,vtcmde->vtcde", w, c))  # Σ coef w Σ_k
        second[..., pidx[:, None], pidx] = own[..., pidx[:, None], pidx] + np.einsum("votcmp,votcmq->vocpq", wdev, dev)
        cross = own[..., lin[:, None], pidx] + np.einsum("votcmp,vtcml->voclp", wdev, m[..., lin])
        second[..., lin[:, None], pidx] = cross
        second[..., pidx[:, None], lin] = np.swapaxes(cross, -1, -2)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = first / mass[..., None]
        cov = second / mass[..., None, None] - mean[..., :, None] * mean[..., None, :]
    return mass, 0.5 * (cov + np.swapaxes(cov, -1, -2))


def _mixed_entropy(mass, cov):
    """(V, O) mixed-state entropy (nats) from class masses (V, O, C) and covariances (V, O, C, D, D): the class
    entropy + Σ_c P(c) h_c (eq. 12 per class); nan where a class has a negative mass or a class with mass
    has a covariance that is not positive definite."""
    eye = np.eye(cov.shape[-1])
    positive = mass > 0
    definite = np.all(np.linalg.eigvalsh(np.where(positive[..., None, None], cov, eye)) > 0, axis=-1)
    ok = np.all((positive & definite) | (mass == 0), axis=-1) & positive.any(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        class_term, p = class_entropy(np.log(np.maximum(mass, 0.0)))
        h = class_term + np.where(
            p > 0, p * gaussian_entropy(np.where((positive & definite)[..., None, None], cov, eye)), 0.0
        ).sum(-1)
    return np.where(ok, h, np.nan)


class ExpectedEntropyCriterion(Criterion):
    """Σ_o P(o | a) h(posterior after o) for every candidate (see the module docstring).

    Args:
        negative_information: whether the filter multiplies in the missed features (the estimator's setting).
        cap: components kept per class in each product G_T (as the paper's criterion).
        max_features: most features enumerated per candidate (2^max_features outcomes).
        epsilon: features predicted with probability ≤ ε or ≥ 1 − ε are fixed, not enumerated.
        backend: `numpy` (this module) or `numba` (`avp_cli.kernels.expected`, the same to rounding); None: the
            estimator's (`GmmEstimator.backend`).
    """

    name = "expected_entropy"
    provides_outcomes = True  # `outcomes`: what the two-step lookahead branches on

    def __init__(
        self,
        negative_information: bool = False,
        cap: int = 20,
        max_features: int = 6,
        epsilon: float = 1e-3,
        backend: str | None = None,
    ):
        if max_features < 1 or not 0 <= epsilon <= 0.5:
            raise ValueError(f"need max_features ≥ 1 and 0 ≤ epsilon ≤ ½ (got {max_features}, {epsilon})")
        if backend is not None and backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
        self.negative_information = negative_information
        self.cap = cap
        self.max_features = max_features
        self.epsilon = epsilon
        self.backend = backend

    def scores(self, estimator: GmmView, rng: np.random.Generator | None = None) -> np.ndarray:
        """(V,) `Outcomes.expected`; on the numba backend from the kernel's arrays, without the `Outcomes`."""
        if self._backend(estimator) == "numba":
            _, _, probability, entropy, _ = self._compiled_arrays(estimator)
            return (probability * np.where(probability > 0, entropy, 0.0)).sum(-1)
        return self.outcomes(estimator).expected

    def _backend(self, estimator: GmmView) -> str:
        return self.backend or estimator.backend

    def enumerated(self, prob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(features (V, n) enumerated per candidate, most uncertain first, −1 pads; the fixed features'
        truncation bound (V,)) from the predicted probabilities (V, F)."""
        uncertain = (prob > self.epsilon) & (prob < 1.0 - self.epsilon)
        rank = np.where(uncertain, tie_key(binary_entropy(prob)), -1.0)  # ties (after rounding) by index
        n = int(min(self.max_features, uncertain.sum(1).max(initial=0)))
        order = np.argsort(-rank, axis=1, kind="stable")[:, :n]
        features = np.where(np.take_along_axis(rank, order, 1) >= 0, order, -1)
        fixed = np.ones(prob.shape, dtype=bool)
        rows, slots = np.nonzero(features >= 0)
        fixed[rows, features[rows, slots]] = False
        return features, np.where(fixed, np.minimum(prob, 1.0 - prob), 0.0).sum(1)

    def outcomes(self, estimator: GmmView) -> Outcomes:
        """Every candidate's enumerated outcomes, their probabilities and posterior entropy bounds."""
        if self._backend(estimator) == "numba":
            return _assembled(*self._compiled_arrays(estimator))
        lw, m, c = padded(estimator.belief)
        table = estimator.table
        n_v = table.n_viewpoints
        prob, pairs = predicted_detection_probability(lw, m, c, table)  # (V, F)
        features, truncation = self.enumerated(prob)
        n = features.shape[1]
        valid = features >= 0
        fixed_detected = prob >= 0.5
        fixed_detected[np.nonzero(valid)[0], features[valid]] = False

        # G_∅: the belief × the fixed detected features (the paper's estimated posterior for them)
        root = estimated_posteriors(lw, m, c, table, fixed_detected, self.cap, pairs)
        root_k = root[0].shape[-1]
        k = max(root_k, self.cap) if features.shape[1] else root_k  # a product keeps ≤ cap components
        root = pad_to(*root, k)
        reuse = not fixed_detected.any()  # then G_∅ is the belief and its pair terms apply in round 1
        n_t = 2**n
        g = [np.repeat(x[:, None], n_t, axis=1) for x in root]  # (V, T, C, k, …)
        computed = np.zeros((n_v, n_t), dtype=bool)
        computed[:, 0] = True
        member, top_bit, sizes = subset_bits(n)
        for r in range(1, n + 1):  # round r: the subsets of r features, each from its parent
            v, t = (x.ravel() for x in np.meshgrid(np.arange(n_v), np.flatnonzero(sizes == r), indexing="ij"))
            f = features[v, top_bit[t]]
            parent = t ^ (1 << top_bit[t])
            ok = (f >= 0) & computed[v, parent]
            v, t, f, parent = v[ok], t[ok], f[ok], parent[ok]
            if v.size == 0:
                continue
            computed[v, t] = True
            x = [s[v, parent] for s in g]
            terms = None
            if r == 1 and reuse:
                terms = (*(np.swapaxes(p[:, v, f], 0, 1) for p in pairs[:3]), pairs[3])
                x = [a[:, :, : lw.shape[-1]] for a in x]  # the belief's own components, as in the pair terms
            x_lw, x_m, x_c = x
            new = pad_to(*times_gaussian_part(x_lw, x_m, x_c, table, v, f, self.cap, terms), k)
            for s, value in zip(g, new, strict=True):
                s[v, t] = value
        w = np.where(computed[..., None, None], np.exp(g[0]), 0.0)  # (V, T, C, k)

        floors = np.where(valid, table.floor[np.maximum(features, 0)], 0.0)
        full = outcome_coefficients(floors, valid, negative=True)
        if self.negative_information:
            mass, cov = outcome_moments(full, w, g[1], g[2], table.periodic)
            entropy = _mixed_entropy(mass, cov)
            total = mass.sum(-1)
        else:
            total = np.einsum("vot,vtcm->vo", full, w)  # the masses P(o | a) of the full posteriors
            entropy = np.full(total.shape, np.nan)
        probability = np.clip(total, 0.0, None)
        probability = probability / probability.sum(1, keepdims=True)
        missing = np.isnan(entropy) & (probability > 0)
        if missing.any():  # the detected-only posteriors (proper mixtures)
            det_mass, det_cov = outcome_moments(
                outcome_coefficients(floors, valid, negative=False), w, g[1], g[2], table.periodic
            )
            entropy = np.where(missing, _mixed_entropy(det_mass, det_cov), entropy)
        return _assembled(prob, features, probability, entropy, truncation)

    def _compiled_arrays(self, estimator: GmmView) -> tuple:
        """`_assembled`'s arguments by the kernel (`kernels.expected.expected_entropy`) on the estimator's padded
        arrays."""
        from avp_cli import kernels
        from avp_cli.filtering.backend import scoring_args
        from avp_cli.kernels import expected

        prob, features, mass, entropy, truncation = expected.expected_entropy(
            *scoring_args(estimator.arrays, estimator.table),
            int(self.cap),
            int(self.max_features),
            float(self.epsilon),
            bool(self.negative_information),
            kernels.constants(),
        )
        n = int((features >= 0).sum(1).max(initial=0))
        mass = mass[:, : 2**n]
        return prob, features[:, :n], mass / mass.sum(1, keepdims=True), entropy[:, : 2**n], truncation


def _assembled(prob, features, probability, entropy, truncation) -> Outcomes:
    """The `Outcomes` from the predicted probabilities (V, F), the enumerated features (V, n), P(o | a) and
    h(o) (V, 2^n) (h only where P > 0) and the truncation bound (V,)."""
    n_t = 2 ** features.shape[1]
    member, _, _ = subset_bits(features.shape[1])
    valid = features >= 0
    fixed_detected = prob >= 0.5
    fixed_detected[np.nonzero(valid)[0], features[valid]] = False
    detected = np.repeat(fixed_detected[:, None], n_t, axis=1)
    vv, oo, jj = np.nonzero(member[None] & valid[:, None, :])
    detected[vv, oo, features[vv, jj]] = True
    return Outcomes(features, detected, probability, np.where(probability > 0, entropy, 0.0), truncation)
