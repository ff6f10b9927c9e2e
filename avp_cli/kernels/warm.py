"""What every kernel module's warm-up and the backend pass besides the arrays: the reference's tunable
constants (`constants`) and tiny inputs of every argument type (`tiny_problem`). Compiles nothing."""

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
