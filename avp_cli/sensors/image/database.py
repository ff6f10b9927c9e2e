"""The feature database of the training views (the paper's §VI.B): build, count, save, load.

For every object: its training views (``training.views`` renders of the tin in azimuth steps from
``training.distance_m``, or the user's photographs), SIFT keypoints of each, correspondences between
neighbouring views (see `features`), physical features as chains of correspondences, the single-view ones
suppressed (SIFT on a rendered view runs on the tin's image box plus `CROP_MARGIN_PX` of its plain
backdrop, its origin on a multiple of 64 px: nearly the same keypoints as on the whole image, at a fraction of
the cost); then one mean descriptor per physical feature of every object, clustered into feature types
shared by all objects. Views are processed by ``workers`` processes; the result does not depend on them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avp_cli.errors import UserError
from avp_cli.io.npz import load_npz, save_npz
from avp_cli.sensors.image import features as ft
from avp_cli.sensors.image import scenes
from avp_cli.sensors.image.parallel import MapTasks, parallel_map
from avp_cli.sensors.image.photos import load_photos
from avp_cli.sensors.image.render import relative_pose, render, scene_box, surface_points

FORMAT = "avp image feature database"
KEYPOINT_ARRAYS = (
    "object_index",
    "view",
    "azimuth",
    "distance",
    "xy",
    "size",
    "angle",
    "bearing",
    "descriptors",
    "feature",
)
FEATURE_ARRAYS = ("feature_object", "feature_type", "feature_surface", "feature_descriptor")
CROP_MARGIN_PX = 48  # SIFT runs on the tin's image box + this margin of the plain training backdrop
SUPPRESSED_ARRAYS = ("suppressed_object", "suppressed_view", "suppressed_xy", "suppressed_size")
ARRAYS = KEYPOINT_ARRAYS + FEATURE_ARRAYS + SUPPRESSED_ARRAYS


@dataclass(frozen=True)
class FeatureDatabase:
    """The kept training keypoints (M), their physical features (P) and feature types (T).

    Per keypoint: object_index, view, azimuth (rad), distance (m), xy (M, 2) px, size (px), angle (deg),
    bearing (rad: horizontal bearing of the keypoint's ray, the object on the optical axis), descriptors
    (M, 128) uint8, feature (physical feature id). Per physical feature: feature_object, feature_type,
    feature_surface (P, 3) object-frame surface point (m; NaN for photographs), feature_descriptor (P, 128)
    mean descriptor. The suppressed keypoints' object, view, xy and size are kept for Figure 6.
    """

    object_index: np.ndarray
    view: np.ndarray
    azimuth: np.ndarray
    distance: np.ndarray
    xy: np.ndarray
    size: np.ndarray
    angle: np.ndarray
    bearing: np.ndarray
    descriptors: np.ndarray
    feature: np.ndarray
    feature_object: np.ndarray
    feature_type: np.ndarray
    feature_surface: np.ndarray
    feature_descriptor: np.ndarray
    suppressed_object: np.ndarray
    suppressed_view: np.ndarray
    suppressed_xy: np.ndarray
    suppressed_size: np.ndarray
    metadata: dict = field(default_factory=dict)

    @property
    def n_types(self) -> int:
        return int(self.feature_type.max()) + 1 if len(self.feature_type) else 0

    @property
    def keypoint_type(self) -> np.ndarray:
        """(M,) feature type of each kept keypoint."""
        return self.feature_type[self.feature]

    @property
    def counts(self) -> dict:
        """keypoints, suppressed, suppressed_share, physical_features, types (and per object)."""
        return self.metadata["counts"]

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ARRAYS}

    def save(self, path: str | Path) -> None:
        save_npz(path, self.arrays(), dict(self.metadata, format=FORMAT))

    @classmethod
    def load(cls, path: str | Path) -> FeatureDatabase:
        arrays, meta = load_npz(path, ARRAYS, "image feature database (written by the image training)")
        return cls(**arrays, metadata=meta)


# ---- worker side: one training view -----------------------------------------------------------------------
_STATE: dict = {}


def _init(cfg) -> None:
    _STATE.update(
        cfg=cfg,
        tins=scenes.tins(cfg),
        sift=ft.make_sift(cfg.features),
        camera=scenes.training_camera(cfg),
        conditions=scenes.training_conditions(cfg),
    )


def _view(item) -> tuple[ft.Keypoints, np.ndarray]:
    """SIFT keypoints of one training view and their surface points (NaN for photographs)."""
    obj, k, azimuth, image = item
    cfg, tin, cam = _STATE["cfg"], _STATE["tins"][obj], _STATE["camera"]
    if image is not None:
        kp = ft.detect(image, _STATE["sift"])
        return kp, np.full((len(kp), 3), np.nan)
    pose = relative_pose(azimuth, cfg.training.distance_m)
    image = render(tin, cam, pose, _STATE["conditions"], np.random.default_rng([cfg.seed, 10, obj, k]))
    box = scene_box(tin, cam, pose, None)
    assert box is not None  # a training view looks at the tin
    u0, u1, v0, v1 = box
    u0, v0 = (max(x - CROP_MARGIN_PX, 0) // 64 * 64 for x in (u0, v0))  # keep the pyramid's sampling phase
    crop = image[v0 : v1 + CROP_MARGIN_PX, u0 : u1 + CROP_MARGIN_PX]
    kp = ft.detect(crop, _STATE["sift"])
    kp = ft.Keypoints(kp.xy + [u0, v0], kp.size, kp.angle, kp.response, kp.octave, kp.descriptors)
    return kp, surface_points(tin, cam, pose, kp.xy)


def training_images(cfg, obj: int) -> tuple[np.ndarray, float, Sequence[np.ndarray | None]]:
    """(azimuths (V,) rad, distance m, images) of object `obj`: None images for a tin (rendered in the
    workers), the grey photographs otherwise."""
    if cfg.objects[obj].tin is not None:
        az = cfg.training_azimuths
        return az, float(cfg.training.distance_m), [None] * len(az)
    photos = load_photos(cfg, obj)
    return photos.azimuths, photos.distance, photos.images


def neighbour_pairs(azimuths: np.ndarray) -> list[tuple[int, int]]:
    """Pairs of consecutive views (azimuths sorted, rad), closing the circle when its last gap is at most
    1.5 × the median gap."""
    n = len(azimuths)
    pairs = [(k, k + 1) for k in range(n - 1)]
    if n > 2:
        gaps = np.diff(azimuths)
        if 2 * np.pi - azimuths[-1] + azimuths[0] <= 1.5 * np.median(gaps):
            pairs.append((n - 1, 0))
    return pairs


def build_database(cfg, progress: bool = False, map_tasks: MapTasks | None = None) -> FeatureDatabase:
    """The feature database of `cfg` (module docstring), with counts and timings in ``metadata``; views on
    `map_tasks` (`parallel.parallel_map`)."""
    t0 = time.perf_counter()
    views = [training_images(cfg, c) for c in range(len(cfg.objects))]
    items = [(c, k, float(az[k]), imgs[k]) for c, (az, _, imgs) in enumerate(views) for k in range(len(az))]
    results = parallel_map(
        _view,
        items,
        workers=cfg.workers,
        initializer=_init,
        initargs=(cfg,),
        desc="SIFT on training views",
        progress=progress,
        map_tasks=map_tasks,
    )
    t_sift = time.perf_counter() - t0
    f = cfg.features
    parts, per_object, next_feature, start = [], [], 0, 0
    for c, (az, dist, _) in enumerate(views):
        res = results[start : start + len(az)]
        start += len(az)
        kps = [r[0] for r in res]
        offsets = np.concatenate([[0], np.cumsum([len(k) for k in kps])])
        edges = []
        for a, b in neighbour_pairs(az):
            if cfg.objects[c].tin is not None:
                ia, ib = ft.match_by_surface(
                    res[a][1], res[b][1], kps[a], kps[b], f.surface_tolerance_m, f.descriptor_max_distance
                )
            else:
                ia, ib = ft.match_turntable(kps[a], kps[b], f.ratio, f.ransac_px, cfg.seed + 1000 * c + a)
            edges.append((ia + offsets[a], ib + offsets[b]))
        feature = ft.chain_features(offsets, edges)
        view = np.repeat(np.arange(len(az)), np.diff(offsets))
        single = ft.single_view_mask(feature, view)
        kp = _concat(kps)
        surf = np.concatenate([r[1] for r in res]) if res else np.zeros((0, 3))
        keep = ~single
        if not keep.any():
            raise UserError(
                f"{cfg.source}: objects[{c}] ({cfg.objects[c].name}): no feature is left after single-view "
                f"suppression: {len(kp)} keypoints found in {len(az)} training views, "
                f"{len(np.unique(feature))} physical features, 0 kept (a feature must be matched in two "
                "neighbouring views: closer azimuths, a more textured or sharper object, or a lower "
                "features.contrast_threshold)"
            )
        new_id = np.full(feature.max() + 1 if len(feature) else 0, -1)
        kept_features = np.unique(feature[keep])
        new_id[kept_features] = np.arange(len(kept_features))
        cam = scenes.training_camera(cfg)
        parts.append(
            dict(
                object_index=np.full(keep.sum(), c, np.int16),
                view=view[keep].astype(np.int16),
                azimuth=az[view[keep]],
                distance=np.full(keep.sum(), dist),
                xy=kp.xy[keep].astype(np.float32),
                size=kp.size[keep].astype(np.float32),
                angle=kp.angle[keep].astype(np.float32),
                bearing=cam.bearing(kp.xy[keep, 0], kp.xy[keep, 1]),
                descriptors=kp.descriptors[keep],
                feature=(new_id[feature[keep]] + next_feature).astype(np.int32),
                surface=surf[keep],
                suppressed_object=np.full(single.sum(), c, np.int16),
                suppressed_view=view[single].astype(np.int16),
                suppressed_xy=kp.xy[single].astype(np.float32),
                suppressed_size=kp.size[single].astype(np.float32),
            )
        )
        per_object.append(
            {
                "object": cfg.objects[c].name,
                "views": len(az),
                "keypoints": len(kp),
                "off_object": int((~np.isfinite(surf).all(1)).sum()) if cfg.objects[c].tin else 0,
                "suppressed": int(single.sum()),
                "physical_features": len(kept_features),
                "correspondences": int(sum(len(e[0]) for e in edges)),
            }
        )
        next_feature += len(kept_features)
    t1 = time.perf_counter()
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    n_feat = next_feature
    desc = ft.group_mean(cat["descriptors"], cat["feature"], n_feat).astype(np.float32)
    surface = ft.group_mean(cat.pop("surface"), cat["feature"], n_feat)
    ftype = ft.feature_types(desc, f.type_distance)
    feature_object = np.zeros(n_feat, np.int16)
    feature_object[cat["feature"]] = cat["object_index"]
    t_types = time.perf_counter() - t1
    n_kp = sum(p["keypoints"] for p in per_object)
    n_sup = sum(p["suppressed"] for p in per_object)
    counts = {
        "keypoints": n_kp,
        "suppressed": n_sup,
        "suppressed_share": n_sup / max(n_kp, 1),
        "physical_features": n_feat,
        "types": int(ftype.max()) + 1 if n_feat else 0,
        "kept_keypoints": int(len(cat["feature"])),
        "per_object": per_object,
    }
    meta = {
        "config_hash": cfg.likelihood_hash(),
        "config_name": cfg.name,
        "counts": counts,
        "timings_s": {"render_and_sift": t_sift, "correspondences": t1 - t0 - t_sift, "types": t_types},
    }
    cat["descriptors"] = np.clip(np.rint(cat["descriptors"]), 0, 255).astype(np.uint8)
    return FeatureDatabase(
        **cat,
        feature_object=feature_object,
        feature_type=ftype.astype(np.int32),
        feature_surface=surface,
        feature_descriptor=desc,
        metadata=meta,
    )


def _concat(kps: list[ft.Keypoints]) -> ft.Keypoints:
    return ft.Keypoints(
        *(
            np.concatenate([getattr(k, n) for k in kps])
            for n in ("xy", "size", "angle", "response", "octave", "descriptors")
        )
    )


def summary(db: FeatureDatabase) -> str:
    """Counts as text: keypoints, suppressed (share), physical features, types, per object."""
    c = db.counts
    lines = [
        f"{c['keypoints']} keypoints in the training views, {c['suppressed']} ({c['suppressed_share']:.1%}) "
        f"suppressed as seen in a single view, {c['physical_features']} physical features, "
        f"{c['types']} feature types"
    ]
    for o in c["per_object"]:
        lines.append(
            f"  {o['object']}: {o['views']} views, {o['keypoints']} keypoints, {o['suppressed']} "
            f"suppressed, {o['physical_features']} physical features"
        )
    return "\n".join(lines)
