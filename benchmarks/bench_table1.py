"""The Table I protocol (`make table1`'s run-trials: 1000 trials × {random, planned} × {17.5°, 27.5°}) on each
backend, alternating for a few rounds, with its wall and CPU seconds and the rows compared.

    python benchmarks/bench_table1.py [--trials 1000] [--rounds 3] [--workers 2]

The numba kernels are compiled (or loaded from numba's disk cache) before timing. Wall times are of whole
`avp` commands; "trials" is the run's own wall from its provenance (no interpreter start-up). Not a test.
Needs `make likelihoods` (data/likelihoods/octagon.npz).
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

from bench_cluster import CPU, _median, run_wall, timed

CONFIG = "configs/octagon.yaml"
DISCRETE = ("strategy", "stop_angular_std_deg", "trial", "views", "viewpoint_sequence", "est_object", "stopped_by")


def discrete(path: Path) -> list[tuple]:
    with path.open(newline="") as f:
        return [tuple(r[c] for c in DISCRETE) for r in csv.DictReader(f)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    from avp_cli import kernels

    kernels.warm_up()
    walls: dict[str, list[float]] = {"numba": [], "numpy": []}
    runs: dict[str, list[float]] = {"numba": [], "numpy": []}
    cpu: dict[str, list[float]] = {"numba": [], "numpy": []}
    with tempfile.TemporaryDirectory() as tmp:
        outs = {b: Path(tmp) / f"{b}.csv" for b in walls}
        for _ in range(a.rounds):
            for b, out in outs.items():
                walls[b].append(
                    timed(
                        [
                            "run-trials",
                            CONFIG,
                            "--trials",
                            str(a.trials),
                            "--workers",
                            str(a.workers),
                            "--backend",
                            b,
                            "--no-progress",
                            "--force",
                            "--out",
                            str(out),
                        ]
                    )
                )
                runs[b].append(run_wall(out))
                cpu[b].append(CPU[-1])
        same = discrete(outs["numba"]) == discrete(outs["numpy"])
    print(
        f"Table I protocol: {a.trials} trials × 4 strategy/threshold, --workers {a.workers}, {a.rounds} alternating "
        f"rounds (median [all])"
    )
    for b in walls:
        print(
            f"  --backend {b:5s}: {_median(walls[b]):6.1f} s wall {[round(w, 1) for w in walls[b]]}, trials "
            f"{_median(runs[b]):.1f} s, CPU {_median(cpu[b]):.1f} s"
        )
    print(
        f"  numpy / numba: {_median(walls['numpy']) / _median(walls['numba']):.1f}× wall, "
        f"{_median(cpu['numpy']) / _median(cpu['numba']):.1f}× CPU; views, sequences, classes, stops identical: "
        f"{same}"
    )


if __name__ == "__main__":
    main()
