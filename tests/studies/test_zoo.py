"""The zoo: its configs, the variant configs and commands of `make zoo`, and the table's statistics."""

from __future__ import annotations

import shlex

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import ROOT
from scipy import stats
from typer.testing import CliRunner

from avp_cli.cli.commands.zoo import app
from avp_cli.config.load import load_config
from avp_cli.errors import UserError
from avp_cli.studies.zoo import (
    load_zoo,
    negative_information_effect,
    plan_commands,
    ratio_ci,
    render_negative,
    render_targets,
    targets,
    zoo_table,
)

ZOO = sorted((ROOT / "configs" / "zoo").glob("*.yaml"))


def test_the_zoo_has_seven_valid_configs_and_the_papers_octagon():
    """Seven objects, camera-frame fits; the zoo's octagon trains the likelihoods of octagon_camera.yaml."""
    cfgs = {p.stem: load_config(p) for p in ZOO}
    assert len(cfgs) >= 7 and all(c.trials.count >= 300 for c in cfgs.values())
    assert all(c.likelihood.frame == "camera" for c in cfgs.values())
    octagon = load_config(ROOT / "configs" / "octagon_camera.yaml")
    assert cfgs["octagon"].likelihood_hash() == octagon.likelihood_hash()
    assert len({c.likelihood_hash() for c in cfgs.values()}) == len(cfgs)  # each a different object or sensor
    assert cfgs["narrow24"].camera.aperture_deg == 50 and cfgs["narrow24"].viewpoints.ring.count == 24
    assert len(cfgs["pair_one_face"].objects) == 2


def test_plan_writes_the_variants_and_the_commands(tmp_path):
    lines = plan_commands(
        [ROOT / "configs/zoo/square.yaml", ROOT / "configs/zoo/octagon.yaml"],
        tmp_path,
        300,
        0.07,
        2,
        avp="avp",
        lookahead=["zoo_octagon"],
        lookahead_trials=50,
    )
    base = load_config(ROOT / "configs/zoo/square.yaml")
    for variant, neg, cost in [
        ("base", False, 0.0),
        ("neg", True, 0.0),
        ("move", False, 0.07),
        ("neg_move", True, 0.07),
    ]:
        v = load_config(tmp_path / "configs" / f"zoo_square.{variant}.yaml")
        assert v.name == f"zoo_square.{variant}"
        assert (v.filter.negative_information, v.planner.movement_cost) == (neg, cost)
        assert v.likelihood_hash() == base.likelihood_hash()  # one training serves every variant
    runs = [shlex.split(line) for line in lines if "run-trials" in line]
    assert len(runs) == 9 and runs[-1][runs[-1].index("--planner") + 1] == "lookahead_expected_entropy"
    for args in runs:
        assert args[args.index("--likelihoods") + 1].endswith(f"{load_config(args[2]).name.split('.')[0]}.npz")
        strategies = {args[i + 1] for i, a in enumerate(args) if a == "--strategy"}
        assert ("random" in strategies) == any(s in args[2] for s in (".base.yaml", ".neg.yaml"))
    la = load_config(runs[-1][2])
    assert la.name == "zoo_octagon.base" and la.planner.lookahead_candidates == 4
    assert runs[-1][runs[-1].index("--trials") + 1] == "50"
    with pytest.raises(UserError, match="movement-cost"):
        plan_commands([ROOT / "configs/zoo/square.yaml"], tmp_path, 300, -1.0, 2)


def test_ratio_interval_against_a_paired_bootstrap():
    rng = np.random.default_rng(0)
    random = rng.integers(3, 15, 400).astype(float)
    method = np.maximum(1, np.round(0.8 * random + rng.normal(0, 1.5, 400)))
    r, lo, hi = ratio_ci(method, random)
    assert r == pytest.approx(method.mean() / random.mean())
    boot = stats.bootstrap(
        (method, random),
        lambda m, b: m.mean() / b.mean(),
        paired=True,
        n_resamples=4000,
        random_state=1,
        method="percentile",
    ).confidence_interval
    assert lo == pytest.approx(boot.low, abs=0.01) and hi == pytest.approx(boot.high, abs=0.01)
    assert ratio_ci(2 * random, random) == pytest.approx((2.0, 2.0, 2.0))


def _rows(config, planner, strategy, views, theta_err, std_theta=10.0):
    n = len(views)
    return pd.DataFrame(
        {
            "config": config,
            "estimator": "gmm",
            "strategy": strategy,
            "planner": planner,
            "stop_angular_std_deg": 17.5,
            "trial": np.arange(n),
            "views": views,
            "true_x": 0.3,
            "true_y": -0.4,
            "true_theta_deg": 100.0,
            "est_x": 0.1,
            "est_y": -0.4,
            "est_theta_deg": 100.0 + np.asarray(theta_err),
            "est_std_x": 0.2,
            "est_std_y": 0.2,
            "est_std_theta_deg": std_theta,
            "class_correct": True,
            "translational_error_m": 0.2,
            "angular_error_deg": np.abs(theta_err),
            "path_length_m": 3.0,
            "step_ms_median": 5.0,
        }
    )


def test_zoo_table_pairs_every_variant_with_random_on_the_papers_filter(tmp_path):
    base = pd.concat(
        [
            _rows("zoo_x.base", "random", "random", [10, 8, 6, 12], [5, 150, 5, 5]),
            _rows("zoo_x.base", "merged_upper_bound", "planned", [8, 8, 5, 9], [5, 5, 25, 5]),
        ]
    )
    neg = pd.concat(
        [
            _rows("zoo_x.neg", "random", "random", [9, 7, 6, 10], [5, 5, 5, 5]),
            _rows("zoo_x.neg", "expected_entropy", "planned", [5, 6, 4, 5], [1, 1, 1, 1]),
        ]
    )
    base.to_csv(tmp_path / "zoo_x.base.csv", index=False)
    neg.to_csv(tmp_path / "zoo_x.neg.csv", index=False)
    t = zoo_table(load_zoo([tmp_path / "zoo_x.base.csv", tmp_path / "zoo_x.neg.csv"]))
    assert t["object"].unique().tolist() == ["zoo_x"] and len(t) == 4
    row = t[(t["planner"] == "expected_entropy")].iloc[0]
    assert bool(row["negative_information"]) and row["ratio"] == pytest.approx(20 / 36)
    paper = t[t["planner"] == "merged_upper_bound"].iloc[0]
    assert paper["ratio"] == pytest.approx(30 / 36)
    assert paper["within_2sigma"] == pytest.approx(0.75)  # 25° off with a 10° std: outside 2σ
    rnd = t[(t["planner"] == "random") & ~t["negative_information"]].iloc[0]
    assert rnd["flipped"] == pytest.approx(0.25) and rnd["ratio"] == 1.0
    assert rnd["guess_translational_m"] == pytest.approx(0.5) and rnd["guess_angular_deg"] == pytest.approx(80.0)
    res = CliRunner().invoke(app, ["table", str(tmp_path / "zoo_x.base.csv"), str(tmp_path / "zoo_x.neg.csv")])
    assert res.exit_code == 0 and "| zoo_x | 17.5 | negative | 0 | expected_entropy | 4 | 5.00 |" in res.stdout


def test_a_missing_results_file_is_an_error_that_names_it(tmp_path):
    res = CliRunner().invoke(app, ["table", str(tmp_path / "nope.csv")])
    assert res.exit_code == 2
    assert f"results file {tmp_path / 'nope.csv'} does not exist" in res.stderr


def _table_row(planner, neg, ratio, flipped, covered, cost=0.0):
    return {
        "object": "zoo_x",
        "stop_angular_std_deg": 17.5,
        "negative_information": neg,
        "movement_cost": cost,
        "planner": planner,
        "ratio": ratio,
        "ratio_ci_high": ratio + 0.03,
        "flipped": flipped,
        "within_2sigma": covered,
    }


def test_targets_pick_the_lowest_sound_ratio_and_say_when_none_meets():
    t = pd.DataFrame(
        [
            _table_row("random", False, 1.0, 0.010, 0.80),
            _table_row("random", True, 0.85, 0.010, 0.90),
            _table_row("merged_upper_bound", False, 0.90, 0.010, 0.80),
            _table_row("expected_entropy", False, 0.70, 0.020, 0.80),  # lowest, but flips 1 point more than random
            _table_row("expected_entropy", True, 0.75, 0.012, 0.785),  # sound: within both slacks
            _table_row("mutual_information", True, 0.60, 0.0, 0.70),  # covers 10 points less
            _table_row("lookahead_expected_entropy", False, 0.50, 0.0, 0.90),  # not a greedy planner
        ]
    )
    tt = targets(t).set_index("scope")
    best = tt.loc["any filter"]
    assert (best["planner"], bool(best["negative_information"]), best["ratio"]) == ("expected_entropy", True, 0.75)
    assert best["meets"] and best["within_2sigma_random_own_filter"] == 0.90
    paper = tt.loc["paper's filter"]  # only the paper's planner is sound there, at 0.90
    assert (paper["planner"], paper["ratio"], bool(paper["meets"])) == ("merged_upper_bound", 0.90, False)
    t.loc[t["planner"] == "merged_upper_bound", "within_2sigma"] = 0.5  # no sound row left: the lowest ratio
    paper = targets(t).set_index("scope").loc["paper's filter"]
    assert (paper["planner"], paper["ratio"], bool(paper["meets"])) == ("expected_entropy", 0.70, False)
    assert "| zoo_x | 17.5 | any filter | expected_entropy + negative | 0.750 |" in render_targets(targets(t))


def test_the_filter_and_movement_cost_of_a_run_come_from_its_resolved_config(tmp_path):
    from avp_cli.io.outputs import sidecar_paths

    for name, neg, cost in (("zoo_x.move", False, 0.07), ("zoo_x.neg_move", True, 0.07)):
        csv = tmp_path / f"{name}.csv"
        _rows(name, "expected_entropy", "planned", [5, 6], [1, 1]).to_csv(csv, index=False)
        config = {"filter": {"negative_information": neg}, "planner": {"movement_cost": cost}}
        sidecar_paths(csv)[0].write_text(yaml.safe_dump(config))
    old = tmp_path / "zoo_x.base.csv"  # an earlier run: the resolved config named after the stem
    _rows("zoo_x.base", "random", "random", [5, 6], [1, 1]).to_csv(old, index=False)
    (tmp_path / "zoo_x.base.config.yaml").write_text(
        yaml.safe_dump({"filter": {"negative_information": False}, "planner": {"movement_cost": 0.0}})
    )
    df = load_zoo(sorted(tmp_path.glob("*.csv")))
    got = df.groupby("config")[["negative", "movement_cost"]].first()
    assert got.loc["zoo_x.move"].tolist() == [False, 0.07] and got.loc["zoo_x.neg_move"].tolist() == [True, 0.07]
    assert got.loc["zoo_x.base"].tolist() == [False, 0.0] and set(df["object"]) == {"zoo_x"}


def test_diagnosis_premise_an_empty_estimated_observation_scores_the_belief_itself(tiny_two_objects, tmp_path):
    from avp_cli import Belief, GaussianMixture
    from avp_cli.planning.gmm_entropy import GmmEntropyCriterion, padded, predicted_detection_probability
    from avp_cli.studies import diagnosis
    from avp_cli.studies.benchmark import PAPER, recorded_histories

    setup = tiny_two_objects.setup()
    d = diagnosis.diagnose(setup, 8)
    n_features = len(setup.table.features)
    assert d.steps >= 8 and d.probabilities.size == d.steps * setup.config.n_viewpoints * n_features
    assert 0 <= d.share_all_empty <= d.share_empty <= 1 and 0 < d.share_identical <= 1
    # what the shares count: a candidate with Ô(a) = ∅ gets the belief's own entropy bound, whatever a is
    empty_seen, empty_count, total = False, 0, 0
    paper = GmmEntropyCriterion(cap=setup.config.filter.max_components)
    for _, history in recorded_histories(setup, 8):
        est = setup.estimator(PAPER)
        for k, (viewpoint, detected) in enumerate([(None, None), *history]):  # the prior, then each update
            if k:
                est.update(viewpoint, detected)
            none = ~(predicted_detection_probability(*padded(est.belief), est.table)[0] >= 0.5).any(1)
            np.testing.assert_allclose(paper.scores(est)[none], est.entropy(), rtol=1e-9)
            empty_seen |= none.any()
            if k:
                empty_count, total = empty_count + none.sum(), total + none.size
    assert d.share_empty == pytest.approx(empty_count / total, rel=1e-12)
    if not empty_seen:  # this small object always shows something: move the belief out of every view
        far = [
            GaussianMixture(g.weights, g.means + [40.0, 0.0, 0.0], g.covariances, g.periodic)
            for g in est.belief.mixtures
        ]
        est.belief = Belief(far, est.belief.names)
        p = predicted_detection_probability(*padded(est.belief), est.table)[0]
        assert np.all(p < 0.5)
        np.testing.assert_allclose(paper.scores(est), est.entropy(), rtol=1e-9)
    saved = tmp_path / "d.npz"
    diagnosis.save([d], saved)
    (back,) = diagnosis.load(saved)
    assert back.config == d.config and back.steps == d.steps and back.share_empty == d.share_empty
    np.testing.assert_array_equal(back.probabilities, d.probabilities)
    res = CliRunner().invoke(app, ["diagnose", "--load", str(saved), "--figure", str(tmp_path / "d.png")])
    assert res.exit_code == 0 and (tmp_path / "d.png").stat().st_size > 0
    assert f"| {d.config} | {d.steps} | {100 * d.share_empty:.0f} % |" in res.stdout
    res = CliRunner().invoke(app, ["diagnose"])
    assert res.exit_code == 2 and "either zoo configs or --load" in res.stderr


def test_negative_information_effect_pairs_each_planner_across_the_two_filters():
    t = pd.DataFrame(
        [
            {
                **_table_row("random", False, 1.0, 0.04, 0.5),
                "views": 10.0,
                "translational_error_m": 0.7,
                "angular_error_deg": 20.0,
            },
            {
                **_table_row("random", True, 0.8, 0.01, 0.6),
                "views": 8.0,
                "translational_error_m": 0.6,
                "angular_error_deg": 12.0,
            },
            {
                **_table_row("expected_entropy", False, 0.7, 0.0, 0.45, cost=0.05),
                "views": 7.0,
                "translational_error_m": 0.7,
                "angular_error_deg": 9.0,
            },  # a movement-cost row: left out
            {
                **_table_row("merged_upper_bound", False, 0.9, 0.0, 0.45),
                "views": 9.0,
                "translational_error_m": 0.7,
                "angular_error_deg": 9.0,
            },  # no negative-information row to pair with: left out
        ]
    )
    e = negative_information_effect(t)
    assert e["planner"].tolist() == ["random"]
    r = e.iloc[0]
    assert (r["views_paper"], r["views_negative"], r["within_2sigma_negative"]) == (10.0, 8.0, 0.6)
    assert (
        "| zoo_x | 17.5 | random | 10.00 → 8.00 | 1.000 → 0.800 | 0.70 → 0.60 | 20.0 → 12.0 | 4.0 → 1.0 % | "
        "50.0 → 60.0 % |" in render_negative(e)
    )
