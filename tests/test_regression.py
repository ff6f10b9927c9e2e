"""50 paired octagon trials against the results written by the code before the restructuring.

`tests/data/octagon_50_trials.csv` is `avp run-trials configs/octagon.yaml --trials 50 --workers 2` (random
and planned, 17.5° and 27.5°); the trials are rerun from freshly trained likelihoods and every reproducible
column must match: the discrete ones exactly, the floats within 1e-9.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from avp_cli.config import load_config
from avp_cli.runner import run_trials
from avp_cli.training import train_likelihoods
from avp_cli.trials import TIMING_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "octagon_50_trials.csv"
KEYS = ["estimator", "strategy", "planner", "stop_angular_std_deg", "trial"]
EXACT = ["true_object", "est_object", "class_correct", "views", "viewpoint_sequence", "stopped_by"]


@pytest.fixture(scope="module")
def octagon_likelihoods(tmp_path_factory):
    cfg = load_config(ROOT / "configs" / "octagon.yaml")
    path = tmp_path_factory.mktemp("octagon") / "octagon.npz"
    train_likelihoods(cfg).save(path)
    return cfg, path


@pytest.mark.slow
def test_octagon_50_trials_match_the_recorded_results(octagon_likelihoods, tmp_path):
    cfg, lik = octagon_likelihoods
    out = tmp_path / "octagon.csv"
    run_trials(cfg, lik, config_path="configs/octagon.yaml", trials=50, workers=2, out=out)
    want = pd.read_csv(REFERENCE, keep_default_na=False).sort_values(KEYS).reset_index(drop=True)
    got = pd.read_csv(out, keep_default_na=False).sort_values(KEYS).reset_index(drop=True)
    assert list(got.columns) == list(want.columns)
    assert len(got) == len(want) == 200
    assert got[KEYS].equals(want[KEYS])
    for col in EXACT:
        diff = np.flatnonzero(got[col].to_numpy() != want[col].to_numpy())
        assert diff.size == 0, f"{col} differs in rows {want.loc[diff, KEYS].to_dict('records')[:5]}"
    floats = [c for c in want.columns if c not in KEYS + EXACT + list(TIMING_COLUMNS) and want[c].dtype == float]
    assert "est_theta_deg" in floats and "translational_error_m" in floats
    for col in floats:
        err = np.abs(got[col].to_numpy() - want[col].to_numpy())
        assert err.max() <= 1e-9, f"{col}: max |Δ| {err.max():.3g} in trial {want.loc[int(np.argmax(err)), KEYS].to_dict()}"
    assert (got["config_hash"] == want["config_hash"]).all()
