"""Where the translational error of the estimate comes from: Bayes' rule on a grid beside the filter.

For N trials of a config (the same truths, starting viewpoints and detector draws as `avp run-trials`, the
viewpoints drawn at random, a fixed number of views), the posterior over (class, x, y, θ) is computed on a
0.1 m × 0.1 m × 5° grid over `likelihood.region` with

* the *true* detection probabilities of the synthetic sensor (detections and misses, or detections only as
  the paper's filter uses them), or the *fitted* likelihood table (detections only, or with misses),
* under the config's prior (`prior`) or under the trial distribution (uniform in
  `trials.true_pose_region`, θ uniform),

and its mean and maximum are scored against the truth, beside the Gaussian-mixture filter's mode and merged
mean on the same observations and the constant guess (the prior mean). See docs/estimate.md.

    .venv/bin/python scripts/estimate_diagnosis.py configs/octagon.yaml --trials 100 --views 8
    .venv/bin/python scripts/estimate_diagnosis.py configs/octagon.yaml --truth prior   # truths from the prior

Needs the trained likelihoods (`avp train-likelihoods CONFIG`). Memory: grid points × viewpoints × features
× classes floats (≈ 0.4 GB for the octagon).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from avp_cli.config.load import load_config
from avp_cli.models.likelihood import LikelihoodTable, default_path, feature_probabilities
from avp_cli.planning.methods import Method
from avp_cli.run.trials import TrialSetup, draw_truth
from avp_cli.sensors.synthetic.sensor import SyntheticSensor


def grid(region: dict, step: float = 0.1, angle_step_deg: float = 5.0) -> np.ndarray:
    """(N, 3) grid states over the x-y region and the whole circle."""
    xs = np.arange(region["x"][0], region["x"][1] + 1e-9, step)
    ys = np.arange(region["y"][0], region["y"][1] + 1e-9, step)
    ts = np.deg2rad(np.arange(0.0, 360.0, angle_step_deg))
    mesh = np.meshgrid(xs, ys, ts, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])


def point_estimates(log_post: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, maximum) (3,) of the most probable class of a grid log-posterior (C, N); θ mean circular."""
    w = np.exp(log_post - log_post.max())
    c = int(np.argmax(w.sum(axis=1)))
    wc = w[c] / w[c].sum()
    mean = np.r_[wc @ g[:, :2], np.angle(wc @ np.exp(1j * g[:, 2])) % (2 * np.pi)]
    return mean, g[int(np.argmax(wc))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("config")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument(
        "--truth",
        choices=["region", "prior"],
        default="region",
        help="truths uniform in trials.true_pose_region (as the trials) or from the prior's x-y",
    )
    args = ap.parse_args()
    cfg = load_config(args.config)
    table = LikelihoodTable.load(default_path(cfg))
    sensor = SyntheticSensor.from_config(cfg)
    g = grid(cfg.likelihood.region)
    n_c = len(cfg.objects)
    p_true = [sensor.detection_probability_of(c, g) for c in range(n_c)]  # (N, V, F) each
    p_fit = [feature_probabilities(table, c, g) for c in range(n_c)]
    region = cfg.trials.true_pose_region
    inside = (
        (g[:, 0] >= region["x"][0])
        & (g[:, 0] <= region["x"][1])
        & (g[:, 1] >= region["y"][0])
        & (g[:, 1] <= region["y"][1])
    )
    priors = {"config prior": cfg.prior_mixture().logpdf(g), "trial region": np.where(inside, 0.0, -np.inf)}
    likelihoods = {
        "true, detections and misses": (p_true, True),
        "true, detections only": (p_true, False),
        "fitted, detections only": (p_fit, False),
        "fitted, detections and misses": (p_fit, True),
    }
    setup = TrialSetup.build(cfg, table, "numpy")
    errors: dict[str, list[tuple[float, float]]] = {}

    def score(name: str, est: np.ndarray, truth: np.ndarray) -> None:
        d_ang = abs((est[2] - truth[2] + np.pi) % (2 * np.pi) - np.pi)
        errors.setdefault(name, []).append((float(np.hypot(*(est[:2] - truth[:2]))), float(np.rad2deg(d_ang))))

    guess = np.where(
        cfg.periodic, np.deg2rad([cfg.prior.mean[n] for n in cfg.dim_names]), [cfg.prior.mean[n] for n in cfg.dim_names]
    )
    for trial in range(args.trials):
        rng = np.random.default_rng([cfg.seed, trial])
        truth = draw_truth(cfg, rng)
        if args.truth == "prior":
            std = np.array([cfg.prior.std["x"], cfg.prior.std["y"]])
            xy = np.clip(guess[:2] + std * rng.standard_normal(2), g[:, :2].min(0), g[:, :2].max(0))
            truth = dataclasses.replace(truth, pose=np.r_[xy, truth.pose[2]])
        filters = {p: setup.estimator(Method("gmm", "random")) for p in ("mode", "mean")}
        for est in filters.values():
            est.point = "mode" if est is filters["mode"] else "mean"
        log_lik = {k: np.zeros((n_c, len(g))) for k in likelihoods}
        viewpoint = truth.start_viewpoint
        for step in range(args.views):
            if step:
                viewpoint = int(rng.integers(cfg.n_viewpoints))
            detected = sensor.observe(truth.object_index, truth.pose, viewpoint, rng)
            for k, (p, misses) in likelihoods.items():
                for c in range(n_c):
                    pv = p[c][:, viewpoint, :]
                    terms = np.where(detected, pv, 1.0 - pv) if misses else pv[:, detected]
                    log_lik[k][c] += np.log(np.clip(terms, 1e-300, None)).sum(axis=1)
            for est in filters.values():
                est.update(viewpoint, detected)
        score("constant guess (prior mean)", guess, truth.pose)
        for p, est in filters.items():
            score(f"filter: {p}", est.pose_estimate()[1], truth.pose)
        for k in likelihoods:
            for pn, lp in priors.items():
                mean, top = point_estimates(log_lik[k] + lp, g)
                score(f"grid: {k}; {pn}; mean", mean, truth.pose)
                score(f"grid: {k}; {pn}; maximum", top, truth.pose)
    print(
        f"{cfg.name}: {args.trials} trials × {args.views} random views, truths from the "
        f"{'trial region' if args.truth == 'region' else 'prior'}; mean translational (m) and angular (°) error"
    )
    for name, e in errors.items():
        e = np.array(e)
        print(f"  {name:70s} {e[:, 0].mean():6.3f}  {e[:, 1].mean():7.2f}")


if __name__ == "__main__":
    main()
