"""The expected-entropy kernel against the numpy reference: recorded steps of trained octagon and two-object
trials, generated mixtures (components across the 0/2π cut, D = 1…4, the periodic dim anywhere), nothing
enumerated (the paper's score), whole trials on both backends, and its cache keyed on every kernel source."""

from __future__ import annotations

import copy
import warnings
from unittest import mock

import numpy as np
import pytest
import yaml
from helpers import ROOT

from avp_cli import kernels
from avp_cli.config.load import load_config
from avp_cli.config.schema import Config
from avp_cli.core.arrays import wrap_angle
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering import backend as B
from avp_cli.filtering.belief import Belief
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.kernels import cache, expected, lattice, pairs, planner
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning import expected_entropy as ee
from avp_cli.planning.expected_entropy import ExpectedEntropyCriterion
from avp_cli.planning.gmm_entropy import GmmEntropyCriterion
from avp_cli.planning.methods import Method
from avp_cli.run.trials import TrialSetup, run_trial_thresholds
from avp_cli.sensors.synthetic.training import train_likelihoods
from avp_cli.studies.benchmark import record_steps

TOL = 1e-12


@pytest.fixture(scope="module", autouse=True)
def compiled():
    kernels.warm_up()


@pytest.fixture(scope="module")
def tiny_octagon(tmp_path_factory):
    """configs/octagon.yaml with few likelihood samples (3000) and two components: (config data, table)."""
    d = yaml.safe_load((ROOT / "configs" / "octagon.yaml").read_text())
    d["likelihood"].update(samples=3000, max_components=2)
    d["trials"]["max_views"] = 6
    path = tmp_path_factory.mktemp("tiny_octagon") / "octagon.yaml"
    path.write_text(yaml.safe_dump(d))
    return d, train_likelihoods(load_config(path))


def _estimator(belief, table, backend):
    return GmmEstimator(belief, table, max_components=20, prune_below=1e-4, merge_distance=0.5, backend=backend)


def entropy_rounding(coef, w, m, c, periodic, mass, cov) -> np.ndarray:
    """(V, O) first-order bound on the rounding error (nats) of the entropy bound h(o) that `outcome_moments`'
    results (mass, cov) give, from its arguments.

    Each class's covariance Σ = S/m − μμᵀ comes from signed sums of n = T·M terms coef·w·(Σ_k + δδᵀ) (δ the
    component mean about 0 in linear dims, about the posterior's circular mean in periodic ones): its entries
    are off by at most 3γκ‖S̄‖ (γ = nε, κ = Σ|coef·w| / m the cancellation, ‖S̄‖ the largest entry of the
    |coef·w|-weighted Σ_k + |δ||δ|ᵀ per unit of that weight), so ½ log det Σ by at most ½D‖Σ⁻¹‖₂ times that,
    and the class entropy by γκ(1 + |log p|). nan where a class with mass has no positive-definite Σ."""
    a = np.abs(coef)
    n_t, n_m, dim = w.shape[1], w.shape[3], m.shape[-1]
    gamma = n_t * n_m * np.finfo(float).eps
    pidx = np.flatnonzero(periodic)
    ref = np.arctan2(
        np.einsum("vot,vtcm,vtcmp->vocp", coef, w, np.sin(m[..., pidx])),
        np.einsum("vot,vtcm,vtcmp->vocp", coef, w, np.cos(m[..., pidx])),
    )  # (V, O, C, P)
    delta = np.broadcast_to(np.abs(m)[:, None], (*coef.shape[:2], *m.shape[1:])).copy()  # (V, O, T, C, M, D)
    delta[..., pidx] = np.abs(wrap_angle(m[:, None][..., pidx] - ref[:, :, None, :, None, :]))
    weight = a[..., None, None] * w[:, None]  # (V, O, T, C, M)
    absolute = weight.sum((2, 4))  # (V, O, C)
    second = np.einsum("votcm,votcmde->vocde", weight, np.abs(c)[:, None] + delta[..., :, None] * delta[..., None, :])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = absolute / np.abs(mass)
        s_bar = (second / absolute[..., None, None]).max((-1, -2))
        eig = np.linalg.eigvalsh(np.where((mass > 0)[..., None, None], cov, np.eye(dim)))[..., 0]
        p = np.clip(mass, 0.0, None) / np.clip(mass, 0.0, None).sum(-1, keepdims=True)
        per_class = 0.5 * dim / eig * 3 * gamma * kappa * s_bar + gamma * kappa * (1 + np.abs(np.log(p)))
    per_class = np.where(mass > 0, np.where(eig > 0, per_class, np.nan), 0.0)
    return (p * per_class).sum(-1)


def assert_same_outcomes(belief, table, negative: bool, cap: int = 20, **kw):
    """Kernel vs numpy on one belief: the same enumerated features and detections, probabilities, entropies
    and scores within 1e-12 (absolute: probabilities and nats). Returns the numpy outcomes.

    With negative information an outcome's posterior is a signed sum of the G_T (coefficients −1 for the
    missed features), so a rare outcome's moments come from the cancellation of terms up to 1/P(o) times
    larger, and a posterior covariance close to singular takes its log-determinant from them: there the
    summand P(o)·h(o) of the score is compared, within 1e-12 plus P(o) times the reference's own first-order
    rounding bound on h(o) (`entropy_rounding`)."""
    with mock.patch.object(ee, "outcome_moments", wraps=ee.outcome_moments) as moments:
        want = ExpectedEntropyCriterion(negative, cap=cap, backend="numpy", **kw).outcomes(
            _estimator(belief, table, "numpy")
        )
    got = ExpectedEntropyCriterion(negative, cap=cap, backend="numba", **kw).outcomes(
        _estimator(belief, table, "numba")
    )
    np.testing.assert_array_equal(got.features, want.features)
    np.testing.assert_array_equal(got.detected, want.detected)
    for name in ("probability", "truncation"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=TOL, err_msg=name)
    if negative:
        # the full posteriors, then the detected-only ones that outcomes without a proper full one fall back to
        full, *fallback = (
            entropy_rounding(*call.args, *ee.outcome_moments(*call.args)) for call in moments.call_args_list
        )
        bound = full
        for b in fallback:
            bound = np.where(np.isnan(bound), b, bound)
        slack = TOL + want.probability * np.nan_to_num(bound, nan=0.0)  # no bound: 1e-12 (outcomes of empty slots)
        assert np.all(np.abs(got.probability * got.entropy - want.probability * want.entropy) <= slack)
        assert np.all(np.abs(got.expected - want.expected) <= slack.sum(-1))
    else:
        np.testing.assert_allclose(got.entropy, want.entropy, rtol=0, atol=TOL)
        np.testing.assert_allclose(got.expected, want.expected, rtol=0, atol=TOL)
    return want


@pytest.mark.parametrize("negative", [False, True])
def test_recorded_octagon_steps(tiny_octagon, negative):
    d, table = tiny_octagon
    setup = TrialSetup.build(Config.model_validate(d), table)
    steps = record_steps(setup, 24)
    enumerated = 0
    for s in steps:
        out = assert_same_outcomes(s.belief, table, negative)
        enumerated += int((out.features >= 0).sum())
    assert enumerated >= 24  # outcomes were enumerated, not only the paper's single one


@pytest.mark.parametrize("negative", [False, True])
def test_recorded_two_object_steps(tiny_two_objects, negative):
    """Two classes: the class term of the mixed-state entropy and per-class masses of each outcome."""
    setup = tiny_two_objects.setup()
    for s in record_steps(setup, 24):
        assert_same_outcomes(s.belief, setup.table, negative)


def _spd(rng, dim, low, high):
    q, _ = np.linalg.qr(rng.normal(size=(dim, dim)))
    return (q * rng.uniform(low, high, dim)) @ q.T


def random_problem(seed: int, periodic: np.ndarray | None = None):
    """A belief and likelihood table over D = 1…4 dims with a random periodic mask (or the given one); a third
    of the angles within 0.3 rad of the 0/2π cut, weights down to 1e-30, likelihood components up to 5 rad
    wide (with one periodic dim)."""
    rng = np.random.default_rng(seed)
    dim = int(rng.integers(1, 5))
    mask = rng.random(dim) < 0.5
    if rng.random() < 0.8:
        mask[rng.integers(dim)] = True
    periodic, dim = (mask, dim) if periodic is None else (np.asarray(periodic, dtype=bool), len(periodic))
    n_c, n_v, n_f, n_l, k = (int(rng.integers(1, n + 1)) for n in (2, 3, 4, 3, 8))

    def means(shape):
        x = rng.uniform(-1.0, 1.0, (*shape, dim))
        near_cut = np.mod(rng.uniform(-0.3, 0.3, (*shape, dim)), 2 * np.pi)
        angle = np.where(rng.random((*shape, dim)) < 0.35, near_cut, np.mod(x * np.pi, 2 * np.pi))
        return np.where(periodic, angle, x)

    mixtures = []
    for _ in range(n_c):
        n = int(rng.integers(1, k + 1))
        covs = np.array([_spd(rng, dim, 0.02, 0.8) for _ in range(n)])
        mixtures.append(
            GaussianMixture.from_log_weights(np.log(10.0 ** rng.uniform(-30, 0, n)), means((n,)), covs, periodic)
        )
    belief = Belief(mixtures, [str(c) for c in range(n_c)])
    shape = (n_c, n_v, n_f, n_l)
    t_lw = np.log(rng.uniform(0.1, 1.0, shape) * 2.0 / n_l)  # peaks of P up to ~0.9
    t_lw[rng.random(shape) < 0.2] = -np.inf  # padding and features an object does not carry
    wide = 1.0 + 24.0 * periodic * (periodic.sum() == 1) * (rng.random((*shape, dim)) < 0.2)  # copies: (2n + 1)^P
    t_cov = np.array([_spd(rng, dim, 0.05, 1.0) for _ in range(t_lw.size)]).reshape(*shape, dim, dim)
    t_cov = t_cov * np.sqrt(wide[..., :, None] * wide[..., None, :])
    t_lw = t_lw + 0.5 * np.log(np.linalg.det(2 * np.pi * t_cov))  # component peaks of the given heights
    floor = rng.uniform(0.0, 0.1, n_f) * (rng.random(n_f) < 0.8)
    table = LikelihoodTable(
        tuple(map(str, range(n_c))), tuple(map(str, range(n_f))), floor, t_lw, means(shape), t_cov, periodic
    )
    return belief, table


@pytest.mark.parametrize("negative", [False, True])
def test_generated_mixtures(negative):
    cut = 0
    for seed in range(40):
        belief, table = random_problem(seed)
        pidx = np.flatnonzero(belief.periodic)
        angles = np.concatenate([gm.means[:, pidx].ravel() for gm in belief.mixtures])
        cut += int(np.sum((angles < 0.3) | (angles > 2 * np.pi - 0.3)))
        assert_same_outcomes(belief, table, negative, cap=int(1 + seed % 12), epsilon=1e-3 * (seed % 3))
    assert cut >= 20  # components straddling 0/2π were exercised


@pytest.mark.parametrize("negative", [False, True])
def test_generated_poses(negative):
    """D = 3 with the periodic dim at each place or none: the kernel's scalar pose path (`_pose_product`),
    with likelihoods wide enough in the angle that its work space grows."""
    for seed in range(16):
        periodic = np.zeros(3, dtype=bool)
        if seed % 4 < 3:
            periodic[seed % 4] = True
        belief, table = random_problem(100 + seed, periodic)
        assert_same_outcomes(belief, table, negative, cap=int(2 + seed % 9))


def test_pose_product_is_the_general_product():
    """`_pose_product` (pairs set up where used) gives the same bits as `_pair_setups` then `_gaussian_product`
    on every (class, viewpoint, feature) of generated poses; with too little work space it writes nothing and
    says how many copies per side a pair needs."""
    from avp_cli.filtering.backend import kernel_table

    ke = lattice
    calls = grown = 0
    for seed in range(8):
        periodic = np.zeros(3, dtype=bool)
        if seed % 4 < 3:
            periodic[seed % 4] = True
        belief, table = random_problem(200 + seed, periodic)
        lw, m, c, counts = B.belief_args(_estimator(belief, table, "numba").arrays)
        t = kernel_table(table)
        n_c, k, n_l = lw.shape[0], lw.shape[1], t.log_weights.shape[3]
        p, cap, consts = (int(t.pidx[0]) if t.pidx.size else -1), 3, kernels.constants()
        rows = k * n_l
        q = pairs._pair_arrays(rows, 3)
        for cls, v, f in np.ndindex(n_c, t.log_weights.shape[1], t.log_weights.shape[2]):
            t_args = (t.log_weights, t.means, t.covariances)
            copies, _ = pairs._pair_setups(m, c, cls, counts[cls], *t_args, v, f, t.pidx, consts[1], q, 0, lw, False)
            grid, largest = kernels.shift_grid(t.pidx.size, max(copies, 1))
            work = pairs._candidates(rows * grid.shape[0], np.empty(cap, dtype=np.int64))
            out = [
                (
                    np.zeros((n_c, cap)),
                    np.zeros((n_c, cap, 3)),
                    np.zeros((n_c, cap, 3, 3)),
                    np.zeros(n_c, dtype=np.int64),
                )
                for _ in range(2)
            ]
            belief = (lw, m, c, counts)
            dd, gain = np.empty(3), np.empty((1, 3, 3))
            ke._gaussian_product(
                belief, cls, v, f, t.log_weights, t.pidx, cap, consts[0], q, 0, grid, largest, work, dd, gain, out[0]
            )
            pose_args = (cls, v, f, *t_args, p, cap, consts[0], consts[1])
            assert ke._pose_product(belief, *pose_args, work, out[1]) == -1
            for a, b in zip(*out, strict=True):
                np.testing.assert_array_equal(a, b)
            calls += int(out[1][3][cls] > 0)
            small = pairs._candidates(1, np.empty(cap, dtype=np.int64))
            n_before = out[1][3].copy()
            n_pairs = counts[cls] * int(np.isfinite(t.log_weights[cls, v, f]).sum())
            if n_pairs >= 2 or (n_pairs == 1 and copies > 0):
                need = ke._pose_product(belief, *pose_args, small, out[1])
                assert 0 <= need <= copies and np.array_equal(out[1][3], n_before)
                grown += 1
    assert calls >= 20 and grown >= 20


def test_top_is_kernels_select_for_any_window():
    """`_top` chooses as `kernels._select` (ties to the lower index) whatever bound its quickselect starts from:
    below every key, among them (at least cap above, or fewer: the fallback) and above every key."""
    rng = np.random.default_rng(5)
    for _ in range(300):
        n, cap = int(rng.integers(1, 60)), int(rng.integers(1, 25))
        keys = np.rint(rng.normal(0.0, 3.0, n)).astype(float)  # many ties
        want = np.empty(cap, dtype=np.int64)
        kept = planner._select(keys, n, cap, want)
        for low in (-np.inf, *rng.uniform(-8.0, 8.0, 3), np.inf):
            got = np.empty(cap, dtype=np.int64)
            assert lattice._top(keys, n, cap, got, np.empty(n), float(low)) == kept
            np.testing.assert_array_equal(got[:kept], want[:kept])


def test_nothing_enumerated_gives_the_papers_score(tiny_two_objects):
    setup = tiny_two_objects.setup()
    for s in record_steps(setup, 12):
        for negative in (False, True):
            est = _estimator(s.belief, setup.table, "numba")
            out = ExpectedEntropyCriterion(negative, cap=20, epsilon=0.5, backend="numba").outcomes(est)
            assert out.features.shape[1] == 0 and out.probability.shape == (setup.table.n_viewpoints, 1)
            paper = GmmEntropyCriterion(cap=20, backend="numba").scores(est)
            np.testing.assert_allclose(out.expected, paper, rtol=0, atol=TOL)
            np.testing.assert_allclose(
                out.expected,
                GmmEntropyCriterion(cap=20).scores(_estimator(s.belief, setup.table, "numpy")),
                rtol=0,
                atol=TOL,
            )


@pytest.mark.parametrize("negative", [False, True])
def test_whole_trials_choose_the_same_viewpoints_on_both_backends(tiny_two_objects, negative):
    d = copy.deepcopy(tiny_two_objects.data)
    d["filter"]["negative_information"] = negative
    cfg = Config.model_validate(d)
    runs = {}
    for backend in B.BACKENDS:
        setup = TrialSetup.build(cfg, tiny_two_objects.table, backend=backend)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", B.BackendNote)  # the non-detection update runs on numpy
            runs[backend] = [
                run_trial_thresholds(setup, t, Method("gmm", "planned", "expected_entropy"), [10.0]) for t in range(5)
            ]
    views = 0
    for a, b in zip(*runs.values(), strict=True):
        for x, y in zip(a, b, strict=True):
            assert x.sequence == y.sequence and x.stopped_by == y.stopped_by and x.est_object == y.est_object
            np.testing.assert_allclose(x.est_pose, y.est_pose, rtol=0, atol=1e-12)
            views += len(x.sequence)
    assert views >= 10


def test_no_backend_note_for_expected_entropy(tiny_two_objects):
    setup = TrialSetup.build(tiny_two_objects.config, tiny_two_objects.table, backend="numba")
    est = setup.estimator(Method("gmm", "planned"))
    strategy = setup.strategy(Method("gmm", "planned", "expected_entropy"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", B.BackendNote)  # a note would raise here
        choice = strategy.choose(est, np.zeros(setup.table.n_viewpoints), 0, np.random.default_rng(0))
    assert 0 <= int(choice) < setup.table.n_viewpoints


def test_the_cache_is_keyed_on_every_kernel_source():
    """The stamp numba compares before loading a cached kernel holds the digest of every file it is compiled
    from: the cache just written loads under it, and is stale when any one digest differs (as after an edit of
    pairs.py, a helper this kernel inlines, or of arrays.py)."""
    cache_file = expected.expected_entropy._cache._cache_file
    stamp = cache_file._source_stamp
    names = [p.name for p in cache.sources(expected.__file__)]
    assert isinstance(stamp, tuple) and len(stamp) == len(names) and all(len(h) == 64 for h in stamp)
    assert names[0] == "expected.py" and {"pairs.py", "lattice.py", "arrays.py"} <= set(names)
    assert cache_file._load_index()  # fresh: warm_up's compile (or load) is in the index
    for i in range(len(stamp)):
        stale = copy.copy(cache_file)
        stale._source_stamp = stamp[:i] + ("0" * 64,) + stamp[i + 1 :]
        assert stale._load_index() == {}, names[i]
    assert set(kernels.warm_up()) == {k.__name__ for k in kernels.KERNELS} >= {"expected_entropy", "planner_scores"}
