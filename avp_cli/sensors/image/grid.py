"""The precomputed detection grid: real SIFT matches of real degraded renders on a grid of relative poses.

Cells: every rendered object × condition variant g (``detection.variants``, drawn by `scenes.variant_conditions`)
× azimuth α_i = offset + i·step (``detection.azimuth_step_deg`` from ``azimuth_offset_deg``, off the training
azimuths) × distance r_j (``detection.distances_m``); the object stands on the optical axis (bearing 0). Each
cell is rendered with its own noise and backdrop offset (``default_rng([seed, 8, object, g, i, j])``),
SIFT-detected and matched against the database (`detect`). A photographed object with ``test_images`` takes
its cell's photograph instead (`photos.grid_photo_files`; the same one for every variant); whether its
matches are correct is unknown (``correct`` False; the per-cell counts of correct matches are the tins').
The grid is built once by ``workers`` processes (tqdm on stderr) and cached as
``data/detections/<name>-<hash>.npz`` keyed by `ImageConfig.grid_hash`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avp_cli.errors import UserError
from avp_cli.io.npz import load_npz, save_npz
from avp_cli.sensors.image import detect, scenes
from avp_cli.sensors.image.parallel import MapTasks, parallel_map
from avp_cli.sensors.image.photos import grid_photo_files
from avp_cli.sensors.image.render import relative_pose

FORMAT = "avp image detection grid"
ARRAYS = ("azimuths", "distances", "objects", "offsets", "type", "u", "v", "size", "correct")


@dataclass(frozen=True)
class DetectionGrid:
    """Detections per cell (object k of `objects`, variant g, azimuth i, distance j) in CSR form: cell
    ((k·G + g)·A + i)·R + j holds entries offsets[cell]:offsets[cell + 1] of type, u, v, size, correct."""

    azimuths: np.ndarray  # (A,) rad
    distances: np.ndarray  # (R,) m
    objects: np.ndarray  # (K,) config object index of each gridded object
    offsets: np.ndarray  # (K·G·A·R + 1,)
    type: np.ndarray
    u: np.ndarray
    v: np.ndarray
    size: np.ndarray
    correct: np.ndarray
    metadata: dict = field(default_factory=dict)

    @property
    def n_variants(self) -> int:
        return (len(self.offsets) - 1) // (len(self.objects) * len(self.azimuths) * len(self.distances))

    def cell_index(self, obj: int, variant: int, i: int, j: int) -> int:
        k = int(np.flatnonzero(self.objects == obj)[0])
        return ((k * self.n_variants + variant) * len(self.azimuths) + i) * len(self.distances) + j

    def save(self, path: str | Path) -> None:
        save_npz(path, {n: getattr(self, n) for n in ARRAYS}, dict(self.metadata, format=FORMAT))

    @classmethod
    def load(cls, path: str | Path) -> DetectionGrid:
        arrays, meta = load_npz(path, ARRAYS, "detection grid")
        return cls(**arrays, metadata=meta)


def grid_path(cfg) -> Path:
    return Path("data") / "detections" / f"{cfg.name}-{cfg.grid_hash()[:16]}.npz"


def grid_axes(cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(azimuths (A,) rad, distances (R,) m, gridded object indices (K,))."""
    d = cfg.detection
    n = round(360.0 / d.azimuth_step_deg)
    az = np.mod(np.deg2rad(d.azimuth_offset_deg + d.azimuth_step_deg * np.arange(n)), 2 * np.pi)
    objs = np.array(
        [c for c, o in enumerate(cfg.objects) if o.tin is not None or o.test_images is not None], dtype=np.int64
    )
    return az, np.asarray(d.distances_m, dtype=float), objs


def grid_items(cfg) -> list[tuple]:
    """(object, relative pose, variant, seed, test photograph or None) of every cell, in cell order (the
    photographs checked first: `UserError` naming a missing or bad one)."""
    az, dist, objs = grid_axes(cfg)
    photos = {int(c): grid_photo_files(cfg, int(c)) for c in objs if cfg.objects[c].tin is None}
    return [
        (
            int(c),
            relative_pose(float(a), float(r)),
            g,
            [cfg.seed, 8, int(c), g, i, j],
            photos[int(c)][i * len(dist) + j] if int(c) in photos else None,
        )
        for c in objs
        for g in range(cfg.detection.variants)
        for i, a in enumerate(az)
        for j, r in enumerate(dist)
    ]


def build_grid(cfg, model, progress: bool = False, map_tasks: MapTasks | None = None) -> DetectionGrid:
    """Render, detect and match every cell (module docstring), on `map_tasks` (`parallel.parallel_map`);
    deterministic for a config and database."""
    az, dist, objs = grid_axes(cfg)
    if len(objs) == 0:
        raise UserError(
            f"{cfg.source}: objects: the detection grid needs at least one rendered object (tin) "
            "or a photographed one with test_images"
        )
    t0 = time.perf_counter()
    items = grid_items(cfg)
    scenes.decode_inputs(cfg)
    dets = parallel_map(
        detect.detect_item,
        items,
        workers=cfg.workers,
        initializer=detect.init_detector,
        initargs=detect.detector_args(cfg, model.database),
        desc="detection grid",
        progress=progress,
        chunksize=4,
        map_tasks=map_tasks,
    )
    counts = np.array([len(d) for d in dets])
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def cat(name, dtype):
        return np.concatenate([getattr(d, name) for d in dets]).astype(dtype) if dets else np.zeros(0, dtype)

    correct = cat("correct", bool)
    rendered = sum(item[4] is None for item in items)
    meta = {
        "grid_hash": cfg.grid_hash(),
        "config_hash": cfg.likelihood_hash(),
        "cells": len(items),
        "build_s": time.perf_counter() - t0,
        "workers": cfg.workers if map_tasks is not None else 1,
        "detections_per_cell": float(counts.mean()) if len(counts) else 0.0,
        "correct_per_cell": float(correct.sum() / rendered) if rendered else float("nan"),
    }
    return DetectionGrid(
        az,
        dist,
        objs,
        offsets,
        cat("type", np.int32),
        cat("u", np.float32),
        cat("v", np.float32),
        cat("size", np.float32),
        correct,
        meta,
    )


def load_or_build_grid(
    cfg, model, progress: bool = False, path: str | Path | None = None, map_tasks: MapTasks | None = None
) -> DetectionGrid:
    """The cached grid of `cfg` if its hash matches, else built and cached (the cache file is ours: it is
    named by the hash, so no other file is replaced)."""
    path = grid_path(cfg) if path is None else Path(path)
    if path.is_file():
        grid = DetectionGrid.load(path)
        if grid.metadata.get("grid_hash") == cfg.grid_hash():
            return grid
    grid = build_grid(cfg, model, progress, map_tasks)
    grid.save(path)
    return grid
