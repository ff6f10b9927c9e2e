"""Per-phase timing of the perception–action step on realistic states.

Steps are taken from real planned trials; each recorded step is then re-run phase by phase — the
Bayesian update of the detected features (eq. 1–8), the reduction (merge and prune), and the planning
over every viewpoint (eq. 5, 12, 13) — and the medians are reported. Wall times of one process.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from avp_cli.belief import Belief
from avp_cli.methods import Method
from avp_cli.trials import TrialSetup, run_trial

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


def bench_steps(setup: TrialSetup, n_steps: int = 300, repeat: int = 3) -> dict:
    """Median ms per phase over `n_steps` recorded steps: update, reduce, plan, and their sum per step."""
    steps = record_steps(setup, n_steps)
    est = setup.estimator(PAPER)
    planner = setup.strategy(PAPER)
    reduction = est.reduction
    update_ms, reduce_ms, plan_ms, step_ms, components = [], [], [], [], []
    for s in steps:
        likelihoods = [est.likelihoods(s.viewpoint, int(f)) for f in np.flatnonzero(s.detected)]

        starts, products = [], []  # the belief before each feature's product, and the product
        belief = s.belief
        for lik in likelihoods:
            starts.append(belief)
            belief, _ = belief.update(lik)
            products.append(belief)
            belief = belief.reduced(*reduction)
        pairs = list(zip(starts, likelihoods, strict=True))
        t_upd = _median_ms(lambda pairs=pairs: [b.update(lik) for b, lik in pairs], repeat)
        t_red = _median_ms(lambda products=products: [p.reduced(*reduction) for p in products], repeat)
        est.belief = belief
        t_plan = _median_ms(lambda s=s: planner.choose(est, s.visits, s.viewpoint, None), repeat)
        update_ms.append(t_upd)
        reduce_ms.append(t_red)
        plan_ms.append(t_plan)
        step_ms.append(t_upd + t_red + t_plan)
        components.append(sum(gm.n_components for gm in est.belief.mixtures))
    return {
        "config": setup.config.name,
        "steps": len(steps),
        "update_ms": float(np.median(update_ms)),
        "reduce_ms": float(np.median(reduce_ms)),
        "plan_ms": float(np.median(plan_ms)),
        "step_ms": float(np.median(step_ms)),
        "step_ms_p90": float(np.percentile(step_ms, 90)),
        "components_median": float(np.median(components)),
        "detected_per_step": float(np.mean([s.detected.sum() for s in steps])),
    }
