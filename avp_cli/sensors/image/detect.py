"""Real detections of a test view: render it under bad conditions, SIFT, match against the feature database.

Matching (FLANN kd-trees, OpenCV's RNG seeded so that the index and the result are reproducible): a query
keypoint is a detection of feature type t when its nearest database keypoint has type t and is nearer than
``match_ratio`` × the nearest database keypoint of another type among its `NEIGHBOURS` nearest, or than
``match_ratio`` × the farthest of them when all have type t (Lowe's ratio test at the level of types: two
database keypoints of one physical feature or one type do not compete).
A detection is *correct* when the matched type has a physical feature of the viewed object within
`TRUE_MATCH_M` of the keypoint's back-projected surface point (the renderer knows it); every other detection —
on the backdrop, on the occluding card, or a wrong type — is clutter.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from avp_cli.sensors.image import features as ft
from avp_cli.sensors.image.render import Conditions, PinholeCamera, Tin, render, surface_points

NEIGHBOURS = 8
TRUE_MATCH_M = 0.006  # a detection is correct within this distance (m) of a physical feature of its type
FLANN_TREES, FLANN_CHECKS = 4, 64


class TypeMatcher:
    """FLANN index over the database keypoints' descriptors (M, 128) with their types (M,)."""

    def __init__(self, descriptors: np.ndarray, types: np.ndarray, ratio: float, seed: int):
        self.types = np.asarray(types)
        self.ratio = ratio
        cv2.setRNGSeed(int(seed) % (2**31))
        self._flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": FLANN_TREES}, {"checks": FLANN_CHECKS})
        self._flann.add([np.ascontiguousarray(descriptors, dtype=np.float32)])
        self._flann.train()

    def match(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(query indices, database indices) of the query descriptors (N, 128) that pass the type ratio test."""
        k = min(NEIGHBOURS, len(self.types))
        if len(descriptors) == 0 or k < 2:
            return np.zeros(0, int), np.zeros(0, int)
        res = self._flann.knnMatch(np.ascontiguousarray(descriptors, dtype=np.float32), k=k)
        idx = np.full((len(res), k), -1)
        dist = np.full((len(res), k), np.inf)
        for r, row in enumerate(res):  # unpack OpenCV's DMatch lists
            for j, m in enumerate(row):
                idx[r, j], dist[r, j] = m.trainIdx, m.distance
        ok = idx[:, 0] >= 0
        t = np.where(idx >= 0, self.types[np.maximum(idx, 0)], -1)
        other = (t != t[:, :1]) & (idx >= 0)
        first = np.where(other.any(1), np.argmax(other, 1), k - 1)
        d2 = dist[np.arange(len(res)), first]
        keep = ok & (dist[:, 0] < self.ratio * d2)
        q = np.flatnonzero(keep)
        return q, idx[q, 0]


@dataclass(frozen=True)
class Detections:
    """The matches of one view: type (n,), pixel u, v (n,), size (n,) px; correct (n,) bool is ground truth
    (calibration, diagnostics: the filter never reads it). The running sensor's `sensor.Observation`."""

    type: np.ndarray
    u: np.ndarray
    v: np.ndarray
    size: np.ndarray
    correct: np.ndarray

    def __len__(self) -> int:
        return len(self.type)


class TruthOracle:
    """Which feature types sit where on each object: for marking detections correct (calibration, grid)."""

    def __init__(self, feature_object: np.ndarray, feature_type: np.ndarray, feature_surface: np.ndarray):
        self._per_object = []
        for c in range(int(feature_object.max()) + 1 if len(feature_object) else 0):
            sel = np.flatnonzero((feature_object == c) & np.isfinite(feature_surface).all(1))
            self._per_object.append((cKDTree(feature_surface[sel]) if len(sel) else None, feature_type[sel]))

    def correct(self, obj: int, surface: np.ndarray, types: np.ndarray) -> np.ndarray:
        """(n,) bool: a physical feature of type types[i] of object `obj` lies within TRUE_MATCH_M of
        surface[i] (n, 3; NaN: not on the object)."""
        out = np.zeros(len(types), dtype=bool)
        if obj >= len(self._per_object):
            return out
        tree, ftypes = self._per_object[obj]
        if tree is None:
            return out
        ok = np.flatnonzero(np.isfinite(surface).all(1))
        for i, near in zip(ok, tree.query_ball_point(surface[ok], TRUE_MATCH_M), strict=True):
            out[i] = bool(np.any(ftypes[near] == types[i]))
        return out


def detect_view(
    tin: Tin,
    camera: PinholeCamera,
    rel_pose: np.ndarray,
    conditions: Conditions,
    rng: np.random.Generator,
    sift: cv2.SIFT,
    matcher: TypeMatcher,
    oracle: TruthOracle,
    obj: int,
) -> Detections:
    """Render object `obj` (its `tin`) at `rel_pose` under `conditions`, detect SIFT keypoints, match them."""
    image = render(tin, camera, rel_pose, conditions, rng)
    kp = ft.detect(image, sift)
    q, db = matcher.match(kp.descriptors)
    types = matcher.types[db]
    surf = surface_points(tin, camera, rel_pose, kp.xy[q], conditions.card)
    return Detections(
        types.astype(np.int32),
        kp.xy[q, 0],
        kp.xy[q, 1],
        kp.size[q],
        oracle.correct(obj, surf, types),
    )


# ---- worker side: one test view per item (calibration views, grid cells) --------------------------------
_STATE: dict = {}


def init_detector(
    cfg,
    descriptors: np.ndarray,
    keypoint_type: np.ndarray,
    feature_object: np.ndarray,
    feature_type: np.ndarray,
    feature_surface: np.ndarray,
) -> None:
    """Per process: the tins, the test camera, SIFT, the FLANN index and the truth oracle of a database."""
    from avp_cli.sensors.image import scenes

    _STATE.clear()
    _STATE.update(
        cfg=cfg,
        tins=scenes.tins(cfg),
        camera=scenes.test_camera(cfg),
        sift=ft.make_sift(cfg.features),
        matcher=TypeMatcher(descriptors, keypoint_type, cfg.features.match_ratio, cfg.seed),
        oracle=TruthOracle(feature_object, feature_type, feature_surface),
        variants={},
    )


def detect_photo(path, sift: cv2.SIFT, matcher: TypeMatcher) -> Detections:
    """The matches of a test photograph (grey); whether they are correct is unknown (False)."""
    grey = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert grey is not None  # a photograph checked when the config loaded (`config_files.check_files`)
    kp = ft.detect(grey, sift)
    q, db = matcher.match(kp.descriptors)
    return Detections(
        matcher.types[db].astype(np.int32),
        kp.xy[q, 0],
        kp.xy[q, 1],
        kp.size[q],
        np.zeros(len(q), dtype=bool),
    )


def detect_item(item) -> Detections:
    """item = (object, relative pose (3,), condition variant, seed sequence[, test photograph]): that view's
    detections, of the photograph if one is given, else of a render whose noise and backdrop offset come
    from ``default_rng(seed sequence)``."""
    from avp_cli.sensors.image import scenes

    obj, rel_pose, variant, seed = item[:4]
    if len(item) > 4 and item[4] is not None:
        return detect_photo(item[4], _STATE["sift"], _STATE["matcher"])
    cfg = _STATE["cfg"]
    key = (obj, variant)
    if key not in _STATE["variants"]:
        _STATE["variants"][key] = scenes.variant_conditions(cfg, obj, variant)
    rng = np.random.default_rng(seed)
    conditions = scenes.with_backdrop_offset(_STATE["variants"][key], rng)
    return detect_view(
        _STATE["tins"][obj],
        _STATE["camera"],
        np.asarray(rel_pose),
        conditions,
        rng,
        _STATE["sift"],
        _STATE["matcher"],
        _STATE["oracle"],
        obj,
    )


def detector_args(cfg, db) -> tuple:
    """The `init_detector` arguments for a feature database."""
    return (cfg, db.descriptors, db.keypoint_type, db.feature_object, db.feature_type, db.feature_surface)
