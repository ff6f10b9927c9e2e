"""Sampling-based planners, the paper's related work (section II), beside its parametric rule (eq. 13).

`ParticleEntropyPlanner` is the `planned` rule on a particle belief: for each candidate viewpoint a the
predicted detection probability of each feature is Σ_i w_i P(f | q_i, c_i, a), the estimated observation
Ô(a) holds the features with probability ≥ 0.5, the estimated posterior (eq. 5) reweights the particles by
Π_{f ∈ Ô(a)} P(f | q_i, a), and its entropy (the weighted-covariance bound of eq. 12, or a Parzen estimate)
plus `revisit_penalty` × earlier visits is minimized.

`MutualInformationPlanner` is Denzler & Brown's criterion: the expected reduction of the state entropy
over the possible observations of a candidate viewpoint, which is the mutual information

    I(q; O(a)) = H(O(a)) − E_q[H(O(a) | q)],

estimated by Monte Carlo over states q_s drawn from the belief (the particles themselves, or
`GaussianMixture.sample` of a Gaussian-mixture belief). With binary features that are conditionally
independent given q (naive Bayes, eq. 4) the inner terms are exact per sampled state:
H(O | q_s) = Σ_f h_b(p_f(q_s, a)) with h_b the binary entropy, and the observation marginal
P(o | a) = Σ_s w_s Π_f p_f^{o_f} (1 − p_f)^{1−o_f} is enumerated over all 2^F detection vectors (up to
`max_enumerated_features`; beyond, H(O) is estimated from simulated detection vectors). The estimate is
then exactly the mutual information between the sample index and O(a), hence ≥ 0 (clipped at 0 against
round-off, and in the simulated case against noise). Units: nats.

Note: it scores the information in the sensor's full binary vector, non-detections included, while the
trial loop's update only multiplies in the detected features (as in the paper); a viewpoint whose value
lies in likely non-detections is over-credited relative to what the filter will extract.
"""

from __future__ import annotations

import numpy as np

from avp_cli.arrays import logsumexp
from avp_cli.entropy import gaussian_entropy
from avp_cli.estimators.particles import (
    class_entropy_term,
    feature_probabilities,
    parzen_entropy,
    systematic_indices,
    weighted_moments,
)

PARTICLE_CRITERIA = ("merged_upper_bound", "parzen")
_EPS = 1e-12
_SIM_BLOCK = 4_000_000  # elements of one block of simulated-observation likelihoods


def _binary_entropy(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, _EPS, 1.0 - _EPS)
    return -(p * np.log(p) + (1.0 - p) * np.log1p(-p))


def belief_samples(estimator, n: int | None, rng: np.random.Generator):
    """States drawn from the estimator's joint belief over (class, pose) → (classes (S,), states (S, D), log-w (S,)).

    Particle estimators (`particles`, `log_weights` (C, N)): every particle with its joint log-weight when
    n is None or ≥ C·N, else n particles by systematic resampling (offset from `rng`), equal weights.
    Gaussian-mixture estimators (`belief`): n states, class counts multinomial in the class probabilities,
    poses by `GaussianMixture.sample`; n None means 200.
    """
    if hasattr(estimator, "particles"):
        x, lw = estimator.particles, estimator.log_weights
        n_c, n_p = lw.shape
        classes = np.repeat(np.arange(n_c), n_p)
        flat_x, flat_lw = x.reshape(n_c * n_p, -1), lw.reshape(-1)
        if n is None or n >= n_c * n_p:
            return classes, flat_x, flat_lw - logsumexp(flat_lw)
        idx = systematic_indices(flat_lw, n, float(rng.random()))
        return classes[idx], flat_x[idx], np.full(n, -np.log(n))
    belief = estimator.belief
    n = 200 if n is None else n
    counts = rng.multinomial(n, belief.class_probabilities)
    states = [gm.normalized().sample(int(k), rng) for gm, k in zip(belief.mixtures, counts, strict=True) if k]
    classes = np.repeat(np.arange(belief.n_classes), counts)
    return classes, np.concatenate(states), np.full(n, -np.log(n))


def sample_probabilities(table, classes: np.ndarray, states: np.ndarray) -> np.ndarray:
    """(S, V, F) P(f | state_s, class_s, a) for every sampled state, viewpoint and feature."""
    out = np.empty((states.shape[0], table.n_viewpoints, table.floor.size))
    for c in np.unique(classes):  # a loop over classes (few)
        sel = classes == c
        out[sel] = feature_probabilities(table, int(c), states[sel])
    return out


def detection_mutual_information(
    p: np.ndarray,
    log_w: np.ndarray,
    max_enumerated_features: int = 12,
    rng: np.random.Generator | None = None,
    n_simulated: int = 1000,
) -> np.ndarray:
    """I(q; O(a)) in nats for binary naive-Bayes features, per candidate → (V,).

    Args:
        p: (S, V, F) detection probabilities P(f | q_s, a) of the sampled states.
        log_w: (S,) log-weights of the samples (normalized here).
        max_enumerated_features: up to this many features P(o | a) is enumerated over all 2^F vectors
            (exact given the samples); beyond, H(O) is −mean log P(o_m | a) over `n_simulated` detection
            vectors simulated from the samples (needs `rng`).
    """
    p = np.clip(p, _EPS, 1.0 - _EPS)
    w = np.exp(log_w - logsumexp(log_w))  # (S,)
    n_s, n_v, n_f = p.shape
    conditional = np.einsum("s,sv->v", w, _binary_entropy(p).sum(-1))  # E_q H(O | q)
    lp, lq = np.log(p), np.log1p(-p)
    if n_f <= max_enumerated_features:
        o = ((np.arange(2**n_f)[:, None] >> np.arange(n_f)) & 1).astype(float)  # (2^F, F)
        log_po = lp @ o.T + lq @ (1.0 - o).T  # (S, V, 2^F)
        marginal = np.einsum("s,svo->vo", w, np.exp(log_po))
        with np.errstate(divide="ignore", invalid="ignore"):
            h_obs = -np.where(marginal > 0, marginal * np.log(marginal), 0.0).sum(-1)
    else:
        if rng is None:
            raise ValueError(f"{n_f} features: simulated observations need an rng")
        src = rng.choice(n_s, size=n_simulated, p=w)
        obs = (rng.random((n_simulated, n_v, n_f)) < p[src]).astype(float)  # (M, V, F)
        log_w_n = np.log(np.maximum(w, 1e-300))
        h_obs = np.zeros(n_v)
        step = max(1, _SIM_BLOCK // (n_v * n_s))
        for start in range(0, n_simulated, step):  # blocks of observations bound the (V, M, S) temporaries
            ob = obs[start : start + step]
            log_po = np.einsum("mvf,svf->vms", ob, lp) + np.einsum("mvf,svf->vms", 1.0 - ob, lq)
            h_obs -= logsumexp(log_po + log_w_n, axis=-1).sum(-1) / n_simulated
    return np.maximum(h_obs - conditional, 0.0)


class MutualInformationPlanner:
    """argmax_a I(q; O(a)) − `revisit_penalty` × visits (Denzler & Brown), for either estimator.

    Maximizing I is minimizing the expected posterior entropy h(q) − I(a), so the penalty (nats per
    earlier visit) enters as in the paper's rule.

    Args:
        samples: states per Monte Carlo estimate; None: every particle of a particle belief (weighted),
            200 for a Gaussian-mixture belief.
        revisit_penalty: nats subtracted per earlier visit of a viewpoint.
        max_enumerated_features: see `detection_mutual_information`.
    """

    name = "planned"
    planner = "mutual_information"

    def __init__(self, samples: int | None = 200, revisit_penalty: float = 1.0, max_enumerated_features: int = 12):
        if samples is not None and samples < 1:
            raise ValueError(f"samples must be ≥ 1 (or None for every particle), got {samples}")
        self.samples = samples
        self.revisit_penalty = revisit_penalty
        self.max_enumerated_features = max_enumerated_features

    def scores(self, estimator, rng: np.random.Generator) -> np.ndarray:
        """(V,) Monte Carlo mutual information (nats) of every candidate viewpoint."""
        classes, states, log_w = belief_samples(estimator, self.samples, rng)
        p = sample_probabilities(estimator.table, classes, states)
        return detection_mutual_information(p, log_w, self.max_enumerated_features, rng)

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        return int(np.argmax(self.scores(estimator, rng) - self.revisit_penalty * visits))


class ParticleEntropyPlanner:
    """The paper's `planned` rule (eq. 5, 13) on a `ParticleEstimator`.

    Args:
        criterion: "merged_upper_bound" (eq. 12 on each class's weighted covariance: cheap) or "parzen"
            (resubstitution kernel density estimate of −E[log p] on the estimator's KDE points, bandwidth
            from the current belief, shared by all candidates).
        revisit_penalty: nats added per earlier visit of a viewpoint.
    """

    name = "planned"

    def __init__(self, criterion: str = "merged_upper_bound", revisit_penalty: float = 1.0):
        if criterion not in PARTICLE_CRITERIA:
            raise ValueError(f"unknown particle criterion {criterion!r}; known: {', '.join(PARTICLE_CRITERIA)}")
        self.planner = criterion
        self.revisit_penalty = revisit_penalty

    def scores(self, estimator) -> tuple[np.ndarray, np.ndarray]:
        """(entropy (V,) of each candidate's estimated posterior, estimated observations (V, F))."""
        table, x, lw = estimator.table, estimator.particles, estimator.log_weights
        n_c = lw.shape[0]
        prob = np.stack([feature_probabilities(table, c, x[c]) for c in range(n_c)])  # (C, N, V, F)
        detected = np.einsum("cn,cnvf->vf", np.exp(lw), prob) >= 0.5
        loglik = np.einsum("cnvf,vf->vcn", np.log(prob), detected.astype(float))  # (V, C, N)
        post = lw[None] + loglik
        mass = logsumexp(post, axis=-1)  # (V, C)
        class_term, p = class_entropy_term(mass)
        if self.planner == "merged_upper_bound":
            h = gaussian_entropy(weighted_moments(post, x[None], estimator.periodic)[2])  # (V, C)
        else:
            h = np.empty(mass.shape)
            for c in range(n_c):  # a loop over classes (few)
                idx, base = estimator.kde_indices(c)
                bw = estimator.kde_bandwidth(c, idx.size)
                h[:, c] = parzen_entropy(x[c][idx], base[None] + loglik[:, c, idx], bw, estimator.periodic)
        return class_term + (p * h).sum(-1), detected

    def choose(self, estimator, visits: np.ndarray, current: int, rng: np.random.Generator) -> int:
        h, _ = self.scores(estimator)
        return int(np.argmin(h + self.revisit_penalty * visits))
