"""The constant-guess baseline of the report against closed forms, numerical integration and hand values."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers.report_data import make_run, resolved_config, row
from scipy import integrate
from typer.testing import CliRunner

from avp_cli import report as rep
from avp_cli.cli.main import app


def _uniform_trials(n: int, seed: int = 1, half: float = 0.5) -> pd.DataFrame:
    """n trials with truths uniform on the square [−half, half]² and θ uniform, random and planned rows."""
    rng = np.random.default_rng(seed)
    x, y, t = rng.uniform(-half, half, n), rng.uniform(-half, half, n), rng.uniform(0, 360, n)
    rows = [
        row("octagon", "gmm", strategy, strategy, 17.5, i, 5, true_x=x[i], true_y=y[i], true_theta_deg=t[i])
        for i in range(n)
        for strategy in ("random", "planned")
    ]
    return pd.DataFrame(rows)


def _guess_row(df: pd.DataFrame, configs: dict) -> pd.Series:
    guess = rep.constant_guess(df, configs)
    t = rep.table1(df, guess=guess.errors)
    return t.set_index("strategy").loc["planned"]


def test_the_unit_square_around_the_prior_mean_matches_the_closed_form():
    """E|p| for p uniform on [−½, ½]²: (√2 + asinh 1)/6 ≈ 0.3826 m; a uniform angle is 90° off on average."""
    n = 20_000
    df = _uniform_trials(n)
    errors = rep.constant_guess(df, {"octagon": resolved_config()}).errors
    closed = (math.sqrt(2) + math.asinh(1)) / 6
    assert closed == pytest.approx(0.38260, abs=1e-5)
    transl = errors["guess_translational_error_m"]
    angular = errors["guess_angular_error_deg"]
    se_t = transl.std() / math.sqrt(len(transl) / 2)  # the rows come in pairs of one truth
    se_a = angular.std() / math.sqrt(len(angular) / 2)
    row = _guess_row(df, {"octagon": resolved_config()})
    assert row["guess_translational_error_m"] == pytest.approx(closed, abs=4 * se_t)
    assert row["guess_angular_error_deg"] == pytest.approx(90.0, abs=4 * se_a)
    assert 4 * se_t < 0.005 and 4 * se_a < 1.5  # the tolerances are tight enough to catch a wrong guess


def test_an_off_centre_prior_mean_matches_numerical_integration():
    mean = {"x": 0.3, "y": -0.2, "theta": 30.0}
    df = _uniform_trials(20_000, seed=2)
    ref, _ = integrate.dblquad(lambda y, x: math.hypot(x - 0.3, y + 0.2), -0.5, 0.5, -0.5, 0.5)
    errors = rep.constant_guess(df, {"octagon": resolved_config(prior_mean=mean)}).errors
    se = errors["guess_translational_error_m"].std() / math.sqrt(20_000)
    row = _guess_row(df, {"octagon": resolved_config(prior_mean=mean)})
    assert row["guess_translational_error_m"] == pytest.approx(ref, abs=4 * se)
    assert abs(ref - (math.sqrt(2) + math.asinh(1)) / 6) > 10 * se  # distinguishable from the centred guess


def test_angular_error_wraps_across_zero_by_hand():
    thetas = [350.0, 10.0, 200.0, 30.0]
    df = pd.DataFrame(
        [
            row("c", "gmm", "random", "random", 20.0, i, 3, true_x=0.3 * i, true_y=-0.4 * i, true_theta_deg=t)
            for i, t in enumerate(thetas)
        ]
    )
    cfg = resolved_config("c", prior_mean={"x": 0.0, "y": 0.0, "theta": 0.0})
    errors = rep.constant_guess(df, {"c": cfg}).errors
    np.testing.assert_allclose(errors["guess_angular_error_deg"], [10.0, 10.0, 160.0, 30.0])
    np.testing.assert_allclose(errors["guess_translational_error_m"], [0.0, 0.5, 1.0, 1.5])  # 3-4-5
    t = rep.table1(df, guess=errors).iloc[0]
    assert t["guess_angular_error_deg"] == pytest.approx(52.5)
    assert t["guess_translational_error_m"] == pytest.approx(0.75)


def test_configs_without_a_usable_prior_are_named_and_left_out():
    df = pd.concat([_uniform_trials(10), _uniform_trials(10).assign(config="other")], ignore_index=True)
    guess = rep.constant_guess(df, {"octagon": resolved_config()})
    assert guess.errors is not None
    assert guess.errors[df["config"] == "other"].isna().all().all()
    assert guess.errors[df["config"] == "octagon"].notna().all().all()
    assert guess.left_out == (
        "no constant guess for config other: its resolved config was not given, so the baseline is left out",
    )
    t = rep.table1(df, guess=guess.errors).set_index("config")
    assert t.loc["other", "guess_translational_error_m"].isna().all()
    md = rep.render(rep.report_tables(df, guess=guess), notes={"table1": guess.notes})
    assert "| other | gmm random | 17.5 | 10 |" in md and "| – | – |" in md

    no_theta = resolved_config(prior_mean={"x": 0.0, "y": 0.0})
    guess = rep.constant_guess(df, {"octagon": no_theta})
    assert guess.errors is None  # no config has a usable prior: no columns at all
    assert "its prior.mean has no number for theta" in guess.left_out[0]
    assert "guess_translational_error_m" not in rep.report_tables(df, guess=guess)["table1"].columns


# --------------------------------------------------------------------------------------------- CLI

runner = CliRunner()


def test_cli_puts_the_guess_beside_the_methods_in_every_format(tmp_path):
    results, _ = make_run(tmp_path, trials=4)
    df = pd.read_csv(results)
    expected = np.hypot(df["true_x"], df["true_y"]).groupby([df["strategy"], df["stop_angular_std_deg"]]).mean()
    res = runner.invoke(app, ["report", str(results)])
    assert res.exit_code == 0, res.output
    header = res.stdout.split("\n")[2]
    assert "| angular error (°) | guess transl. (m) | guess angular (°) | class accuracy |" in header
    assert "- constant guess (octagon): always answering the prior mean (x = 0, y = 0, theta = 180°)" in res.stdout
    data = json.loads(runner.invoke(app, ["report", str(results), "-f", "json"]).stdout)["table1"]
    for r in data:
        assert r["guess_translational_error_m"] == pytest.approx(expected[(r["strategy"], r["stop_angular_std_deg"])])
    res = runner.invoke(app, ["report", str(results), "-f", "csv"])
    table = pd.read_csv(pd.io.common.StringIO(res.stdout))
    assert {"guess_translational_error_m", "guess_angular_error_deg"} <= set(table.columns)
    assert "no constant guess" not in res.stderr


def test_cli_says_so_when_the_resolved_config_is_missing(tmp_path):
    results, _ = make_run(tmp_path, trials=3, with_config=False)
    expected = (
        f"no constant guess for config octagon: no readable resolved config of that name beside its "
        f"results (looked for {tmp_path / 'results.csv.config.yaml'}), so the baseline is left out"
    )
    res = runner.invoke(app, ["report", str(results)])
    assert res.exit_code == 0
    assert f"- {expected}." in res.stdout and "guess transl." not in res.stdout
    res = runner.invoke(app, ["report", str(results), "-f", "csv"])
    assert f"note: {expected}" in res.stderr and "guess_" not in res.stdout
    (tmp_path / "results.csv.config.yaml").write_bytes(b"name: \xff\n")  # unreadable: the same note
    assert expected in runner.invoke(app, ["report", str(results)]).stdout
    (tmp_path / "results.csv.config.yaml").write_text(yaml.safe_dump(resolved_config("another_name")))
    assert expected in runner.invoke(app, ["report", str(results)]).stdout


def test_cli_finds_the_resolved_config_under_its_older_name(tmp_path):
    """Older versions wrote `<stem>.config.yaml`; the current name `<name>.config.yaml` wins if both exist."""
    results, _ = make_run(tmp_path, trials=3, with_config=False)
    older = tmp_path / "results.config.yaml"
    older.write_text(yaml.safe_dump(resolved_config(prior_mean={"x": 0.0, "y": 0.0, "theta": 90.0})))
    assert rep.config_path(results) == older
    assert "(x = 0, y = 0, theta = 90°)" in runner.invoke(app, ["report", str(results)]).stdout
    current = tmp_path / "results.csv.config.yaml"
    current.write_text(yaml.safe_dump(resolved_config(prior_mean={"x": 0.0, "y": 0.0, "theta": 45.0})))
    assert rep.config_path(results) == current
    assert "(x = 0, y = 0, theta = 45°)" in runner.invoke(app, ["report", str(results)]).stdout
