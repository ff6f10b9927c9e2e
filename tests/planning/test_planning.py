"""The planner (eq. 2, 5, 12, 13) and the trial loop's stop rule, against Monte Carlo and grid references."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.planning import PERIODIC, belief_mixture, random_table
from scipy import stats

from avp_cli import Belief, GaussianMixture
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning import GreedyChooser, RandomChooser
from avp_cli.planning.base import Criterion
from avp_cli.planning.gmm_entropy import (
    GmmEntropyCriterion,
    estimated_posteriors,
    padded,
    predicted_detection_probability,
)
from avp_cli.planning.methods import Method
from avp_cli.run.records import rows
from avp_cli.run.trials import run_trial


def _rows(setup, *args, **kw):
    """(results row, steps rows) of `run_trial`."""
    return rows(setup.config, run_trial(setup, *args, **kw))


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
        objects=one.objects,
        features=one.features,
        floor=one.floor,
        log_weights=np.repeat(one.log_weights, 4, axis=1),
        means=np.repeat(one.means, 4, axis=1),
        covariances=np.repeat(one.covariances, 4, axis=1),
        periodic=PERIODIC,
        metadata={},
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


def test_scores_of_a_two_class_belief_equal_the_entropy_of_the_updated_belief():
    """Each candidate's score is `Belief.entropy` (class term + P(c)-weighted bounds) of the belief really
    updated with its estimated observation by Bayes' rule (no reduction, no truncation)."""
    rng = np.random.default_rng(11)
    table = random_table(rng, n_v=4, n_f=3, n_l=1, n_c=2, peak=0.9)
    means = table.means[:, :2, 0, 0]  # near the likelihood peaks, so that features are predicted
    covs = np.array([np.diag([0.02, 0.02, 0.02])] * 2)
    belief = Belief(
        [
            GaussianMixture([0.7, 0.3], means[0], covs, PERIODIC),
            GaussianMixture([0.5, 0.5], means[1], covs, PERIODIC).scaled(np.log(0.4)),
        ],
        ["o0", "o1"],
    )
    est = planner_estimator(table, belief)
    for bound in ("merged_upper_bound", "huber_upper_bound"):
        h, detected = GmmEntropyCriterion(bound, cap=10_000).estimated(est)
        assert detected.any() and not detected.all()
        for a in range(4):
            post = belief
            for f in np.flatnonzero(detected[a]):
                post, _ = post.update(est.likelihoods(a, int(f)))
            assert h[a] == pytest.approx(post.entropy(bound), rel=1e-9, abs=1e-9)


class _RandomScores(Criterion):
    """A criterion with random scores in [0, 5) nats (drawn from the chooser's rng)."""

    name = "random_scores"

    def scores(self, estimator, rng):
        return rng.uniform(0, 5, 10)


def test_infinite_movement_cost_takes_the_nearest_unvisited_viewpoint(tiny_two_objects):
    setup = tiny_two_objects.setup()
    positions = setup.config.viewpoint_poses()[:, :2]
    dist = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    chooser = GreedyChooser(_RandomScores(), revisit_penalty=1.0, movement_cost=1e9, positions=positions)
    rng = np.random.default_rng(8)
    for _ in range(200):
        visits = (rng.random(10) < rng.uniform(0.1, 0.9)).astype(float) * rng.integers(1, 3, 10)
        current = int(rng.integers(10))
        visits[current] = max(visits[current], 1)
        if visits.all():
            continue
        choice = chooser.choose(None, visits, current, rng)
        unvisited = np.flatnonzero(visits == 0)
        assert visits[choice] == 0
        assert dist[current, choice] == pytest.approx(dist[current, unvisited].min())


def test_movement_cost_adds_the_distance_and_zero_is_the_papers_rule():
    rng = np.random.default_rng(9)
    angles = 2 * np.pi * np.arange(10) / 10
    positions = 2.5 * np.column_stack([np.cos(angles), np.sin(angles)])
    dist = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    crit = _RandomScores()
    for _ in range(50):
        visits = rng.integers(0, 2, 10).astype(float)
        current = int(rng.integers(10))
        seed = int(rng.integers(1 << 30))
        scores = crit.scores(None, np.random.default_rng(seed))
        paper = GreedyChooser(crit, 0.7).choose(None, visits, current, np.random.default_rng(seed))
        assert paper == int(np.argmin(scores + 0.7 * visits))
        zero = GreedyChooser(crit, 0.7, 0.0, positions).choose(None, visits, current, np.random.default_rng(seed))
        assert zero == paper
        lam = float(rng.uniform(0.05, 2.0))
        moved = GreedyChooser(crit, 0.7, lam, positions).choose(None, visits, current, np.random.default_rng(seed))
        by_hand = scores + (0.7 + 2 * lam * 5.0) * visits + lam * dist[current]  # diameter 5 m
        assert moved == int(np.argmin(by_hand))


def test_path_length_is_the_sum_of_the_moves(tiny_two_objects):
    setup = tiny_two_objects.setup()
    poses = setup.config.viewpoint_poses()
    for strategy in ("random", "planned"):
        row, _ = _rows(setup, 3, Method("gmm", strategy), 20.0)
        seq = [int(v) for v in row["viewpoint_sequence"].split("-")]
        moves = sum(np.linalg.norm(poses[b, :2] - poses[a, :2]) for a, b in zip(seq, seq[1:], strict=False))
        assert row["path_length_m"] == pytest.approx(moves, rel=1e-12)
        assert (row["path_length_m"] > 0) == (len(seq) > 1)


def test_mutual_information_without_negative_information_credits_detections_only():
    """H(w) − Σ_o P(o) H(π_o), π_o ∝ w_s Π_{f detected} p_sf, by hand on two states; the full mutual
    information when the filter uses non-detections; simulated outcomes agree with the enumeration."""
    from avp_cli.planning.mutual_information import detection_mutual_information

    p = np.array([[[0.9, 0.2]], [[0.1, 0.6]]])  # (S=2, V=1, F=2)
    w = np.array([0.7, 0.3])

    def h(x):
        x = x / x.sum()
        return -np.sum(x * np.log(x))

    gain, mi = h(w), h(w)
    for o in ([0, 0], [0, 1], [1, 0], [1, 1]):
        o = np.array(o, dtype=bool)
        like = np.prod(np.where(o, p[:, 0], 1 - p[:, 0]), axis=1)
        prob = (w * like).sum()
        gain -= prob * h(w * np.prod(np.where(o, p[:, 0], 1.0), axis=1))
        mi -= prob * h(w * like)
    got = detection_mutual_information(p, np.log(w), negative_information=False)
    assert got[0] == pytest.approx(gain, rel=1e-12)
    assert detection_mutual_information(p, np.log(w))[0] == pytest.approx(mi, rel=1e-12)
    assert gain < mi  # the missed features' evidence is not credited
    rng = np.random.default_rng(0)
    many = rng.uniform(0.05, 0.95, (30, 3, 4))
    exact = detection_mutual_information(many, np.zeros(30), negative_information=False)
    sim = detection_mutual_information(
        many, np.zeros(30), max_enumerated_features=0, rng=rng, n_simulated=20000, negative_information=False
    )
    np.testing.assert_allclose(sim, exact, atol=0.03)
