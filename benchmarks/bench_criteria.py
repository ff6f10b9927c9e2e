"""Step time of every planner criterion on the same recorded steps (default: the octagon), one process.

    .venv/bin/python benchmarks/bench_criteria.py [CONFIG] [--steps N] [--json]

The steps are those of `avp bench` (paper-planned trials, replayed); at each step every criterion plans on
the same belief, in turn (interleaved, so that a noisy machine slows all alike). Printed per criterion: the
median planning time per step (wall, ms), the median CPU time of the process (ms; robust to other load),
both as a ratio to the paper's criterion, and the median update time of the filter with and without
negative information. Not a test: the figures go in the notes.
"""

from __future__ import annotations

import copy
import json
import sys
import time

import numpy as np

from avp_cli.benchmark import record_steps
from avp_cli.config import load_config
from avp_cli.likelihood import default_path, load_trained
from avp_cli.methods import Method
from avp_cli.trials import TrialSetup
from avp_cli.zoo import variant_config

PLANNERS = ("merged_upper_bound", "expected_entropy", "mutual_information", "lookahead_expected_entropy")


def main(argv: list[str]) -> None:
    args = [a for a in argv if not a.startswith("--")]
    path = args[0] if args else "configs/octagon.yaml"
    n_steps = int(argv[argv.index("--steps") + 1]) if "--steps" in argv else 60
    cfg0 = load_config(path)
    table = load_trained(cfg0, path, default_path(cfg0))
    steps = record_steps(TrialSetup.build(cfg0, table), n_steps)
    rows = {}
    for variant in ("base", "neg"):
        setup = TrialSetup.build(variant_config(cfg0, variant, 0.0), table)
        strategies = {p: setup.strategy(Method("gmm", "planned", p)) for p in PLANNERS}
        est = setup.estimator(Method("gmm", "planned"))
        wall = {p: [] for p in PLANNERS}
        cpu = {p: [] for p in PLANNERS}
        update = []
        for k, s in enumerate(steps):
            est.belief = s.belief
            for p, strategy in strategies.items():
                if p.startswith("lookahead") and k % 5:  # the lookahead is slow: every fifth step
                    continue
                rng = np.random.default_rng([k])
                t0, c0 = time.perf_counter(), time.process_time()
                strategy.choose(est, s.visits, s.viewpoint, rng)
                wall[p].append(time.perf_counter() - t0)
                cpu[p].append(time.process_time() - c0)
            e = copy.copy(est)
            t0 = time.perf_counter()
            e.update(s.viewpoint, s.detected)
            update.append(time.perf_counter() - t0)
        for p in PLANNERS:
            rows[f"{p} ({variant})"] = (1e3 * np.median(wall[p]), 1e3 * np.median(cpu[p]))
        rows[f"filter update ({variant})"] = (1e3 * np.median(update), float("nan"))
    paper = rows["merged_upper_bound (base)"]
    if "--json" in argv:
        print(json.dumps({k: {"wall_ms": w, "cpu_ms": c} for k, (w, c) in rows.items()}))
        return
    print(f"criteria on {cfg0.name}: {len(steps)} recorded steps (lookahead: every fifth), medians per step")
    print(f"{'':42s} {'wall ms':>9s} {'× paper':>8s} {'cpu ms':>9s} {'× paper':>8s}")
    for k, (w, c) in rows.items():
        print(f"  {k:40s} {w:9.2f} {w / paper[0]:8.2f} {c:9.2f} {c / paper[1]:8.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
