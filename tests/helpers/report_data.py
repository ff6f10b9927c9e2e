"""Synthetic results and steps files for the report tests (shared by the `test_report*` modules)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from typer.testing import CliRunner

from avp_cli.cli.main import app

RING = 10
RADIUS = 2.5
MAX_VIEWS = 20  # trials.max_views of the resolved config
HASH = "0042424242424242"  # all digits with leading zeros: read as a number, it would no longer match


def row(config, estimator, strategy, planner, thr, trial, views, **kw):
    """One results row with plausible values; `kw` overrides columns."""
    r = {
        "config": config,
        "config_hash": HASH,
        "estimator": estimator,
        "strategy": strategy,
        "planner": planner,
        "stop_angular_std_deg": thr,
        "trial": trial,
        "true_object": "octagon",
        "true_x": 0.0,
        "true_y": 0.0,
        "true_theta_deg": 180.0,
        "est_object": "octagon",
        "est_class_probability": 0.99,
        "est_x": 0.1,
        "est_y": 0.0,
        "est_theta_deg": 185.0,
        "est_std_x": 0.2,
        "est_std_y": 0.2,
        "est_std_theta_deg": 10.0,
        "class_correct": True,
        "views": views,
        "viewpoint_sequence": "1-2",
        "translational_error_m": 0.1,
        "angular_error_deg": 5.0,
        "stopped_by": "threshold",
        "step_ms_median": 0.5,
        "step_ms_max": 1.0,
    }
    r.update(kw)
    return r


def small_table() -> pd.DataFrame:
    """Four trials at one threshold: random needs 5, 7, 9, 11 views; planned 3, 5, 7, 9."""
    rows = []
    random_views = [5, 7, 9, 11]
    planned_views = [3, 5, 7, 9]
    for t, (r, p) in enumerate(zip(random_views, planned_views, strict=True)):
        rows.append(
            row("octagon", "gmm", "random", "random", 17.5, t, r, stopped_by="max_views" if t == 3 else "threshold")
        )
        rows.append(
            row(
                "octagon",
                "gmm",
                "planned",
                "merged_upper_bound",
                17.5,
                t,
                p,
                translational_error_m=[0.1, 0.2, 0.3, 0.4][t],
                angular_error_deg=[2.0, 4.0, 6.0, 170.0][t],
                class_correct=t != 1,
            )
        )
    return pd.DataFrame(rows)


def _pose_gaussian(rng, true, step):
    """A two-component posterior that narrows around the truth as steps go on (theta in radians)."""
    sx = 1.2 / math.sqrt(step)
    st = math.radians(max(150.0 / step, 8.0))
    m1 = [true[0] + rng.normal(0, sx / 3), true[1] + rng.normal(0, sx / 3), math.radians(true[2]) + 0.1]
    m2 = [true[0] + 0.6 / step, true[1] - 0.5 / step, math.radians(true[2]) + math.pi]
    cov = np.diag([sx**2, (0.8 * sx) ** 2, st**2]).tolist()
    w2 = 0.4 / step
    return {"weights": [1 - w2, w2], "means": [m1, m2], "covariances": [cov, cov]}


def resolved_config(config: str = "octagon", prior_mean=None) -> dict:
    """The parts of a resolved config that the report reads."""
    return {
        "name": config,
        "state": {
            "dims": [
                {"name": "x", "kind": "linear"},
                {"name": "y", "kind": "linear"},
                {"name": "theta", "kind": "angular"},
            ]
        },
        "prior": {
            "mean": prior_mean or {"x": 0.0, "y": 0.0, "theta": 180.0},
            "std": {"x": 1.0, "y": 1.0, "theta": 180.0},
        },
        "trials": {"max_views": MAX_VIEWS},
        "viewpoints": {"ring": {"count": RING, "radius": RADIUS, "center": [0, 0]}},
        "objects": [
            {"name": "octagon", "prism": {"sides": 8, "circumradius": 0.3}},
            {"name": "decoy", "prism": {"sides": 4, "circumradius": 0.3}},
        ],
    }


def make_run(directory: Path, trials: int = 5, config: str = "octagon", seed: int = 0, with_config=True):
    """Write a small synthetic `results.csv`, `steps.csv` and `results.csv.config.yaml`; return their paths."""
    rng = np.random.default_rng(seed)
    angles = 2 * np.pi * np.arange(RING) / RING
    vp_xy = np.column_stack([RADIUS * np.cos(angles), RADIUS * np.sin(angles)])
    headings = np.rad2deg(angles + np.pi) % 360
    rows, steps = [], []
    methods = [("gmm", "random", "random"), ("gmm", "planned", "merged_upper_bound")]
    for trial in range(trials):
        true = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(0, 360))
        start = int(rng.integers(RING))
        for thr in (17.5, 27.5):
            for est, strategy, planner in methods:
                views = int(rng.integers(3, 7)) + (2 if strategy == "random" else 0)
                others = [v for v in range(RING) if v != start]
                seq = [start] + [int(v) for v in rng.choice(others, views - 1)]
                err = rng.normal(0, 0.3, 2)
                ang = rng.normal(0, 6.0) + (180.0 if rng.random() < 0.1 else 0.0)  # some flips
                rows.append(
                    row(
                        config,
                        est,
                        strategy,
                        planner,
                        thr,
                        trial,
                        views,
                        true_x=true[0],
                        true_y=true[1],
                        true_theta_deg=true[2],
                        est_x=true[0] + err[0],
                        est_y=true[1] + err[1],
                        est_theta_deg=(true[2] + ang) % 360,
                        est_std_x=0.3,
                        est_std_y=0.3,
                        est_std_theta_deg=thr * 0.9,
                        viewpoint_sequence="-".join(map(str, seq)),
                        translational_error_m=float(np.hypot(*err)),
                        angular_error_deg=float(abs((ang + 180.0) % 360.0 - 180.0)),
                        stopped_by="max_views" if views >= 8 else "threshold",
                    )
                )
                for step, vp in enumerate(seq, start=1):
                    g = _pose_gaussian(rng, true, step)
                    p = min(0.5 + 0.1 * step, 0.99)
                    steps.append(
                        {
                            "config": config,
                            "config_hash": HASH,
                            "estimator": est,
                            "strategy": strategy,
                            "planner": planner,
                            "stop_angular_std_deg": thr,
                            "trial": trial,
                            "step": step,
                            "viewpoint": vp,
                            "viewpoint_x": vp_xy[vp, 0],
                            "viewpoint_y": vp_xy[vp, 1],
                            "viewpoint_heading_deg": headings[vp],
                            "detected": ";".join(f for f in ("green", "cross") if rng.random() < 0.6),
                            "class_probabilities": json.dumps({"octagon": p, "decoy": 1 - p}),
                            "mean_x": g["means"][0][0],
                            "mean_y": g["means"][0][1],
                            "mean_theta_deg": math.degrees(g["means"][0][2]),
                            "std_x": 1.2 / math.sqrt(step),
                            "std_y": 1.0 / math.sqrt(step),
                            "std_theta_deg": max(150.0 / step, 8.0),
                            "entropy": 1.0 / step,
                            "step_ms": 0.4,
                            "posterior": json.dumps(
                                [
                                    {"object": "octagon", "probability": p, **g},
                                    {"object": "decoy", "probability": 1 - p, **_pose_gaussian(rng, (1, 1, 0), 1)},
                                ]
                            ),
                        }
                    )
    directory.mkdir(parents=True, exist_ok=True)
    results_path, steps_path = directory / "results.csv", directory / "steps.csv"
    pd.DataFrame(rows).to_csv(results_path, index=False)
    pd.DataFrame(steps).to_csv(steps_path, index=False)
    if with_config:
        (directory / "results.csv.config.yaml").write_text(yaml.safe_dump(resolved_config(config)))
    return results_path, steps_path


# ------------------------------------------------------------------------------------------------ CLI


def digest(*paths: Path) -> list[str]:
    """SHA-256 of each file ("dir" for a directory)."""
    return [hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir" for p in paths]


def assert_refused(tmp_path: Path, args: list[str], message: str, inputs: tuple[Path, ...]) -> str:
    """Run `avp report ARGS --out OUT`; assert exit 2, the message, nothing on stdout or written, inputs kept."""
    before = digest(*inputs)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["report", *args, "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.stderr.startswith("error: ") and message in res.stderr, res.stderr
    assert "Traceback" not in res.output
    assert res.stdout == ""
    assert not out.exists()
    assert digest(*inputs) == before
    return res.stderr


def assert_bad_cell_refused(tmp_path: Path, in_steps: bool, row: int, column: str, value: str, problem: str) -> None:
    """A `make_run` of 2 trials with one cell of its results (or, `in_steps`, its steps) file set to `value`:
    `avp report` (with ``--steps``) refuses it with ``FILE: line N: COLUMN: PROBLEM, found 'VALUE'``."""
    results, steps = make_run(tmp_path / "run", trials=2)
    edited = steps if in_steps else results
    line = edit_cell(edited, row, column, value)
    inputs = (results, steps) if in_steps else (results,)
    args = [str(results), "--steps", str(steps)] if in_steps else [str(results)]
    assert_refused(tmp_path, args, f"{edited}: line {line}: {column}: {problem}, found {value!r}", inputs)


def edit_cell(path: Path, row: int, column: str, value: str) -> int:
    """Replace one cell of a CSV written by `make_run` (one line per row); return its line number."""
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    df.loc[row, column] = value
    df.to_csv(path, index=False)
    return row + 2
