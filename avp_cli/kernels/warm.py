"""What every kernel module's warm-up and the backend pass besides the arrays: the reference's tunable
constants (`constants`) and tiny inputs of every argument type (`tiny_problem`, and the filter updates'
arguments on them, `update_arguments`). Compiles nothing."""

from __future__ import annotations

import numpy as np

from avp_cli.core import arrays


def constants() -> np.ndarray:
    """The reference's tunable constants, passed to the kernels as an argument (a cached kernel would keep
    a module constant it was compiled with): [arrays.TIE_SCALE, arrays.WRAP_LOG, log arrays.NEGLIGIBLE_COPY]."""
    return np.array([arrays.TIE_SCALE, arrays.WRAP_LOG, np.log(arrays.NEGLIGIBLE_COPY)])


def tiny_problem() -> tuple:
    """A belief and a likelihood table with every argument type the kernels take, on tiny inputs (warm-ups):
    (lw, m, c, counts, t_lw, t_m, t_c, floor, pidx), one class of 2 components in D = 2 (the second periodic),
    2 viewpoints × 1 feature × 1 component."""
    dim, n_c, k, n_v, n_f, n_l = 2, 1, 2, 2, 1, 1
    c = np.zeros((n_c, k, dim, dim))
    c[...] = np.eye(dim)
    t_c = np.zeros((n_c, n_v, n_f, n_l, dim, dim))
    t_c[...] = np.eye(dim)
    return (
        np.log(np.full((n_c, k), 0.5)),
        np.zeros((n_c, k, dim)),
        c,
        np.full(n_c, k, dtype=np.int64),
        np.zeros((n_c, n_v, n_f, n_l)),
        np.zeros((n_c, n_v, n_f, n_l, dim)),
        t_c,
        np.full(n_f, 0.05),
        np.array([1], dtype=np.int64),
    )


#: the arguments before `constants()` of `gmm_update` and `gmm_non_detection`
UpdateArguments = tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    int,
    np.ndarray,
    np.ndarray,
    int,
    float,
    float,
]


def update_arguments(floor_logs: bool) -> UpdateArguments:
    """The arguments before `constants()` that `gmm_update` (floor_logs: the floors' logs) and
    `gmm_non_detection` (the floors) take, on `tiny_problem`: (lw, m, c, counts, log totals, t_lw, t_m, t_c,
    floors, viewpoint 0, features [0], pidx, max_components 4, log(prune_below) = log 10⁻⁴, merge_distance² 0.25)."""
    lw, m, c, counts, t_lw, t_m, t_c, floor, pidx = tiny_problem()
    floors = np.log(floor) if floor_logs else floor
    zero = np.zeros(1, dtype=np.int64)
    return (
        lw,
        m,
        c,
        counts,
        np.zeros(len(counts)),
        t_lw,
        t_m,
        t_c,
        floors,
        0,
        zero,
        pidx,
        4,
        float(np.log(1e-4)),
        0.25,
    )
