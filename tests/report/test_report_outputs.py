"""The report's outputs: confidence intervals that stay in their quantity's range and are "n too small" below
`MIN_CI_N` trials; spreadsheet formulas in text cells neutralised; work linear in the groups."""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pandas as pd
import pytest
from helpers import DATA
from helpers.report_data import row, small_table
from scipy import stats
from typer.testing import CliRunner

from avp_cli import report as rep
from avp_cli.cli.main import app
from avp_cli.report.stats import MIN_CI_N
from avp_cli.report.trends import MAX_THRESHOLD_PANELS, many_thresholds

runner = CliRunner()


def _table(views_random, views_planned, config="octagon", thresholds=(17.5,), **kw):
    rows = []
    for thr in thresholds:
        for t, (r, p) in enumerate(zip(views_random, views_planned, strict=True)):
            rows.append(row(config, "gmm", "random", "random", thr, t, r, **kw))
            rows.append(row(config, "gmm", "planned", "merged_upper_bound", thr, t, p, **kw))
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------- intervals


def test_two_trials_print_n_too_small_not_a_negative_interval(tmp_path):
    """Views 1 and 12: the t-interval would be 6.50 [−63.4, 76.4]."""
    _table([1, 12], [2, 3]).to_csv(tmp_path / "r.csv", index=False)
    res = runner.invoke(app, ["report", str(tmp_path / "r.csv")])
    assert res.exit_code == 0, res.output
    assert "| octagon | gmm random | 17.5 | 2 | 6.50 (n too small) |" in res.stdout
    assert "[-" not in res.stdout
    data = json.loads(runner.invoke(app, ["report", str(tmp_path / "r.csv"), "-f", "json"]).stdout)
    assert data["table1"][0]["mean_views"] == 6.5 and data["table1"][0]["views_ci_low"] is None
    assert data["paired"][0]["difference_ci_low"] is None
    back = pd.read_csv(io.StringIO(runner.invoke(app, ["report", str(tmp_path / "r.csv"), "-f", "csv"]).stdout))
    assert back["views_ci_low"].isna().all() and back["views_ci_high"].isna().all()  # empty cells


def test_an_interval_near_a_bound_is_clipped_to_it():
    """Five trials, views 1, 1, 1, 1, 9: the t-interval reaches below 1 view; the angular errors' above 180°."""
    views = [1, 1, 1, 1, 9]
    angles = [179.0, 179.5, 100.0, 180.0, 178.0]
    df = pd.concat(
        [
            _table(views, views).iloc[[i]].assign(angular_error_deg=a)
            for i, a in zip(range(0, 10, 2), angles, strict=True)
        ],
        ignore_index=True,
    )
    df = pd.concat([df.assign(**{"planner.revisit_penalty": "0"})[["planner.revisit_penalty", *df.columns]]])
    mean, low, high = stats.tmean(views), *stats.t.interval(0.95, 4, loc=np.mean(views), scale=stats.sem(views))
    assert low < 1 < high
    t = rep.table1(df)
    assert (t["views_ci_low"].iloc[0], t["views_ci_high"].iloc[0]) == (1.0, pytest.approx(high))
    assert rep.mean_ci(views) == (pytest.approx(mean), pytest.approx(low), pytest.approx(high))  # unclipped
    df.attrs["swept"] = ["planner.revisit_penalty"]
    s = rep.sweep_table(df.assign(base_config="octagon"))
    a_low, a_high = stats.t.interval(0.95, 4, loc=np.mean(angles), scale=stats.sem(angles))
    assert a_high > 180 and s["angular_error_ci_high"].iloc[0] == 180.0
    assert s["angular_error_ci_low"].iloc[0] == pytest.approx(a_low)


def test_intervals_far_from_the_bounds_are_the_t_interval_unchanged(tmp_path):
    """The recorded 50-trial run: every Table I interval is exactly Student's t-interval of the views."""

    recorded = DATA / "octagon_50_trials.csv"
    df = rep.load_results([recorded])
    t = rep.table1(df)
    for _, r in t.iterrows():
        v = df[(df["strategy"] == r["strategy"]) & (df["stop_angular_std_deg"] == r["stop_angular_std_deg"])]["views"]
        n = len(v)
        half = stats.t.ppf(0.975, n - 1) * v.std(ddof=1) / math.sqrt(n)
        assert n >= MIN_CI_N and r["views_ci_low"] == v.mean() - half and r["views_ci_high"] == v.mean() + half


# --------------------------------------------------------------------------------------------- formulas

FORMULA = "=cmd|' /C calc'!A0"


@pytest.mark.parametrize("name", [FORMULA, "+1+2", "-2+3", "@SUM(A1)", "\tx"])
def test_formula_text_cells_are_neutralised_in_csv_and_escaped_in_markdown(tmp_path, name):
    small_table().assign(config=name).to_csv(tmp_path / "r.csv", index=False)
    out = tmp_path / "out"
    res = runner.invoke(app, ["report", str(tmp_path / "r.csv"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    for csv_text in (
        (out / "table1.csv").read_text(),
        (out / "paired.csv").read_text(),
        runner.invoke(app, ["report", str(tmp_path / "r.csv"), "-f", "csv"]).stdout,
    ):
        back = pd.read_csv(io.StringIO(csv_text), keep_default_na=False)
        assert set(back["config"]) == {"'" + name}
    md = (out / "table1.md").read_text()
    shown = "\\" + name.replace("|", "\\|").replace("\t", " ").replace("\r", " ")
    assert f"| {shown} | gmm random |" in md


def test_numbers_stay_numbers_in_csv(tmp_path):
    """A negative number in a numeric column, or a swept value -0.5 in a text column, is not prefixed."""
    df = small_table()
    df.insert(0, "planner.revisit_penalty", "-0.5")
    df.to_csv(tmp_path / "r.csv", index=False)
    out = tmp_path / "out"
    assert runner.invoke(app, ["report", str(tmp_path / "r.csv"), "--out", str(out)]).exit_code == 0
    paired = pd.read_csv(out / "paired.csv")
    assert paired["mean_difference"].iloc[0] == -2.0  # a number, read back as one
    sweep = pd.read_csv(out / "sweep.csv", dtype=str)
    assert set(sweep["planner.revisit_penalty"]) == {"-0.5"}
    assert rep.render(rep.report_tables(df.drop(columns="planner.revisit_penalty")), "csv").count("'") == 0


# --------------------------------------------------------------------------------------------- linear work


def _many(thresholds: int) -> pd.DataFrame:
    return _table([5, 7, 9], [3, 5, 7], thresholds=[5 + 0.25 * i for i in range(thresholds)])


def test_groups_are_found_in_one_pass_whatever_their_number(monkeypatch):
    """No per-group scan of the whole table: the count of DataFrame-wide comparisons does not grow with the
    number of groups (it did: one per group, each over every row)."""
    counts, calls = [], []
    original = pd.DataFrame.__eq__

    def counted(self, other):
        calls.append(len(self))
        return original(self, other)

    for n in (4, 60):
        calls.clear()
        monkeypatch.setattr(pd.DataFrame, "__eq__", counted)
        tables = rep.report_tables(_many(n))
        monkeypatch.setattr(pd.DataFrame, "__eq__", original)
        assert len(tables["table1"]) == 2 * n and len(tables["paired"]) == n
        counts.append(len(calls))
    assert counts[0] == counts[1]


def test_iter_groups_yields_each_groups_rows_in_file_order():
    df = _many(7).sample(frac=1.0, random_state=0)
    seen = []
    for key, g in rep.iter_groups(df):
        expected = df[(df["strategy"] == key["strategy"]) & (df["stop_angular_std_deg"] == key["stop_angular_std_deg"])]
        assert list(g.index) == list(expected.index)
        seen += list(g.index)
    assert sorted(seen) == sorted(df.index)


def test_many_thresholds_draw_a_bounded_number_of_panels(tmp_path, monkeypatch):
    """Past `MAX_THRESHOLD_PANELS` thresholds the views and errors figures draw against the threshold: a
    panel per config (two for the errors), not one per threshold (240 thresholds took minutes)."""
    from matplotlib.figure import Figure

    axes = []
    original = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, path, **kw: axes.append(len(self.axes)) or None)
    df = _many(MAX_THRESHOLD_PANELS + 1)
    assert many_thresholds(df) and not many_thresholds(_many(MAX_THRESHOLD_PANELS))
    rep.figure_views(df, tmp_path / "v.png")
    rep.figure_errors(df, tmp_path / "e.png")
    assert axes == [1, 2]
    rep.figure_views(_many(MAX_THRESHOLD_PANELS), tmp_path / "v.png")
    assert axes[-1] == MAX_THRESHOLD_PANELS
    monkeypatch.setattr(Figure, "savefig", original)
    rep.figure_views(df, tmp_path / "v.png")
    rep.figure_errors(df, tmp_path / "e.png")
    assert (tmp_path / "v.png").stat().st_size > 0 and (tmp_path / "e.png").stat().st_size > 0
