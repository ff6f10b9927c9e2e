"""`avp report`: statistics against hand computations, input validation, figures, and the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy import integrate, stats
from typer.testing import CliRunner

from avp_cli import report as rep
from avp_cli.cli import app
from avp_cli.errors import UserError

RING = 10
RADIUS = 2.5


# --------------------------------------------------------------------------------------------- fixtures


def _row(config, estimator, strategy, planner, thr, trial, views, **kw):
    row = {
        "config": config, "estimator": estimator, "strategy": strategy, "planner": planner,
        "stop_angular_std_deg": thr, "trial": trial, "true_object": "octagon", "true_x": 0.0,
        "true_y": 0.0, "true_theta_deg": 180.0, "est_object": "octagon", "est_class_probability": 0.99,
        "est_x": 0.1, "est_y": 0.0, "est_theta_deg": 185.0, "est_std_x": 0.2, "est_std_y": 0.2,
        "est_std_theta_deg": 10.0, "class_correct": True, "views": views, "viewpoint_sequence": "1-2",
        "translational_error_m": 0.1, "angular_error_deg": 5.0, "stopped_by": "threshold",
        "step_ms_median": 0.5, "step_ms_max": 1.0,
    }  # fmt: skip
    row.update(kw)
    return row


def small_table() -> pd.DataFrame:
    """Four trials at one threshold: random needs 5, 7, 9, 11 views; planned 3, 5, 7, 9 ... minus a bit."""
    rows = []
    random_views = [5, 7, 9, 11]
    planned_views = [3, 5, 7, 9]
    for t, (r, p) in enumerate(zip(random_views, planned_views, strict=True)):
        rows.append(_row("octagon", "gmm", "random", "random", 17.5, t, r,
                         stopped_by="max_views" if t == 3 else "threshold"))  # fmt: skip
        rows.append(_row("octagon", "gmm", "planned", "merged_upper_bound", 17.5, t, p,
                         translational_error_m=[0.1, 0.2, 0.3, 0.4][t],
                         angular_error_deg=[2.0, 4.0, 6.0, 170.0][t],
                         class_correct=t != 1))  # fmt: skip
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


def make_run(directory: Path, trials: int = 5, config: str = "octagon", seed: int = 0, with_config=True):
    """Write a small synthetic `results.csv`, `steps.csv` and `results.config.yaml`; return their paths."""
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
                rows.append(_row(
                    config, est, strategy, planner, thr, trial, views,
                    true_x=true[0], true_y=true[1], true_theta_deg=true[2],
                    est_x=true[0] + err[0], est_y=true[1] + err[1], est_theta_deg=(true[2] + ang) % 360,
                    est_std_x=0.3, est_std_y=0.3, est_std_theta_deg=thr * 0.9,
                    viewpoint_sequence="-".join(map(str, seq)),
                    translational_error_m=float(np.hypot(*err)),
                    angular_error_deg=float(abs(rep.wrapped_deg(ang))),
                    stopped_by="max_views" if views >= 8 else "threshold",
                ))  # fmt: skip
                for step, vp in enumerate(seq, start=1):
                    g = _pose_gaussian(rng, true, step)
                    p = min(0.5 + 0.1 * step, 0.99)
                    steps.append({
                        "config": config, "estimator": est, "strategy": strategy, "planner": planner,
                        "stop_angular_std_deg": thr, "trial": trial, "step": step, "viewpoint": vp,
                        "viewpoint_x": vp_xy[vp, 0], "viewpoint_y": vp_xy[vp, 1],
                        "viewpoint_heading_deg": headings[vp],
                        "detected": ";".join(f for f in ("green", "cross") if rng.random() < 0.6),
                        "class_probabilities": json.dumps({"octagon": p, "decoy": 1 - p}),
                        "mean_x": g["means"][0][0], "mean_y": g["means"][0][1],
                        "mean_theta_deg": math.degrees(g["means"][0][2]),
                        "std_x": 1.2 / math.sqrt(step), "std_y": 1.0 / math.sqrt(step),
                        "std_theta_deg": max(150.0 / step, 8.0), "entropy": 1.0 / step, "step_ms": 0.4,
                        "posterior": json.dumps([
                            {"object": "octagon", "probability": p, **g},
                            {"object": "decoy", "probability": 1 - p, **_pose_gaussian(rng, (1, 1, 0), 1)},
                        ]),
                    })  # fmt: skip
    directory.mkdir(parents=True, exist_ok=True)
    results_path, steps_path = directory / "results.csv", directory / "steps.csv"
    pd.DataFrame(rows).to_csv(results_path, index=False)
    pd.DataFrame(steps).to_csv(steps_path, index=False)
    if with_config:
        cfg = {
            "name": config,
            "viewpoints": {"ring": {"count": RING, "radius": RADIUS, "center": [0, 0]}},
            "objects": [{"name": "octagon", "prism": {"sides": 8, "circumradius": 0.3}},
                        {"name": "decoy", "prism": {"sides": 4, "circumradius": 0.3}}],
        }  # fmt: skip
        (directory / "results.config.yaml").write_text(yaml.safe_dump(cfg))
    return results_path, steps_path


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
    half = 3.182446305 * math.sqrt(20 / 3) / 2
    assert planned["views_ci_low"] == pytest.approx(6 - half, abs=1e-8)
    assert planned["views_ci_high"] == pytest.approx(6 + half, abs=1e-8)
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
    assert row["difference_ci_low"] == pytest.approx(-2.5 - half, abs=1e-8)
    assert row["difference_ci_high"] == pytest.approx(-2.5 + half, abs=1e-8)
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
    total, _ = integrate.quad(
        lambda t: rep.angular_marginal(w, mu, cov, np.array([t]))[0], 0, 2 * np.pi, limit=200
    )
    assert total == pytest.approx(1.0, abs=1e-6)
    pts = np.array([[0.2, 0.1], [1.0, -1.0]])
    ref = sum(
        wk * stats.multivariate_normal(mu[k, :2], cov[k, :2, :2]).pdf(pts) for k, wk in enumerate(w)
    )
    np.testing.assert_allclose(rep.xy_marginal(w, mu, cov, pts), ref, rtol=1e-10)


# --------------------------------------------------------------------------------------------- input errors


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match=r"results file .*nope\.csv does not exist"):
        rep.load_results([tmp_path / "nope.csv"])


def test_empty_csv_and_header_only(tmp_path):
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(UserError, match=r"empty\.csv is empty"):
        rep.load_results([tmp_path / "empty.csv"])
    (tmp_path / "header.csv").write_text(",".join(rep.RESULTS_COLUMNS) + "\n")
    with pytest.raises(UserError, match="has a header but no rows"):
        rep.load_results([tmp_path / "header.csv"])


def test_missing_columns_are_named_exactly(tmp_path):
    df = small_table().drop(columns=["views", "angular_error_deg"])
    df.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(UserError) as err:
        rep.load_results([tmp_path / "r.csv"])
    message = str(err.value)
    assert "lacks the required columns views, angular_error_deg;" in message
    listed = message.split("required columns ")[1].split(";")[0].split(", ")
    assert listed == ["views", "angular_error_deg"]


def test_optional_method_columns_default(tmp_path):
    small_table().drop(columns=["estimator", "planner"]).to_csv(tmp_path / "r.csv", index=False)
    df = rep.load_results([tmp_path / "r.csv"])
    assert set(df["estimator"]) == {"gmm"}
    assert set(df["planner"]) == {"random", "planned"}


def test_non_numeric_and_bad_bool(tmp_path):
    df = small_table()
    df["views"] = df["views"].astype(object)
    df.loc[2, "views"] = "many"
    df.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(UserError, match=r"column views must be numeric, row 4 has 'many'"):
        rep.load_results([tmp_path / "r.csv"])
    df = small_table()
    df["class_correct"] = df["class_correct"].astype(object)
    df.loc[0, "class_correct"] = "maybe"
    df.to_csv(tmp_path / "b.csv", index=False)
    with pytest.raises(UserError, match="class_correct must be True or False, found 'maybe'"):
        rep.load_results([tmp_path / "b.csv"])


def test_duplicate_trials_across_files(tmp_path):
    small_table().to_csv(tmp_path / "a.csv", index=False)
    small_table().to_csv(tmp_path / "b.csv", index=False)
    expected = r"trial 0 of config octagon, gmm random, threshold 17.5° appears more than once"
    with pytest.raises(UserError, match=expected):
        rep.load_results([tmp_path / "a.csv", tmp_path / "b.csv"])


def test_several_files_are_grouped_by_config(tmp_path):
    small_table().to_csv(tmp_path / "a.csv", index=False)
    small_table().assign(config="two_objects").to_csv(tmp_path / "b.csv", index=False)
    df = rep.load_results([tmp_path / "a.csv", tmp_path / "b.csv"])
    t = rep.table1(df)
    assert list(t["config"]) == ["octagon", "octagon", "two_objects", "two_objects"]
    assert len(rep.paired_comparison(df)) == 2


def test_steps_of_another_config_or_other_trials(tmp_path):
    results, steps = make_run(tmp_path, trials=3)
    df = rep.load_results([results])
    s = pd.read_csv(steps)
    s.assign(config="other").to_csv(tmp_path / "s1.csv", index=False)
    expected = "steps file .*s1.csv is of config other but the results are of octagon"
    with pytest.raises(UserError, match=expected):
        rep.load_steps(tmp_path / "s1.csv", df)
    s.assign(trial=s["trial"] + 10).to_csv(tmp_path / "s2.csv", index=False)
    with pytest.raises(UserError, match=r"trial\(s\) that are not in the results, e.g. trial 10"):
        rep.load_steps(tmp_path / "s2.csv", df)
    s.drop(columns=["posterior"]).to_csv(tmp_path / "s3.csv", index=False)
    with pytest.raises(UserError, match="lacks the required column posterior;"):
        rep.load_steps(tmp_path / "s3.csv", df)


def test_select_trial_default_and_missing(tmp_path):
    results, steps = make_run(tmp_path, trials=3)
    df = rep.load_results([results])
    s = rep.load_steps(steps, df)
    ts = rep.select_trial(df, s)
    assert ts.key["strategy"] == "planned" and ts.key["trial"] == 0
    assert ts.key["stop_angular_std_deg"] == 17.5
    assert list(ts.steps["step"]) == list(range(1, len(ts.steps) + 1))
    assert len(ts.steps) == ts.result["views"]
    assert rep.select_trial(df, s, 2).key["trial"] == 2
    with pytest.raises(UserError, match="trial 7 is not in the steps file; it has trials 0, 1, 2"):
        rep.select_trial(df, s, 7)


# --------------------------------------------------------------------------------------------- rendering


def test_render_formats():
    tables = rep.report_tables(small_table(), paper=True)
    md = rep.render(tables, "markdown")
    assert "| octagon | gmm random | 17.5 | 4 | 8.00 [" in md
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
    for name in ("table1.md", "table1.csv", "paired.csv", "views.png", "errors.png", "figure4.png",
                 "figure5.png"):  # fmt: skip
        assert (out / name).stat().st_size > 0
        assert f"wrote {out / name}" in res.stderr
    assert (out / "table1.md").read_text() == res.stdout  # the file holds what was printed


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


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("missing", "does not exist"),
        ("empty", "is empty"),
        ("columns", "lacks the required column stopped_by;"),
        ("steps_config", "is of config other"),
        ("trial", "trial 99 is not in the steps file"),
        ("trial_without_steps", "--trial chooses the trial of Figures 4 and 5 and needs --steps"),
    ],
)
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, setup, message):
    results, steps = make_run(tmp_path / "run", trials=2)
    args = ["report", str(results), "--steps", str(steps)]
    if setup == "missing":
        args[1] = str(tmp_path / "missing.csv")
    elif setup == "empty":
        (tmp_path / "empty.csv").write_text("")
        args[1] = str(tmp_path / "empty.csv")
    elif setup == "columns":
        pd.read_csv(results).drop(columns=["stopped_by"]).to_csv(results, index=False)
    elif setup == "steps_config":
        pd.read_csv(steps).assign(config="other").to_csv(steps, index=False)
    elif setup == "trial":
        args += ["--trial", "99"]
    elif setup == "trial_without_steps":
        args = ["report", str(results), "--trial", "1"]
    out = tmp_path / "out"
    res = runner.invoke(app, args + ["--out", str(out)])
    assert res.exit_code == 2
    assert res.stderr.startswith("error: ") and message in res.stderr
    assert "Traceback" not in res.output
    assert res.stdout == ""
    assert not out.exists()


def test_cli_help():
    res = runner.invoke(app, ["report", "--help"])
    assert res.exit_code == 0
    for option in ("--steps", "--out", "--format", "--paper", "--trial"):
        assert option in res.stdout
