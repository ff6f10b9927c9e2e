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

from avp_cli.belief import Belief  # noqa: E402
from avp_cli.sensors.image.build import build  # noqa: E402
from avp_cli.sensors.image.sensor import ImageSensor  # noqa: E402
from avp_cli.sensors.image.settings import load_image_config  # noqa: E402
from avp_cli.sensors.image.trials import ImageTrialSetup  # noqa: E402


def draw_trial(cfg, sensor, rng):
    obj = int(rng.integers(len(cfg.objects)))
    region = cfg.trials.true_pose_region
    state = np.array([rng.uniform(*region["x"]), rng.uniform(*region["y"]), rng.uniform(0, 2 * np.pi)])
    return obj, state, sensor.draw_variant(rng)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default=str(ROOT / "configs" / "jam_tin.yaml"))
    ap.add_argument("--retrain", action="store_true", help="train even if the likelihood file is up to date")
    ap.add_argument("--figures", metavar="DIR", help="also write Figures 6 and 7 into DIR")
    ap.add_argument("--trials", type=int, default=100, help="random trials of the belief evaluation")
    args = ap.parse_args()
    cfg = load_image_config(args.config)
    model, grid = build(args.config, retrain=args.retrain, out=sys.stdout)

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
    print(f"lookup: {lookup_us:.1f} µs per observation; likelihoods of one view's matches: {lik_ms:.2f} ms; "
          f"matches per view {n.mean():.1f} ({good.mean():.1f} correct, {(n - good).mean():.1f} false)")

    planning(cfg, sensor, args.trials)
    evaluate(cfg, sensor, args.trials)
    if args.figures:
        from avp_cli.sensors.image.figures import figure6, figure7

        out = Path(args.figures)
        print(f"wrote {figure6(cfg, model, out / 'figure6.png')} and {figure7(model, out / 'figure7.png')}")
    return 0


def planning(cfg, sensor, trials: int) -> None:
    """A planned step (the update of a view's matches + the sparse criterion's scores) on the beliefs of random
    trials after one and two views, on both backends in the same run (wall and CPU time, and their ratio)."""
    import copy

    from avp_cli.methods import Method

    setup = ImageTrialSetup(cfg, sensor, backend="numba")
    t0 = time.perf_counter()
    crit = setup.sparse_criterion
    build_s = time.perf_counter() - t0
    reference = copy.copy(crit)
    reference.backend = "numpy"
    method = Method("gmm", "planned", crit.name)
    crit.scores(setup.estimator(method))  # compile or load the kernels before timing
    rows = {b: {"update": [], "scores": [], "cpu": 0.0} for b in ("numba", "numpy")}
    selected = []
    for trial in range(trials):
        rng = np.random.default_rng([cfg.seed, trial])
        obj, state, variant = draw_trial(cfg, sensor, rng)
        views = [int(v) for v in rng.permutation(len(sensor.viewpoints))[:2]]
        observed = [sensor.thinned(sensor.observe(obj, state, sensor.viewpoints[v], variant), rng,
                                   cfg.running.kept_matches) for v in views]
        for backend, criterion in (("numba", crit), ("numpy", reference)):
            setup.backend = backend
            est = setup.estimator(method)
            r = rows[backend]
            for v, obs in zip(views, observed, strict=True):
                c0, t0 = time.process_time(), time.perf_counter()
                est.update(v, obs)
                t1 = time.perf_counter()
                criterion.scores(est)
                r["update"].append(t1 - t0)
                r["scores"].append(time.perf_counter() - t1)
                r["cpu"] += time.process_time() - c0
                if backend == "numba":
                    selected.append(int((crit.outcomes_of(*est.padded()).types >= 0).sum()))
    n_types = crit.tables.shape[-1]
    print(f"planning: {n_types} feature types (target ≥ 3,000), {len(sensor.viewpoints)} candidates; criterion "
          f"tables built in {build_s:.1f} s ({crit.tables.nbytes / 1e6:.0f} MB); "
          f"{np.mean(selected):.0f} (type, candidate) outcomes per step; {len(selected)} steps:")
    for backend, r in rows.items():
        step = np.add(r["update"], r["scores"]) * 1e3
        print(f"  {backend:>5}: planned step (update + scores) median {np.median(step):.1f} ms, p90 "
              f"{np.percentile(step, 90):.1f} ms (target ≤ 20 ms); update {np.median(r['update']) * 1e3:.1f} ms, "
              f"scores {np.median(r['scores']) * 1e3:.1f} ms; {r['cpu'] / len(step) * 1e3:.1f} CPU ms per step")
    print(f"  numpy ÷ numba CPU time per step: {rows['numpy']['cpu'] / rows['numba']['cpu']:.2f}")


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
        rows.setdefault("guess", []).append((np.hypot(*(guess[:2] - state[:2])),
                                             np.rad2deg(abs((guess[2] - state[2] + np.pi) % (2 * np.pi) - np.pi)),
                                             False))
    print(f"belief after k random views, {trials} trials (update of one view: median {np.median(step_ms):.1f} ms):")
    print(f"{'views':>8} {'transl. mean m':>15} {'median m':>9} {'angle median °':>15} {'p90 °':>7} "
          f"{'flipped':>8} {'class ok':>9}")
    for k, r in rows.items():
        a = np.array(r, dtype=float)
        label = "constant" if k == "guess" else str(k)
        cls = "" if k == "guess" else f"{a[:, 2].mean():>9.1%}"
        print(f"{label:>8} {a[:, 0].mean():>15.3f} {np.median(a[:, 0]):>9.3f} {np.median(a[:, 1]):>15.1f} "
              f"{np.percentile(a[:, 1], 90):>7.1f} {np.mean(a[:, 1] > 90):>8.1%} {cls}")


if __name__ == "__main__":
    raise SystemExit(main())
