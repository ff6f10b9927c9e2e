"""Regression: 50 paired trials of `configs/octagon.yaml` reproduce the rows recorded before the restructuring.

`tests/data/octagon_50_trials.csv` was written by `avp run-trials configs/octagon.yaml --trials 50
--workers 2` with the code as it was before (see tests/data/README.md); every reproducible column must
come out the same: exactly for the discrete ones, within 1e-9 for the floats, on both backends.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from helpers import ROOT

from avp_cli.config.load import load_config
from avp_cli.filtering.backend import BACKENDS
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.methods import Method
from avp_cli.run.records import TIMING_COLUMNS, result_row
from avp_cli.run.runner import run_trials
from avp_cli.run.trials import TrialSetup, run_trial_thresholds
from avp_cli.sensors.synthetic.training import train_likelihoods

RECORDED = ROOT / "tests" / "data" / "octagon_50_trials.csv"
EXACT = [
    "config",
    "estimator",
    "strategy",
    "planner",
    "stop_angular_std_deg",
    "trial",
    "true_object",
    "est_object",
    "class_correct",
    "views",
    "viewpoint_sequence",
    "stopped_by",
]
KEY = ["strategy", "estimator", "planner", "stop_angular_std_deg", "trial"]


@pytest.fixture(scope="module")
def octagon(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("regression")
    cfg = load_config(ROOT / "configs" / "octagon.yaml")
    lik = tmp / "octagon.npz"
    train_likelihoods(cfg).save(lik)
    return cfg, lik, tmp


@pytest.fixture(scope="module", params=BACKENDS)
def rerun(request, octagon):
    """The 200 rows on each backend: numpy through `run_trials` and its two workers, numba from the trial
    loop in this process (same trials, methods and thresholds)."""
    cfg, lik, tmp = octagon
    if request.param == "numpy":
        out = tmp / "octagon.csv"
        run_trials(cfg, lik, config_path=ROOT / "configs" / "octagon.yaml", trials=50, workers=2, out=out)
        return pd.read_csv(out).sort_values(KEY, ignore_index=True)
    setup = TrialSetup.build(cfg, LikelihoodTable.load(lik), request.param)
    thresholds = cfg.trials.stop.angular_std_deg
    rows = [
        result_row(cfg, o)
        for trial in range(50)
        for strategy in ("random", "planned")
        for o in run_trial_thresholds(setup, trial, Method("gmm", strategy), thresholds)
    ]
    return pd.DataFrame(rows).sort_values(KEY, ignore_index=True)


def test_same_rows_as_before(rerun):
    before = pd.read_csv(RECORDED).sort_values(KEY, ignore_index=True)
    assert set(before.columns) <= set(rerun.columns)  # later versions may add columns
    assert len(rerun) == len(before) == 200
    pd.testing.assert_frame_equal(rerun[EXACT], before[EXACT])
    floats = [c for c in before.columns if c not in EXACT and c not in TIMING_COLUMNS and c != "config_hash"]
    assert len(floats) == 12  # true, est, est_std × (x, y, θ); class probability; two errors
    np.testing.assert_allclose(rerun[floats].to_numpy(float), before[floats].to_numpy(float), rtol=0, atol=1e-9)
