"""The table-top kind through the commands: `avp train-likelihoods`, `run-trials` and `report` on a small
config, its own results columns (class and stable pose apart) and nothing added to the synthetic kind's."""

from __future__ import annotations

import copy
import csv

import numpy as np
import pytest
import yaml
from helpers import ROOT
from helpers.tiny_run import tiny_config_dict
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.schema import Config
from avp_cli.run.records import result_columns
from avp_cli.sensors import kinds
from avp_cli.sensors.tabletop.kind import EXTRA_COLUMNS

BASE = yaml.safe_load((ROOT / "configs" / "tabletop.yaml").read_text())


def small_dict() -> dict:
    """The shipped config with 2 objects, one ring of 8 and short training and trials."""
    data = copy.deepcopy(BASE)
    data["name"] = "tabletop_small"
    data["objects"] = data["objects"][:2]
    data["viewpoints"]["hemisphere"] = {"radius_m": 1.0, "elevations_deg": [30, 60], "per_ring": 4}
    data["likelihood"] = {"samples": 2000, "max_components": 2}
    data["trials"]["max_views"] = 4
    return data


def _invoke(args):
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return res


def test_the_synthetic_kinds_columns_are_unchanged():
    cols = result_columns(Config.model_validate(tiny_config_dict()))
    assert not set(EXTRA_COLUMNS) & set(cols) and cols[-1] == "path_length_m"


@pytest.mark.slow
def test_the_tabletop_kind_runs_through_train_run_trials_and_report(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(small_dict(), sort_keys=False))
    lik, out = tmp_path / "t.npz", tmp_path / "t.csv"
    res = _invoke(["train-likelihoods", str(path), "--out", str(lik)])
    assert f"wrote {lik}" in res.output and "fits (config hash" in res.output
    cfg = kinds.load(path)
    args = ["run-trials", str(path), "--likelihoods", str(lik), "--trials", "3", "--workers", "1", "--out", str(out)]
    _invoke([*args, "--no-progress", "--backend", "numpy"])
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == result_columns(cfg) and list(rows[0])[-len(EXTRA_COLUMNS) :] == list(EXTRA_COLUMNS)
    assert len(rows) == 3 * 2 * 2  # trials × strategies × thresholds
    setup = kinds.KINDS["tabletop"].setup(cfg, None)
    for r in rows:
        assert r["true_object"] == f"{r['true_class']}@{r['true_rest']}"
        assert r["est_object"] == f"{r['est_class']}@{r['est_rest']}"
        assert r["object_correct"] == str(r["true_class"] == r["est_class"])
        truth = setup.draw_truth(np.random.default_rng([cfg.seed, int(r["trial"])]))  # the trial's first draws
        assert cfg.object_names[truth.object_index] == r["true_object"]
        assert float(r["true_z"]) == pytest.approx(truth.pose[2], abs=1e-12)
        assert r["viewpoint_sequence"].split("-")[0] == str(truth.start_viewpoint)
        seq = [int(v) for v in r["viewpoint_sequence"].split("-")]
        assert float(r["path_length_m"]) == pytest.approx(setup.path_length(seq), abs=1e-9)
    res = _invoke(["report", str(out)])
    header = next(line for line in res.stdout.splitlines() if line.startswith("| config | method |"))
    assert "| class accuracy | object class accuracy |" in header
