"""The compiled non-detection update and mutual-information kernels against the numpy reference: recorded
beliefs of real trials, generated mixtures (components across the 0/2π cut, weights down to 1e-300, D = 1…4
with any periodic mask, wide components), whole trials on both backends, and the cache stamp that ties the
kernels to the files they are compiled from."""

from __future__ import annotations

import hashlib
import importlib
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers.kernels import assert_same_belief, assert_same_trials, problems
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from numba.core.registry import CPUDispatcher

from avp_cli import kernels
from avp_cli.filtering import backend as B
from avp_cli.filtering.backend import gmm_non_detection
from avp_cli.filtering.estimators import GmmEstimator
from avp_cli.kernels import cache
from avp_cli.planning import mutual_information as MI
from avp_cli.planning.methods import Method
from avp_cli.run.trials import run_trial_thresholds
from avp_cli.studies.benchmark import record_steps

TOL = dict(rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module", autouse=True)
def compiled():
    kernels.warm_up()


def assert_backends_agree(state, table, viewpoint, detected, reduction):
    want = gmm_non_detection(state, table, viewpoint, detected, reduction, "numpy")
    got = gmm_non_detection(state, table, viewpoint, detected, reduction, "numba")
    assert_same_belief(got, want)
    return want


# ---- the non-detection update ----------------------------------------------------------------------------
def test_recorded_beliefs(tiny_two_objects):
    """Every recorded belief of 30 planned steps, with the step's own misses and with every feature missed."""
    setup = tiny_two_objects.setup()
    f = setup.config.filter
    reduction = (f.max_components, f.prune_below, f.merge_distance)
    steps = record_steps(setup, 30)
    n_missed = 0
    for s in steps:
        state = B.BeliefArrays.from_belief(s.belief)
        assert_backends_agree(state, setup.table, s.viewpoint, s.detected, reduction)
        n_missed += int((~s.detected).sum())
        assert_backends_agree(state, setup.table, s.viewpoint, np.zeros_like(s.detected), reduction)
    assert n_missed >= 30


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_generated_mixtures(problem):
    state, table, viewpoint, detected, reduction, _ = problem
    assert_backends_agree(state, table, viewpoint, detected, reduction)
    assert_backends_agree(state, table, viewpoint, np.zeros_like(detected), reduction)


def test_components_across_the_cut_with_tiny_weights():
    """Belief components centred on both sides of 0/2π with weights from 1 to 1e-300, likelihood components
    on the cut, some of them wide (several 2π-copies)."""
    from avp_cli.core.mixture import GaussianMixture
    from avp_cli.filtering.belief import Belief
    from avp_cli.models.likelihood import LikelihoodTable

    rng = np.random.default_rng(7)
    periodic = np.array([False, False, True])
    k = 9
    m = np.column_stack(
        [
            rng.normal(0, 0.3, k),
            rng.normal(0, 0.3, k),
            np.mod(rng.choice([-0.05, 0.05, 0.2, -0.2], k) + rng.normal(0, 0.02, k), 2 * np.pi),
        ]
    )
    cov = np.array([np.diag([0.05, 0.05, s**2]) for s in rng.choice([0.05, 0.5, 2.5], k)])
    lw = np.log(np.array([1.0] + list(10.0 ** rng.uniform(-300, -1, k - 1))))
    belief = B.BeliefArrays.from_belief(Belief([GaussianMixture.from_log_weights(lw, m, cov, periodic)], ["a"]))
    t_m = np.zeros((1, 1, 2, 2, 3))
    t_m[..., 2] = np.mod([[[-0.1, 0.1], [6.2, 0.0]]], 2 * np.pi)
    t_c = np.zeros((1, 1, 2, 2, 3, 3))
    t_c[...] = np.diag([0.1, 0.1, 0.09])
    t_c[0, 0, 1, 1, 2, 2] = 3.0**2  # wide in θ
    t_lw = np.log(np.full((1, 1, 2, 2), 0.3))
    table = LikelihoodTable(("a",), ("f0", "f1"), np.array([0.05, 0.1]), t_lw, t_m, t_c, periodic)
    for reduction in ((20, 0.0, 0.5), (3, 1e-4, 0.5), (1, 1e-2, 2.0)):
        after = assert_backends_agree(belief, table, 0, np.array([False, False]), reduction)
        assert np.isfinite(after.log_weights[0, : after.counts[0]]).all()


def test_the_estimator_uses_the_kernel_without_a_note(tiny_two_objects):
    setup = tiny_two_objects.setup()
    f = setup.config.filter
    prior = setup.estimator(Method("gmm", "planned")).belief
    ests = {
        b: GmmEstimator(
            prior, setup.table, f.max_components, f.prune_below, f.merge_distance, backend=b, negative_information=True
        )
        for b in B.BACKENDS
    }
    detected = np.array([True, False, False, True])
    with warnings.catch_warnings():
        warnings.simplefilter("error", B.BackendNote)
        ests["numba"].update(2, detected)
        ests["numba"].update(0, np.zeros(4, dtype=bool))
    ests["numpy"].update(2, detected)
    ests["numpy"].update(0, np.zeros(4, dtype=bool))
    assert_same_belief(ests["numba"].arrays, ests["numpy"].arrays)
    assert ests["numba"]._belief is None  # stayed in the kernels' padded form


# ---- the mutual-information kernels ------------------------------------------------------------------------
def test_sample_probabilities_of_recorded_beliefs(tiny_two_objects):
    setup = tiny_two_objects.setup()
    est = setup.estimator(Method("gmm", "planned", "mutual_information"))
    for i, s in enumerate(record_steps(setup, 12)):
        est.belief = s.belief
        classes, states, _ = est.sample(200, np.random.default_rng(i))
        states = states + 2 * np.pi * (i % 3 - 1) * setup.table.periodic  # any representative of the angles
        want = MI.sample_probabilities(setup.table, classes, states, "numpy")
        np.testing.assert_allclose(MI.sample_probabilities(setup.table, classes, states, "numba"), want, **TOL)
        assert want.min() >= setup.table.floor.min() and want.max() > 0.5


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems(), st.integers(0, 2**32 - 1))
def test_sample_probabilities_of_generated_tables(problem, seed):
    """D = 1…4, up to two periodic dims (three make numpy's copy grids slow), wide likelihood components,
    states anywhere (also far outside [0, 2π))."""
    _, table, _, _, _, _ = problem
    assume(table.periodic.sum() <= 2)
    rng = np.random.default_rng(seed)
    n_c, dim = table.log_weights.shape[0], table.periodic.size
    classes = rng.integers(n_c, size=30)
    states = rng.uniform(-1.5, 1.5, (30, dim)) + table.periodic * rng.uniform(-20.0, 20.0, (30, dim))
    want = MI.sample_probabilities(table, classes, states, "numpy")
    np.testing.assert_allclose(MI.sample_probabilities(table, classes, states, "numba"), want, **TOL)


@pytest.mark.parametrize("negative_information", [True, False])
@pytest.mark.parametrize("n_f", [1, 4, 7])
def test_enumerated_information(negative_information, n_f):
    """Probabilities at the clip bounds, weights down to 1e-300 and one dominant sample."""
    rng = np.random.default_rng(n_f + 10 * negative_information)
    p = rng.uniform(0.0, 1.0, (60, 5, n_f)) ** rng.uniform(0.2, 5.0, (1, 1, n_f))
    p[::7] = np.where(rng.random((9, 5, n_f)) < 0.5, 0.0, 1.0)
    log_w = np.log(10.0 ** rng.uniform(-300, 0, 60))
    log_w[3] = 5.0
    for lw in (log_w, np.full(60, -np.log(60))):
        want = MI.detection_mutual_information(p, lw, negative_information=negative_information)
        got = MI.detection_mutual_information(p, lw, negative_information=negative_information, backend="numba")
        np.testing.assert_allclose(got, want, **TOL)
    assert np.ptp(want) > 1e-3  # the candidates differ


def test_many_features_simulate_on_numpy_with_the_same_draws():
    p = np.random.default_rng(1).uniform(0.05, 0.95, (40, 3, 6))
    lw = np.full(40, -np.log(40))
    a = MI.detection_mutual_information(p, lw, 4, np.random.default_rng(5), 300)
    b = MI.detection_mutual_information(p, lw, 4, np.random.default_rng(5), 300, backend="numba")
    np.testing.assert_array_equal(a, b)


# ---- whole trials ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("negative_information", [True, False])
def test_trials_are_the_same_on_both_backends(tiny_two_objects, negative_information):
    """Random, the paper's planner and mutual information, with or without negative information: the same
    views, viewpoint sequences and estimates on both backends (the MI samples are drawn by the same rng calls)."""
    methods = [Method("gmm", "planned", "mutual_information"), Method("gmm", "random")]
    if negative_information:
        methods.append(Method("gmm", "planned"))
    runs = {}
    for backend in B.BACKENDS:
        setup = tiny_two_objects.setup()
        setup.backend = backend
        filt = setup.config.filter.model_copy(update={"negative_information": negative_information})
        setup.config = setup.config.model_copy(update={"filter": filt})
        runs[backend] = [run_trial_thresholds(setup, t, m, [10.0, 30.0]) for t in range(5) for m in methods]
    assert_same_trials(runs, atol=1e-12)


# ---- the cache stamp -------------------------------------------------------------------------------------
def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


MODULES = (
    "scalars",
    "matrices",
    "pairs",
    "update",
    "planner",
    "estimates",
    "lattice",
    "expected",
    "negative",
    "information",
    "particles",
)


def test_every_module_of_the_package_is_listed():
    assert {p.stem for p in Path(kernels.__file__).parent.glob("*.py")} == {*MODULES, "__init__", "cache", "warm"}


@pytest.mark.parametrize("name", MODULES)
def test_cached_kernels_are_stamped_with_every_source_they_compile(name):
    """Each cached kernel's stamp is the digests of its own file, then of the package's other files by name,
    then of core/arrays.py (listed here by hand, not by `cache.sources`)."""
    module = importlib.import_module(f"avp_cli.kernels.{name}")
    here = Path(module.__file__)
    others = sorted(f"{n}.py" for n in (*MODULES, "__init__", "cache", "warm") if n != name)
    want = (_sha(here), *(_sha(here.with_name(n)) for n in others), _sha(here.parent.parent / "core" / "arrays.py"))
    stamped = [
        obj
        for obj in vars(module).values()
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == module.__name__
    ]
    assert stamped and set(getattr(module, "KERNELS", ())) <= set(stamped)
    for obj in stamped:
        assert obj._cache._cache_file._source_stamp == want


def test_a_changed_or_added_kernel_file_changes_the_stamp(tmp_path):
    src = Path(kernels.__file__).parent
    copy = tmp_path / "avp_cli" / "kernels"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy.parent / "core").mkdir()
    shutil.copy(src.parent / "core" / "arrays.py", copy.parent / "core" / "arrays.py")
    before = cache.source_stamp(copy / "negative.py")
    assert before == cache.source_stamp(src / "negative.py") and len(before) == len(MODULES) + 3 + 1
    with open(copy / "pairs.py", "a") as fh:
        fh.write("\n# a change\n")
    after = cache.source_stamp(copy / "negative.py")
    i = [p.name for p in cache.sources(copy / "negative.py")].index("pairs.py")
    assert [a != b for a, b in zip(after, before, strict=True)] == [j == i for j in range(len(before))]
    (copy / "zeta.py").write_text("# a new module\n")
    assert len(cache.source_stamp(copy / "negative.py")) == len(before) + 1
