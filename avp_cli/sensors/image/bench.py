"""The image experiment's planned-step benchmark: the update of a view's real matches plus the sparse
criterion's scores, on both backends in the same run (`avp bench IMAGE_CONFIG`, `benchmarks/bench_images.py`).

The beliefs are those of random trials after one and two distinct ring views (truth, condition variant and
views drawn from ``default_rng([seed, trial])``; each view's grid matches thinned to ``running.kept_matches``),
so a step is timed on the states a trial meets. Times are wall ms per step (median, p90) and CPU ms, in one
process; the kernels are compiled or loaded before timing.
"""

from __future__ import annotations

import copy
import time
from typing import TypedDict

import numpy as np


class _Times(TypedDict):
    """One backend's timings: per step the update's and the scores' wall seconds, and the CPU seconds in all."""

    update: list[float]
    scores: list[float]
    cpu: float


def draw_trial(cfg, sensor, rng: np.random.Generator) -> tuple[int, np.ndarray, int]:
    """(object, pose (x m, y m, θ rad), condition variant) of a random trial drawn from `rng`."""
    obj = int(rng.integers(len(cfg.objects)))
    region = cfg.trials.true_pose_region
    state = np.array([rng.uniform(*region["x"]), rng.uniform(*region["y"]), rng.uniform(0, 2 * np.pi)])
    return obj, state, sensor.draw_variant(rng)


def planning_steps(cfg, sensor, trials: int) -> dict:
    """Time 2 × `trials` planned steps on numba and numpy (module docstring) → a JSON-ready dict: per backend
    ``step_ms`` (median), ``step_ms_p90``, ``update_ms``, ``scores_ms`` (medians) and ``cpu_ms`` (mean), and
    ``types``, ``candidates``, ``tables_s`` / ``tables_mb`` (the criterion's azimuth tables), ``outcomes``
    (selected (type, candidate) pairs per step, mean), ``steps`` and ``cpu_ratio`` (numpy ÷ numba)."""
    from avp_cli.planning.methods import Method
    from avp_cli.sensors.image.trials import ImageTrialSetup

    setup = ImageTrialSetup(cfg, sensor, backend="numba")
    t0 = time.perf_counter()
    crit = setup.sparse_criterion
    tables_s = time.perf_counter() - t0
    reference = copy.copy(crit)
    reference.backend = "numpy"
    method = Method("gmm", "planned", crit.name)
    crit.scores(setup.estimator(method))  # compile or load the kernels before timing
    rows: dict[str, _Times] = {b: {"update": [], "scores": [], "cpu": 0.0} for b in ("numba", "numpy")}
    selected = []
    for trial in range(trials):
        rng = np.random.default_rng([cfg.seed, trial])
        obj, state, variant = draw_trial(cfg, sensor, rng)
        views = [int(v) for v in rng.permutation(len(sensor.viewpoints))[:2]]
        observed = [
            sensor.thinned(sensor.observe(obj, state, sensor.viewpoints[v], variant), rng, cfg.running.kept_matches)
            for v in views
        ]
        for backend, criterion in (("numba", crit), ("numpy", reference)):
            setup.backend = backend
            est = setup.estimator(method)
            r = rows[backend]
            for v, obs in zip(views, observed, strict=True):
                c0, t0 = time.process_time(), time.perf_counter()
                est.update(v, obs)
                t1 = time.perf_counter()
                criterion.scores(est)
                r["update"].append(t1 - t0)
                r["scores"].append(time.perf_counter() - t1)
                r["cpu"] += time.process_time() - c0
                if backend == "numba":
                    selected.append(int((crit.outcomes_of(*est.padded()).types >= 0).sum()))
    out = {
        "config": cfg.name,
        "types": int(crit.tables.shape[-1]),
        "candidates": len(sensor.viewpoints),
        "tables_s": tables_s,
        "tables_mb": crit.tables.nbytes / 1e6,
        "steps": len(selected),
        "outcomes": float(np.mean(selected)) if selected else 0.0,
    }
    for backend, r in rows.items():
        step = np.add(r["update"], r["scores"]) * 1e3
        out[backend] = {
            "step_ms": float(np.median(step)),
            "step_ms_p90": float(np.percentile(step, 90)),
            "update_ms": float(np.median(r["update"]) * 1e3),
            "scores_ms": float(np.median(r["scores"]) * 1e3),
            "cpu_ms": r["cpu"] / len(step) * 1e3,
        }
    out["cpu_ratio"] = rows["numpy"]["cpu"] / rows["numba"]["cpu"]
    return out


def format_planning(res: dict) -> str:
    """`planning_steps`'s figures as text."""
    lines = [
        f"planning: {res['types']} feature types (target ≥ 3,000), {res['candidates']} candidates; criterion "
        f"tables built in {res['tables_s']:.1f} s ({res['tables_mb']:.0f} MB); {res['outcomes']:.0f} (type, "
        f"candidate) outcomes per step; {res['steps']} steps:"
    ]
    for backend in ("numba", "numpy"):
        r = res[backend]
        lines.append(
            f"  {backend:>5}: planned step (update + scores) median {r['step_ms']:.1f} ms, p90 "
            f"{r['step_ms_p90']:.1f} ms (target ≤ 20 ms); update {r['update_ms']:.1f} ms, scores "
            f"{r['scores_ms']:.1f} ms; {r['cpu_ms']:.1f} CPU ms per step"
        )
    lines.append(f"  numpy ÷ numba CPU time per step: {res['cpu_ratio']:.2f}")
    return "\n".join(lines)
