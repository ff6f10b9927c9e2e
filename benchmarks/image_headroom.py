"""How much any planner could save in the image experiment: random, the planner, and an oracle, paired.

    .venv/bin/python benchmarks/image_headroom.py [CONFIG] [--trials N] [--backend numba|numpy]
        [--conditions known|unknown] [--json]

The oracle is not a strategy a robot could run: it knows the trial's truth (class, pose) and its condition
variant (light, blur, noise, occluder). At each step it looks, from every viewpoint but the current one,
at that viewpoint's real grid matches (thinned with a draw of its own stream, so not the draw the trial
will make), updates a copy of the belief with them, and chooses the viewpoint whose copy stops the trial
(most probable class ≥ the stop probability, angular std ≤ the threshold), or has the smallest angular std
among those that do not; the revisit penalty does not apply. With ``--conditions unknown`` it knows the truth
only: it looks under every condition variant of the grid and chooses by the share of them that stop, then
the mean angular std. Its views bound from below what a myopic
planner could reach on the same trials (same truths, conditions and first view: paired). Also printed: the
share of trials that stop after the first view, before any strategy chooses. Not a test: the figures go
in the notes. The trained model and the detection grid must exist (`make experiment-b` builds them).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys

import numpy as np

from avp_cli.models.likelihood import default_path
from avp_cli.planning.methods import Method
from avp_cli.run.trials import run_trial_thresholds
from avp_cli.sensors import kinds as experiment_kinds
from avp_cli.sensors.image.trials import ImageTrialSetup


def _stop_key(
    estimator, viewpoint: int, observations, stop, threshold_rad: float, ang: int, objective: str = "stop"
) -> tuple:
    """(−share of `observations` from `viewpoint` whose update stops the trial, mean angular std after them),
    or with `objective` "entropy" (the mean entropy bound after them,): smaller is better. Each updates a copy of
    the estimator (it shares the sensor; an update replaces the belief, it does not edit it)."""
    stops, stds, entropies = [], [], []
    for seen in observations:
        probe = copy.copy(estimator)
        probe.update(viewpoint, seen)
        p = probe.class_probabilities
        c = int(np.argmax(p))
        stds.append(float(np.sqrt(probe.merged()[1][c, ang, ang])))
        stops.append(p[c] >= stop.class_probability and stds[-1] <= threshold_rad)
        if objective == "entropy":
            entropies.append(probe.entropy())
    if objective == "entropy":
        return (float(np.mean(entropies)),)
    return -float(np.mean(stops)), float(np.mean(stds))


class OracleChooser:
    """Chooses with the trial's truth and conditions (see the module docstring)."""

    stop_aware = False  # `run_trial_thresholds` asks every strategy

    name = "oracle"
    criterion_name = "oracle"

    def __init__(self, look, stop, threshold_rad: float, ang: int):
        self.look, self.stop, self.threshold, self.ang = look, stop, threshold_rad, ang

    def choose(self, estimator, visits, current, rng):
        best, key = None, None
        for v in range(len(visits)):
            if v == current:
                continue
            k = _stop_key(estimator, v, self.look(v), self.stop, self.threshold, self.ang)
            if key is None or k < key:
                best, key = v, k
        return best


class SampledChooser:
    """A planner that could run (it knows only the belief) but uses the true sensor as its model: it draws
    `samples` (class, pose) from the belief and, for each candidate, looks up the grid's real matches of each
    draw under a random condition variant, updates a copy of the belief, and chooses as the oracle does (the
    share of draws that stop, then the mean angular std). It bounds what a belief-based myopic planner with a
    perfect sensor model reaches; ~100× the planner's step time."""

    stop_aware = False  # `run_trial_thresholds` asks every strategy

    name = criterion_name = "sampled"

    def __init__(self, sensor, keep, stop, threshold_rad: float, ang: int, samples: int, rng, objective: str):
        self.sensor, self.keep, self.stop, self.threshold, self.ang = sensor, keep, stop, threshold_rad, ang
        self.samples, self.rng, self.objective = samples, rng, objective

    def choose(self, estimator, visits, current, rng):
        belief, s, r = estimator.belief, self.sensor, self.rng
        counts = r.multinomial(self.samples, belief.class_probabilities)
        draws = [
            (c, x)
            for c, (gm, k) in enumerate(zip(belief.mixtures, counts, strict=True))
            if k
            for x in gm.normalized().sample(int(k), r)
        ]
        variants = r.integers(s.n_variants, size=len(draws))
        best, key = None, None
        for v in range(len(visits)):
            if v == current:
                continue
            seen = [
                s.thinned(s.observe(c, x, s.viewpoints[v], int(g)), r, self.keep)
                for (c, x), g in zip(draws, variants, strict=True)
            ]
            k = _stop_key(estimator, v, seen, self.stop, self.threshold, self.ang, self.objective)
            if key is None or k < key:
                best, key = v, k
        return best


class OracleSetup(ImageTrialSetup):
    """The image setup whose strategy is the oracle of the trial being run (one trial and threshold at a time)."""

    threshold_deg: float = 27.5
    conditions: str = "known"
    samples: int = 0  # draws of the sampled planner (0: not run)
    objective: str = "stop"  # what the sampled planner minimizes

    def observer(self, truth, rng):
        variant = self.sensor.draw_variant(rng)  # the same draw as `ImageTrialSetup.observer`
        sensor, viewpoints, keep = self.sensor, self.sensor.viewpoints, self.config.running.kept_matches
        # a stream of its own, seeded by the truth: the trial's stream stays as in the product's runs
        own = np.random.default_rng(
            [self.config.seed, 7, *np.frombuffer(np.asarray(truth.pose, float).tobytes(), dtype=np.uint32)]
        )

        def observe(viewpoint: int):
            return sensor.thinned(
                sensor.observe(truth.object_index, truth.pose, viewpoints[viewpoint], variant), rng, keep
            )

        considered = [variant] if self.conditions == "known" else range(sensor.n_variants)

        def look(viewpoint: int):
            return [
                sensor.thinned(sensor.observe(truth.object_index, truth.pose, viewpoints[viewpoint], g), own, keep)
                for g in considered
            ]

        self._look, self._own = look, own
        return observe

    def estimator(self, method: Method, rng=None):
        own = method.strategy in ("oracle", "sampled")
        return super().estimator(Method("gmm", "random") if own else method, rng)

    def strategy(self, method: Method):
        if method.strategy not in ("oracle", "sampled"):
            return super().strategy(method)
        ang = int(np.flatnonzero(self.config.periodic)[0])
        stop, threshold = self.config.trials.stop, np.deg2rad(self.threshold_deg)
        if method.strategy == "oracle":
            return OracleChooser(self._look, stop, threshold, ang)
        return SampledChooser(
            self.sensor, self.config.running.kept_matches, stop, threshold, ang, self.samples, self._own, self.objective
        )


def _paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    d = b - a
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
    return float(d.mean()), float(d.mean() - half), float(d.mean() + half)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default="configs/jam_tin.yaml")
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--backend", default="numba", choices=("numba", "numpy"))
    ap.add_argument(
        "--conditions",
        default="known",
        choices=("known", "unknown"),
        help="whether the oracle knows the trial's condition variant (default) or only its truth",
    )
    ap.add_argument(
        "--sampled",
        type=int,
        default=0,
        metavar="S",
        help="also run the sampled planner with S belief draws per candidate (slow; default: not run)",
    )
    ap.add_argument(
        "--objective",
        default="stop",
        choices=("stop", "entropy"),
        help="the sampled planner's score: the share of draws that stop (default), or the mean "
        "entropy bound after them (what the planner's criterion approximates)",
    )
    ap.add_argument("--json", action="store_true")
    opts = ap.parse_args(argv)
    cfg = experiment_kinds.load(opts.config)
    base = experiment_kinds.trial_setup(cfg, default_path(cfg), opts.backend)
    setup = OracleSetup(base.config, base.sensor, base.backend)
    setup.conditions, setup.samples, setup.objective = opts.conditions, opts.sampled, opts.objective
    if opts.backend == "numba":
        from avp_cli import kernels

        kernels.warm_up()
    methods = {
        "random": Method("gmm", "random"),
        "planned": Method("gmm", "planned", cfg.planner.criterion),
        "oracle": Method("gmm", "oracle", "oracle"),
    }
    if opts.sampled:
        methods["sampled"] = Method("gmm", "sampled", "sampled")
    out = {}
    for t in cfg.trials.stop.angular_std_deg:
        setup.threshold_deg = t
        views = {k: [] for k in methods}
        for i in range(opts.trials):
            for k, m in methods.items():
                views[k].append(len(run_trial_thresholds(setup, i, m, [t])[0].sequence))
        v = {k: np.array(x, dtype=float) for k, x in views.items()}
        out[t] = {
            "trials": opts.trials,
            "first_view_stops": float(np.mean(v["random"] == 1)),
            "views": {k: float(x.mean()) for k, x in v.items()},
            **{f"{k}_minus_random": _paired(v["random"], v[k]) for k in methods if k != "random"},
        }
    if opts.json:
        print(json.dumps(out, indent=2))
        return
    for t, r in out.items():
        print(
            f"stop σθ {t:g}°, {r['trials']} paired trials: {100 * r['first_view_stops']:.1f} % stop after the "
            f"first view; mean views " + ", ".join(f"{k} {x:.2f}" for k, x in r["views"].items())
        )
        for k in (m for m in methods if m != "random"):
            d, lo, hi = r[f"{k}_minus_random"]
            print(f"  {k} − random: {d:+.3f} views [{lo:+.3f}, {hi:+.3f}]")


if __name__ == "__main__":
    main(sys.argv[1:])
