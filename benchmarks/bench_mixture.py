"""Benchmarks of the core mixture operations (issue 2): D = 3 with one periodic dimension.

Prints median wall times; `--json` prints one JSON object. Not a test: the figures go in the notes.
"""

from __future__ import annotations

import json
import sys
import timeit

import numpy as np

from avp_cli import entropy
from avp_cli.arrays import merged_moments, product
from avp_cli.mixture import GaussianMixture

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
        lw, m, c = product(prior.log_weights, prior.means, prior.covariances, lw2, m2, c2, PERIODIC)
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
    if "--json" in sys.argv:
        print(json.dumps(rows))
        return
    print(f"{'operation (D=3, one periodic dim)':58s} {'median ms':>10s} {'target':>8s}")
    for name, value in rows.items():
        t = targets.get(name)
        print(f"{name:58s} {value:10.4f} {f'≤ {t:.1f}' if t else '':>8s}")


if __name__ == "__main__":
    main()
