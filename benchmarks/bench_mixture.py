"""Benchmarks of the core mixture operations (D = 3 with one periodic dimension), then numpy vs the numba
kernels on recorded steps of planned octagon trials (needs `make likelihoods`; `--likelihoods PATH`
for another file): update of one step, the planner's scores, merged moments and the mode, with ratios.

Prints median wall times; `--json` prints one JSON object. Not a test: the figures go in the notes.
"""

from __future__ import annotations

import json
import sys
import time
import timeit
from pathlib import Path

import numpy as np

from avp_cli.core import entropy
from avp_cli.core.arrays import merged_moments, product
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering import backend
from avp_cli.planning import gmm_entropy

PERIODIC = np.array([False, False, True])


def random_mixture(k: int, rng: np.random.Generator, scale: float = 1.0) -> GaussianMixture:
    a = rng.normal(size=(k, 3, 3)) * 0.3 * scale
    cov = a @ np.swapaxes(a, 1, 2) + np.diag([0.05, 0.05, 0.05])
    means = np.column_stack([rng.uniform(-1, 1, (k, 2)), rng.uniform(0, 2 * np.pi, k)])
    return GaussianMixture(rng.uniform(0.1, 1.0, k), means, cov, PERIODIC)


def median_ms(fn, number: int = 50, repeat: int = 15) -> float:
    fn()
    times = timeit.repeat(fn, number=number, repeat=repeat)
    return 1e3 * float(np.median(times)) / number


def main() -> None:
    rng = np.random.default_rng(0)
    prior = random_mixture(20, rng)
    lik = random_mixture(4, rng, scale=2.0)
    cands = [random_mixture(4, rng, scale=2.0) for _ in range(10)]
    lw2 = np.stack([c.log_weights for c in cands])
    m2 = np.stack([c.means for c in cands])
    c2 = np.stack([c.covariances for c in cands])
    big = random_mixture(100, rng, scale=0.5)

    def batched():
        lw, m, c, _ = product(prior.log_weights, prior.means, prior.covariances, lw2, m2, c2, PERIODIC)
        return entropy.batched_merged_upper_bound(lw, m, c, PERIODIC)

    rows = {
        "product_20x4_ms": median_ms(lambda: prior.product(lik)),
        "batched_product_10x(20x4)_plus_merged_upper_bound_ms": median_ms(batched),
        "reduced_100_to_20_ms": median_ms(lambda: big.reduced(20, 1e-4, 0.5)),
        "merged_moments_100_ms": median_ms(
            lambda: merged_moments(big.log_weights, big.means, big.covariances, PERIODIC)
        ),
        "merged_upper_bound_100_ms": median_ms(lambda: entropy.merged_upper_bound(big)),
        "huber_upper_bound_100_ms": median_ms(lambda: entropy.huber_upper_bound(big)),
        "huber_lower_bound_100_ms": median_ms(lambda: entropy.huber_lower_bound(big), number=10),
        "monte_carlo_100_n1000_ms": median_ms(
            lambda: entropy.monte_carlo(big, 1000, np.random.default_rng(1)), number=5
        ),
    }
    targets = {
        "batched_product_10x(20x4)_plus_merged_upper_bound_ms": 0.5,
        "reduced_100_to_20_ms": 0.5,
    }
    kernels = kernel_rows(_option("--likelihoods", "data/likelihoods/octagon.npz"), int(_option("--steps", "60")))
    if "--json" in sys.argv:
        print(json.dumps({**rows, "kernels": kernels}))
        return
    print(f"{'operation (D=3, one periodic dim)':58s} {'median ms':>10s} {'target':>8s}")
    for name, value in rows.items():
        t = targets.get(name)
        print(f"{name:58s} {value:10.4f} {f'≤ {t:.1f}' if t else '':>8s}")
    if "note" in kernels:
        print(kernels["note"])
        return
    print(
        f"\nkernels on {kernels['steps']} recorded octagon steps (median ms per call; warm_up "
        f"{kernels['warm_up_s']:.2f} s, cache hits {kernels['cache_hits']})"
    )
    print(f"{'function':40s} {'numpy':>9s} {'numba':>9s} {'ratio':>7s}")
    for name, (t_np, t_nb) in kernels["ms"].items():
        print(f"{name:40s} {t_np:9.4f} {t_nb:9.4f} {t_np / t_nb:7.1f}")


def _option(name: str, default: str) -> str:
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


def kernel_rows(likelihoods: str, n_steps: int) -> dict:
    """numpy and numba median ms per call of each backend function over recorded planned steps."""
    from avp_cli import kernels
    from avp_cli.config.load import load_config
    from avp_cli.models.likelihood import LikelihoodTable
    from avp_cli.run.trials import TrialSetup
    from avp_cli.studies.benchmark import record_steps

    if not Path(likelihoods).is_file():
        return {"note": f"(no {likelihoods}: run `make likelihoods` for the numpy vs numba figures)"}
    t0 = time.perf_counter()
    hits = kernels.warm_up()
    warm = time.perf_counter() - t0
    cfg = load_config("configs/octagon.yaml")
    table = LikelihoodTable.load(likelihoods)
    f = cfg.filter
    reduction, cap = (f.max_components, f.prune_below, f.merge_distance), f.max_components
    steps = record_steps(TrialSetup.build(cfg, table), n_steps)
    states = [backend.BeliefArrays.from_belief(s.belief) for s in steps]
    after = [
        backend.gmm_update(x, table, s.viewpoint, s.detected, reduction, "numpy")
        for x, s in zip(states, steps, strict=True)
    ]
    calls = {
        "gmm_update (update + reduction of a step)": lambda b, i: backend.gmm_update(
            states[i], table, steps[i].viewpoint, steps[i].detected, reduction, b
        ),
        "planner_scores (all 10 viewpoints)": lambda b, i: gmm_entropy.planner_scores(after[i], table, cap, backend=b),
        "merged (eq. 9 per class)": lambda b, i: backend.merged(after[i], b),
        "mode": lambda b, i: backend.mode(after[i], 0, b),
    }
    ms = {}
    for name, call in calls.items():
        per = {b: [] for b in ("numpy", "numba")}
        for i in range(len(steps)):
            for b in per:
                per[b].append(median_ms(lambda b=b, i=i, call=call: call(b, i), number=3, repeat=3))
        ms[name] = (float(np.median(per["numpy"])), float(np.median(per["numba"])))
    return {"steps": len(steps), "warm_up_s": warm, "cache_hits": int(sum(hits.values())), "ms": ms}


if __name__ == "__main__":
    main()
