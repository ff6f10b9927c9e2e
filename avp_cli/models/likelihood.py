"""The trained feature likelihoods P(f detected | q, class c, viewpoint v) and their file format.

A likelihood is a *scaled* Gaussian mixture above a floor (paper §VI.A):

    P(f | q, c, v) = floor[f] + Σ_l exp(log_weights[c, v, f, l]) · N_wrapped(q; means[c, v, f, l],
    covariances[c, v, f, l])

with the floor the false-positive probability and the mixture's total weight carrying the scale
(detection − false positive)·s (see `avp_cli.sensors.synthetic.training`). It is not a density in q.

A file is trusted only after checks: its bytes (`avp_cli.io.npz.read_entries`: npy headers before any allocation, the
SHA-256 of the contents), on its own (`table_problem`: names, dtypes, shapes, finite values,
symmetric positive definite covariances) and against the config it serves (`load_trained`: the config hash,
then `config_mismatch`: names, shape, floors, viewpoints).
"""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avp_cli.core.arrays import LOG_2PI, copies_per_side, inv_logdet, shift_grid, wrap_precision
from avp_cli.core.mixture import GaussianMixture
from avp_cli.errors import MAX_SHOWN, UserError, shown
from avp_cli.io.npz import NOT_AN_NPZ, read_entries, save_npz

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
    metadata: dict = field(default_factory=dict)  # config_hash, versions, per-likelihood components/calibration

    @property
    def n_viewpoints(self) -> int:
        return self.log_weights.shape[1]

    def mixture(self, c: int, v: int, f: int) -> GaussianMixture:
        """The scaled mixture (total weight = its scale, not 1) of class c, viewpoint v, feature f; pads dropped
        (zero components when the object does not carry the feature)."""
        keep = np.isfinite(self.log_weights[c, v, f])
        return GaussianMixture.from_log_weights(
            self.log_weights[c, v, f][keep],
            self.means[c, v, f][keep],
            self.covariances[c, v, f][keep],
            self.periodic,
        )

    def at_poses(self, poses) -> LikelihoodTable:
        """The same likelihoods seen from other camera poses (V', 3) [x m, y m, heading rad]: every
        camera-frame mixture of the metadata (written by `avp_cli.sensors.synthetic.training`) moved exactly to
        each pose (`avp_cli.core.frames.to_world_frame`), in this table's layout (C, V', F, L, …). The metadata's
        ``viewpoints`` become ``poses``; its calibration figures are those of the trained viewpoints.
        ValueError when the metadata holds no camera-frame mixtures (a file of an older version)."""
        from avp_cli.core.frames import to_world_frame

        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        entries = [e for e in self.metadata.get("likelihoods", []) if e.get("n_components")]
        if not entries or any("camera_frame" not in e for e in entries):
            raise ValueError("this likelihood file holds no camera-frame mixtures (retrain it)")
        C, _, F, L = self.log_weights.shape
        D = self.periodic.size
        lw = np.full((C, len(poses), F, L), -np.inf)
        means = np.zeros((C, len(poses), F, L, D))
        covs = np.broadcast_to(np.eye(D), (C, len(poses), F, L, D, D)).copy()
        for e in entries:  # object × feature likelihoods
            c, f = self.objects.index(e["object"]), self.features.index(e["feature"])
            cam = e["camera_frame"]
            k = len(cam["log_weights"])
            lw[c, :, f, :k] = cam["log_weights"]
            means[c, :, f, :k], covs[c, :, f, :k] = to_world_frame(
                np.asarray(cam["means"]), np.asarray(cam["covariances"]), poses
            )
        meta = dict(self.metadata, viewpoints=poses.tolist())
        return LikelihoodTable(self.objects, self.features, self.floor, lw, means, covs, self.periodic, meta)

    def probability(self, c: int, v: int, f: int, states: np.ndarray) -> np.ndarray:
        """(N,) P(f detected | states (N, D), c, v) = floor + scaled mixture pdf."""
        return self.probabilities(c, states)[:, v, f]

    def probabilities(self, c: int, states: np.ndarray, viewpoints=None, features=None) -> np.ndarray:
        """(N, V', F') P(f detected | states (N, D), c, v) for the given viewpoints and features (default all)."""
        return feature_probabilities(self, c, states, viewpoints, features)

    # ---- file format: one .npz (stored zip, fixed timestamps) with a JSON metadata entry -------------------
    def save(self, path: str | Path) -> None:
        """Write atomically (temp file renamed over `path`, the umask's permissions); byte-identical for
        identical contents."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(
            self.metadata,
            format_version=FORMAT_VERSION,
            objects=list(self.objects),
            features=list(self.features),
        )
        save_npz(path, {name: getattr(self, name) for name in _ARRAYS}, meta)

    @classmethod
    def load(cls, path: str | Path) -> LikelihoodTable:
        """Read a file written by `save`, checked by `table_problem`; `UserError` naming the file when it is
        missing, a directory, unreadable, not such a file, or inconsistent (shapes, NaN, covariances)."""
        path = Path(path)
        if path.is_dir():
            raise UserError(f"{path}: is a directory, not a likelihood file")
        if not path.exists():
            raise UserError(f"{path}: no such likelihood file (create it with `avp train-likelihoods CONFIG`)")
        try:
            arrays, meta = _read_entries(path)
        except PermissionError:
            raise UserError(f"{path}: cannot read the likelihood file (permission denied)") from None
        except NOT_AN_NPZ as exc:
            why = str(exc)[:MAX_SHOWN]
            raise UserError(f"{path}: not a likelihood file written by `avp train-likelihoods` ({why})") from None
        problem = table_problem(arrays, meta)
        if problem:
            raise UserError(f"{path}: not a valid likelihood file: {problem}")
        return cls(
            objects=tuple(meta["objects"]),
            features=tuple(meta["features"]),
            periodic=arrays.pop("periodic"),
            metadata=meta,
            **arrays,
        )


def _read_entries(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays and the metadata of a likelihood file: no pickles, each npy header checked before anything
    is allocated, the contents against their SHA-256 (`avp_cli.io.npz.read_entries`)."""
    return read_entries(path, _ARRAYS, require_digest=True)


def table_problem(arrays: dict[str, np.ndarray], meta: dict) -> str | None:
    """What is wrong with the arrays and metadata of a likelihood file on their own (None when sound).

    Checks the format version, the names, the dtypes, the shapes (C, V, F, L) / (…, D) / (…, D, D) / (F,) /
    (D,) against each other and the names, and the values: floor in [0, 1], log-weights finite or −inf
    (padding), means and covariances finite, covariances symmetric positive definite.
    """
    if meta.get("format_version") != FORMAT_VERSION:
        return f"format_version {shown(meta.get('format_version'))}, this avp reads {FORMAT_VERSION}"
    for key in ("objects", "features"):
        names = meta.get(key)
        if not (isinstance(names, list) and names and all(isinstance(n, str) and n for n in names)):
            return f"metadata {key} is not a list of names ({shown(names)})"
    for name, arr in arrays.items():
        kind = "b" if name == "periodic" else "f"
        if arr.dtype.kind != kind:
            return f"{name} has dtype {arr.dtype}, not {'bool' if kind == 'b' else 'float'}"
    lw, means, covs = arrays["log_weights"], arrays["means"], arrays["covariances"]
    if lw.ndim != 4:
        return f"log_weights has shape {lw.shape}, not (objects, viewpoints, features, components)"
    D = arrays["periodic"].size
    C, V, F, L = lw.shape
    want = {
        "log_weights": (len(meta["objects"]), V, len(meta["features"]), L),
        "means": (C, V, F, L, D),
        "covariances": (C, V, F, L, D, D),
        "floor": (F,),
        "periodic": (D,),
    }
    for name, shape in want.items():
        if arrays[name].shape != shape:
            return (
                f"{name} has shape {arrays[name].shape}, expected {shape} ({len(meta['objects'])} objects and "
                f"{len(meta['features'])} features named, {L} components, {D} dims)"
            )
    floor = arrays["floor"]
    checks = (
        ("floor", ~((floor >= 0.0) & (floor <= 1.0)), "outside [0, 1] or NaN"),
        ("log_weights", np.isnan(lw) | (lw == np.inf), "NaN or +inf (only -inf pads)"),
        ("means", ~np.isfinite(means), "not finite"),
        ("covariances", ~np.isfinite(covs).all(axis=(-2, -1)), "not finite"),
    )
    for name, bad, what in checks:
        if bad.any():
            return f"{name} is {what} at index {_first(bad)}"
    if covs.size:
        scale = np.maximum(np.abs(covs).max(axis=(-2, -1)), 1e-300)
        asym = np.abs(covs - np.swapaxes(covs, -1, -2)).max(axis=(-2, -1)) > 1e-9 * scale
        if asym.any():
            return f"covariances is not symmetric at index {_first(asym)}"
        not_pd = np.linalg.eigvalsh(covs.reshape(-1, D, D)).min(axis=-1).reshape(covs.shape[:-2]) <= 0.0
        if not_pd.any():
            return f"covariances is not positive definite at index {_first(not_pd)}"
    return None


def _first(mask: np.ndarray) -> tuple[int, ...]:
    """The index of the first True of ``mask``."""
    return tuple(int(i) for i in np.argwhere(mask)[0])


def config_mismatch(table: LikelihoodTable, cfg) -> str | None:
    """What makes a sound `table` unfit for `cfg` beyond its config hash (None when it fits): the object and
    feature names, the shape (objects × viewpoints × features × components, D), the floors (the sensors'
    false-positive probabilities), the periodic dims and the viewpoint poses recorded in the metadata."""
    want = (len(cfg.objects), cfg.n_viewpoints, len(cfg.feature_names), cfg.likelihood.max_components)
    if table.objects != tuple(cfg.object_names):
        return f"objects {shown(list(table.objects))}, the config has {shown(cfg.object_names)}"
    if table.features != tuple(cfg.feature_names):
        return f"features {shown(list(table.features))}, the config has {shown(cfg.feature_names)}"
    if table.log_weights.shape != want or table.periodic.tolist() != cfg.periodic.tolist():
        got = " × ".join(map(str, table.log_weights.shape))
        return (
            f"{got} (objects × viewpoints × features × components) in {table.periodic.size} dims, the config "
            f"needs {' × '.join(map(str, want))} in {cfg.periodic.size}"
        )
    if not np.array_equal(table.floor, cfg.false_positive_probability):
        fp = cfg.false_positive_probability.tolist()
        return f"floor {shown(table.floor.tolist())}, the sensors' false-positive probabilities {shown(fp)}"
    vps = np.asarray(table.metadata.get("viewpoints", []), dtype=float)
    if vps.shape != (want[1], 3) or not np.allclose(vps, cfg.viewpoint_poses(), rtol=0.0, atol=1e-9):
        return f"its metadata viewpoints are not the config's viewpoint {cfg.viewpoints.kind}"
    return None


def default_path(cfg) -> Path:
    """Where `avp train-likelihoods` writes the likelihoods of `cfg` by default."""
    return Path("data") / "likelihoods" / f"{cfg.name}.npz"


def _stale(table: LikelihoodTable, cfg) -> str | None:
    want, got = cfg.likelihood_hash(), str(table.metadata.get("config_hash", ""))
    if got == want:
        return None
    return f"it was trained for another config (its config hash {got[:12] or 'missing'}, this config's {want[:12]})"


def load_trained(cfg, config_path: str | Path, path: str | Path | None = None) -> LikelihoodTable:
    """The likelihood file of `cfg` (default `default_path`), refused if missing, unreadable, trained for
    another config (hash) or not fitting it (`config_mismatch`).

    The messages name the exact command that (re)trains it.
    """
    path = default_path(cfg) if path is None else Path(path)
    train_cmd = f"avp train-likelihoods {shlex.quote(str(config_path))}"
    if path != default_path(cfg):
        train_cmd += f" --out {shlex.quote(str(path))}"
    if path.is_dir():
        raise UserError(f"likelihood file {path} is a directory, not a likelihood file")
    if not path.exists():
        raise UserError(f"likelihood file {path} does not exist; run: {train_cmd}")
    try:
        table = LikelihoodTable.load(path)
    except UserError as exc:
        raise UserError(f"{exc}; retrain it with: {train_cmd}") from None
    stale = _stale(table, cfg)
    if stale:
        raise UserError(f"likelihood file {path} is stale: {stale}; retrain it with: {train_cmd}")
    mismatch = config_mismatch(table, cfg)
    if mismatch:
        raise UserError(
            f"likelihood file {path} does not fit the config its hash names (edited or damaged?): {mismatch}; "
            f"retrain it with: {train_cmd}"
        )
    return table


def retrain_reason(cfg, path: str | Path) -> str | None:
    """Why the existing file at ``path`` cannot serve `cfg` ("is stale", "cannot be read (…)", "does not fit
    the config (…)"), or None when it is up to date: what `avp train-likelihoods --if-needed` asks."""
    try:
        table = LikelihoodTable.load(path)
    except UserError as exc:
        return f"cannot be read ({str(exc).removeprefix(f'{path}: ')})"
    if _stale(table, cfg):
        return "is stale"
    mismatch = config_mismatch(table, cfg)
    return f"does not fit the config ({mismatch})" if mismatch else None


def feature_probabilities(
    table: LikelihoodTable,
    c: int,
    states: np.ndarray,
    viewpoints: Sequence[int] | np.ndarray | None = None,
    features: Sequence[int] | np.ndarray | None = None,
) -> np.ndarray:
    """P(f detected | states, class c, viewpoint v) → (N, V', F') for the chosen viewpoints and features.

    floor + scaled wrapped mixture (as `GaussianMixture.pdf`, the 2π-shifts each block of states needs,
    `copies_per_side`): the shifted Mahalanobis distances are expanded from the unshifted one, and the
    per-feature sums over the components are one matrix product.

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
    covs = table.covariances[c][np.ix_(vi, fi)].reshape(-1, dim, dim)[keep]
    inv, logdet = inv_logdet(covs)
    scale = np.exp(flat[keep] - 0.5 * (dim * LOG_2PI + logdet))  # (K,) weight × Gaussian normalizer
    assign = np.zeros((keep.size, vi.size * fi.size))
    assign[np.arange(keep.size), keep // n_l] = 1.0  # component → its (viewpoint, feature) cell
    pidx = np.flatnonzero(periodic)
    lam = wrap_precision(covs, inv, periodic) if pidx.size else None
    block = max(1, _BLOCK_ELEMENTS // keep.size)
    for start in range(0, x.shape[0], block):
        xb = x[start : start + block]
        # per-dimension (n, K) planes: reductions over a short last axis are slow in numpy
        d = [xb[:, j, None] - means[None, :, j] for j in range(dim)]
        for j in pidx:
            d[j] = (d[j] + np.pi) % (2.0 * np.pi) - np.pi
        inv_d = [sum(inv[None, :, i, j] * d[j] for j in range(dim)) for i in range(dim)]
        maha0 = sum(d[i] * inv_d[i] for i in range(dim))  # (n, K)
        n = copies_per_side(lam, np.sqrt(sum(inv_d[p] ** 2 for p in pidx))) if lam is not None else 0
        ks = shift_grid(periodic, n)[:, pidx]  # (S, P)
        quad = np.einsum("sp,kpq,sq->ks", ks, inv[:, pidx[:, None], pidx], ks)  # (K, S)
        g = np.zeros_like(maha0)
        for s_ in range(ks.shape[0]):  # the (2n+1)^P 2π-shifts of the periodic dims
            cross = sum(ks[s_, j] * inv_d[p] for j, p in enumerate(pidx)) if pidx.size else 0.0
            g += np.exp(-0.5 * (maha0 + 2.0 * cross + quad[None, :, s_]))
        out[start : start + block] += ((g * scale) @ assign).reshape(-1, vi.size, fi.size)
    return out
