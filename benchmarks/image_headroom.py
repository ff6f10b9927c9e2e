"""How much any planner could save in the image experiment: random, the planner, and an oracle, paired.

    .venv/bin/python benchmarks/image_headroom.py [CONFIG] [--trials N] [--backend numba|numpy] [--json]

The oracle is not a strategy a robot could run: it knows the trial's truth (class, pose) and its condition
variant (light, blur, noise, occluder). At each step it looks, from every viewpoint but the current one,
at that viewpoint's real grid matches (thinned with a draw of its own stream, so not the draw the trial
will make), updates a copy of the belief with them, and chooses the viewpoint whose copy stops the trial
(most probable class ≥ the stop probability, angular std ≤ the threshold), or has the smallest angular std
among those that do not; the revisit penalty does not apply. Its views bound from below what a myopic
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

from avp_cli import experiment_kinds
from avp_cli.likelihood import default_path
from avp_cli.methods import Method
from avp_cli.sensors.image.trials import ImageTrialSetup
from avp_cli.trials import run_trial_thresholds


class OracleChooser:
    """Chooses with the trial's truth and conditions (see the module docstring)."""

    name = "oracle"
    planner = "oracle"

    def __init__(self, look, stop, threshold_rad: float, ang: int):
        self.look, self.stop, self.threshold, self.ang = look, stop, threshold_rad, ang

    def choose(self, estimator, visits, current, rng):
        best, key = None, None
        for v in range(len(visits)):
            if v == current:
                continue
            probe = copy.copy(estimator)  # shares the sensor; an update replaces the belief, not edits it
            probe.update(v, self.look(v))
            p = probe.class_probabilities
            c = int(np.argmax(p))
            std = float(np.sqrt(probe.merged()[1][c, self.ang, self.ang]))
            stops = p[c] >= self.stop.class_probability and std <= self.threshold
            k = (not stops, std)
            if key is None or k < key:
                best, key = v, k
        return best


class OracleSetup(ImageTrialSetup):
    """The image setup whose strategy is the oracle of the trial being run (one trial and threshold at a time)."""

    threshold_deg: float = 27.5

    def observer(self, truth, rng):
        variant = self.sensor.draw_variant(rng)  # the same draw as `ImageTrialSetup.observer`
        sensor, viewpoints, keep = self.sensor, self.sensor.viewpoints, self.config.running.kept_matches
        # a stream of its own, seeded by the truth: the trial's stream stays as in the product's runs
        own = np.random.default_rng([self.config.seed, 7, *np.frombuffer(np.asarray(truth.pose, float).tobytes(),
                                                                         dtype=np.uint32)])

        def observe(viewpoint: int):
            return sensor.thinned(sensor.observe(truth.object_index, truth.pose, viewpoints[viewpoint], variant),
                                  rng, keep)

        def look(viewpoint: int):
            return sensor.thinned(sensor.observe(truth.object_index, truth.pose, viewpoints[viewpoint], variant),
                                  own, keep)

        self._look = look
        return observe

    def estimator(self, method: Method, rng=None):
        return super().estimator(Method("gmm", "random") if method.strategy == "oracle" else method, rng)

    def strategy(self, method: Method):
        if method.strategy != "oracle":
            return super().strategy(method)
        ang = int(np.flatnonzero(self.config.periodic)[0])
        return OracleChooser(self._look, self.config.trials.stop, np.deg2rad(self.threshold_deg), ang)


def _paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    d = b - a
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
    return float(d.mean()), float(d.mean() - half), float(d.mean() + half)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", default="configs/jam_tin.yaml")
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--backend", default="numba", choices=("numba", "numpy"))
    ap.add_argument("--json", action="store_true")
    opts = ap.parse_args(argv)
    cfg = experiment_kinds.load(opts.config)
    base = experiment_kinds.trial_setup(cfg, default_path(cfg), opts.backend)
    setup = OracleSetup(base.config, base.sensor, base.backend)
    if opts.backend == "numba":
        from avp_cli import kernels

        kernels.warm_up()
    methods = {"random": Method("gmm", "random"),
               "planned": Method("gmm", "planned", cfg.planner.criterion),
               "oracle": Method("gmm", "oracle", "oracle")}
    out = {}
    for t in cfg.trials.stop.angular_std_deg:
        setup.threshold_deg = t
        views = {k: [] for k in methods}
        for i in range(opts.trials):
            for k, m in methods.items():
                views[k].append(len(run_trial_thresholds(setup, i, m, [t])[0].sequence))
        v = {k: np.array(x, dtype=float) for k, x in views.items()}
        out[t] = {"trials": opts.trials, "first_view_stops": float(np.mean(v["random"] == 1)),
                  "views": {k: float(x.mean()) for k, x in v.items()},
                  "planned_minus_random": _paired(v["random"], v["planned"]),
                  "oracle_minus_random": _paired(v["random"], v["oracle"])}
    if opts.json:
        print(json.dumps(out, indent=2))
        return
    for t, r in out.items():
        print(f"stop σθ {t:g}°, {r['trials']} paired trials: {100 * r['first_view_stops']:.1f} % stop after the "
              f"first view; mean views random {r['views']['random']:.2f}, planned {r['views']['planned']:.2f}, "
              f"oracle {r['views']['oracle']:.2f}")
        for k in ("planned", "oracle"):
            d, lo, hi = r[f"{k}_minus_random"]
            print(f"  {k} − random: {d:+.3f} views [{lo:+.3f}, {hi:+.3f}]")


if __name__ == "__main__":
    main(sys.argv[1:])
