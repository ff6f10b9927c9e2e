"""Random likelihood tables and beliefs on (x, y, θ) for the planners' reference tests."""

from __future__ import annotations

import numpy as np

from avp_cli.core.mixture import GaussianMixture
from avp_cli.models.likelihood import LikelihoodTable

PERIODIC = np.array([False, False, True])


def random_table(rng, n_v=3, n_f=2, n_l=2, n_c=1, peak=0.4) -> LikelihoodTable:
    """Scaled mixtures whose components peak at `peak` / L, so that P(f|q) ≤ floor + peak stays a probability."""
    shape = (n_c, n_v, n_f, n_l)
    means = np.concatenate([rng.uniform(-1, 1, (*shape, 2)), rng.uniform(0, 2 * np.pi, (*shape, 1))], axis=-1)
    stds = rng.uniform(0.4, 1.2, (*shape, 3))
    covs = np.einsum("...i,ij->...ij", stds**2, np.eye(3))
    peak = peak / n_l
    # weight = peak height × normalizing constant of the component
    lw = np.log(peak) + 0.5 * (3 * np.log(2 * np.pi) + np.log(stds**2).sum(-1))
    return LikelihoodTable(
        objects=tuple(f"o{i}" for i in range(n_c)),
        features=tuple(f"f{i}" for i in range(n_f)),
        floor=np.full(n_f, 0.05),
        log_weights=lw,
        means=means,
        covariances=covs,
        periodic=PERIODIC,
        metadata={},
    )


def belief_mixture(rng, k=3) -> GaussianMixture:
    means = np.column_stack([rng.uniform(-0.5, 0.5, (k, 2)), rng.uniform(0, 2 * np.pi, k)])
    covs = np.array([np.diag(rng.uniform(0.1, 0.5, 3)) for _ in range(k)])
    return GaussianMixture(rng.uniform(0.2, 1, k), means, covs, PERIODIC)


def after_views(trained, trial: int = 3, views: int = 2, step: int = 3):
    """(setup on numba, truth, GMM filter) of trial `trial` of a trained config (`conftest.Trained`) after `views`
    observations of its own stream, from its first viewpoint on in strides of `step`: a belief where some
    candidates can stop a trial at 0.5 / 30° and others cannot (the oracle's and the stop criterion's tests)."""
    from avp_cli.config.schema import Config
    from avp_cli.planning.methods import Method
    from avp_cli.run.trials import TrialSetup

    cfg = Config.model_validate(trained.data)
    setup = TrialSetup.build(cfg, trained.table, backend="numba")
    rng = np.random.default_rng([cfg.seed, trial])
    truth = setup.draw_truth(rng)
    est = setup.estimator(Method("gmm", "random"), rng)
    observe = setup.observer(truth, rng)
    v = truth.start_viewpoint
    for _ in range(views):
        est.update(v, observe(v))
        v = (v + step) % cfg.n_viewpoints
    return setup, truth, est
