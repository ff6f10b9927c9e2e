"""Step time of every planner criterion on the same recorded steps (default: the octagon), one process.

    .venv/bin/python benchmarks/bench_criteria.py [CONFIG] [--steps N] [--json]

The steps are those of `avp bench` (paper-planned trials, replayed); at each step every criterion plans on
the same belief, in turn (interleaved, so that a noisy machine slows all alike). Printed per criterion: the
median planning time per step (wall, ms), the median CPU time of the process (ms; robust to other load),
both as a ratio to the paper's criterion (numpy) and, last column, the CPU time as a ratio to the paper's
criterion compiled (numba) in the same filter variant (compare ratios within one run: the header gives the
machine's load average before and after), and the median update time of the filter with and
without negative information. The criteria with kernels (the paper's and expected_entropy) and the filter
update are also timed on the numba backend (`[numba]` rows; the other criteria are numpy only). Not a test:
the figures go in the notes. BLAS runs on one thread (`threadpool_limits`): its idle worker threads
would otherwise spin after the numpy criteria and add their CPU time to the next criterion timed (a 2×
inflation of the compiled expected_entropy measured).

    --lookahead-every K   time the (slow) lookahead at every K-th step only (default 5; 0: never)
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

from avp_cli.config.load import load_config
from avp_cli.models.likelihood import default_path, load_trained
from avp_cli.planning.methods import Method
from avp_cli.run.trials import TrialSetup
from avp_cli.studies.benchmark import record_steps
from avp_cli.studies.zoo import variant_config

PAPER = "merged_upper_bound"
PLANNERS = (PAPER, "expected_entropy", "mutual_information", "lookahead_expected_entropy")
COMPILED = (PAPER, "expected_entropy")  # the criteria with a kernel (`gmm_entropy.planner_scores`, `kernels.expected`)


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description="Step time of every planner criterion on recorded steps.")
    parser.add_argument("config", nargs="?", default="configs/octagon.yaml")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--lookahead-every", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    opts = parser.parse_args(argv)
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())  # the machine may be shared: ratios, one run
    path, n_steps, every = opts.config, opts.steps, opts.lookahead_every
    cfg0 = load_config(path)
    table = load_trained(cfg0, path, default_path(cfg0))
    steps = record_steps(TrialSetup.build(cfg0, table), n_steps)
    rows = {}
    for variant in ("base", "neg"):
        setup = TrialSetup.build(variant_config(cfg0, variant, 0.0), table)
        fast = TrialSetup.build(variant_config(cfg0, variant, 0.0), table, backend="numba")
        strategies = {
            p: setup.strategy(Method("gmm", "planned", p)) for p in PLANNERS if every or not p.startswith("lookahead")
        }
        for p in COMPILED:
            strategies[f"{p} [numba]"] = fast.strategy(Method("gmm", "planned", p))
        planned = Method("gmm", "planned")
        estimators = {"": setup.estimator(planned), " [numba]": fast.estimator(planned)}
        wall = {p: [] for p in strategies}
        cpu = {p: [] for p in strategies}
        update = {b: [] for b in estimators}
        for k, s in enumerate(steps):
            for est in estimators.values():
                est.belief = s.belief
            for p, strategy in strategies.items():
                if p.startswith("lookahead") and k % every:  # the lookahead is slow: every few steps
                    continue
                est = estimators[" [numba]" if p.endswith("[numba]") else ""]
                rng = np.random.default_rng([k])
                t0, c0 = time.perf_counter(), time.process_time()
                strategy.choose(est, s.visits, s.viewpoint, rng)
                wall[p].append(time.perf_counter() - t0)
                cpu[p].append(time.process_time() - c0)
            for b, est in estimators.items():
                e = copy.copy(est)
                t0, c0 = time.perf_counter(), time.process_time()
                e.update(s.viewpoint, s.detected)
                update[b].append((time.perf_counter() - t0, time.process_time() - c0))
        for p in strategies:
            rows[f"{p} ({variant})"] = (1e3 * np.median(wall[p]), 1e3 * np.median(cpu[p]))
        for b, times in update.items():
            w, c = np.median(np.array(times), axis=0)
            rows[f"filter update{b} ({variant})"] = (1e3 * w, 1e3 * c)
    paper = rows[f"{PAPER} (base)"]

    def compiled_ratio(key: str) -> float:  # CPU time / the compiled paper criterion's, same variant
        return rows[key][1] / rows[f"{PAPER} [numba] ({key.rsplit('(', 1)[1]}"][1]

    if opts.json:
        print(
            json.dumps(
                {
                    "load_average": [load_before, " ".join(f"{x:.2f}" for x in os.getloadavg())],
                    **{
                        k: {"wall_ms": w, "cpu_ms": c, "cpu_x_paper_numba": compiled_ratio(k)}
                        for k, (w, c) in rows.items()
                    },
                }
            )
        )
        return
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"criteria on {cfg0.name}: {len(steps)} recorded steps (lookahead: every {every or '–'}), medians per step;"
        f" load average before the run {load_before}, after {load}"
    )
    print(f"{'':42s} {'wall ms':>9s} {'× paper':>8s} {'cpu ms':>9s} {'× paper':>8s} {'cpu × paper [numba]':>20s}")
    for k, (w, c) in rows.items():
        print(f"  {k:40s} {w:9.2f} {w / paper[0]:8.2f} {c:9.2f} {c / paper[1]:8.2f} {compiled_ratio(k):20.2f}")


if __name__ == "__main__":
    with threadpool_limits(limits=1):
        main(sys.argv[1:])
