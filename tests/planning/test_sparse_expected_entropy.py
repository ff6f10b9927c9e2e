"""The sparse expected-entropy criterion: predicted probabilities against Monte Carlo over the belief, each
outcome's entropy against the filter's own update, the expectation against brute-force enumeration, and the
config-kind checks of run-trials."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from helpers.cylinder import CAM, fitted
from helpers.image import tiny_dict, write_config

from avp_cli.config.load import load_config
from avp_cli.config.viewpoints import ring_poses
from avp_cli.core.mixture import GaussianMixture
from avp_cli.errors import UserError
from avp_cli.filtering.belief import Belief
from avp_cli.planning import methods
from avp_cli.planning.gmm_entropy import padded
from avp_cli.planning.sparse_expected_entropy import (
    LEVELS_DEG,
    SparseExpectedEntropyCriterion,
    azimuth_tables,
    expected_best,
)
from avp_cli.run.plan import prepare
from avp_cli.sensors.image.likelihoods import TypeLikelihoods

PERIODIC = np.array([False, False, True])
VIEWPOINTS = ring_poses(8, 0.5)


def two_class_model(detection: float = 0.02) -> TypeLikelihoods:
    """The cylinder types of test_image_likelihoods as class 0 and, turned by 90°, as class 1."""
    _, lik, _ = fitted(1)
    turned = lik.means.copy()
    turned[..., 0] = np.mod(turned[..., 0] + np.pi / 2, 2 * np.pi)
    n_t = lik.log_weights.shape[1]
    return TypeLikelihoods(
        np.concatenate([lik.log_weights, lik.log_weights]),
        np.concatenate([lik.means, turned]),
        np.concatenate([lik.covariances, lik.covariances]),
        np.full(n_t, detection),
        np.full(n_t, 0.01),
        np.concatenate([lik.counts, lik.counts]),
        lik.clutter_density,
    )


def belief(theta_std_deg: float, pos_std: float = 0.01) -> Belief:
    """Two classes, two components each (θ ≈ 40° and 220°), joint weights 0.3/0.2 and 0.35/0.15."""
    cov = np.diag([pos_std**2, pos_std**2, np.deg2rad(theta_std_deg) ** 2])
    means = np.array([[0.02, -0.01, np.deg2rad(40.0)], [0.02, -0.01, np.deg2rad(220.0)]])
    mix = [GaussianMixture(np.array(w), means, np.array([cov, cov]), PERIODIC) for w in ([0.3, 0.2], [0.35, 0.15])]
    return Belief(mix, ["a", "b"])


def criterion(types, **kw) -> SparseExpectedEntropyCriterion:
    return SparseExpectedEntropyCriterion(types, CAM, VIEWPOINTS, **kw)


def monte_carlo_probability(types, b: Belief, selected: np.ndarray, n: int = 4_000, seed: int = 1) -> np.ndarray:
    """(V, T) P(type t matched from viewpoint v) = 1 − exp(−E_b[p_t ∫ρ dℓ da at the sample's azimuth]), from
    belief samples and `TypeLikelihoods.expected_counts` (the object's centre in the field of view), for the
    `selected` types (0 for the others)."""
    keep = np.zeros(types.log_weights.shape[1], bool)
    keep[selected] = True
    types = TypeLikelihoods(
        types.log_weights[:, keep],
        types.means[:, keep],
        types.covariances[:, keep],
        types.detection[keep],
        types.clutter[keep],
        types.counts[:, keep],
        types.clutter_density,
    )
    rng = np.random.default_rng(seed)
    half_fov = np.arctan(CAM.width / 2 / CAM.focal_px)
    out = np.zeros((len(VIEWPOINTS), keep.size))
    for c, gm in enumerate(b.mixtures):
        share = gm.total_weight
        q = gm.normalized().sample(n, rng)
        for v, a in enumerate(VIEWPOINTS):
            phi = np.arctan2(q[:, 1] - a[1], q[:, 0] - a[0])
            seen = np.abs(np.mod(phi - a[2] + np.pi, 2 * np.pi) - np.pi) < half_fov
            counts = types.expected_counts(np.mod(phi + np.pi - q[:, 2], 2 * np.pi), c) * types.detection
            out[v, keep] += share * (counts * seen[:, None]).mean(0)
    return -np.expm1(-out)


def test_the_predicted_probabilities_equal_monte_carlo_over_the_belief():
    """θ std 8° (a table level) and a tiny position spread: the tables' only approximation left is the 1° bin
    (≤ 0.5° from the sample's azimuth against spreads ≥ 8.5°), hence the 5 % tolerance."""
    types = two_class_model()
    b = belief(LEVELS_DEG[1], pos_std=1e-4)
    out = criterion(types, epsilon=0.0, max_types=10).outcomes(b)
    ref = monte_carlo_probability(types, b, np.unique(out.types))
    rows = np.arange(len(VIEWPOINTS))[:, None]
    assert (out.types >= 0).all()
    np.testing.assert_allclose(out.probability, ref[rows, out.types], rtol=0.05, atol=1e-4)


def test_each_outcome_entropy_equals_the_filters_update_with_that_match():
    types = two_class_model()
    b = belief(12.0)
    out = criterion(types, epsilon=0.0, max_types=4, keep=64, cap=10_000).outcomes(b)
    assert out.prior_entropy == pytest.approx(b.entropy(), abs=1e-9)
    for v, j in itertools.product(range(len(VIEWPOINTS)), range(4)):
        t = out.types[v, j]
        row = types.likelihoods(CAM, VIEWPOINTS[v], [t], [out.u[v, j]], [out.v[v, j]], [out.size[v, j]])[0]
        posterior, _ = b.update(row)
        assert out.entropy[v, j] == pytest.approx(posterior.entropy(), abs=1e-6), (v, j)


@pytest.mark.parametrize("theta_std_deg", [5.0, 40.0, 150.0])
def test_the_compiled_posterior_entropies_equal_the_numpy_reference(theta_std_deg):
    """With the `cap` truncation and the 2π-copies of a broad belief (several copies per side)."""
    types = two_class_model(0.2)
    b = belief(theta_std_deg, 0.03)
    got = criterion(types, epsilon=0.0, max_types=12, cap=6, backend="numba").outcomes(b)
    want = criterion(types, epsilon=0.0, max_types=12, cap=6, backend="numpy").outcomes(b)
    assert np.array_equal(got.types, want.types) and (got.entropy < got.prior_entropy - 1e-3).any()
    np.testing.assert_allclose(got.entropy, want.entropy, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.expected, want.expected, rtol=0, atol=1e-9)


def test_each_outcome_stop_flag_equals_the_stop_rule_on_the_filters_update():
    """The most probable class's probability and merged angular std of belief × each predicted match, against
    `Belief.update` then `Belief.merged`; the thresholds sit among the outcomes so that flags differ."""
    types = two_class_model()
    b = belief(12.0)
    crit = criterion(types, epsilon=0.0, max_types=4, keep=64, cap=10_000)
    ref_p, ref_std = np.zeros((len(VIEWPOINTS), 4)), np.zeros((len(VIEWPOINTS), 4))
    plain = crit.outcomes(b)
    for v, j in itertools.product(range(len(VIEWPOINTS)), range(4)):
        row = types.likelihoods(
            CAM, VIEWPOINTS[v], [plain.types[v, j]], [plain.u[v, j]], [plain.v[v, j]], [plain.size[v, j]]
        )[0]
        posterior, _ = b.update(row)
        c = posterior.most_probable_class
        ref_p[v, j] = posterior.class_probabilities[c]
        ref_std[v, j] = np.sqrt(posterior.merged()[1][c, 2, 2])
    p_stop, std_stop = np.median(ref_p), np.median(ref_std)
    out = crit.for_stop(p_stop, std_stop).outcomes(b)
    want = (ref_p >= p_stop) & (ref_std <= std_stop)
    assert want.any() and not want.all()
    assert np.array_equal(out.stops, want)
    assert plain.stops is None and np.array_equal(out.entropy, plain.entropy)


@pytest.mark.parametrize("theta_std_deg", [5.0, 40.0])
def test_the_compiled_stop_statistics_equal_the_numpy_reference(theta_std_deg):
    types = two_class_model(0.2)
    b = belief(theta_std_deg, 0.03)
    got, want = (criterion(types, epsilon=0.0, max_types=12, cap=6, backend=k) for k in ("numba", "numpy"))
    out = want.outcomes(b)  # the predicted matches of every candidate
    rows, slots = np.nonzero(out.types >= 0)
    match = (out.types[rows, slots], out.u[rows, slots], out.v[rows, slots], out.size[rows, slots])
    from avp_cli.planning.gmm_entropy import padded

    lw, m, c = padded(b)
    a = got.posterior_stats(lw, m, c, rows, *match)
    r = want.posterior_stats(lw, m, c, rows, *match)
    for x, y in zip(a, r, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)
    assert 0.5 - 1e-12 <= r[1].min() and r[1].max() > 0.6 and (r[2] > 0).all()


def test_the_stop_probability_equals_brute_force_enumeration():
    """P(some detected type's posterior stops) over all 2^M detection subsets."""
    from avp_cli.planning.sparse_expected_entropy import TypeOutcomes

    rng = np.random.default_rng(5)
    prob = rng.uniform(0.0, 0.6, (3, 5))
    stops = rng.uniform(size=(3, 5)) < 0.5
    zeros = np.zeros((3, 5))
    out = TypeOutcomes(np.zeros((3, 5), int), prob, zeros, zeros, zeros, zeros, 0.0, stops)
    ref = np.zeros(3)
    for bits in itertools.product([False, True], repeat=5):
        o = np.array(bits)
        ref += np.where(o, prob, 1.0 - prob).prod(1) * (o & stops).any(1)
    np.testing.assert_allclose(out.stop_probability, ref, rtol=1e-12)


def test_a_stop_weight_lowers_each_score_by_weight_times_the_stop_probability():
    types = two_class_model(0.2)
    b = belief(40.0, 0.03)

    class Holder:  # the image estimator's view: its belief as padded arrays
        def padded(self):
            return padded(b)

    plain = criterion(types, epsilon=0.0, max_types=12)
    aware = criterion(types, epsilon=0.0, max_types=12, stop_weight=3.0)
    assert not plain.stop_aware and aware.stop_aware
    aware = aware.for_stop(0.6, np.deg2rad(30.0))
    out = aware.outcomes(b)
    assert (out.stop_probability > 0).any()
    np.testing.assert_allclose(
        aware.scores(Holder()), plain.scores(Holder()) - 3.0 * out.stop_probability, rtol=0, atol=1e-12
    )


def test_the_predicted_match_lies_where_the_dominant_component_puts_it():
    """The predicted keypoint, back through the likelihood, peaks at the belief's dominant component."""
    types = two_class_model()
    b = belief(3.0, pos_std=0.002)
    out = criterion(types, epsilon=0.0, max_types=1, keep=64, cap=10_000).outcomes(b)
    for v in range(len(VIEWPOINTS)):
        row = types.likelihoods(CAM, VIEWPOINTS[v], [out.types[v, 0]], [out.u[v, 0]], [out.v[v, 0]], [out.size[v, 0]])[
            0
        ]
        posterior, _ = b.update(row)
        c, mode = posterior.pose_estimate()
        dists = [np.hypot(*(gm.means[:, :2] - mode[:2]).T).min() for gm in b.mixtures]
        assert min(dists) < 0.01


def test_expected_best_equals_brute_force_enumeration():
    rng = np.random.default_rng(3)
    prob = rng.uniform(0.0, 0.6, (4, 6))
    prob[0, 2] = 0.0
    entropy = rng.normal(-2.0, 2.0, (4, 6))
    h0 = 0.5
    ref = np.zeros(4)
    for bits in itertools.product([False, True], repeat=6):
        o = np.array(bits)
        p = np.where(o, prob, 1.0 - prob).prod(1)
        h = np.array([min([h0, *entropy[v, o]]) for v in range(4)])
        ref += p * h
    np.testing.assert_allclose(expected_best(prob, entropy, h0), ref, rtol=1e-12)


def test_one_type_scores_its_exact_expectation():
    """With one type per candidate the score is P·h(b ⊗ L) + (1 − P)·h(b), the outcomes enumerated by hand
    with the filter's own update."""
    types = two_class_model()
    b = belief(20.0)
    crit = criterion(types, epsilon=0.0, max_types=1, keep=64, cap=10_000)
    out = crit.outcomes(b)

    class Holder:  # the image estimator's view: its belief as padded arrays
        def padded(self):
            return padded(b)

    scores = crit.scores(Holder())
    for v in range(len(VIEWPOINTS)):
        row = types.likelihoods(CAM, VIEWPOINTS[v], out.types[v], out.u[v], out.v[v], out.size[v])[0]
        p = out.probability[v, 0]
        ref = p * min(b.update(row)[0].entropy(), b.entropy()) + (1 - p) * b.entropy()
        assert scores[v] == pytest.approx(ref, abs=1e-6)


def test_no_type_above_epsilon_scores_the_current_entropy():
    b = belief(30.0)
    out = criterion(two_class_model(), epsilon=0.999).outcomes(b)
    assert (out.types == -1).all()
    np.testing.assert_allclose(out.expected, b.entropy(), atol=1e-9)


def test_the_convolved_tables_equal_direct_evaluation():
    """Level σ by FFT against ∫ρ evaluated with the component azimuth variances widened by σ² (3 wraps)."""
    types = two_class_model()
    tables = azimuth_tables(types)
    alpha = 2 * np.pi * (np.arange(360) + 0.5) / 360
    for level, s in enumerate(LEVELS_DEG):
        widened = TypeLikelihoods(
            types.log_weights,
            types.means,
            types.covariances.copy(),
            types.detection,
            types.clutter,
            types.counts,
            types.clutter_density,
        )
        widened.covariances[..., 0, 0] += np.deg2rad(s) ** 2
        for c in range(2):
            ref = widened.expected_counts(alpha, c) * types.detection
            np.testing.assert_allclose(tables[c, level], ref, atol=2e-4 * ref.max())
    np.testing.assert_allclose(tables[:, -1].mean(1), tables[:, 0].mean(1), rtol=1e-4)  # uniform = average


def test_the_criterion_is_registered_for_the_gmm_estimator(tiny_two_objects):
    assert "sparse_expected_entropy" in methods.criteria_of("gmm")
    with pytest.raises(ValueError, match="needs an image config"):
        methods.ESTIMATORS["gmm"].criteria["sparse_expected_entropy"].build(tiny_two_objects.setup())


def test_run_trials_refuses_the_sparse_criterion_for_a_synthetic_config(tmp_path):
    cfg = load_config("configs/octagon.yaml")
    with pytest.raises(UserError, match="needs an image config"):
        prepare(cfg, tmp_path / "l.npz", planners=["sparse_expected_entropy"], out=tmp_path / "r.csv")
    assert list(tmp_path.iterdir()) == []


def test_run_trials_refuses_other_criteria_for_an_image_config(tmp_path):
    cfg = write_config(tmp_path, tiny_dict())
    before = sorted(tmp_path.iterdir())
    with pytest.raises(UserError, match="plans with sparse_expected_entropy"):
        prepare(cfg, tmp_path / "l.npz", planners=["merged_upper_bound"], out=tmp_path / "r.csv")
    with pytest.raises(UserError, match="does not exist"):
        prepare(cfg, tmp_path / "l.npz", out=tmp_path / "r.csv")
    assert sorted(tmp_path.rglob("*")) == before


@pytest.mark.parametrize("command", ["run-trials", "sweep"])
def test_particles_are_refused_for_an_image_config(tmp_path, command):
    from typer.testing import CliRunner

    from avp_cli.cli.main import app

    cfg = write_config(tmp_path, tiny_dict())
    extra = ["--set", "planning.stop_weight=0,1"] if command == "sweep" else []
    before = sorted(tmp_path.iterdir())
    res = CliRunner().invoke(
        app, [command, str(cfg.source), *extra, "--particles", "100", "--out", str(tmp_path / "r.csv")]
    )
    assert res.exit_code == 2
    assert (
        "--particles 100: the image experiment runs the gmm estimator only (its config has no particle filter)"
    ) in " ".join(res.output.split())
    assert sorted(tmp_path.iterdir()) == before


def test_the_image_config_refuses_a_repeated_key(tmp_path):
    path = tmp_path / "dup.yaml"
    write_config(tmp_path, tiny_dict(), "dup.yaml")
    path.write_text(path.read_text() + "seed: 3\n")
    from avp_cli.sensors.kinds import load

    with pytest.raises(UserError, match=f"{path}.*seed"):
        load(path)


def test_run_trials_refuses_a_photographed_object_before_writing(tmp_path):
    import cv2

    d = tiny_dict()
    photos = tmp_path / "photos"
    photos.mkdir()
    for az in (0, 180):  # two readable photographs of the training camera's size (checked when the config loads)
        cv2.imwrite(str(photos / f"{az:03d}.png"), np.full((240, 320), 128, np.uint8))
    d["objects"][1] = {"name": "mug", "images": {"dir": str(photos), "azimuths_deg": [0, 180], "distance_m": 0.4}}
    cfg = write_config(tmp_path, d)
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(
        UserError,
        match=r"objects\[1\] \(mug\): run-trials needs test views of every object; a "
        r"photographed object needs test_images",
    ):
        prepare(cfg, tmp_path / "l.npz", out=tmp_path / "r.csv")
    assert sorted(tmp_path.rglob("*")) == before
