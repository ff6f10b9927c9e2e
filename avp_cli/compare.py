"""The peers side by side (issue 6): step time and accuracy of each estimator × planner in one run.

`compare_methods` (behind `avp bench CONFIG --compare`) measures the paper's GMM + entropy bound, the
GMM + Monte Carlo mutual information, and particles + Parzen entropy / + Monte Carlo mutual information
at several particle counts:

* `step_ms`: the median wall time of one step (update + merged moments + planning) over the *same* steps
  for every method: the observation histories of GMM + paper trials (trial 0, 1, … until `n_steps` steps),
  replayed into each method's estimator, each step planned;
* `views`, `translational_error_m`, `angular_error_deg`: means over `n_trials` trials of the method itself
  (`trials.run_trial`: trial i has the same truth for every method), at the first configured threshold.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from avp_cli.benchmark import recorded_histories
from avp_cli.config import Config
from avp_cli.likelihood import LikelihoodTable
from avp_cli.methods import Method
from avp_cli.records import result_row
from avp_cli.trials import TrialSetup, draw_truth, run_trial

DEFAULT_PARTICLE_COUNTS = (500, 2000, 5000, 20000)


@dataclass(frozen=True)
class MethodSpec:
    """One compared method: estimator kind, planner criterion, particle count (None for the GMM)."""

    estimator: str  # "gmm" | "particles"
    planner: str  # "merged_upper_bound" | "mutual_information" | "parzen"
    particles: int | None = None

    @property
    def method(self) -> Method:
        return Method(self.estimator, "planned", self.planner)


def default_methods(particle_counts: Sequence[int] = DEFAULT_PARTICLE_COUNTS) -> list[MethodSpec]:
    """GMM + paper, GMM + MC MI, then per count particles + Parzen and particles + MC MI."""
    out = [MethodSpec("gmm", "merged_upper_bound"), MethodSpec("gmm", "mutual_information")]
    for n in particle_counts:
        out += [MethodSpec("particles", "parzen", int(n)), MethodSpec("particles", "mutual_information", int(n))]
    return out


def setup_for(base: TrialSetup, spec: MethodSpec) -> TrialSetup:
    """`base` with the particle count of `spec` (the same table, sensor and likelihood cache)."""
    if spec.particles is None:
        return base
    cfg = base.config.model_copy(
        update={"estimator": base.config.estimator.model_copy(update={"count": spec.particles})}
    )
    return TrialSetup(cfg, base.table, base.sensor, base.likelihood_cache)


def replay_step_ms(setup: TrialSetup, spec: MethodSpec, histories, n_steps: int) -> list[float]:
    """Wall times (ms) of update + merged + planning on the first n_steps recorded steps, replayed."""
    cfg = setup.config
    strategy = setup.strategy(spec.method)
    out: list[float] = []
    for trial, history in histories:
        rng = np.random.default_rng([cfg.seed, trial])
        draw_truth(cfg, rng)
        estimator = setup.estimator(spec.method, rng.spawn(1)[0])
        visits = np.zeros(cfg.viewpoints.ring.count)
        for viewpoint, detected in history:
            if len(out) >= n_steps:
                return out
            t0 = time.perf_counter()
            estimator.update(viewpoint, detected)
            visits[viewpoint] += 1
            estimator.merged()
            strategy.choose(estimator, visits, viewpoint, rng)
            out.append(1e3 * (time.perf_counter() - t0))
    return out


def compare_methods(
    cfg: Config,
    table: LikelihoodTable,
    n_steps: int = 200,
    particle_counts: Sequence[int] = DEFAULT_PARTICLE_COUNTS,
    n_trials: int = 20,
    threshold_deg: float | None = None,
    methods: Sequence[MethodSpec] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict]:
    """One row per method: {estimator, planner, particles, step_ms, ratio_to_gmm, views,
    translational_error_m, angular_error_deg} (see the module docstring).

    Args:
        n_steps: steps timed per method (the same recorded steps for all).
        particle_counts: particle counts of the particle methods (ignored when `methods` is given).
        n_trials: trials 0..n_trials−1 per method for the accuracy columns (0: skip, NaN columns).
        threshold_deg: stop threshold (default: the first of `trials.stop.angular_std_deg`).
        methods: explicit list (default `default_methods(particle_counts)`); `ratio_to_gmm` is relative to
            the GMM + merged_upper_bound row, measured in this run (None when it is not among them).
        progress: called with a line of text per finished method (e.g. print to stderr).
    """
    base = TrialSetup.build(cfg, table)
    threshold_deg = cfg.trials.stop.angular_std_deg[0] if threshold_deg is None else float(threshold_deg)
    methods = list(methods) if methods is not None else default_methods(particle_counts)
    histories = recorded_histories(base, n_steps, threshold_deg)
    rows = []
    for spec in methods:
        setup = setup_for(base, spec)
        step = float(np.median(replay_step_ms(setup, spec, histories, n_steps)))
        acc = [result_row(cfg, run_trial(setup, t, spec.method, threshold_deg)) for t in range(n_trials)]

        def mean(key, acc=acc):
            return float(np.mean([a[key] for a in acc])) if acc else float("nan")

        rows.append({
            "estimator": spec.estimator, "planner": spec.planner, "particles": spec.particles, "step_ms": step,
            "ratio_to_gmm": None, "views": mean("views"), "translational_error_m": mean("translational_error_m"),
            "angular_error_deg": mean("angular_error_deg"),
        })
        if progress is not None:
            r = rows[-1]
            progress(
                f"{spec.estimator:9s} {spec.planner:18s} {spec.particles or '':>6} {step:9.2f} ms  "
                f"views {r['views']:.2f}  err {r['translational_error_m']:.3f} m {r['angular_error_deg']:.2f}°"
            )
    ref = [r["step_ms"] for r in rows if r["estimator"] == "gmm" and r["planner"] == "merged_upper_bound"]
    for r in rows:
        r["ratio_to_gmm"] = r["step_ms"] / ref[0] if ref else None
    return rows
