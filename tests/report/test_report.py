"""`avp report`: statistics against hand computations, rendering, figures, and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from helpers.report_data import make_run, resolved_config, small_table
from scipy import integrate, stats
from typer.testing import CliRunner

from avp_cli import report as rep
from avp_cli.cli.main import app

# --------------------------------------------------------------------------------------------- statistics


def test_mean_ci_matches_hand_computed_t_interval():
    # views 3, 5, 7, 9: mean 6, s² = (9 + 1 + 1 + 9) / 3 = 20/3, t_{0.975, 3} = 3.182446305
    mean, low, high = rep.mean_ci([3, 5, 7, 9])
    half = 3.182446305 * math.sqrt(20 / 3) / math.sqrt(4)
    assert mean == pytest.approx(6.0)
    assert half == pytest.approx(4.10850, abs=1e-4)
    assert (low, high) == (pytest.approx(6 - half, abs=1e-8), pytest.approx(6 + half, abs=1e-8))


def test_mean_ci_degenerate_cases():
    assert rep.mean_ci([4.0])[0] == 4.0 and math.isnan(rep.mean_ci([4.0])[1])
    assert rep.mean_ci([2, 2, 2]) == (2.0, 2.0, 2.0)


def test_table1_on_small_table():
    t = rep.table1(small_table()).set_index("strategy")
    planned, random = t.loc["planned"], t.loc["random"]
    assert planned["trials"] == 4 and planned["mean_views"] == pytest.approx(6.0)
    assert math.isnan(planned["views_ci_low"]) and math.isnan(planned["views_ci_high"])  # 4 < MIN_CI_N trials
    assert random["mean_views"] == pytest.approx(8.0)
    assert planned["mean_translational_error_m"] == pytest.approx(0.25)
    assert planned["mean_angular_error_deg"] == pytest.approx((2 + 4 + 6 + 170) / 4)
    assert planned["class_accuracy"] == pytest.approx(0.75)
    assert random["share_max_views"] == pytest.approx(0.25) and planned["share_max_views"] == 0
    assert list(t.index) == ["random", "planned"]  # random first, as in the paper


def test_accuracy_table_quantiles_flips_and_calibration():
    df = small_table()
    # planned: est_std_x = 0.2, so |true_x − est_x| = 0.1 is within 2σ; make trial 0's x miss (0.5 > 0.4)
    # and trial 2's angle miss (|350 − 5| wrapped = 15° > 2·5°) while wrapping 359 vs 1 stays inside.
    sel = df["strategy"] == "planned"
    df.loc[sel & (df["trial"] == 0), "est_x"] = 0.5
    df.loc[sel, "est_std_theta_deg"] = 5.0
    df.loc[sel, ["true_theta_deg", "est_theta_deg"]] = [[359.0, 1.0], [10.0, 12.0], [350.0, 5.0], [0, 0]]
    a = rep.accuracy_table(df).set_index("strategy").loc["planned"]
    assert a["median_translational_error_m"] == pytest.approx(0.25)
    assert a["p90_translational_error_m"] == pytest.approx(np.quantile([0.1, 0.2, 0.3, 0.4], 0.9))
    assert a["p90_translational_error_m"] == pytest.approx(0.37)  # 0.3 + 0.7·(0.4 − 0.3), linear
    assert a["median_angular_error_deg"] == pytest.approx(5.0)
    assert a["share_flipped"] == pytest.approx(0.25)
    assert a["within_2sigma_x"] == pytest.approx(0.75)
    assert a["within_2sigma_y"] == pytest.approx(1.0)
    assert a["within_2sigma_theta"] == pytest.approx(0.75)
    assert a["within_2sigma_joint"] == pytest.approx(0.5)  # trials 1 and 3


def test_paired_comparison_against_hand_values_and_scipy():
    df = small_table()
    # planned − random per trial = [-2, -2, -2, -2] → make them distinct: [-2, -1, -4, -3]
    df.loc[(df["strategy"] == "planned"), "views"] = [3, 6, 5, 8]
    p = rep.paired_comparison(df)
    assert len(p) == 1
    row = p.iloc[0]
    d = np.array([3 - 5, 6 - 7, 5 - 9, 8 - 11], dtype=float)  # -2, -1, -4, -3
    # mean −2.5, s² = (0.25 + 2.25 + 2.25 + 0.25) / 3 = 5/3
    half = 3.182446305 * math.sqrt(5 / 3) / 2
    assert row["pairs"] == 4
    assert row["mean_difference"] == pytest.approx(-2.5)
    assert math.isnan(row["difference_ci_low"]) and math.isnan(row["difference_ci_high"])  # 4 < MIN_CI_N pairs
    assert rep.mean_ci(d) == (pytest.approx(-2.5), pytest.approx(-2.5 - half), pytest.approx(-2.5 + half))
    # all four differences negative and distinct: exact two-sided p = 2 · (1/2⁴) = 0.125
    assert row["wilcoxon_p"] == pytest.approx(0.125)
    assert row["wilcoxon_p"] == pytest.approx(stats.wilcoxon(d).pvalue)
    assert row["ratio"] == pytest.approx(5.5 / 8.0)
    assert row["baseline_estimator"] == "gmm"


def test_wilcoxon_exact_value_and_all_zero_differences():
    assert rep.wilcoxon_p([-1, -2, -3, -4, -5]) == pytest.approx(2 / 2**5)
    d = [1.0, -2.0, 3.5, 4.0, -0.5, 6.0, 7.0]
    assert rep.wilcoxon_p(d) == pytest.approx(stats.wilcoxon(d).pvalue)
    assert rep.wilcoxon_p([0, 0, 0]) == 1.0
    df = small_table()
    df.loc[df["strategy"] == "planned", "views"] = [5, 7, 9, 11]  # identical to random
    row = rep.paired_comparison(df).iloc[0]
    assert row["wilcoxon_p"] == 1.0 and row["mean_difference"] == 0.0 and row["ratio"] == 1.0


def test_paired_comparison_matches_trials_and_prefers_same_estimator():
    df = small_table()
    particles = df.copy()
    particles["estimator"] = "particles"
    particles.loc[particles["strategy"] == "random", "views"] = [10, 10, 10, 10]
    both = pd.concat([df, particles[particles["trial"] != 0]], ignore_index=True)
    # a planned particles row for trial 0 with no random particles partner for trial 0
    both = pd.concat([both, particles[(particles["trial"] == 0) & (particles["strategy"] == "planned")]])
    p = rep.paired_comparison(both).set_index("estimator")
    assert p.loc["particles", "baseline_estimator"] == "particles"
    assert p.loc["particles", "pairs"] == 3  # trial 0 has no random particles row
    assert p.loc["particles", "mean_views_random"] == pytest.approx(10.0)
    # an estimator without a random row of its own is compared with the gmm random
    mi = df[df["strategy"] == "planned"].assign(estimator="mc", planner="mutual_information")
    p2 = rep.paired_comparison(pd.concat([df, mi])).set_index("estimator")
    assert p2.loc["mc", "baseline_estimator"] == "gmm"


def test_paper_columns_match_strategy_and_threshold():
    df = small_table()
    t = rep.table1(df, paper=True).set_index("strategy")
    assert t.loc["random", "paper_mean_views"] == 8.03 and t.loc["planned", "paper_mean_views"] == 6.92
    assert t.loc["planned", "paper_angular_error_deg"] == 5.93
    other = rep.table1(df.assign(stop_angular_std_deg=20.0), paper=True)
    assert other["paper_mean_views"].isna().all()
    p = rep.paired_comparison(df, paper=True).iloc[0]
    assert p["paper_mean_difference"] == pytest.approx(6.92 - 8.03)
    assert p["paper_ratio"] == pytest.approx(6.92 / 8.03)


def test_marginals_integrate_to_one_and_match_a_reference():
    w = np.array([0.3, 0.7])
    mu = np.array([[0.0, 0.5, 3.0], [1.0, -0.5, 6.0]])  # second angle beyond 2π: wrapped
    cov = np.array([np.diag([0.3, 0.2, 0.5]), [[0.4, 0.1, 0.0], [0.1, 0.3, 0.0], [0.0, 0.0, 2.0]]])
    total, _ = integrate.quad(lambda t: rep.angular_marginal(w, mu, cov, np.array([t]))[0], 0, 2 * np.pi, limit=200)
    assert total == pytest.approx(1.0, abs=1e-6)
    pts = np.array([[0.2, 0.1], [1.0, -1.0]])
    ref = sum(wk * stats.multivariate_normal(mu[k, :2], cov[k, :2, :2]).pdf(pts) for k, wk in enumerate(w))
    np.testing.assert_allclose(rep.xy_marginal(w, mu, cov, pts), ref, rtol=1e-10)


# --------------------------------------------------------------------------------------------- rendering


def test_render_formats():
    tables = rep.report_tables(small_table(), paper=True)
    md = rep.render(tables, "markdown")
    assert "| octagon | gmm random | 17.5 | 4 | 8.00 (n too small) |" in md
    assert "paper views" in md and "| 8.03 |" in md
    assert "Wilcoxon p" in md
    csv_text = rep.render(tables, "csv")
    back = pd.read_csv(pd.io.common.StringIO(csv_text))
    assert len(back) == 2 and {"mean_views", "within_2sigma_joint", "paper_mean_views"} <= set(back.columns)
    data = json.loads(rep.render(tables, "json"))
    assert set(data) == {"table1", "accuracy", "paired"}
    assert data["table1"][0]["mean_views"] == pytest.approx(8.0)
    one = rep.report_tables(small_table()[small_table()["trial"] == 0])
    assert json.loads(rep.render(one, "json"))["table1"][0]["views_ci_low"] is None  # NaN → null


def test_markdown_columns_follow_each_tables_spec():
    df = small_table()
    guess = rep.constant_guess(df, {"octagon": resolved_config()})
    tables = rep.report_tables(df, paper=True, guess=guess)
    header, rows = rep.markdown_rows("table1", tables["table1"])
    assert header == [
        "config",
        "method",
        "threshold (°)",
        "trials",
        "mean views (95 % CI)",
        "transl. error (m)",
        "angular error (°)",
        "guess transl. (m)",
        "guess angular (°)",
        "class accuracy",
        "stopped by max_views",
        "step ms (median)",
        "paper views",
        "paper transl. (m)",
        "paper angular (°)",
    ]
    # every truth of small_table is (0, 0, 180°), the prior mean: the constant guess is exact
    assert rows[1][:9] == [
        "octagon",
        "gmm planned/merged_upper_bound",
        "17.5",
        "4",
        rows[1][4],
        "0.25",
        "45.50",
        "0.00",
        "0.00",
    ]
    plain = rep.report_tables(df)
    assert rep.markdown_rows("table1", plain["table1"])[0] == header[:7] + header[9:12]
    assert rep.markdown_rows("paired", plain["paired"])[0][-2:] == ["Wilcoxon p", "ratio"]
    assert rep.markdown_rows("paired", tables["paired"])[0][-2:] == ["paper Δ views", "paper ratio"]
    assert len(rep.markdown_rows("accuracy", tables["accuracy"])[0]) == 13
    odd = pd.DataFrame({"a": [1], "b": ["x"]})  # a table without a spec shows its columns as they are
    assert rep.markdown_rows("other", odd) == (["a", "b"], [["1", "x"]])
    md = rep.render({"table1": tables["table1"]}, notes={"table1": ["first", "second"]})
    assert md.endswith(" |\n\n- first.\n- second.\n")


# --------------------------------------------------------------------------------------------- figures


def test_every_figure_is_written_and_non_empty(tmp_path):
    results, steps = make_run(tmp_path / "run", trials=4)
    df = rep.load_results([results])
    s = rep.load_steps(steps, df)
    paths = rep.write_figures(df, s, tmp_path / "out", configs=rep.load_configs([results]))
    names = sorted(p.name for p in paths)
    assert names == ["errors.png", "figure4.png", "figure5.png", "views.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_figures_without_config_or_steps(tmp_path):
    results, steps = make_run(tmp_path / "run", trials=2, with_config=False)
    df = rep.load_results([results])
    assert rep.load_configs([results]) == {}
    paths = rep.write_figures(df, rep.load_steps(steps, df), tmp_path / "out", trial=1)
    assert all(p.stat().st_size > 10_000 for p in paths) and len(paths) == 4
    assert [p.name for p in rep.write_figures(df, None, tmp_path / "out2")] == ["views.png", "errors.png"]


# --------------------------------------------------------------------------------------------- CLI

runner = CliRunner()


def test_cli_prints_tables_and_writes_outputs(tmp_path):
    results, steps = make_run(tmp_path / "run", trials=4)
    out = tmp_path / "out"
    res = runner.invoke(app, ["report", str(results), "--steps", str(steps), "--out", str(out), "--paper"])
    assert res.exit_code == 0, res.output
    assert "## Table I" in res.stdout and "Paired comparison" in res.stdout and "8.03" in res.stdout
    assert "wrote" not in res.stdout
    for name in ("table1.md", "table1.csv", "paired.csv", "views.png", "errors.png", "figure4.png", "figure5.png"):
        assert (out / name).stat().st_size > 0
        assert f"wrote {out / name}" in res.stderr
    assert (out / "table1.md").read_text() == res.stdout  # the file holds what was printed


def test_cli_replaces_an_earlier_report_only_with_force(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=3)
    out = tmp_path / "out"
    assert runner.invoke(app, ["report", str(results), "--out", str(out)]).exit_code == 0
    before = (out / "table1.md").read_bytes()
    (out / "table1.md").write_text("kept")
    res = runner.invoke(app, ["report", str(results), "--out", str(out)])
    assert res.exit_code == 2 and "add --force to overwrite it" in res.stderr and res.stdout == ""
    assert (out / "table1.md").read_text() == "kept"
    assert runner.invoke(app, ["report", str(results), "--out", str(out), "--force"]).exit_code == 0
    assert (out / "table1.md").read_bytes() == before


def test_cli_formats(tmp_path):
    results, _ = make_run(tmp_path, trials=3)
    res = runner.invoke(app, ["report", str(results), "--format", "json"])
    assert res.exit_code == 0
    assert len(json.loads(res.stdout)["table1"]) == 4
    res = runner.invoke(app, ["report", str(results), "--format", "csv"])
    assert res.exit_code == 0
    assert len(pd.read_csv(pd.io.common.StringIO(res.stdout))) == 4
    assert "note: --format csv" in res.stderr
    res = runner.invoke(app, ["report", str(results), "--format", "xml"])
    assert res.exit_code == 2


def test_cli_help():
    res = runner.invoke(app, ["report", "--help"])
    assert res.exit_code == 0
    for option in ("--steps", "--out", "--format", "--paper", "--trial"):
        assert option in res.stdout
