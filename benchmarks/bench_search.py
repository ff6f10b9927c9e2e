"""Planning over many candidates: the exhaustive and the coarse-to-fine search against a 10-candidate ring.

    .venv/bin/python benchmarks/bench_search.py [--many configs/octagon_circle.yaml]
        [--few configs/octagon_camera.yaml] [--steps N] [--backend numba|numpy] [--json]

Both configs must share everything but the viewpoints (the shipped pair does: the circle's 72 candidates
are the ring's circle at 5° spacing, with the same camera-frame fit). Steps are recorded from paper-planned
trials of each config (`avp_cli.studies.benchmark.record_steps`); at each recorded step of the many-candidate config
both searches choose on the same belief, in turn (interleaved, so a noisy machine slows both alike), and
the few-candidate config's steps are timed in the same process. Printed: the median planning time (wall
and CPU ms) of each and its ratio to the few-candidate planning, and for the coarse-to-fine search how
often it chose a viewpoint as good as the exhaustive search's (the same or one tied with it), and the median
/ worst score + cost it gave up (nats) when it did not. Not a test: the figures go in the notes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

from avp_cli.config.load import load_config
from avp_cli.models.likelihood import default_path, load_trained
from avp_cli.planning.search import CoarseToFineSearch, ExhaustiveSearch
from avp_cli.run.trials import TrialSetup
from avp_cli.studies.benchmark import PAPER, record_steps


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, 1e3 * (time.perf_counter() - w), 1e3 * (time.process_time() - c)


def _setup(path: str, backend: str) -> TrialSetup:
    cfg = load_config(path)
    return TrialSetup.build(cfg, load_trained(cfg, path, default_path(cfg)), backend=backend)


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description="Exhaustive and coarse-to-fine planning over many candidates.")
    parser.add_argument("--many", default="configs/octagon_circle.yaml")
    parser.add_argument("--few", default="configs/octagon_camera.yaml")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--backend", default="numba", choices=("numba", "numpy"))
    parser.add_argument("--cells", type=int, default=None, help="coarse_to_fine cells (default √(refine·V))")
    parser.add_argument("--refine", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    opts = parser.parse_args(argv)
    many, few = _setup(opts.many, opts.backend), _setup(opts.few, opts.backend)
    if opts.backend == "numba":
        from avp_cli import kernels

        kernels.warm_up()
    n_v = many.config.n_viewpoints
    chooser = many.strategy(PAPER)
    searches = {"exhaustive": ExhaustiveSearch(), "coarse_to_fine": CoarseToFineSearch(n_v, opts.cells, opts.refine)}
    few_chooser = few.strategy(PAPER)
    times = {k: ([], []) for k in (*searches, "few")}
    same, regret = [], []
    with threadpool_limits(1):
        for setup, recorded, key in (
            (many, record_steps(many, opts.steps), None),
            (few, record_steps(few, opts.steps), "few"),
        ):
            est = setup.estimator(PAPER)
            for s in recorded:
                est.belief = s.belief
                est.update(s.viewpoint, s.detected)
                if key == "few":
                    _, w, c = _timed(lambda s=s, est=est: few_chooser.choose(est, s.visits, s.viewpoint, None))
                    times["few"][0].append(w)
                    times["few"][1].append(c)
                    continue
                costs = chooser.costs(s.visits, s.viewpoint)
                totals = {}
                for name, search in searches.items():
                    out, w, c = _timed(
                        lambda search=search, costs=costs, est=est: search.totals(
                            lambda e: chooser.criterion.scores(e, None), est, costs
                        )
                    )
                    totals[name] = out
                    times[name][0].append(w)
                    times[name][1].append(c)
                full, pick = totals["exhaustive"], int(np.argmin(totals["coarse_to_fine"]))
                regret.append(float(full[pick] - full.min()))
                same.append(regret[-1] <= 1e-9 * max(1.0, abs(full.min())))  # as good (ties are common)
    med = {k: (float(np.median(w)), float(np.median(c))) for k, (w, c) in times.items()}
    lost = np.array(regret)[~np.array(same)]
    c2f = searches["coarse_to_fine"]
    result = {
        "many": opts.many,
        "few": opts.few,
        "backend": opts.backend,
        "steps": len(same),
        "candidates": {"many": n_v, "few": few.config.n_viewpoints},
        "scored_coarse_to_fine": int(len(c2f.middles) + sum(sorted(map(len, c2f.rests))[-c2f.refine :])),
        "plan_ms": {k: {"wall": w, "cpu": c, "cpu_ratio_to_few": c / med["few"][1]} for k, (w, c) in med.items()},
        "same_choice": float(np.mean(same)),
        "regret_nats_when_different": {
            "median": float(np.median(lost)) if lost.size else 0.0,
            "max": float(lost.max()) if lost.size else 0.0,
        },
    }
    if opts.json:
        print(json.dumps(result, indent=2))
        return
    print(
        f"planning on {opts.backend}, medians over {len(same)} steps of {opts.many} ({n_v} candidates) and "
        f"{len(times['few'][0])} of {opts.few} ({few.config.n_viewpoints})"
    )
    print(f"  {'':<28}{'wall ms':>10}{'cpu ms':>10}{'cpu × few':>11}")
    for k, (w, c) in med.items():
        label = f"{few.config.n_viewpoints} candidates" if k == "few" else f"{n_v} candidates, {k}"
        print(f"  {label:<28}{w:>10.2f}{c:>10.2f}{c / med['few'][1]:>11.2f}")
    r = result["regret_nats_when_different"]
    print(
        f"coarse_to_fine scores ≤ {result['scored_coarse_to_fine']} of {n_v} candidates; chose as well as the "
        f"exhaustive search at {100 * result['same_choice']:.1f} % of the steps; otherwise gave up "
        f"{r['median']:.3f} nats (median), {r['max']:.3f} (worst) of score + cost"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
