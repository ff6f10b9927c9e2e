"""Monte Carlo mutual information between the state and a candidate's observation, for either estimator.

Denzler & Brown's criterion (section II): the expected reduction of the state entropy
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

Consistency with the filter. I(q; O(a)) = H(S) − E_o H(π_o) with π_o ∝ w_s P(o | q_s) the Bayesian
posterior of the samples: what a filter that uses every outcome extracts. A filter without negative
information (the paper's, `filter.negative_information: false`) holds π_o ∝ w_s Π_{f: o_f = 1} P(f | q_s)
instead, so with `negative_information=False` the score is the expected entropy reduction of *that*
belief, H(S) − Σ_o P(o | a) H(π_o^det), P(o | a) still the true predictive probability: the missed features
count only through the probabilities of the outcomes, never as evidence. It is not a mutual information
(it can be negative: a detection may spread the filter's belief) and is not clipped.

Backends. On the numba backend (either estimator's `backend`) the detection probabilities of the samples and
the enumeration over the outcomes are compiled (`avp_cli.kernels.information`), and so is the transform of a
Gaussian-mixture belief's samples (`avp_cli.kernels.particles.gmm_sample`: components and normals drawn with
numpy by the same rng calls as `GmmEstimator.sample`), so both backends score alike (≤ 1e-12).
"""

from __future__ import annotations

from typing import cast

import numpy as np

from avp_cli.core.arrays import logsumexp
from avp_cli.models.likelihood import feature_probabilities
from avp_cli.planning.base import Criterion, EstimatorView, GmmView

_EPS = 1e-12
_SIM_BLOCK = 4_000_000  # elements of one block of simulated-observation likelihoods


def _binary_entropy(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, _EPS, 1.0 - _EPS)
    return -(p * np.log(p) + (1.0 - p) * np.log1p(-p))


def sample_probabilities(table, classes: np.ndarray, states: np.ndarray, backend: str = "numpy") -> np.ndarray:
    """(S, V, F) P(f | state_s, class_s, a) for every sampled state, viewpoint and feature; `backend` numba
    runs `avp_cli.kernels.information.sample_probabilities`."""
    if backend == "numba":
        from avp_cli.core.arrays import WRAP_LOG
        from avp_cli.filtering.backend import kernel_table
        from avp_cli.kernels import information

        t = kernel_table(table)
        return information.sample_probabilities(
            np.ascontiguousarray(classes, dtype=np.int64),
            np.ascontiguousarray(states, dtype=float),
            t.log_weights,
            t.means,
            t.covariances,
            t.floor,
            t.pidx,
            WRAP_LOG,
        )
    out = np.empty((states.shape[0], table.n_viewpoints, table.floor.size))
    for c in np.unique(classes):  # a loop over classes (few)
        sel = classes == c
        out[sel] = feature_probabilities(table, int(c), states[sel])
    return out


def gmm_sample(
    estimator: GmmView, n: int | None, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`GmmEstimator.sample` with the points transformed by the compiled `kernels.particles.gmm_sample`: the
    same rng calls (the class counts, then per class the uniforms of `Generator.choice`'s components and the
    normals), so the same samples to rounding."""
    from avp_cli.kernels import particles

    belief = estimator.belief
    n = 200 if n is None else n
    counts = rng.multinomial(n, belief.class_probabilities)
    states = []
    for gm, k in zip(belief.mixtures, counts, strict=True):
        if not k:
            continue
        gm = gm.normalized()
        w = np.exp(gm.log_weights - gm.log_total_weight)
        cdf = (w / w.sum()).cumsum()
        cdf /= cdf[-1]  # as `Generator.choice(K, size=k, p=…)`: searchsorted(cdf, random(k), "right")
        u = rng.random(int(k))
        z = rng.standard_normal((int(k), gm.dim))
        states.append(
            particles.gmm_sample(
                cdf, u, np.ascontiguousarray(gm.means), np.ascontiguousarray(gm.covariances), z, gm.periodic
            )
        )
    classes = np.repeat(np.arange(belief.n_classes), counts)
    return classes, np.concatenate(states), np.full(n, -np.log(n))


def detection_mutual_information(
    p: np.ndarray,
    log_w: np.ndarray,
    max_enumerated_features: int = 12,
    rng: np.random.Generator | None = None,
    n_simulated: int = 1000,
    negative_information: bool = True,
    backend: str = "numpy",
) -> np.ndarray:
    """I(q; O(a)) in nats for binary naive-Bayes features, per candidate → (V,); with
    `negative_information=False` the expected entropy reduction of a detections-only filter (see module).

    Args:
        p: (S, V, F) detection probabilities P(f | q_s, a) of the sampled states.
        log_w: (S,) log-weights of the samples (normalized here).
        max_enumerated_features: up to this many features P(o | a) is enumerated over all 2^F vectors
            (exact given the samples); beyond, H(O) is −mean log P(o_m | a) over `n_simulated` detection
            vectors simulated from the samples (needs `rng`).
        backend: numba runs the enumeration as `avp_cli.kernels.information.enumerated_information` (the
            simulated observations stay on numpy: the same rng calls on both backends).
    """
    p = np.clip(p, _EPS, 1.0 - _EPS)
    w = np.exp(log_w - logsumexp(log_w))  # (S,)
    n_s, n_v, n_f = p.shape
    if backend == "numba" and n_f <= max_enumerated_features:
        from avp_cli.kernels import information

        p = np.ascontiguousarray(p)
        return information.enumerated_information(p, np.log(p), np.log1p(-p), w, bool(negative_information))
    if not negative_information:
        return _detections_only_gain(p, w, max_enumerated_features, rng, n_simulated)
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


def _sample_entropy(log_post: np.ndarray) -> np.ndarray:
    """Entropy (nats) of the normalized weights exp(log_post) over the samples axis 0 → the other axes."""
    log_post = log_post - logsumexp(log_post, axis=0)
    return -(np.exp(log_post) * log_post).sum(0)


def _detections_only_gain(p, w, max_enumerated_features, rng, n_simulated) -> np.ndarray:
    """H(S) − E_o H(π_o^det), π_o^det ∝ w_s Π_{f: o_f=1} p_sf, o drawn from the true predictive (see module)."""
    n_s, n_v, n_f = p.shape
    log_w = np.log(np.maximum(w, 1e-300))
    prior_h = float(_sample_entropy(log_w[:, None])[0])
    lp, lq = np.log(p), np.log1p(-p)
    if n_f <= max_enumerated_features:
        o = ((np.arange(2**n_f)[:, None] >> np.arange(n_f)) & 1).astype(float)  # (2^F, F)
        log_det = lp @ o.T  # (S, V, 2^F): the detected features only
        marginal = np.einsum("s,svo->vo", w, np.exp(log_det + lq @ (1.0 - o).T))
        return prior_h - (marginal * _sample_entropy(log_w[:, None, None] + log_det)).sum(-1)
    if rng is None:
        raise ValueError(f"{n_f} features: simulated observations need an rng")
    src = rng.choice(n_s, size=n_simulated, p=w)
    obs = (rng.random((n_simulated, n_v, n_f)) < p[src]).astype(float)  # (M, V, F)
    h = np.zeros(n_v)
    step = max(1, _SIM_BLOCK // (n_v * n_s))
    for start in range(0, n_simulated, step):  # blocks of observations bound the (S, M, V) temporaries
        log_det = np.einsum("mvf,svf->smv", obs[start : start + step], lp)
        h += _sample_entropy(log_w[:, None, None] + log_det).sum(0)
    return prior_h - h / n_simulated


class MutualInformationCriterion(Criterion):
    """Score −I(q; O(a)) (nats) of every candidate: maximizing I is minimizing the expected posterior entropy
    h(q) − I(a), so the greedy chooser's revisit penalty enters as in the paper's rule (eq. 13).

    Args:
        samples: states per Monte Carlo estimate (`Estimator.sample`); None: every particle of a particle
            belief (weighted), 200 for a Gaussian-mixture belief.
        max_enumerated_features: see `detection_mutual_information`.
        negative_information: whether the filter multiplies in non-detections (else the detections-only
            expected entropy reduction, see the module docstring).
    """

    name = "mutual_information"

    def __init__(self, samples: int | None = 200, max_enumerated_features: int = 12, negative_information: bool = True):
        if samples is not None and samples < 1:
            raise ValueError(f"samples must be ≥ 1 (or None for every particle), got {samples}")
        self.samples = samples
        self.max_enumerated_features = max_enumerated_features
        self.negative_information = negative_information

    def information(self, estimator: EstimatorView, rng: np.random.Generator) -> np.ndarray:
        """(V,) Monte Carlo mutual information (nats) of every candidate viewpoint (or the detections-only
        expected entropy reduction)."""
        backend = getattr(estimator, "backend", "numpy")
        if backend == "numba" and estimator.kind == "gmm":
            classes, states, log_w = gmm_sample(cast(GmmView, estimator), self.samples, rng)
        else:
            classes, states, log_w = estimator.sample(self.samples, rng)
        p = sample_probabilities(estimator.table, classes, states, backend)
        return detection_mutual_information(
            p, log_w, self.max_enumerated_features, rng, negative_information=self.negative_information, backend=backend
        )

    def scores(self, estimator: EstimatorView, rng: np.random.Generator) -> np.ndarray:
        return -self.information(estimator, rng)
