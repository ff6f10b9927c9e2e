"""One trial of the perception–action loop (sections III–V): a pure function of (setup, trial index).

The truth (class, pose, starting viewpoint) is drawn first from `numpy.random.default_rng([seed, trial])`;
the same stream then drives the observations and any random choice, so trial i has the same truth
under every strategy and threshold (the paired design). The synthetic kind's setup and truth
(`TrialSetup`, `draw_truth`) are `avp_cli.sensors.synthetic.trials`'; an experiment kind's setup
supplies ``estimator``, ``strategy`` and ``observer``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from avp_cli.planning.methods import Method
from avp_cli.run.records import Outcome, StepRecord
from avp_cli.sensors.synthetic.trials import TrialSetup, Truth, draw_truth, path_length

__all__ = ["TrialSetup", "Truth", "draw_truth", "path_length", "run_trial", "run_trial_thresholds"]


def run_trial(
    setup: TrialSetup, trial: int, method: Method, threshold_deg: float, record_steps: bool = False
) -> Outcome:
    """Run trial `trial` with one method and stop threshold (degrees) → its outcome."""
    return run_trial_thresholds(setup, trial, method, [threshold_deg], record_steps)[0]


def run_trial_thresholds(
    setup: TrialSetup, trial: int, method: Method, thresholds_deg: Sequence[float], record_steps: bool = False
) -> list[Outcome]:
    """Trial `trial` of one method for several stop thresholds (degrees) in one pass → one outcome each.

    Up to its stop, a run with a looser threshold is the same run as with a tighter one (same stream, same
    observations and choices), so each threshold's outcome is taken at the step where that threshold stops
    the loop, and the outcomes equal those of separate runs (the wall times aside). A stopping step is timed
    without the planning that only the still running thresholds need. A strategy whose choices depend on the
    threshold (`stop_aware`, e.g. the image criterion with a stop weight) runs once per threshold instead,
    each run from the trial's own stream (same truth, conditions and first view). The loop stops at the first step
    where the most probable class has probability ≥ `trials.stop.class_probability` and its merged angular
    standard deviation is ≤ the threshold, or after `trials.max_views` views.
    """
    cfg = setup.config
    stop = cfg.trials.stop
    strategy = setup.strategy(method)
    if strategy.stop_aware:  # its choices depend on the threshold: one run each
        if len(thresholds_deg) > 1:
            return [run_trial_thresholds(setup, trial, method, [t], record_steps)[0] for t in thresholds_deg]
        strategy = strategy.for_stop(stop.class_probability, np.deg2rad(thresholds_deg[0]))
    rng = np.random.default_rng([cfg.seed, trial])
    truth = setup.draw_truth(rng)
    estimator = setup.estimator(method, rng.spawn(1)[0])  # spawning draws nothing from the trial stream
    observe = setup.observer(truth, rng)  # draws any per-trial sensor condition (the image experiment's)
    if strategy.knows_truth:  # the oracle of headroom studies (no robot could run it): the true P(detected)
        strategy = strategy.for_truth(setup.true_detection_probabilities(truth))
    ang = int(np.flatnonzero(cfg.periodic)[0])
    visits = np.zeros(cfg.n_viewpoints)
    viewpoint = truth.start_viewpoint
    poses = setup.sensor.viewpoints
    sequence: list[int] = []
    update_s: list[float] = []
    plan_s: list[float] = []
    steps: list[dict] = []
    results: dict[int, Outcome] = {}
    pending = list(range(len(thresholds_deg)))

    def finish(k: int, stopped_by: str) -> Outcome:
        """The outcome of threshold k, stopping after the current step."""
        times = np.array([u + p for u, p in zip(update_s[:-1], plan_s, strict=False)] + [update_s[-1]])
        est_class, est_pose = estimator.pose_estimate()
        _, covs = estimator.merged()
        return Outcome(
            trial=trial,
            estimator=method.estimator,
            strategy=method.strategy,
            planner=strategy.criterion_name,
            threshold_deg=thresholds_deg[k],
            true_object=truth.object_index,
            true_pose=truth.pose,
            est_object=est_class,
            est_class_probability=float(estimator.class_probabilities[est_class]),
            est_pose=est_pose,
            est_std=np.sqrt(np.diagonal(covs[est_class])),
            sequence=tuple(sequence),
            path_length_m=setup.path_length(sequence),
            stopped_by=stopped_by,
            step_seconds=times,
            steps=tuple(StepRecord(**s, seconds=float(t)) for s, t in zip(steps, times, strict=True))
            if record_steps
            else (),
        )

    for step in range(1, cfg.trials.max_views + 1):
        detected = observe(viewpoint)
        t0 = time.perf_counter()
        estimator.update(viewpoint, detected)
        sequence.append(viewpoint)
        visits[viewpoint] += 1
        p = estimator.class_probabilities
        best = int(np.argmax(p))
        means, covs = estimator.merged()
        std = np.sqrt(np.diagonal(covs[best]))
        update_s.append(time.perf_counter() - t0)
        if record_steps:
            steps.append(
                {
                    "step": step,
                    "viewpoint": viewpoint,
                    "viewpoint_pose": poses[viewpoint],
                    "detected": detected,
                    "class_probabilities": p,
                    "mean": means[best],
                    "std": std,
                    "entropy": estimator.entropy(),
                    "posterior": estimator.posterior(),
                }
            )
        confident = p[best] >= stop.class_probability
        for k in list(pending):
            if confident and std[ang] <= np.deg2rad(thresholds_deg[k]):
                results[k] = finish(k, "threshold")
                pending.remove(k)
        if not pending:
            break
        if step == cfg.trials.max_views:
            for k in pending:
                results[k] = finish(k, "max_views")
            break
        t0 = time.perf_counter()
        viewpoint = strategy.choose(estimator, visits, viewpoint, rng)
        plan_s.append(time.perf_counter() - t0)
    return [results[k] for k in range(len(thresholds_deg))]
