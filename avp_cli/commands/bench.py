"""`avp bench`: per-phase step timings on realistic states (and, with --compare, the peers of issue 6)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from avp_cli.errors import UserError, reported_as_exit


def bench(
    config: Annotated[Path, typer.Argument(help="Experiment config (YAML).")],
    likelihoods: Annotated[
        Path | None, typer.Option(help="Trained likelihood file (default: data/likelihoods/<name>.npz).")
    ] = None,
    steps: Annotated[int, typer.Option(help="Realistic steps to time, taken from planned trials.")] = 300,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object instead of a table.")] = False,
) -> None:
    """Time the perception–action step phase by phase: update (eq. 1–8), reduction, planning (eq. 5, 12, 13).

    Steps come from real planned trials of CONFIG; each is re-run and the medians (ms, one process) are
    printed: update_ms, reduce_ms, plan_ms, step_ms (their sum per step).
    """
    from avp_cli.benchmark import bench_steps
    from avp_cli.config import load_config
    from avp_cli.likelihood import load_trained
    from avp_cli.trials import TrialSetup

    with reported_as_exit():
        if steps < 1:
            raise UserError(f"--steps must be ≥ 1 (got {steps})")
        cfg = load_config(config)
        table = load_trained(cfg, config, likelihoods)
        result = bench_steps(TrialSetup.build(cfg, table), steps)
    if as_json:
        print(json.dumps(result))
        return
    print(f"step benchmark on {result['config']}: {result['steps']} steps from planned trials, medians")
    for key, label in [("update_ms", "update (products of detected features)"), ("reduce_ms", "reduce"),
                       ("plan_ms", "plan (all viewpoints)"), ("step_ms", "step = update + reduce + plan"),
                       ("step_ms_p90", "step, 90th percentile")]:
        print(f"  {label:40s} {result[key]:8.3f} ms")
    print(f"  components after reduction (median)      {result['components_median']:8.0f}")
    print(f"  detected features per step (mean)        {result['detected_per_step']:8.2f}")
