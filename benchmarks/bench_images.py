"""Benchmark of the image experiment: training, the detection grid, lookups, and what one belief learns.

    python benchmarks/bench_images.py [CONFIG] [--retrain] [--figures DIR] [--trials N]

Prints: database + likelihood time and counts (keypoints, suppressed share, physical features, types),
the detection grid's build time (built once, then cached under data/detections/), the lookup time per
observation and the likelihood construction time per view, matches per view (correct / false), the time of
a planned step (update + the sparse criterion's scores) on both backends on the beliefs of N random trials,
and for N random trials the translational and angular error of the Gaussian-mixture belief after k random
ring views (all of each view's matches multiplied in, reduced after each) beside the constant guess.
Writes data/likelihoods/NAME.npz (the training's default output) and the grid cache.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avp_cli.filtering.belief import Belief  # noqa: E402
from avp_cli.run.engines import map_tasks  # noqa: E402
from avp_cli.sensors.image.bench import draw_trial, format_planning, planning_steps  # noqa: E402
from avp_cli.sensors.image.build import build  # noqa: E402
from avp_cli.sensors.image.sensor import ImageSensor  # noqa: E402
from avp_cli.sensors.image.settings import load_image_config  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "configs" / "jam_tin.yaml"))
    ap.add_argument("--retrain", action="store_true", help="train even if the likelihood file is up to date")
    ap.add_argument("--figures", metavar="DIR", help="also write Figures 6 and 7 into DIR")
    ap.add_argument("--trials", type=int, default=100, help="random trials of the belief evaluation")
    args = ap.parse_args()
    cfg = load_image_config(args.config)
    model, grid = build(args.config, retrain=args.retrain, out=sys.stdout, map_tasks=map_tasks)

    sensor = ImageSensor(cfg, model, grid)
    rng = np.random.default_rng([cfg.seed, 99])
    draws = [draw_trial(cfg, sensor, rng) for _ in range(2000)]
    vps = sensor.viewpoints
    t0 = time.perf_counter()
    obs = [sensor.observe(o, s, vps[k % len(vps)], g) for k, (o, s, g) in enumerate(draws)]
    lookup_us = (time.perf_counter() - t0) / len(draws) * 1e6
    t0 = time.perf_counter()
    for k, ob in enumerate(obs[:300]):
        sensor.likelihoods(ob, vps[k % len(vps)])
    lik_ms = (time.perf_counter() - t0) / 300 * 1e3
    n = np.array([len(o) for o in obs])
    good = np.array([o.correct.sum() for o in obs])
    print(
        f"lookup: {lookup_us:.1f} µs per observation; likelihoods of one view's matches: {lik_ms:.2f} ms; "
        f"matches per view {n.mean():.1f} ({good.mean():.1f} correct, {(n - good).mean():.1f} false)"
    )

    print(format_planning(planning_steps(cfg, sensor, args.trials)))
    evaluate(cfg, sensor, args.trials)
    if args.figures:
        from avp_cli.sensors.image.figures import figure6, figure7

        out = Path(args.figures)
        print(f"wrote {figure6(cfg, model, out / 'figure6.png')} and {figure7(model, out / 'figure7.png')}")
    return 0


def evaluate(cfg, sensor, trials: int) -> None:
    """Errors of the belief after k random distinct ring views, beside the constant guess (prior mean)."""
    f = cfg.filter
    prior = cfg.prior_mixture()
    guess = cfg._in_radians(cfg.prior.mean)
    rows = {k: [] for k in (1, 3, 5)}
    n_views = max(rows)
    step_ms = []
    for trial in range(trials):
        rng = np.random.default_rng([cfg.seed, trial])
        obj, state, variant = draw_trial(cfg, sensor, rng)
        order = rng.permutation(len(sensor.viewpoints))
        belief = Belief.uniform(prior, cfg.object_names)
        for k in range(1, n_views + 1):
            pose = sensor.viewpoints[order[k - 1]]
            t0 = time.perf_counter()
            obs = sensor.thinned(sensor.observe(obj, state, pose, variant), rng, cfg.running.kept_matches)
            for row in sensor.likelihoods(obs, pose):
                belief, _ = belief.update(row)
                belief = belief.reduced(f.max_components, f.prune_below, f.merge_distance)
            step_ms.append((time.perf_counter() - t0) * 1e3)
            if k in rows:
                c, est = belief.pose_estimate()
                ang = abs((est[2] - state[2] + np.pi) % (2 * np.pi) - np.pi)
                rows[k].append((np.hypot(*(est[:2] - state[:2])), np.rad2deg(ang), c == obj))
        rows.setdefault("guess", []).append(
            (
                np.hypot(*(guess[:2] - state[:2])),
                np.rad2deg(abs((guess[2] - state[2] + np.pi) % (2 * np.pi) - np.pi)),
                False,
            )
        )
    print(f"belief after k random views, {trials} trials (update of one view: median {np.median(step_ms):.1f} ms):")
    print(
        f"{'views':>8} {'transl. mean m':>15} {'median m':>9} {'angle median °':>15} {'p90 °':>7} "
        f"{'flipped':>8} {'class ok':>9}"
    )
    for k, r in rows.items():
        a = np.array(r, dtype=float)
        label = "constant" if k == "guess" else str(k)
        cls = "" if k == "guess" else f"{a[:, 2].mean():>9.1%}"
        print(
            f"{label:>8} {a[:, 0].mean():>15.3f} {np.median(a[:, 0]):>9.3f} {np.median(a[:, 1]):>15.1f} "
            f"{np.percentile(a[:, 1], 90):>7.1f} {np.mean(a[:, 1] > 90):>8.1%} {cls}"
        )


if __name__ == "__main__":
    raise SystemExit(main())
