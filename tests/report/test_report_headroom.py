"""The headroom table: each planner's share of the oracle's gain over random, by hand on a small table and end
to end from `avp run-trials --strategy oracle` to `avp report`'s headroom.csv and HTML page."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.report.stats import headroom, ratio_ci


def _rows(strategy: str, planner: str, views: list[int], threshold: float = 17.5) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "config": "c",
            "estimator": "gmm",
            "strategy": strategy,
            "planner": planner,
            "stop_angular_std_deg": threshold,
            "trial": np.arange(len(views)),
            "views": views,
        }
    )


def test_the_share_is_the_planners_saving_over_the_oracles_on_the_same_trials():
    random, oracle, planned = [10, 8, 12, 6, 9], [4, 4, 5, 3, 4], [7, 6, 9, 5, 8]
    df = pd.concat(
        [
            _rows("random", "random", random),
            _rows("oracle", "oracle", oracle),
            _rows("planned", "merged_upper_bound", planned),
            _rows("planned", "expected_entropy", planned[:3]),  # fewer trials: only those three pair up
            _rows("random", "random", random, threshold=27.5),  # no oracle at 27.5°: no row
        ]
    )
    t = headroom(df).set_index("planner")
    assert list(t.index) == ["expected_entropy", "merged_upper_bound"] and (t["stop_angular_std_deg"] == 17.5).all()
    row = t.loc["merged_upper_bound"]
    assert row["pairs"] == 5 and row["mean_views_random"] == 9 and row["mean_views_oracle"] == 4
    assert row["share"] == pytest.approx((9 - 7) / (9 - 4), abs=1e-15)  # 0.4 of the 5 views the oracle saves
    assert row["oracle_ratio"] == pytest.approx(4 / 9, abs=1e-15) and row["ratio"] == pytest.approx(7 / 9, abs=1e-15)
    assert row["share_ci_low"] < row["share"] < row["share_ci_high"]
    r, o, p = (np.array(x, dtype=float) for x in (random, oracle, planned))
    assert (row["share_ci_low"], row["share_ci_high"]) == pytest.approx(ratio_ci(r - p, r - o)[1:], abs=1e-15)
    three = t.loc["expected_entropy"]
    assert three["pairs"] == 3 and three["share"] == pytest.approx((10 - 7.333333333333333) / (10 - 4.333333333333333))
    assert headroom(pd.concat([_rows("random", "random", random), _rows("planned", "x", planned)])).empty


def test_report_of_an_oracle_run_writes_the_headroom_table(tiny_two_objects, tmp_path):
    t = tiny_two_objects
    out = tmp_path / "runs.csv"
    run = ["run-trials", str(t.config_path), "--likelihoods", str(t.likelihoods), "--trials", "12", "--workers", "1"]
    strategies = ["--strategy", "random", "--strategy", "planned", "--strategy", "oracle"]
    result = CliRunner().invoke(app, [*run, *strategies, "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    report = CliRunner().invoke(app, ["report", str(out), "--out", str(tmp_path / "rep"), "--html"])
    assert report.exit_code == 0, report.output
    rows = pd.read_csv(out)
    room = pd.read_csv(tmp_path / "rep" / "headroom.csv")
    assert len(room) == rows["stop_angular_std_deg"].nunique()
    for _, h in room.iterrows():
        at = rows[rows["stop_angular_std_deg"] == h["stop_angular_std_deg"]]
        mean = at.groupby("strategy")["views"].mean()
        assert h["mean_views_oracle"] == pytest.approx(mean["oracle"], abs=1e-12)
        want = (mean["random"] - mean["planned"]) / (mean["random"] - mean["oracle"])
        assert h["share"] == pytest.approx(want, abs=1e-12)
    assert "## Headroom" in report.stdout and "gmm oracle (knows the truth)" in report.stdout
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "Headroom" in page and "knows the truth" in page
