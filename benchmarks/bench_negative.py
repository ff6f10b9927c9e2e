"""numpy against numba for the non-detection update and the mutual-information scores, and whole zoo steps.

    .venv/bin/python benchmarks/bench_negative.py [CONFIG] [--steps N] [--trials N]

Default CONFIG configs/zoo/square.yaml (trained first: `avp train-likelihoods CONFIG`). One process, one run:

1. Kernels: on the same recorded steps (paper-planned trials, replayed as `avp bench` does), each step runs the
   non-detection update of its missed features (`backend.gmm_non_detection`) and the mutual-information
   scores of the GMM estimator (`MutualInformationCriterion.scores`, 200 samples, the same rng seed) on both
   backends in turn, so that a noisy machine slows both alike. Medians of wall and CPU (process) time, ms.
2. Zoo steps: `--trials` trials (default 30) of random, the paper's planner and mutual information, with and
   without negative information, on the numba backend "before" (the non-detection update and the MI sums on
   numpy, as they ran without these kernels) and "after", trial by trial in turn: the median step time
   (update + planning, as the zoo's step ms) and the views, which must be the same (same choices).
Not a test: the figures go in the notes. On a loaded machine run it with OPENBLAS_NUM_THREADS=1: numpy's
BLAS threads otherwise oversubscribe the cores, slow numpy 2–3× and their spinning counts as CPU time of
whatever runs next (the header prints the setting).
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager

import numpy as np

from avp_cli import kernels
from avp_cli.config.load import load_config
from avp_cli.filtering import backend as B
from avp_cli.filtering.backend import gmm_non_detection
from avp_cli.filtering.estimators import gmm as gmm_module
from avp_cli.models.likelihood import default_path, load_trained
from avp_cli.planning import mutual_information as MI
from avp_cli.planning.methods import Method
from avp_cli.run.trials import TrialSetup, run_trial_thresholds
from avp_cli.studies.benchmark import record_steps
from avp_cli.studies.zoo import variant_config


def _timed(fn, *args) -> tuple[float, float]:
    """(wall ms, CPU ms) of fn(*args)."""
    w, c = time.perf_counter(), time.process_time()
    fn(*args)
    return 1e3 * (time.perf_counter() - w), 1e3 * (time.process_time() - c)


@contextmanager
def before():
    """The numba backend as it ran without these kernels: non-detection update and MI sums on numpy."""
    update, probs, info = gmm_module.gmm_non_detection, MI.sample_probabilities, MI.detection_mutual_information
    gmm_module.gmm_non_detection = lambda *a: update(*a[:-1], "numpy")
    MI.sample_probabilities = lambda *a: probs(*a[:3], "numpy")
    MI.detection_mutual_information = lambda *a, backend="numpy", **k: info(*a, **k)
    try:
        yield
    finally:
        gmm_module.gmm_non_detection, MI.sample_probabilities, MI.detection_mutual_information = update, probs, info


def kernel_rows(cfg, table, n_steps: int) -> None:
    steps = record_steps(TrialSetup.build(cfg, table), n_steps)
    f = cfg.filter
    reduction = (f.max_components, f.prune_below, f.merge_distance)
    times: dict[str, list[tuple[float, float]]] = {}
    for neg in (False, True):
        setup = TrialSetup.build(variant_config(cfg, "neg" if neg else "base", 0.0), table, backend="numba")
        estimator = setup.estimator(Method("gmm", "planned", "mutual_information"))
        criterion = setup.strategy(Method("gmm", "planned", "mutual_information")).criterion
        for k, s in enumerate(steps):
            state = B.BeliefArrays.from_belief(s.belief)
            for backend in B.BACKENDS:
                if not neg:
                    times.setdefault(f"non-detection update [{backend}]", []).append(
                        _timed(gmm_non_detection, state, table, s.viewpoint, s.detected, reduction, backend)
                    )
                estimator.backend = backend
                estimator.arrays = state
                times.setdefault(f"MI scores{' (neg)' if neg else ''} [{backend}]", []).append(
                    _timed(criterion.scores, estimator, np.random.default_rng(k))
                )
    print(
        f"{len(steps)} recorded steps of {cfg.name}; missed features per step: "
        f"{np.mean([(~s.detected).sum() for s in steps]):.2f}; load average {os.getloadavg()[0]:.1f}; "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}"
    )
    print(f"{'':28} {'wall ms':>8} {'cpu ms':>8} {'numpy/numba (cpu)':>18}")
    for name, rows in times.items():
        wall, cpu = np.median(np.array(rows), axis=0)
        ratio = ""
        if name.endswith("[numba]"):
            ratio = f"{np.median(np.array(times[name.replace('numba', 'numpy')]), axis=0)[1] / cpu:18.1f}"
        print(f"{name:28} {wall:8.3f} {cpu:8.3f} {ratio}")


def zoo_rows(cfg, table, n_trials: int) -> None:
    thresholds = list(cfg.trials.stop.angular_std_deg)
    methods = [Method("gmm", "random"), Method("gmm", "planned"), Method("gmm", "planned", "mutual_information")]
    print(
        f"\n{n_trials} trials of {cfg.name} per row, numba backend, thresholds {thresholds}; "
        f"median step ms (update + planning); load average {os.getloadavg()[0]:.1f}"
    )
    print(f"{'':34} {'before':>8} {'after':>8} {'ratio':>6}  same views")
    for variant in ("base", "neg"):
        setup = TrialSetup.build(variant_config(cfg, variant, 0.0), table, backend="numba")
        for method in methods:
            steps: dict[str, list[float]] = {"before": [], "after": []}
            views: dict[str, list] = {"before": [], "after": []}
            for t in range(n_trials):
                for when in ("before", "after"):
                    if when == "before":
                        with before():
                            out = run_trial_thresholds(setup, t, method, thresholds)
                    else:
                        out = run_trial_thresholds(setup, t, method, thresholds)
                    steps[when] += [float(x) for o in out[-1:] for x in o.step_seconds]
                    views[when].append([o.sequence for o in out])
            b, a = (1e3 * float(np.median(steps[w])) for w in ("before", "after"))
            name = f"{method.strategy} {method.criterion or ''}".strip() + (" + negative" if variant == "neg" else "")
            print(f"{name:34} {b:8.2f} {a:8.2f} {b / a:6.1f}  {views['before'] == views['after']}")


def main(argv: list[str]) -> None:
    args = [a for i, a in enumerate(argv) if not a.startswith("--") and (i == 0 or not argv[i - 1].startswith("--"))]
    path = args[0] if args else "configs/zoo/square.yaml"
    n_steps = int(argv[argv.index("--steps") + 1]) if "--steps" in argv else 60
    n_trials = int(argv[argv.index("--trials") + 1]) if "--trials" in argv else 30
    cfg = load_config(path)
    table = load_trained(cfg, path, default_path(cfg))
    kernels.warm_up()
    kernel_rows(cfg, table, n_steps)
    zoo_rows(cfg, table, n_trials)


if __name__ == "__main__":
    main(sys.argv[1:])
