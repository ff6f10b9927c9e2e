"""Per-phase timing of the perception–action step on realistic states.

Steps are taken from real planned trials; each recorded step is then re-run phase by phase — the
Bayesian update of the detected features with its reduction (eq. 1–8), the estimate the stop rule reads
(eq. 9), and the planning over every viewpoint (eq. 5, 12, 13) — on one backend (`avp_cli.filtering.backend`), and
the medians are reported. Wall times of one process.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from avp_cli.filtering.backend import BeliefArrays
from avp_cli.filtering.belief import Belief
from avp_cli.planning.choosers import RandomChooser
from avp_cli.planning.methods import Method
from avp_cli.run.trials import TrialSetup, run_trial

PAPER = Method("gmm", "planned", "merged_upper_bound")


@dataclass(frozen=True)
class RecordedStep:
    belief: Belief  # before the update
    viewpoint: int
    detected: np.ndarray  # (F,) bool
    visits: np.ndarray  # (V,) visits including this step


def recorded_histories(setup: TrialSetup, n_steps: int, threshold_deg: float | None = None):
    """Observation histories [(trial, [(viewpoint, detected (F,) bool), …]), …] of GMM + paper trials 0, 1, …
    (stopping at `threshold_deg`, default the first configured threshold) totalling ≥ n_steps steps."""
    cfg = setup.config
    threshold_deg = cfg.trials.stop.angular_std_deg[0] if threshold_deg is None else threshold_deg
    out, total, trial = [], 0, 0
    while total < n_steps:
        steps = run_trial(setup, trial, PAPER, threshold_deg, record_steps=True).steps
        history = [(s.viewpoint, s.detected) for s in steps]
        out.append((trial, history))
        total += len(history)
        trial += 1
    return out


def record_steps(setup: TrialSetup, n_steps: int) -> list[RecordedStep]:
    """The first `n_steps` steps of `recorded_histories`, each with the belief before its update."""
    out: list[RecordedStep] = []
    for _, history in recorded_histories(setup, n_steps):
        est = setup.estimator(PAPER)
        visits = np.zeros(setup.config.n_viewpoints)
        for viewpoint, detected in history:
            visits[viewpoint] += 1
            out.append(RecordedStep(est.belief, viewpoint, detected, visits.copy()))
            est.update(viewpoint, detected)
    return out[:n_steps]


def _median_ms(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _reduce_ms(setup: TrialSetup, s: RecordedStep, repeat: int) -> float:
    """The numpy reduction's share of one step's update: each product's `Belief.reduced`, timed alone."""
    est = setup.estimator(PAPER)
    products, belief = [], s.belief
    for f in np.flatnonzero(s.detected):
        belief, _ = belief.update(est.likelihoods(s.viewpoint, int(f)))
        products.append(belief)
        belief = belief.reduced(*est.reduction)
    return _median_ms(lambda: [p.reduced(*est.reduction) for p in products], repeat)


def bench_steps(setup: TrialSetup, n_steps: int = 300, repeat: int = 3) -> dict:
    """Median ms per phase over `n_steps` recorded steps, on `setup.backend`.

    Phases as the trial loop runs them (`avp_cli.run.trials`): update (the products of the detected features with
    the reduction after each, eq. 1–8), estimate (class probabilities and merged moments, eq. 9, for the stop
    rule), plan (the paper's criterion over every viewpoint, eq. 5, 12, 13, and the greedy choice). A planned
    step is update + estimate + plan, a random step update + estimate + a uniform choice. On numpy the
    reduction's share of the update is also timed alone (`reduce_ms`); the numba kernel does both in one call.
    """
    steps = record_steps(setup, n_steps)
    est = setup.estimator(PAPER)
    planner, randomly = setup.strategy(PAPER), RandomChooser(setup.config.n_viewpoints)
    rng = np.random.default_rng(0)
    numba = setup.backend == "numba"
    phases: dict[str, list[float]] = {k: [] for k in ("update", "reduce", "estimate", "plan", "choose", "components")}
    for s in steps:
        before = BeliefArrays.from_belief(s.belief) if numba else s.belief

        def update(s=s, before=before):
            if numba:
                est.arrays = before
            else:
                est.belief = before
            est.update(s.viewpoint, s.detected)

        phases["update"].append(_median_ms(update, repeat))
        update()  # leave the updated belief for the later phases
        phases["reduce"].append(float("nan") if numba else _reduce_ms(setup, s, repeat))
        phases["estimate"].append(_median_ms(lambda: (est.class_probabilities, est.merged()), repeat))
        phases["plan"].append(_median_ms(lambda s=s: planner.choose(est, s.visits, s.viewpoint, None), repeat))
        phases["choose"].append(_median_ms(lambda s=s: randomly.choose(est, s.visits, s.viewpoint, rng), repeat))
        phases["components"].append(
            float(est.arrays.counts.sum() if numba else sum(gm.n_components for gm in est.belief.mixtures))
        )
    a = {k: np.array(v) for k, v in phases.items()}
    planned = a["update"] + a["estimate"] + a["plan"]
    random = a["update"] + a["estimate"] + a["choose"]
    return {
        "config": setup.config.name,
        "backend": setup.backend,
        "steps": len(steps),
        "update_ms": float(np.median(a["update"])),
        "reduce_ms": None if numba else float(np.median(a["reduce"])),
        "estimate_ms": float(np.median(a["estimate"])),
        "plan_ms": float(np.median(a["plan"])),
        "step_ms": float(np.median(planned)),
        "step_ms_p90": float(np.percentile(planned, 90)),
        "random_step_ms": float(np.median(random)),
        "random_step_ms_p90": float(np.percentile(random, 90)),
        "components_median": float(np.median(a["components"])),
        "detected_per_step": float(np.mean([s.detected.sum() for s in steps])),
    }


def bench_backends(setup: TrialSetup, n_steps: int = 300, repeat: int = 3) -> dict:
    """`bench_steps` on `setup.backend`, and on numpy in the same run when that is another backend: the
    figures of the first, with `numpy` (its figures) and `speedup` (numpy ms / these ms, planned and random
    step) for the ratio."""
    result = bench_steps(setup, n_steps, repeat)
    if setup.backend != "numpy":
        ref = bench_steps(dataclasses.replace(setup, backend="numpy"), n_steps, repeat)
        result["numpy"] = ref
        result["speedup"] = {
            "step": ref["step_ms"] / result["step_ms"],
            "random_step": ref["random_step_ms"] / result["random_step_ms"],
        }
    return result
