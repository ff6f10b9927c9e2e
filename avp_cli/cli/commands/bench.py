"""`avp bench`: per-phase step timings on realistic states (and, with --compare, the peers at matched accuracy)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from avp_cli.cli.commands.options import Backend
from avp_cli.errors import UserError, reported_as_exit


def bench(
    config: Annotated[Path, typer.Argument(help="Experiment config (YAML).")],
    likelihoods: Annotated[
        Path | None, typer.Option(help="Trained likelihood file (default: data/likelihoods/<name>.npz).")
    ] = None,
    steps: Annotated[int, typer.Option(help="Realistic steps to time, taken from planned trials.")] = 300,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of a table.")] = False,
    compare: Annotated[
        bool,
        typer.Option(
            "--compare",
            help="Compare the peers on the same steps, every one on --backend: GMM + paper criterion, GMM + MC "
            "mutual information, particles + Parzen entropy, particles + MC mutual information (step ms, ratio to "
            "the GMM + paper on the same backend with its 95 % CI, accuracy with 95 % CIs, paired tests against "
            "the GMM, the smallest particle count of matched accuracy).",
        ),
    ] = False,
    particles: Annotated[
        str, typer.Option(help="With --compare: particle counts, comma-separated.", metavar="N,N,…")
    ] = "250,500,1000,2000,5000",
    profile: Annotated[
        bool,
        typer.Option(
            "--profile",
            help="Split a trial's time into setup, sensor, update, estimate, plan, record and the loop's glue, over "
            "--trials trials of each of the config's methods (all its thresholds in one pass, as a run), one process.",
        ),
    ] = False,
    trials: Annotated[
        int,
        typer.Option(
            help="With --compare: paired trials per method for the accuracy columns; with --profile: trials per "
            "method.",
            metavar="N",
        ),
    ] = 200,
    workers: Annotated[
        int, typer.Option(help="With --compare: processes for the accuracy trials (step times use one).")
    ] = 2,
    all_counts: Annotated[
        bool,
        typer.Option(
            "--all-counts",
            help="With --compare: also run the particle counts above a planner's "
            "matched count (skipped by default: they cannot change the smallest matched count).",
        ),
    ] = False,
    backend: Backend = "numba",
) -> None:
    """Time the perception–action step phase by phase: update (eq. 1–8), reduction, planning (eq. 5, 12, 13).
    For an image config (experiment B): the planned step (update of a view's matches + the sparse criterion's
    scores) on numba and numpy, on the beliefs of STEPS/2 random trials after one and two views.

    Steps come from real planned trials of CONFIG; each is re-run and the medians (ms, one process) are
    printed (BLAS on one thread, as in trials) for the planned step (update + estimate + plan) and the random
    step (update + estimate + a uniform choice). With the numba backend the same run also times numpy, for
    the speed-up. With --compare, the same steps are replayed into each estimator × planner, all on --backend
    (numba: compiled vs compiled; numpy: numpy vs numpy), and a trial run of each gives its accuracy.
    """
    from avp_cli import kernels
    from avp_cli.run.engines.local import one_blas_thread
    from avp_cli.sensors.kinds import kind_of, load
    from avp_cli.studies.benchmark import bench_backends

    with reported_as_exit():
        if steps < 1:
            raise UserError(f"--steps must be ≥ 1 (got {steps})")
        cfg = load(config)
        kind = kind_of(cfg)
        if profile:
            _profile(kind, cfg, config, likelihoods, trials, as_json, backend)
            return
        with one_blas_thread():
            own = kind.bench(cfg, config, likelihoods, steps, compare, backend)
        if own is not None:  # the kind's own benchmark
            print(json.dumps(own[0]) if as_json else own[1])
            return
        if compare and not kind.peers:
            raise UserError(
                f"{config}: --compare runs the synthetic sensor's peers; a {kind.name} config times "
                "its steps only (without --compare)"
            )
        setup = kind.bench_setup(cfg, config, likelihoods, backend)
        if backend == "numba":
            kernels.warm_up()
        if compare:
            try:
                counts = [int(n) for n in particles.split(",") if n.strip()]
            except ValueError:
                raise UserError(f"--particles must be comma-separated whole numbers (got {particles!r})") from None
            if not counts or min(counts) < 1 or trials < 0 or workers < 1:
                raise UserError("--particles needs counts ≥ 1, --trials must be ≥ 0 and --workers ≥ 1")
            with one_blas_thread():  # as trials run (`avp_cli.run.runner`)
                _compare(cfg, setup.table, steps, counts, trials, workers, as_json, backend, all_counts)
            return
        with one_blas_thread():
            result = bench_backends(setup, steps)
    if as_json:
        print(json.dumps(result))
        return
    runs = [result] + ([result["numpy"]] if "numpy" in result else [])
    print(
        f"step benchmark on {result['config']}: {result['steps']} steps from planned trials, medians (ms, one process)"
    )
    print(f"  {'':42s}" + "".join(f"{r['backend']:>10s}" for r in runs) + ("   speed-up" if len(runs) > 1 else ""))
    for key, label in [
        ("update_ms", "update (products + reduction)"),
        ("reduce_ms", "  of which reduction"),
        ("estimate_ms", "estimate (class probabilities, eq. 9)"),
        ("plan_ms", "plan (all viewpoints)"),
        ("step_ms", "planned step = update + estimate + plan"),
        ("step_ms_p90", "  90th percentile"),
        ("random_step_ms", "random step = update + estimate + draw"),
        ("random_step_ms_p90", "  90th percentile"),
    ]:
        cells = "".join(f"{'(in update)' if r[key] is None else f'{r[key]:.3f}':>10s}" for r in runs)
        ratio = f"{runs[1][key] / runs[0][key]:10.1f}×" if len(runs) > 1 and runs[0][key] else ""
        print(f"  {label:42s}{cells}{ratio}")
    print(f"  components after reduction (median)       {result['components_median']:8.0f}")
    print(f"  detected features per step (mean)         {result['detected_per_step']:8.2f}")


def _profile(kind, cfg, config: Path, likelihoods: Path | None, trials: int, as_json: bool, backend: str) -> None:
    from avp_cli.planning.methods import expand, kernel_groups, warm_kernels
    from avp_cli.run.engines.local import one_blas_thread
    from avp_cli.sensors.base import ExperimentKind
    from avp_cli.studies.profile import profile_trials, render_profile

    if trials < 1:
        raise UserError(f"--trials must be ≥ 1 with --profile (got {trials})")
    if type(kind).bench_setup is ExperimentKind.bench_setup:  # the kind replays no trial setup (the image kind)
        raise UserError(f"{config}: --profile times synthetic and table-top configs, not {kind.name} configs")
    setup = kind.bench_setup(cfg, config, likelihoods, backend)
    methods = expand([cfg.estimator.kind], cfg.trials.strategies, [cfg.planner.criterion])
    if backend == "numba":  # the kernels its methods call, compiled before the timing
        warm_kernels(kernel_groups(methods, bool(getattr(cfg.filter, "negative_information", False))))
    with one_blas_thread():  # as trials run (`avp_cli.run.runner`)
        result = profile_trials(setup, methods, cfg.trials.stop.angular_std_deg, trials)
    print(json.dumps({**result, "backend": backend}) if as_json else render_profile(result))


def _compare(
    cfg, table, steps: int, counts: list[int], trials: int, workers: int, as_json: bool, backend: str, all_counts: bool
) -> None:
    from avp_cli.studies.compare import METRICS, compare_methods

    res = compare_methods(
        cfg,
        table,
        n_steps=steps,
        particle_counts=counts,
        n_trials=trials,
        workers=workers,
        progress=lambda line: print(line, file=sys.stderr),
        backend=backend,
        all_counts=all_counts,
    )
    if as_json:
        print(json.dumps(res))
        return
    footing = "compiled vs compiled (numba)" if backend == "numba" else "numpy vs numpy"
    print(
        f"peers on {cfg.name}, every method on the {backend} backend ({footing}): {steps} replayed steps each, "
        f"step ms their median, × GMM the ratio of medians to GMM + merged_upper_bound [the ratio of means, "
        f"95 % CI]; accuracy over {trials} paired trials (stop at {res['threshold_deg']:g}°), mean [95 % CI]; "
        f"p: one-sided Wilcoxon signed-rank test that the method is worse than GMM + merged_upper_bound on the "
        f"same trials"
    )
    print(
        "| estimator | planner | particles | step ms | × GMM [mean, 95 % CI] | views | transl. error (m) "
        "| angular error (°) | p views / transl. / angular | matched |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in res["rows"]:
        cells = [f"{r[k]:.3g} [{r[k + '_low']:.3g}, {r[k + '_high']:.3g}]" for k in METRICS]
        reference = r["estimator"] == "gmm" and r["planner"] == "merged_upper_bound"
        ps = " / ".join(f"{r['worse_p_' + k]:.2g}" for k in METRICS) if "worse_p_views" in r else ""
        ps = "reference" if reference else ps
        ratio = "" if r["ratio_to_gmm"] is None else f"{r['ratio_to_gmm']:.1f} {_ratio_ci(r)}"
        print(
            f"| {r['estimator']} | {r['planner']} | {r['particles'] or ''} | {r['step_ms']:.2f} | {ratio} | "
            f"{' | '.join(cells)} | {ps} | {'yes' if r.get('matched') else ''} |"
        )
    for planner, m in res["matched"].items():
        if not trials:
            continue  # no accuracy, no matched count
        if m is None:
            print(
                f"particles + {planner}: no count up to {max(counts)} matches GMM + paper's accuracy "
                f"(α = {res['alpha']:g})"
            )
        else:
            print(
                f"particles + {planner} ({footing}): matched accuracy from {m['particles']} particles, "
                f"{m['ratio_to_gmm']:.1f}× the GMM + paper step time (mean ratio {_ratio_ci(m)})"
            )
    if res["skipped"]:
        print(
            "skipped (above the matched count; --all-counts runs them): "
            + ", ".join(f"{s['planner']} {s['particles']}" for s in res["skipped"])
        )


def _ratio_ci(r: dict) -> str:
    """ "[mean ratio, low–high]" of a row or matched entry (its ratio of mean step times and 95 % CI)."""
    return f"[{r['mean_ratio_to_gmm']:.2f}, {r['ratio_low']:.2f}–{r['ratio_high']:.2f}]"
