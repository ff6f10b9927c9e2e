"""The trained feature likelihoods P(f detected | q, class c, viewpoint v) and their file format.

A likelihood is a *scaled* Gaussian mixture above a floor (paper §VI.A):

    P(f | q, c, v) = floor[f] + Σ_l exp(log_weights[c, v, f, l]) · N_wrapped(q; means[c, v, f, l],
    covariances[c, v, f, l])

with the floor the false-positive probability and the mixture's total weight carrying the scale
(detection − false positive)·s (see `avp_cli.training`). It is not a density in q.
"""

from __future__ import annotations

import io
import json
import os
import shlex
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avp_cli.arrays import LOG_2PI, PDF_SHIFTS, inv_logdet, shift_grid
from avp_cli.errors import UserError
from avp_cli.mixture import GaussianMixture

FORMAT_VERSION = 1
#: Evaluate pointwise likelihoods in blocks bounding the (states × components) temporaries.
_BLOCK_ELEMENTS = 2_000_000
_ARRAYS = ("floor", "log_weights", "means", "covariances", "periodic")


@dataclass(frozen=True)
class LikelihoodTable:
    """P(f detected | q, class c, viewpoint v) = floor[f] + Σ_l exp(log_weights[c,v,f,l]) N(q; means[c,v,f,l],
    covariances[c,v,f,l]) (periodic dims wrapped).

    Shapes: C classes, V viewpoints, F features, L components (padded), D state dims.
    """

    objects: tuple[str, ...]  # C class names
    features: tuple[str, ...]  # F feature names
    floor: np.ndarray  # (F,) false-positive probability
    log_weights: np.ndarray  # (C, V, F, L); -inf pads (a feature absent from an object: all -inf, P = floor)
    means: np.ndarray  # (C, V, F, L, D), periodic dims in [0, 2π)
    covariances: np.ndarray  # (C, V, F, L, D, D), symmetric positive definite (pads: identity)
    periodic: np.ndarray  # (D,) bool
    metadata: dict = field(
        default_factory=dict
    )  # config_hash, versions, per-likelihood components/calibration

    @property
    def n_viewpoints(self) -> int:
        return self.log_weights.shape[1]

    def mixture(self, c: int, v: int, f: int) -> GaussianMixture:
        """The scaled mixture (total weight = its scale, not 1) of class c, viewpoint v, feature f; pads
        dropped
        (zero components when the object does not carry the feature)."""
        keep = np.isfinite(self.log_weights[c, v, f])
        return GaussianMixture.from_log_weights(
            self.log_weights[c, v, f][keep],
            self.means[c, v, f][keep],
            self.covariances[c, v, f][keep],
            self.periodic,
        )

    def probability(self, c: int, v: int, f: int, states: np.ndarray) -> np.ndarray:
        """(N,) P(f detected | states (N, D), c, v) = floor + scaled mixture pdf."""
        return self.probabilities(c, states)[:, v, f]

    def probabilities(self, c: int, states: np.ndarray, viewpoints=None, features=None) -> np.ndarray:
        """(N, V', F') P(f detected | states (N, D), c, v) for the given viewpoints and features (default all)."""
        return feature_probabilities(self, c, states, viewpoints, features)

    # ---- file format: one .npz (stored zip, fixed timestamps) with a JSON metadata entry -------------------
    def save(self, path: str | Path) -> None:
        """Write atomically (temp file + os.replace); byte-identical for identical contents."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(
            self.metadata,
            format_version=FORMAT_VERSION,
            objects=list(self.objects),
            features=list(self.features),
        )
        entries = {name: np.ascontiguousarray(getattr(self, name)) for name in _ARRAYS}
        entries["metadata"] = np.array(json.dumps(meta, sort_keys=True))
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED) as zf:
                for name, arr in entries.items():
                    buf = io.BytesIO()
                    np.lib.format.write_array(buf, arr, allow_pickle=False)
                    info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                    info.external_attr = 0o644 << 16
                    zf.writestr(info, buf.getvalue())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | Path) -> LikelihoodTable:
        """Read a file written by `save`; a missing or unreadable file raises `UserError`."""
        path = Path(path)
        if not path.exists():
            raise UserError(
                f"{path}: no such likelihood file (create it with `avp train-likelihoods CONFIG`)"
            )
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {name: z[name] for name in _ARRAYS}
                meta = json.loads(str(z["metadata"]))
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise UserError(
                f"{path}: not a likelihood file written by `avp train-likelihoods` ({exc})"
            ) from None
        return cls(
            objects=tuple(meta["objects"]),
            features=tuple(meta["features"]),
            periodic=arrays.pop("periodic").astype(bool),
            metadata=meta,
            **arrays,
        )


def default_path(cfg) -> Path:
    """Where `avp train-likelihoods` writes the likelihoods of `cfg` by default."""
    return Path("data") / "likelihoods" / f"{cfg.name}.npz"


def load_trained(cfg, config_path: str | Path, path: str | Path | None = None) -> LikelihoodTable:
    """The likelihood file of `cfg` (default `default_path`), refused if missing or trained for another config.

    The messages name the exact command that (re)trains it.
    """
    path = default_path(cfg) if path is None else Path(path)
    train_cmd = f"avp train-likelihoods {shlex.quote(str(config_path))}"
    if path != default_path(cfg):
        train_cmd += f" --out {shlex.quote(str(path))}"
    if not path.is_file():
        raise UserError(f"likelihood file {path} does not exist; run: {train_cmd}")
    table = LikelihoodTable.load(path)
    want, got = cfg.likelihood_hash(), str(table.metadata.get("config_hash", ""))
    if got != want:
        raise UserError(
            f"likelihood file {path} is stale: it was trained for another config (its config hash "
            f"{got[:12] or 'missing'}, this config's {want[:12]}); retrain it with: {train_cmd}"
        )
    return table


def feature_probabilities(
    table: LikelihoodTable,
    c: int,
    states: np.ndarray,
    viewpoints: Sequence[int] | np.ndarray | None = None,
    features: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """P(f detected | states, class c, viewpoint v) → (N, V', F') for the chosen viewpoints and features.

    floor + scaled wrapped mixture (2π-shifts −2..+2 per periodic dimension, as `GaussianMixture.pdf`):
    the shifted Mahalanobis distances are expanded from the unshifted one, and the per-feature sums over
    the components are one matrix product.

    Args:
        table: the trained likelihoods.
        c: class index.
        states: (N, D) points (periodic dims in radians, any representative).
        viewpoints, features: indices (default: all).
    """
    x = np.atleast_2d(np.asarray(states, dtype=float))
    n_v_all, n_f_all = table.log_weights.shape[1:3]
    vi = np.arange(n_v_all) if viewpoints is None else np.atleast_1d(np.asarray(viewpoints, dtype=int))
    fi = np.arange(n_f_all) if features is None else np.atleast_1d(np.asarray(features, dtype=int))
    periodic = table.periodic
    dim = periodic.size
    lw = table.log_weights[c][np.ix_(vi, fi)]  # (V', F', L)
    n_l = lw.shape[-1]
    out = np.empty((x.shape[0], vi.size, fi.size))
    out[...] = table.floor[fi]
    flat = lw.reshape(-1)
    keep = np.flatnonzero(np.isfinite(flat))
    if keep.size == 0 or x.shape[0] == 0:
        return out
    means = table.means[c][np.ix_(vi, fi)].reshape(-1, dim)[keep]  # (K, D)
    inv, logdet = inv_logdet(table.covariances[c][np.ix_(vi, fi)].reshape(-1, dim, dim)[keep])
    scale = np.exp(flat[keep] - 0.5 * (dim * LOG_2PI + logdet))  # (K,) weight × Gaussian normalizer
    assign = np.zeros((keep.size, vi.size * fi.size))
    assign[np.arange(keep.size), keep // n_l] = 1.0  # component → its (viewpoint, feature) cell
    pidx = np.flatnonzero(periodic)
    ks = shift_grid(periodic, PDF_SHIFTS)[:, pidx]  # (S, P)
    quad = np.einsum("sp,kpq,sq->ks", ks, inv[:, pidx[:, None], pidx], ks)  # (K, S)
    n_s = ks.shape[0]
    block = max(1, _BLOCK_ELEMENTS // keep.size)
    for start in range(0, x.shape[0], block):
        xb = x[start : start + block]
        # per-dimension (n, K) planes: reductions over a short last axis are slow in numpy
        d = [xb[:, j, None] - means[None, :, j] for j in range(dim)]
        for j in pidx:
            d[j] = (d[j] + np.pi) % (2.0 * np.pi) - np.pi
        inv_d = [sum(inv[None, :, i, j] * d[j] for j in range(dim)) for i in range(dim)]
        maha0 = sum(d[i] * inv_d[i] for i in range(dim))  # (n, K)
        g = np.zeros_like(maha0)
        for s_ in range(n_s):  # the 5^P 2π-shifts (−2..+2) of the periodic dims
            cross = sum(ks[s_, j] * inv_d[p] for j, p in enumerate(pidx)) if pidx.size else 0.0
            g += np.exp(-0.5 * (maha0 + 2.0 * cross + quad[None, :, s_]))
        out[start : start + block] += ((g * scale) @ assign).reshape(-1, vi.size, fi.size)
    return out
