"""How much any planner could save on each config, and how much of it each planner takes: one line per config ×
filter × threshold from the results of runs with the oracle (`avp report`'s headroom table, compacted).

    for c in configs/octagon.yaml configs/zoo/*.yaml; do
      avp sweep $c --set filter.negative_information=false,true --trials 500 --strategy random \\
        --strategy planned --strategy oracle --planner merged_upper_bound --planner expected_entropy \\
        --planner stop_expected_entropy --planner mutual_information --out results/headroom/$(basename $c .yaml).csv
    done
    python benchmarks/headroom.py results/headroom/*.csv

Prints a markdown table: random's and the oracle's mean views, oracle × random, and each planner's share of
the oracle's gain (random − planner) / (random − oracle) with its 95 % CI, all on the same filter and trials.
Not a test.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from avp_cli.report import load_results
from avp_cli.report.stats import headroom


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path, help="results CSVs of runs or sweeps with --strategy oracle")
    a = ap.parse_args()
    table = headroom(load_results(a.results))
    planners = list(dict.fromkeys(table["planner"]))
    head = ["config", "threshold (°)", "pairs", "random", "oracle", "oracle × random", *planners]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for (config, thr), g in table.groupby(["config", "stop_angular_std_deg"], sort=False):
        first = g.iloc[0]
        cells = [
            str(config),
            f"{thr:g}",
            str(first["pairs"]),
            f"{first['mean_views_random']:.2f}",
            f"{first['mean_views_oracle']:.2f}",
            f"{first['oracle_ratio']:.2f}",
        ]
        by = g.set_index("planner")
        for p in planners:
            r = by.loc[p] if p in by.index else None
            cells.append("" if r is None else f"{r['share']:.2f} [{r['share_ci_low']:.2f}, {r['share_ci_high']:.2f}]")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
