"""One trial of a steps file: which trial the figures draw, its posteriors parsed and checked, and the
marginals of a Gaussian-mixture posterior that Figure 4 draws (x–y integrated over θ, and θ alone)."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pandas as pd

from avp_cli.errors import UserError
from avp_cli.report.load import GROUP, RANDOM
from avp_cli.report.steps import round_thresholds


@dataclass(frozen=True)
class TrialSteps:
    """The steps of one trial of one method and threshold, with the posteriors parsed."""

    key: dict
    steps: pd.DataFrame
    result: pd.Series
    posteriors: list[list[dict]]
    best: list[str]


def select_trial(results: pd.DataFrame, steps: pd.DataFrame, trial: int | None = None) -> TrialSteps:
    """Pick the trial drawn in Figures 4 and 5: `trial` (default the first trial of the first planned
    method in the steps file), preferring planned methods and the first config and threshold."""
    s = steps.assign(_random=steps["strategy"] == RANDOM).sort_values(
        ["config", "_random", "estimator", "strategy", "planner", "stop_angular_std_deg", "trial", "step"]
    )
    if trial is not None:
        s = s[s["trial"] == trial]
        if s.empty:
            have = sorted(set(steps["trial"]))
            shown = ", ".join(map(str, have[:10])) + (" …" if len(have) > 10 else "")
            raise UserError(f"trial {trial} is not in the steps file; it has trials {shown}")
    first = s.iloc[0]
    key = {c: first[c] for c in GROUP + ["trial"]}
    mask = (s[list(key)] == pd.Series(key)).all(axis=1)
    rows = s[mask].sort_values("step").reset_index(drop=True)
    rmask = (round_thresholds(results)[list(key)] == pd.Series(_rounded(key))).all(axis=1)
    result = results[rmask.to_numpy()].iloc[0]

    posteriors, best = [], []
    for _, row in rows.iterrows():
        where = (
            f"{row['source']}: line {row['source_line']}"
            if "source_line" in row
            else f"steps file, trial {key['trial']} step {row['step']}"
        )
        try:
            probs = json.loads(row["class_probabilities"])
            post = json.loads(row["posterior"])
        except (TypeError, json.JSONDecodeError) as exc:
            raise UserError(f"{where}: class_probabilities or posterior is not JSON ({exc})") from None
        if (
            not isinstance(probs, dict)
            or not probs
            or not all(isinstance(p, int | float) for p in probs.values())
            or not isinstance(post, list)
        ):
            raise UserError(f"{where}: class_probabilities must be an object of numbers and posterior a list")
        name = max(probs, key=lambda k: probs[k])
        entry = next((e for e in post if isinstance(e, dict) and e.get("object") == name), None)
        if entry is None:
            raise UserError(f"{where}: the posterior has no entry for the most probable class {name!r}")
        try:
            w = np.asarray(entry["weights"], dtype=float)
            mu = np.asarray(entry["means"], dtype=float)
            cov = np.asarray(entry["covariances"], dtype=float)
        except (KeyError, ValueError, TypeError) as exc:
            raise UserError(f"{where}: posterior of {name!r} needs weights, means and covariances ({exc})") from None
        k = w.size
        if mu.ndim != 2 or mu.shape[0] != k or mu.shape[1] < 3 or cov.shape != (k, mu.shape[1], mu.shape[1]):
            raise UserError(
                f"{where}: posterior of {name!r} must have K weights, K×D means and K×D×D covariances with "
                f"D ≥ 3 (x, y, theta); got {w.shape}, {mu.shape}, {cov.shape}"
            )
        posteriors.append(post)
        best.append(name)
    return TrialSteps(key=key, steps=rows, result=result, posteriors=posteriors, best=best)


def _rounded(key: dict) -> dict:
    return {**key, "stop_angular_std_deg": round(float(key["stop_angular_std_deg"]), 6)}


def class_mixture(ts: TrialSteps, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    entry = next(e for e in ts.posteriors[i] if e.get("object") == ts.best[i])
    w = np.asarray(entry["weights"], dtype=float)
    return w / w.sum(), np.asarray(entry["means"], dtype=float), np.asarray(entry["covariances"], dtype=float)


def xy_marginal(weights: np.ndarray, means: np.ndarray, covs: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Density of a Gaussian mixture's x–y marginal (dims 0, 1) at `points` (P×2): the posterior
    integrated over the other dimensions, which for a mixture is the mixture of the marginals."""
    mu = means[:, :2]
    S = covs[:, :2, :2]
    diff = points[None, :, :] - mu[:, None, :]  # K×P×2
    L = np.linalg.cholesky(S)  # K×2×2
    z = np.linalg.solve(L[:, None], diff[..., None])[..., 0]  # K×P×2
    maha = np.sum(z**2, axis=-1)
    norm = 2 * np.pi * L[:, 0, 0] * L[:, 1, 1]
    return np.sum(weights[:, None] * np.exp(-0.5 * maha) / norm[:, None], axis=0)


def angular_marginal(
    weights: np.ndarray, means: np.ndarray, covs: np.ndarray, theta: np.ndarray, wraps: int = 6
) -> np.ndarray:
    """Density on the circle of the last dimension (radians): a wrapped-Gaussian mixture."""
    mu = means[:, -1]
    sd = np.sqrt(covs[:, -1, -1])
    shifts = 2 * np.pi * np.arange(-wraps, wraps + 1)
    d = theta[None, :, None] - mu[:, None, None] + shifts[None, None, :]
    dens = np.exp(-0.5 * (d / sd[:, None, None]) ** 2) / (np.sqrt(2 * np.pi) * sd[:, None, None])
    return np.sum(weights[:, None] * dens.sum(axis=-1), axis=0)
