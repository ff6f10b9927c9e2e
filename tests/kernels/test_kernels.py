"""The compiled kernels against the numpy reference: recorded steps of real trials, generated mixtures
(components across the 0/2π cut, weights down to 1e-300, D = 1…4 with the periodic dimension anywhere),
the tie-robust orders, numpy's pairwise summation, the fallback note and the on-disk cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT
from helpers.kernels import TOL, assert_same_belief, problems, spd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from avp_cli import kernels
from avp_cli.core.arrays import descending_order, tie_key, top_indices
from avp_cli.core.mixture import GaussianMixture
from avp_cli.filtering import backend as B
from avp_cli.kernels import estimates, information, matrices, negative, pairs, planner, scalars
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning import gmm_entropy
from avp_cli.planning.methods import Method
from avp_cli.run.trials import run_trial_thresholds
from avp_cli.studies.benchmark import record_steps


@pytest.fixture(scope="module", autouse=True)
def compiled():
    kernels.warm_up()


def assert_same_everything(
    state: B.BeliefArrays, table: LikelihoodTable, viewpoint: int, detected: np.ndarray, reduction, cap: int
) -> B.BeliefArrays:
    """Every kernel against numpy on one state; returns the (numpy) updated state."""
    want = B.gmm_update(state, table, viewpoint, detected, reduction, "numpy")
    assert_same_belief(B.gmm_update(state, table, viewpoint, detected, reduction, "numba"), want)
    h_np, det_np = gmm_entropy.planner_scores(want, table, cap, backend="numpy")
    h_nb, det_nb = gmm_entropy.planner_scores(want, table, cap, backend="numba")
    np.testing.assert_array_equal(det_nb, det_np)
    np.testing.assert_allclose(h_nb, h_np, **TOL)
    for x, y in zip(B.merged(want, "numba"), B.merged(want, "numpy"), strict=True):
        np.testing.assert_allclose(x, y, **TOL)
    np.testing.assert_allclose(want.class_probabilities, want.to_belief().class_probabilities, **TOL)
    c = int(np.argmax(want.class_probabilities))
    np.testing.assert_allclose(B.mode(want, c, "numba"), B.mode(want, c, "numpy"), rtol=0, atol=1e-12)
    return want


# ---- recorded steps of real trials -------------------------------------------------------------------
def test_recorded_steps_of_planned_trials(tiny_two_objects):
    setup = tiny_two_objects.setup()
    f = setup.config.filter
    reduction, cap = (f.max_components, f.prune_below, f.merge_distance), f.max_components
    steps = record_steps(setup, 40)
    assert len(steps) == 40 and sum(s.detected.sum() for s in steps) >= 30
    choices = []
    for s in steps:
        state = B.BeliefArrays.from_belief(s.belief)
        after = assert_same_everything(state, setup.table, s.viewpoint, s.detected, reduction, cap)
        h, _ = gmm_entropy.planner_scores(after, setup.table, cap, backend="numba")
        h_np, _ = gmm_entropy.planner_scores(after, setup.table, cap, backend="numpy")
        choices.append((int(np.argmin(h + s.visits)), int(np.argmin(h_np + s.visits))))
    assert all(a == b for a, b in choices)


def test_whole_trials_are_the_same_on_both_backends(tiny_two_objects):
    cfg = tiny_two_objects.setup().config
    runs = {}
    for backend in B.BACKENDS:
        setup = tiny_two_objects.setup()
        setup.backend = backend
        runs[backend] = [
            run_trial_thresholds(setup, t, Method("gmm", s), [10.0, 30.0])
            for t in range(6)
            for s in ("planned", "random")
        ]
    assert cfg.trials.max_views == 6
    for a, b in zip(*runs.values(), strict=True):
        for x, y in zip(a, b, strict=True):
            assert x.sequence == y.sequence and x.stopped_by == y.stopped_by and x.est_object == y.est_object
            np.testing.assert_allclose(x.est_pose, y.est_pose, rtol=0, atol=1e-12)
            np.testing.assert_allclose(x.est_std, y.est_std, rtol=0, atol=1e-12)


# ---- generated mixtures ----------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problems())
def test_generated_mixtures(problem):
    state, table, viewpoint, detected, reduction, cap = problem
    if not (table.floor > 0).all():  # zero floor: an absent feature annihilates its class
        present = np.isfinite(table.log_weights[:, viewpoint]).any(axis=-1)  # (C, F)
        if detected[~present.all(axis=0) & (table.floor == 0)].any():
            with pytest.raises(ValueError):
                B.gmm_update(state, table, viewpoint, detected, reduction, "numpy")
            with pytest.raises(ValueError):
                B.gmm_update(state, table, viewpoint, detected, reduction, "numba")
            return
    assert_same_everything(state, table, viewpoint, detected, reduction, cap)


# ---- wide components: the copies each sum needs -----------------------------------------------------------
def test_kernel_pdf_and_evidence_of_wide_components():
    from helpers.wrapped import fourier_wrapped_normal, periodic_grid

    pidx = np.array([0], dtype=np.int64)
    t = np.linspace(0.0, 2 * np.pi, 25)
    for sigma in (0.3, 3.0, 100.0):
        c = np.full((1, 1, 1), sigma**2)
        inv, logdet = 1.0 / c, np.log(c[:, 0, 0])
        got = [
            estimates._logpdf(
                np.array([x]),
                np.zeros(1),
                np.array([[0.4]]),
                c,
                inv,
                logdet,
                pidx,
                np.empty(1),
                np.empty(1),
                kernels.constants()[1],
            )
            for x in t
        ]
        np.testing.assert_allclose(np.exp(got), fourier_wrapped_normal(t, 0.4, sigma), rtol=1e-12, atol=1e-15)
    # P(f) of a σ = 2.5 rad belief under a σ = 2.5 rad likelihood without floor: their overlap
    lw, m, c = np.zeros((1, 1)), np.array([[[0.3]]]), np.full((1, 1, 1, 1), 2.5**2)
    t_lw, t_m, t_c = np.zeros((1, 1, 1, 1)), np.full((1, 1, 1, 1, 1), 2.0), np.full((1, 1, 1, 1, 1, 1), 2.5**2)
    prob = kernels.detection_probabilities(
        lw, m, c, np.ones(1, dtype=np.int64), t_lw, t_m, t_c, np.zeros(1), pidx, kernels.constants()
    )
    g = periodic_grid(4096)
    overlap = (fourier_wrapped_normal(g, 0.3, 2.5) * fourier_wrapped_normal(g, 2.0, 2.5)).sum() * (2 * np.pi / g.size)
    assert prob[0, 0] == pytest.approx(overlap, rel=1e-12)


@pytest.mark.parametrize(
    "periodic",
    [[False, False, True], [True, False, False], [False, True, False], [False, False, False], [True, False, True]],
)
def test_scalar_pose_paths_give_the_bits_of_the_general_ones(periodic):
    """D = 3 with at most one periodic dim runs as scalar code: the same bits as the general loops (one pair
    at a time), whichever dim is periodic; with two periodic dims the general path runs."""
    rng = np.random.default_rng(len(periodic) + 3 * int(np.argmax(periodic)) + sum(periodic))
    pidx = np.flatnonzero(periodic).astype(np.int64)
    k, n_v, n_f, n_l, wrap_log = 6, 2, 2, 3, kernels.constants()[1]
    m = rng.uniform(0.0, 2 * np.pi, (1, k, 3))
    c = np.array([[spd(rng, 3, 0.02, 1.5) * (40.0 if i % 3 == 0 else 1.0) for i in range(k)]])  # some wide
    lw = np.log(rng.uniform(0.01, 1.0, (1, k)))
    t_lw = np.log(rng.uniform(0.1, 1.0, (1, n_v, n_f, n_l)))
    t_lw[0, 1, 0, 1] = -np.inf
    t_m = rng.uniform(0.0, 2 * np.pi, (1, n_v, n_f, n_l, 3))
    t_c = np.array([spd(rng, 3, 0.05, 3.0) for _ in range(t_lw.size)]).reshape(*t_lw.shape, 3, 3)
    rows = 2 + k * n_l  # rows from offset 2
    for v in range(n_v):
        for f in range(n_f):
            q = pairs._pair_arrays(rows, 3)
            q_base, q_maha, q_n, q_inv, q_d, q_inv_d = q
            n_max, share = pairs._pair_setups(m, c, 0, k, t_lw, t_m, t_c, v, f, pidx, wrap_log, q, 2, lw, True)
            assert n_max == q_n[2:].max() and (n_max > 0) == (pidx.size > 0)
            grid, largest = kernels.shift_grid(pidx.size, n_max + 1)  # a larger grid: the same terms, same order
            assert share == pairs._evidence(lw, 0, k, t_lw, v, f, pidx, grid, largest, q, 2)
            assert pairs._pair_setups(m, c, 0, k, t_lw, t_m, t_c, v, f, pidx, wrap_log, q, 2, lw, False) == (n_max, 0.0)
            for kk in range(k):
                for lc in range(n_l):
                    r = 2 + kk * n_l + lc
                    if not np.isfinite(t_lw[0, v, f, lc]):
                        assert q_n[r] == -1
                        continue
                    inv, d, inv_d = np.empty((3, 3)), np.empty(3), np.empty(3)
                    base, maha, n = pairs._pair_setup(
                        m[0, kk],
                        c[0, kk],
                        t_m[0, v, f, lc],
                        t_c[0, v, f, lc],
                        pidx,
                        inv,
                        d,
                        inv_d,
                        np.empty((3, 3)),
                        wrap_log,
                    )
                    assert (q_base[r], q_maha[r], q_n[r]) == (base, maha, n)
                    for got, want in ((q_inv[r], inv), (q_d[r], d), (q_inv_d[r], inv_d)):
                        np.testing.assert_array_equal(got, want)
                    gain, cov = np.empty((1, 3, 3)), np.empty((4, 3, 3))
                    matrices._gain_cov(c, 0, kk, q_inv, r, gain, 0, cov, 3)
                    mean_ref, cov_ref, gain_ref = np.empty(3), np.empty((3, 3)), np.empty((3, 3))
                    matrices._posterior(m[0, kk], c[0, kk], inv, d, pidx, mean_ref, cov_ref, gain_ref)
                    np.testing.assert_array_equal(gain[0], gain_ref)
                    np.testing.assert_array_equal(cov[3], cov_ref)


def test_shift_grids_are_the_reference_order():
    from avp_cli.core.arrays import shift_grid

    for mask in ([True], [True, False, True], [True, True, True]):
        periodic = np.array(mask)
        pidx = np.flatnonzero(periodic)
        for n in range(4):
            grid, largest = kernels.shift_grid(pidx.size, n)
            np.testing.assert_array_equal(2 * np.pi * grid, shift_grid(periodic, n)[:, pidx])
            np.testing.assert_array_equal(largest, np.abs(grid).max(axis=1))


# ---- orders and sums -----------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.sampled_from([-3.0, -1.0, -1.0 + 1e-13, -1.0 - 4e-14, 0.0, -np.inf, -2.5]), min_size=1, max_size=60),
    st.integers(1, 70),
)
def test_tie_robust_orders_match_brute_force(values, cap):
    x = np.array(values)
    brute = sorted(range(len(x)), key=lambda i: (-tie_key(x[i]), i))
    np.testing.assert_array_equal(descending_order(x), brute)
    np.testing.assert_array_equal(scalars._descending(tie_key(x), len(x)), brute)
    want = sorted(brute[:cap])
    np.testing.assert_array_equal(top_indices(x, cap), want)
    out = np.empty(cap, dtype=np.int64)
    n = planner._select(tie_key(x), len(x), cap, out)
    np.testing.assert_array_equal(out[:n], want)


def test_reduction_leaders_do_not_depend_on_the_last_bits():
    """Mirror-image components (a symmetric prior) whose weights differ only by rounding noise: the
    reduction picks the same leaders, in the same order, whichever of the two is heavier in the last bits."""
    periodic = np.array([False, True])
    means = np.array([[0.0, 1.0], [0.0, 2 * np.pi - 1.0], [0.0, 0.0], [0.0, np.pi]])
    cov = np.broadcast_to(np.diag([0.1, 0.05]), (4, 2, 2))
    base = np.log([0.3, 0.3, 0.2, 0.2])
    out = []
    for noise in (0.0, 1e-15, -1e-15):
        lw = base + np.array([0.0, noise, 0.0, -noise])
        red = GaussianMixture.from_log_weights(lw, means, cov, periodic).reduced(2, 1e-4, 0.5)
        out.append(red.means)
    for means_ in out[1:]:
        np.testing.assert_allclose(means_, out[0], rtol=0, atol=1e-12)
    # component 0 leads and the cap gives it both components equidistant from the two leaders (θ = 0, π)
    assert out[0][0, 1] == pytest.approx(1.0 + (0.2 * (np.pi - 1.0) - 0.2) / 0.7, abs=1e-12)
    assert out[0][1, 1] == pytest.approx(2 * np.pi - 1.0, abs=1e-12)


@pytest.mark.parametrize("n", [1, 3, 7, 8, 9, 15, 16, 17, 100, 128, 129, 200, 300, 1000])
def test_pairwise_sum_is_numpys(n):
    rng = np.random.default_rng(n)
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-8, 8, n)
    assert scalars._psum(x, n) == np.sum(x)
    shift = float(x.max())
    np.testing.assert_allclose(scalars._pairwise(x, n, shift, True), np.sum(np.exp(x - shift)), rtol=1e-14)


# ---- dispatch, fallback and cache ------------------------------------------------------------------------
def test_unknown_backend_and_fallback_note(tiny_two_objects):
    setup = tiny_two_objects.setup()
    state = B.BeliefArrays.from_belief(setup.estimator(Method("gmm", "planned")).belief)
    with pytest.raises(ValueError, match=r"unknown backend 'cuda' \(known: numba, numpy\)"):
        B.merged(state, "cuda")
    with pytest.warns(B.BackendNote, match="no kernel for criterion 'huber_upper_bound'; its scores run on numpy"):
        h, det = gmm_entropy.planner_scores(state, setup.table, 20, "huber_upper_bound", "numba")
    h_np, det_np = gmm_entropy.planner_scores(state, setup.table, 20, "huber_upper_bound", "numpy")
    np.testing.assert_array_equal(h, h_np)
    np.testing.assert_array_equal(det, det_np)


def test_a_second_process_loads_the_kernels_from_the_cache():
    code = "import json; from avp_cli import kernels; print(json.dumps(kernels.warm_up()))"
    env = dict(os.environ, NUMBA_DEBUG_CACHE="0")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env, cwd=ROOT)
    hits = json.loads(out.stdout.strip().splitlines()[-1])
    every = (*kernels.KERNELS, *negative.KERNELS, *information.KERNELS)
    assert set(hits) == {k.__name__ for k in every}
    assert all(v >= 1 for v in hits.values()), hits
