"""Per-phase timing of the perception–action step on realistic states (issue 4 §3).

Steps are taken from real planned trials; each recorded step is then re-run phase by phase — the
Bayesian update of the detected features (eq. 1–8), the reduction (merge and prune), and the planning
over every viewpoint (eq. 5, 12, 13) — and the medians are reported. Wall times of one process.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from avp_cli.belief import Belief
from avp_cli.trials import Method, TrialSetup, draw_truth

PAPER = Method("gmm", "planned", "merged_upper_bound")


@dataclass(frozen=True)
class RecordedStep:
    belief: Belief  # before the update
    viewpoint: int
    detected: np.ndarray  # (F,) bool
    visits: np.ndarray  # (V,) visits including this step


def record_steps(setup: TrialSetup, n_steps: int, first_trial: int = 0) -> list[RecordedStep]:
    """Run planned trials from `first_trial` on until `n_steps` steps are recorded."""
    cfg = setup.config
    out: list[RecordedStep] = []
    trial = first_trial
    strategy = setup.strategy(PAPER)
    while len(out) < n_steps:
        rng = np.random.default_rng([cfg.seed, trial])
        truth = draw_truth(cfg, rng)
        est = setup.estimator(PAPER)
        visits = np.zeros(cfg.viewpoints.ring.count)
        viewpoint = truth.start_viewpoint
        for _ in range(cfg.trials.max_views):
            detected = setup.sensor.observe(truth.object_index, truth.pose, viewpoint, rng)
            visits[viewpoint] += 1
            out.append(RecordedStep(est.belief, viewpoint, detected, visits.copy()))
            est.update(viewpoint, detected)
            if len(out) >= n_steps:
                break
            viewpoint = strategy.choose(est, visits, viewpoint, rng)
        trial += 1
    return out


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
