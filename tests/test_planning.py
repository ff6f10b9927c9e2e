"""The planner (eq. 2, 5, 12, 13) and the trial loop's stop rule, against Monte Carlo and grid references."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import stats

from avp_cli import Belief, GaussianMixture
from avp_cli.config import load_config
from avp_cli.estimators import GmmEstimator
from avp_cli.likelihood import LikelihoodTable
from avp_cli.methods import Method
from avp_cli.planning import GreedyChooser, RandomChooser
from avp_cli.planning.gmm_entropy import (
    GmmEntropyCriterion,
    estimated_posteriors,
    padded,
    predicted_detection_probability,
)
from avp_cli.records import rows
from avp_cli.training import train_likelihoods
from avp_cli.trials import TrialSetup, run_trial, run_trial_thresholds

ROOT = Path(__file__).resolve().parents[1]
PERIODIC = np.array([False, False, True])


def _rows(setup, *args, **kw):
    """(results row, steps rows) of `run_trial`."""
    return rows(setup.config, run_trial(setup, *args, **kw))


def random_table(rng, n_v=3, n_f=2, n_l=2, n_c=1, peak=0.4) -> LikelihoodTable:
    """Scaled mixtures whose components peak at `peak` / L, so that P(f|q) ≤ floor + peak stays a probability."""
    shape = (n_c, n_v, n_f, n_l)
    means = np.concatenate([rng.uniform(-1, 1, (*shape, 2)), rng.uniform(0, 2 * np.pi, (*shape, 1))], axis=-1)
    stds = rng.uniform(0.4, 1.2, (*shape, 3))
    covs = np.einsum("...i,ij->...ij", stds**2, np.eye(3))
    peak = peak / n_l
    # weight = peak height × normalizing constant of the component
    lw = np.log(peak) + 0.5 * (3 * np.log(2 * np.pi) + np.log(stds**2).sum(-1))
    return LikelihoodTable(
        objects=tuple(f"o{i}" for i in range(n_c)), features=tuple(f"f{i}" for i in range(n_f)),
        floor=np.full(n_f, 0.05), log_weights=lw, means=means, covariances=covs, periodic=PERIODIC, metadata={},
    )


def belief_mixture(rng, k=3) -> GaussianMixture:
    means = np.column_stack([rng.uniform(-0.5, 0.5, (k, 2)), rng.uniform(0, 2 * np.pi, k)])
    covs = np.array([np.diag(rng.uniform(0.1, 0.5, 3)) for _ in range(k)])
    return GaussianMixture(rng.uniform(0.2, 1, k), means, covs, PERIODIC)


def test_predicted_detection_probability_matches_monte_carlo():
    rng = np.random.default_rng(0)
    table = random_table(rng, n_c=2)
    belief = Belief([belief_mixture(rng), belief_mixture(rng).scaled(np.log(0.5))], ["o0", "o1"])
    p, _ = predicted_detection_probability(*padded(belief), table)
    n = 200_000
    probs = belief.class_probabilities
    mc = np.zeros_like(p)
    se2 = np.zeros_like(p)
    for c in range(2):
        x = belief.mixtures[c].sample(n, np.random.default_rng(c + 10))
        vals = table.probabilities(c, x)  # (N, V, F)
        mc += probs[c] * vals.mean(0)
        se2 += probs[c] ** 2 * vals.var(0) / n
    np.testing.assert_array_less(np.abs(p - mc), 5 * np.sqrt(se2) + 1e-12)
    assert np.all((p > 0.05) & (p < 1))


def test_estimated_posterior_moments_match_grid_integration():
    rng = np.random.default_rng(3)
    table = random_table(rng, n_v=2, n_f=2, n_l=2)
    belief = Belief([belief_mixture(rng, k=2)], ["o0"])
    prior = belief.mixtures[0]  # normalized
    detected = np.array([[True, False], [True, True]])  # candidate 1 multiplies two features
    lw, m, c = estimated_posteriors(*padded(belief), table, detected, cap=10_000)
    xs = np.linspace(-4, 4, 81)
    ts = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    g = np.stack(np.meshgrid(xs, xs, ts, indexing="ij"), -1).reshape(-1, 3)
    base = np.zeros(len(g))
    for w, mu, cov in zip(prior.weights, prior.means, prior.covariances, strict=True):
        for k in (-1, 0, 1):
            base += w * stats.multivariate_normal(mu + [0, 0, 2 * np.pi * k], cov).pdf(g)
    lik = table.probabilities(0, g)  # (N, V, F)
    for a in range(2):
        dens = base * np.prod(np.where(detected[a], lik[:, a, :], 1.0), axis=1)
        cell = (xs[1] - xs[0]) ** 2 * (ts[1] - ts[0])
        post = GaussianMixture.from_log_weights(lw[a, 0], m[a, 0], c[a, 0], PERIODIC)
        assert post.total_weight == pytest.approx(dens.sum() * cell, rel=2e-3)
        np.testing.assert_allclose(post.pdf(g[::97]), dens[::97], rtol=1e-3, atol=1e-6)


def planner_estimator(table, belief):
    return GmmEstimator(belief, table, max_components=20, prune_below=1e-4, merge_distance=0.5)


def test_revisit_penalty_trades_information_against_repetition():
    rng = np.random.default_rng(5)
    table = random_table(rng, n_v=3, n_f=2, n_l=1, peak=0.9)
    # A belief around the likelihood means of viewpoints 0 and 1: some features are predicted (P ≥ 0.5).
    means = table.means[0, :2, 0, 0]
    covs = np.array([np.diag([0.02, 0.02, 0.02])] * 2)
    belief = Belief([GaussianMixture([0.6, 0.4], means, covs, PERIODIC)], ["o0"])
    est = planner_estimator(table, belief)
    h, _ = GmmEntropyCriterion().estimated(est)
    order = np.argsort(h)
    best, second = order[0], order[1]
    gap = h[second] - h[best]
    assert gap > 0
    visits = np.zeros(3)
    visits[best] = 1
    assert GreedyChooser(GmmEntropyCriterion(), 0.5 * gap).choose(est, visits, best, None) == best
    assert GreedyChooser(GmmEntropyCriterion(), 2.0 * gap).choose(est, visits, best, None) == second


def test_identical_viewpoints_rank_by_visits():
    rng = np.random.default_rng(6)
    one = random_table(rng, n_v=1)
    same = LikelihoodTable(
        objects=one.objects, features=one.features, floor=one.floor,
        log_weights=np.repeat(one.log_weights, 4, axis=1), means=np.repeat(one.means, 4, axis=1),
        covariances=np.repeat(one.covariances, 4, axis=1), periodic=PERIODIC, metadata={},
    )
    est = planner_estimator(same, Belief([belief_mixture(rng)], ["o0"]))
    h, _ = GmmEntropyCriterion().estimated(est)
    np.testing.assert_allclose(h, h[0])
    assert GreedyChooser(GmmEntropyCriterion(), 1.0).choose(est, np.array([2.0, 1.0, 0.0, 1.0]), 0, None) == 2


def test_random_strategy_is_uniform_over_the_other_viewpoints():
    rng = np.random.default_rng(7)
    s = RandomChooser(5)
    picks = np.array([s.choose(None, np.zeros(5), 2, rng) for _ in range(5000)])
    assert not np.any(picks == 2)
    counts = np.bincount(picks, minlength=5)[[0, 1, 3, 4]]
    assert stats.chisquare(counts).pvalue > 1e-3


@pytest.fixture(scope="module")
def small_setup(tmp_path_factory):
    d = yaml.safe_load((ROOT / "configs" / "two_objects.yaml").read_text())
    d["likelihood"].update(samples=3000, max_components=2)
    d["trials"].update(max_views=6)
    path = tmp_path_factory.mktemp("cfg") / "small.yaml"
    path.write_text(yaml.safe_dump(d))
    cfg = load_config(path)
    return d, TrialSetup.build(cfg, train_likelihoods(cfg))


def with_stop(setup, class_probability):
    d, base = setup
    d = copy.deepcopy(d)
    d["trials"]["stop"]["class_probability"] = class_probability
    cfg = base.config.model_validate(d)
    return TrialSetup(cfg, base.table, base.sensor)


def test_stop_rule_threshold_and_max_views(small_setup):
    setup = with_stop(small_setup, 0.5)
    row, steps = _rows(setup, 0, Method("gmm", "planned"), 360.0, record_steps=True)
    assert (row["views"], row["stopped_by"]) == (1, "threshold")  # any spread is below 360°
    row, steps = _rows(setup, 0, Method("gmm", "planned"), 0.01, record_steps=True)
    assert (row["views"], row["stopped_by"]) == (6, "max_views")
    assert [s["step"] for s in steps] == [1, 2, 3, 4, 5, 6]
    # It stops at the first step whose merged angular std is at or below the threshold, not before.
    stds = np.array([s["std_theta_deg"] for s in steps])
    k = next(i for i in range(1, len(stds)) if stds[i] < stds[:i].min())
    row, _ = _rows(setup, 0, Method("gmm", "planned"), (stds[k] + stds[:k].min()) / 2)
    assert (row["views"], row["stopped_by"]) == (k + 1, "threshold")


def test_class_probability_gates_the_stop(small_setup):
    setup = with_stop(small_setup, 1.0)  # two classes: never certain, so only max_views can stop
    row, _ = _rows(setup, 1, Method("gmm", "random"), 360.0)
    assert (row["views"], row["stopped_by"]) == (6, "max_views")


def test_paired_truth_and_viewpoint_sequence_start(small_setup):
    _, setup = small_setup
    rows = [_rows(setup, 4, Method("gmm", s), t)[0] for s in ("random", "planned") for t in (17.5, 27.5)]
    keys = ("true_object", "true_x", "true_y", "true_theta_deg")
    assert len({tuple(r[k] for k in keys) for r in rows}) == 1
    assert len({r["viewpoint_sequence"].split("-")[0] for r in rows}) == 1
    other = _rows(setup, 5, Method("gmm", "random"), 17.5)[0]
    assert other["true_x"] != rows[0]["true_x"]


@pytest.mark.parametrize("strategy", ["random", "planned"])
def test_one_pass_over_thresholds_equals_separate_runs(small_setup, strategy):
    setup = with_stop(small_setup, 0.5)
    thresholds = [60.0, 10.0, 30.0]
    method = Method("gmm", strategy, "merged_upper_bound" if strategy == "planned" else "random")
    together = [rows(setup.config, o) for o in run_trial_thresholds(setup, 3, method, thresholds, record_steps=True)]
    for threshold, (row, steps) in zip(thresholds, together, strict=True):
        alone, alone_steps = _rows(setup, 3, method, threshold, record_steps=True)
        timing = ("step_ms_median", "step_ms_max", "step_ms")
        assert {k: v for k, v in row.items() if k not in timing} == {
            k: v for k, v in alone.items() if k not in timing
        }
        assert [{k: v for k, v in s.items() if k != "step_ms"} for s in steps] == [
            {k: v for k, v in s.items() if k != "step_ms"} for s in alone_steps
        ]
    assert len({row["views"] for row, _ in together}) > 1  # the thresholds did stop at different steps
