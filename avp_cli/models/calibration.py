"""How well trained likelihoods match the sensor they model, on held-out states, and when to say so.

`calibrate` measures per likelihood (class c, viewpoint v, feature f) the mean absolute error |P_model −
P_true| with P_true = d or fp from the geometry, and the share of the visible held-out states within
Mahalanobis distance 2 of the nearest component (the paper's Figure 3 reports 97 %). Training measures
both over its sampling distribution and over ``trials.true_pose_region`` (θ uniform) — where the trials
happen: a wide sampling region makes the first figure look good (most of it is invisible on both sides)
without the fit being any better where the object stands. `fidelity_warnings` words the lines that
``avp train-likelihoods`` prints on stderr when the trial-region figure is too coarse.
"""

from __future__ import annotations

import numpy as np

from avp_cli.models.likelihood import LikelihoodTable

WARN_MAE = 0.15  # worst trial-region MAE of P(f | q, a) above which training warns


def calibrate(table: LikelihoodTable, sensor, states: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Held-out calibration at ``states[c]`` (N_c, D) of each class c seen from every viewpoint of the table:
    ``mae`` (C, V, F) mean |P_model − P_true| and ``coverage`` (C, V, F) share of the visible states within
    Mahalanobis 2 of the nearest component (NaN when the feature is never visible or not modelled)."""
    C, V, F, _ = table.log_weights.shape
    mae, cov = np.zeros((C, V, F)), np.full((C, V, F), np.nan)
    for c in range(C):
        vis = sensor.visible(c, states[c])
        truth = np.where(vis, sensor.detection_probability, sensor.false_positive_probability)
        mae[c] = np.abs(table.probabilities(c, states[c]) - truth).mean(axis=0)
        for v in range(V):  # likelihoods: viewpoints × features
            for f in range(F):
                keep = np.isfinite(table.log_weights[c, v, f])
                if keep.any() and vis[:, v, f].any():
                    dist = table.mixture(c, v, f).mahalanobis(states[c][vis[:, v, f]]).min(axis=1)
                    cov[c, v, f] = float((dist <= 2.0).mean())
    return {"mae": mae, "coverage": cov}


def fidelity_warnings(meta: dict, cfg) -> list[str]:
    """One line per fitted object × feature whose worst trial-region MAE (over the viewpoints) exceeds
    `WARN_MAE`, worst first, naming the keys that help; empty when every likelihood is fine."""
    lik = cfg.likelihood
    bad = sorted(
        ((max(e["trial_region"]["mae"]), e) for e in meta["likelihoods"] if e["n_components"]),
        key=lambda item: -item[0],
    )
    if lik.frame == "camera":
        keys = (
            f"likelihood.max_components (now {lik.max_components}), likelihood.samples (now {lik.samples}), "
            f"likelihood.position_std (now {lik.position_std:g} m)"
        )
    else:
        keys = (
            f"likelihood.max_components (now {lik.max_components}), a likelihood.region closer to "
            f"trials.true_pose_region, likelihood.samples (now {lik.samples}), likelihood.covariance_inflation, "
            "or likelihood.frame: camera"
        )
    return [
        f"warning: likelihood {e['object']}/{e['feature']}: mean absolute error {mae:.3f} of P(detected) over "
        f"trials.true_pose_region (worst viewpoint; above {WARN_MAE:g}): the fit is coarse where the trials "
        f"happen; try {keys}"
        for mae, e in bad
        if mae > WARN_MAE
    ]
