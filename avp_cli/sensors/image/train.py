"""Offline training of an image experiment: the feature database, the type likelihoods and their calibration,
saved together in one .npz (no pickle) with the counts in its metadata.

`train_image_model(cfg)` builds the database (`database`), fits ρ_tc per class and type (`likelihoods`),
renders ``likelihood.calibration_views`` degraded views per tin at azimuths and distances drawn with
``default_rng([seed, 5, object])`` (uniform azimuth, distance uniform over the grid's range, other condition
variants than the grid's), matches them and measures detection probability and clutter per type.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avp_cli.errors import UserError
from avp_cli.io.npz import load_npz, save_npz
from avp_cli.sensors.image import database as dbm
from avp_cli.sensors.image import detect, scenes
from avp_cli.sensors.image.likelihoods import ARRAYS as LIK_ARRAYS
from avp_cli.sensors.image.likelihoods import TypeLikelihoods, calibrate, canonical, fit_densities
from avp_cli.sensors.image.parallel import MapTasks, parallel_map
from avp_cli.sensors.image.render import relative_pose

FORMAT = "avp image likelihoods"
CALIBRATION_VARIANTS = 1_000_000  # calibration views use condition variants from here on (the grid's are 0..G-1)


@dataclass(frozen=True)
class ImageModel:
    """What `avp train-likelihoods` writes for an image config: the feature database and the likelihoods."""

    database: dbm.FeatureDatabase
    likelihoods: TypeLikelihoods

    @property
    def metadata(self) -> dict:
        return {
            "format": FORMAT,
            "config_hash": self.database.metadata["config_hash"],
            "database": self.database.metadata,
            "likelihoods": self.likelihoods.metadata,
            "clutter_density": self.likelihoods.clutter_density,
            "counts": self.database.counts,
        }

    def save(self, path: str | Path) -> None:
        arrays = {f"db_{k}": v for k, v in self.database.arrays().items()}
        arrays.update({f"lik_{k}": v for k, v in self.likelihoods.arrays().items()})
        save_npz(path, arrays, self.metadata)

    @classmethod
    def load(cls, path: str | Path) -> ImageModel:
        names = tuple(f"db_{k}" for k in dbm.ARRAYS) + tuple(f"lik_{k}" for k in LIK_ARRAYS)
        arrays, meta = load_npz(path, names, "image likelihood file (written by `avp train-likelihoods`)")
        if meta.get("format") != FORMAT:
            raise UserError(f"{path}: not an image likelihood file (format {meta.get('format')!r})")
        db = dbm.FeatureDatabase(**{k: arrays[f"db_{k}"] for k in dbm.ARRAYS}, metadata=meta["database"])
        lik = TypeLikelihoods(
            **{k: arrays[f"lik_{k}"] for k in LIK_ARRAYS},
            clutter_density=float(meta["clutter_density"]),
            metadata=meta["likelihoods"],
        )
        return cls(db, lik)


def default_path(cfg) -> Path:
    """Where the likelihood file of an image config goes by default (as for the synthetic sensor)."""
    return Path("data") / "likelihoods" / f"{cfg.name}.npz"


def load_trained(cfg, path: str | Path | None, config_path: str, remedy: str) -> ImageModel:
    """The likelihood file of `cfg` (default `default_path`), refused (`UserError` naming `remedy`, the
    command that makes it) if missing or trained for another config."""
    path = default_path(cfg) if path is None else Path(path)
    if not path.is_file():
        raise UserError(f"image likelihood file {path} does not exist; train it with: {remedy}")
    model = ImageModel.load(path)
    got, want = str(model.metadata.get("config_hash", "")), cfg.likelihood_hash()
    if got != want:
        raise UserError(
            f"image likelihood file {path} is stale (trained for config hash {got[:12] or 'missing'}, "
            f"{config_path} has {want[:12]}); retrain it with: {remedy}"
        )
    return model


def calibration_items(cfg) -> list[tuple]:
    """(object, relative pose, condition variant, seed) of every calibration view (rendered objects only)."""
    lo, hi = min(cfg.detection.distances_m), max(cfg.detection.distances_m)
    items = []
    for c, o in enumerate(cfg.objects):
        if o.tin is None:
            continue
        rng = np.random.default_rng([cfg.seed, 5, c])
        for i in range(cfg.likelihood.calibration_views):
            pose = relative_pose(float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(lo, hi)))
            items.append((c, pose, CALIBRATION_VARIANTS + i, [cfg.seed, 6, c, i]))
    return items


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and its finished children (worker pools)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def train_image_model(cfg, progress: bool = False, map_tasks: MapTasks | None = None) -> ImageModel:
    """Database, likelihoods and calibration of `cfg` (module docstring), `cfg.workers` processes of
    `map_tasks` (`parallel.parallel_map`; none: this process). Deterministic for a config."""
    from threadpoolctl import threadpool_limits

    t0, c0 = time.perf_counter(), cpu_seconds()
    scenes.decode_inputs(cfg)
    db = dbm.build_database(cfg, progress=progress, map_tasks=map_tasks)
    t1, c1 = time.perf_counter(), cpu_seconds()
    f_train = cfg.camera.training.focal_px
    z = canonical(db.azimuth, db.distance, db.bearing, db.size, f_train)
    n_views = np.array([o["views"] for o in db.counts["per_object"]])
    ms = cfg.likelihood.min_std
    min_std = np.array([np.deg2rad(ms.azimuth_deg), ms.lateral_m, ms.log_size])
    with threadpool_limits(limits=1):
        lw, means, covs, counts, fit_info = fit_densities(
            z,
            db.object_index,
            db.keypoint_type,
            db.feature,
            db.n_types,
            n_views,
            min_std,
            cfg.likelihood.max_components,
            cfg.seed,
            cfg.workers,
            map_tasks,
        )
    t2, c2 = time.perf_counter(), cpu_seconds()
    T = db.n_types
    lik = TypeLikelihoods(lw, means, covs, np.zeros(T), np.zeros(T), counts, 1.0)
    items = calibration_items(cfg)
    dets = parallel_map(
        detect.detect_item,
        items,
        workers=cfg.workers,
        initializer=detect.init_detector,
        initargs=detect.detector_args(cfg, db),
        desc="calibration views",
        progress=progress,
        map_tasks=map_tasks,
    )
    expected, hits, false = np.zeros(T), np.zeros(T), np.zeros(T)
    view_sizes: list[np.ndarray] = []
    for (c, pose, _, _), d in zip(items, dets, strict=True):
        azimuth = np.mod(np.arctan2(pose[1], pose[0]) + np.pi - pose[2], 2 * np.pi)
        expected += lik.expected_counts(np.array([azimuth]), c)[0]
        np.add.at(hits, d.type[d.correct], 1)
        np.add.at(false, d.type[~d.correct], 1)
        view_sizes.append(d.size)
    type_kp = np.bincount(db.keypoint_type, minlength=T).astype(float)
    sizes = np.concatenate(view_sizes) if view_sizes else np.zeros(0)
    if len(items) and len(sizes) >= 2:
        p, lam, cal = calibrate(expected, hits, false, len(items), type_kp, cfg.likelihood.shrinkage)
        lo, hi = np.quantile(sizes, [0.005, 0.995])
        log_range = float(np.log(hi / lo))
    else:  # nothing rendered to calibrate with (photographs only): the configured rates
        p = np.full(T, cfg.likelihood.detection_probability)
        lam = cfg.likelihood.clutter_per_view * type_kp / max(type_kp.sum(), 1)
        cal = {"views": 0, "note": "no rendered object: likelihood.detection_probability and clutter_per_view"}
        log_range = float(np.log(cfg.camera.test.width / 8.0))
    kappa = 1.0 / (cfg.camera.test.width * max(log_range, 1e-3))
    t3, c3 = time.perf_counter(), cpu_seconds()
    meta = {
        "config_hash": cfg.likelihood_hash(),
        "fit": fit_info,
        "calibration": cal,
        "log_size_range": log_range,
        "min_std": min_std.tolist(),
        "timings_s": {"database": t1 - t0, "densities": t2 - t1, "calibration": t3 - t2, "total": t3 - t0},
        "cpu_s": {"database": c1 - c0, "densities": c2 - c1, "calibration": c3 - c2, "total": c3 - c0},
        "detection_probability": {"median": float(np.median(p)), "mean": float(np.mean(p))},
        "clutter_per_view": float(lam.sum()),
    }
    lik = TypeLikelihoods(lw, means, covs, p, lam, counts, kappa, meta)
    return ImageModel(db, lik)


def summary(model: ImageModel) -> str:
    """The database counts and the likelihood fit as text."""
    m = model.likelihoods.metadata
    cal = m["calibration"]
    lines = [
        dbm.summary(model.database),
        f"{m['fit']['groups']} type likelihoods (class × type), {m['fit']['em_fits']} by EM with more than one "
        f"component; calibration on {cal['views']} degraded views: "
        f"{cal.get('correct_matches_per_view', float('nan')):.1f} correct and "
        f"{cal.get('false_matches_per_view', float('nan')):.1f} false matches per view, detection "
        f"probability {cal.get('global_detection_probability', float('nan')):.3f} per training keypoint",
        "times: " + _phases(m["timings_s"]),
    ]
    if m.get("cpu_s"):  # files trained before CPU times were recorded have none
        lines.append("CPU: " + _phases(m["cpu_s"]))
    return "\n".join(lines)


def _phases(seconds: dict) -> str:
    """The phases' seconds in the order they run (a loaded file's metadata comes back with sorted keys)."""
    order = ("database", "densities", "calibration", "total")
    keys = [k for k in order if k in seconds] + sorted(k for k in seconds if k not in order)
    return ", ".join(f"{k} {seconds[k]:.1f} s" for k in keys)
