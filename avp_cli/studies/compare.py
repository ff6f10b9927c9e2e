"""The peers side by side: step time and accuracy of each estimator × planner, at matched accuracy.

`compare_methods` (behind `avp bench CONFIG --compare`) measures the paper's GMM + entropy bound, the
GMM + Monte Carlo mutual information, and particles + Parzen entropy / + Monte Carlo mutual information
at several particle counts, every method on the same backend (numba: the compiled GMM and the compiled peers,
`avp_cli.kernels.particles`; numpy: the numpy references of both), so the ratios compare the methods, not the
implementations:

* `step_ms`: the median wall time of one step (update + merged moments + planning) over the *same* steps
  for every method: the observation histories of GMM + paper trials (trial 0, 1, … until `n_steps` steps),
  replayed into each method's estimator, each step planned; `ratio_to_gmm` the ratio of the medians to the
  GMM + paper's, `mean_ratio_to_gmm` [`ratio_low`, `ratio_high`] the ratio of the mean step times with its
  95 % delta-method interval over the paired steps (`report.stats.ratio_ci`);
* `views`, `translational_error_m`, `angular_error_deg`: means with 95 % Student-t intervals over trials
  0..n_trials−1 of the method itself, at the first configured threshold. Trial i has the same truth for
  every method (`trials.run_trial`), so each method is compared with GMM + paper *paired*: for every metric
  the one-sided Wilcoxon signed-rank test of "the method's value is larger" (`worse_p_*`).
* matched accuracy: per particle planner, the smallest particle count none of whose three metrics is
  significantly worse than GMM + paper (every `worse_p` ≥ `ALPHA`); its `ratio_to_gmm` is the headline.
  Counts run in ascending order, and a planner's larger counts are skipped once it matched (they cannot
  change the smallest; `all_counts` runs them anyway).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from avp_cli.config.schema import Config
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.methods import Method
from avp_cli.report.stats import mean_ci, ratio_ci
from avp_cli.report.stats import wilcoxon_greater_p as worse_p  # p of "the method is worse than the reference"
from avp_cli.run.engines import map_tasks
from avp_cli.run.records import result_row
from avp_cli.run.trials import TrialSetup, draw_truth, run_trial
from avp_cli.studies.benchmark import recorded_histories

DEFAULT_PARTICLE_COUNTS = (250, 500, 1000, 2000, 5000)
METRICS = ("views", "translational_error_m", "angular_error_deg")
ALPHA = 0.05  # one-sided level of "significantly worse"


@dataclass(frozen=True)
class MethodSpec:
    """One compared method: estimator kind, planner criterion, particle count (None for the GMM)."""

    estimator: str  # "gmm" | "particles"
    criterion: str  # "merged_upper_bound" | "mutual_information" | "parzen" (its rows' column "planner")
    particles: int | None = None

    @property
    def method(self) -> Method:
        return Method(self.estimator, "planned", self.criterion)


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
    return TrialSetup(cfg, base.table, base.sensor, base.likelihood_cache, base.backend)


def replay_step_ms(setup: TrialSetup, spec: MethodSpec, histories, n_steps: int) -> list[float]:
    """Wall times (ms) of update + merged + planning on the first n_steps recorded steps, replayed."""
    cfg = setup.config
    strategy = setup.strategy(spec.method)
    out: list[float] = []
    for trial, history in histories:
        rng = np.random.default_rng([cfg.seed, trial])
        draw_truth(cfg, rng)
        estimator = setup.estimator(spec.method, rng.spawn(1)[0])
        if getattr(estimator, "backend", setup.backend) != setup.backend:
            raise ValueError(
                f"the {spec.estimator} estimator runs on {estimator.backend}, not on {setup.backend}: "
                "every compared method must run on the same backend"
            )
        visits = np.zeros(cfg.n_viewpoints)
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


def _accuracy(setup: TrialSetup, spec: MethodSpec, trials: Sequence[int], threshold_deg: float) -> np.ndarray:
    """(len(trials), 3) views, translational error (m), angular error (°) of `spec` on the given trials."""
    out = []
    for t in trials:
        row = result_row(setup.config, run_trial(setup, t, spec.method, threshold_deg))
        out.append([row[k] for k in METRICS])
    return np.array(out, dtype=float).reshape(-1, len(METRICS))


_POOL_SETUP: TrialSetup | None = None


def _pool_init(setup: TrialSetup) -> None:
    global _POOL_SETUP
    _POOL_SETUP = setup


def _pool_accuracy(job: tuple[MethodSpec, list[int], float]) -> np.ndarray:
    spec, trials, threshold_deg = job
    assert _POOL_SETUP is not None
    return _accuracy(setup_for(_POOL_SETUP, spec), spec, trials, threshold_deg)


def _all_accuracies(base, methods, n_trials, threshold_deg, workers, progress) -> list[np.ndarray]:
    """Per method its (n_trials, 3) metrics; trials in chunks over `workers` processes of the local engine's
    pool (`avp_cli.run.engines.map_tasks`; same values)."""
    if n_trials == 0:
        return [np.zeros((0, len(METRICS))) for _ in methods]
    if workers <= 1:
        return [_accuracy(setup_for(base, spec), spec, range(n_trials), threshold_deg) for spec in methods]
    chunks = [list(range(i, min(i + 10, n_trials))) for i in range(0, n_trials, 10)]
    jobs = [(spec, c, threshold_deg) for spec in methods for c in chunks]
    results = map_tasks(_pool_accuracy, jobs, workers=workers, initializer=_pool_init, initargs=(base,))
    out = []
    for spec in methods:  # Ctrl-C (the workers ignore it) or a failed chunk: map_tasks drops the queued ones
        out.append(np.concatenate([next(results) for _ in chunks]))
        if progress is not None:
            progress(f"accuracy {spec.estimator} {spec.criterion} {spec.particles or ''}: {n_trials} trials")
    next(results, None)  # past the last result: the pool shuts down
    return out


def compare_methods(
    cfg: Config,
    table: LikelihoodTable,
    n_steps: int = 200,
    particle_counts: Sequence[int] = DEFAULT_PARTICLE_COUNTS,
    n_trials: int = 200,
    threshold_deg: float | None = None,
    methods: Sequence[MethodSpec] | None = None,
    progress: Callable[[str], None] | None = None,
    workers: int = 1,
    backend: str = "numba",
    all_counts: bool = False,
) -> dict:
    """Rows per method and the matched-accuracy summary (see the module docstring).

    Returns {"rows": [...], "matched": {planner: {particles, ratio_to_gmm, mean_ratio_to_gmm, ratio_low,
    ratio_high} or None}, "trials", "threshold_deg", "alpha", "backend", "skipped": [{planner, particles}, …]};
    each row: estimator, planner, particles, step_ms, ratio_to_gmm, mean_ratio_to_gmm, ratio_low, ratio_high
    (None without the reference), for each metric its mean and 95 % interval (`views`, `views_low`, `views_high`, …)
    and, but for the reference, `worse_p_<metric>`,
    and `matched` (no metric significantly worse than the reference).

    Args:
        n_steps: steps timed per method (the same recorded steps for all).
        particle_counts: particle counts of the particle methods (ignored when `methods` is given).
        n_trials: trials 0..n_trials−1 per method for the accuracy columns (0: skip, NaN columns).
        threshold_deg: stop threshold (default: the first of `trials.stop.angular_std_deg`).
        methods: explicit list (default `default_methods(particle_counts)`); `ratio_to_gmm` and the paired
            tests are relative to the GMM + merged_upper_bound row, measured in this run.
        progress: called with a line of text per finished method (e.g. print to stderr).
        workers: processes for the accuracy trials (the step times are always measured in this process).
        backend: of every method, estimators and criteria (`avp_cli.filtering.backend`); a method whose estimator
            runs on another backend is refused (ValueError).
        all_counts: also run the counts above a planner's matched count (by default they are skipped and
            listed in "skipped": the matched count is the smallest, so they cannot change it).
    """
    base = TrialSetup.build(cfg, table, backend)
    threshold_deg = cfg.trials.stop.angular_std_deg[0] if threshold_deg is None else float(threshold_deg)
    methods = list(methods) if methods is not None else default_methods(particle_counts)
    histories = recorded_histories(base, n_steps, threshold_deg)
    is_ref = [s.estimator == "gmm" and s.criterion == "merged_upper_bound" for s in methods]
    ref_i = is_ref.index(True) if any(is_ref) else None
    # stages: the methods without a particle count, then each count ascending (a planner already matched
    # at a smaller count is left out of the larger ones unless all_counts)
    counts = sorted({s.particles for s in methods if s.particles is not None})
    stages = [[i for i, s in enumerate(methods) if s.particles is None]]
    stages += [[i for i, s in enumerate(methods) if s.particles == n] for n in counts]
    steps: dict[int, float] = {}
    times: dict[int, np.ndarray] = {}
    acc: dict[int, np.ndarray] = {}
    matched_at: dict[str, int] = {}
    row_of: dict[int, dict] = {}  # method index -> its row
    skipped = []
    for stage in stages:
        run = [i for i in stage if all_counts or methods[i].criterion not in matched_at or methods[i].particles is None]
        skipped += [methods[i] for i in stage if i not in run]
        if not run:
            continue
        for i in run:
            spec = methods[i]
            times[i] = np.array(replay_step_ms(setup_for(base, spec), spec, histories, n_steps))
            steps[i] = float(np.median(times[i]))
            if progress is not None:
                progress(f"step time {spec.estimator} {spec.criterion} {spec.particles or ''}: {steps[i]:.2f} ms")
        for i, a in zip(
            run,
            _all_accuracies(base, [methods[i] for i in run], n_trials, threshold_deg, workers, progress),
            strict=True,
        ):
            acc[i] = a
        for i in run:
            spec, a = methods[i], acc[i]
            row = {
                "estimator": spec.estimator,
                "planner": spec.criterion,
                "particles": spec.particles,
                "step_ms": steps[i],
                "ratio_to_gmm": None if ref_i is None else steps[i] / steps[ref_i],
            }
            r, low, high = (None, None, None) if ref_i is None else ratio_ci(times[i], times[ref_i])
            row.update(mean_ratio_to_gmm=r, ratio_low=low, ratio_high=high)
            for j, key in enumerate(METRICS):
                row[key], row[f"{key}_low"], row[f"{key}_high"] = mean_ci(a[:, j])
            if ref_i is not None and i != ref_i and n_trials:
                ps = [worse_p(a[:, j] - acc[ref_i][:, j]) for j in range(len(METRICS))]
                row.update({f"worse_p_{k}": p for k, p in zip(METRICS, ps, strict=True)})
                row["matched"] = bool(min(ps) >= ALPHA)
                if row["matched"] and spec.particles is not None:
                    matched_at.setdefault(spec.criterion, spec.particles)
            row_of[i] = row
    rows = [row_of[i] for i in sorted(row_of)]
    matched = {}
    for planner in dict.fromkeys(s.criterion for s in methods if s.particles is not None):
        n = matched_at.get(planner)
        best = None if n is None else next(r for r in rows if r["planner"] == planner and r["particles"] == n)
        ratios = ("ratio_to_gmm", "mean_ratio_to_gmm", "ratio_low", "ratio_high")
        matched[planner] = None if best is None else {"particles": n, **{k: best[k] for k in ratios}}
    return {
        "rows": rows,
        "matched": matched,
        "trials": n_trials,
        "threshold_deg": threshold_deg,
        "alpha": ALPHA,
        "backend": backend,
        "skipped": [{"planner": s.criterion, "particles": s.particles} for s in skipped],
    }
