"""The synthetic prism sensor of the paper's §VI.A: geometry only, no images.

Object pose q = (x, y, θ) in metres and radians. Face k of an object with S sides has its outward normal
along θ + 2πk/S and its centre at apothem = circumradius·cos(π/S) from the object centre. A face is visible
from camera pose (cx, cy, h) when its centre lies (1) within ``max_range`` of the camera, (2) inside the
view cone of half-angle aperture/2 about the heading h, and (3) the direction from the face to the camera is
within ``max_incidence`` of the face's outward normal. A feature type is visible when ANY face carrying it
is visible; the detector then
reports it with d_f, otherwise falsely with fp_f.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_CHUNK = 8192  # states per block, bounds the (N, V, S, 2) temporaries


@dataclass
class SyntheticSensor:
    """Binary feature detectors on regular prisms seen from a fixed set of viewpoints.

    ``face_features[c]`` is the (S_c, F) bool incidence of object c's faces and feature types.
    """

    viewpoints: np.ndarray  # (V, 3) [x m, y m, heading rad]
    feature_names: list[str]
    detection_probability: np.ndarray  # (F,)
    false_positive_probability: np.ndarray  # (F,)
    face_features: list[np.ndarray]  # per object (S, F) bool
    apothems: np.ndarray  # (C,) metres
    half_aperture: float  # rad
    max_range: float  # m
    max_incidence: float  # rad

    @classmethod
    def from_config(cls, cfg) -> SyntheticSensor:
        """Build from a validated `avp_cli.config.schema.Config`."""
        feats = cfg.feature_names
        incidence = []
        for o in cfg.objects:
            m = np.zeros((o.prism.sides, len(feats)), dtype=bool)
            for k, names in o.faces.items():
                m[k, [feats.index(n) for n in names]] = True
            incidence.append(m)
        return cls(
            viewpoints=cfg.viewpoint_poses(),
            feature_names=list(feats),
            detection_probability=cfg.detection_probability,
            false_positive_probability=cfg.false_positive_probability,
            face_features=incidence,
            apothems=np.array([o.prism.circumradius * np.cos(np.pi / o.prism.sides) for o in cfg.objects]),
            half_aperture=np.deg2rad(cfg.camera.aperture_deg) / 2.0,
            max_range=float(cfg.camera.max_range),
            max_incidence=np.deg2rad(cfg.camera.max_incidence_deg),
        )

    def faces_visible(self, obj_index: int, states: np.ndarray) -> np.ndarray:
        """(N, V, S) bool: face s of object ``obj_index`` at ``states`` (N, 3) is visible from viewpoint v."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        S = self.face_features[obj_index].shape[0]
        out = np.empty((len(states), len(self.viewpoints), S), dtype=bool)
        cam = self.viewpoints[None, :, None, :2]  # (1, V, 1, 2)
        look = np.stack([np.cos(self.viewpoints[:, 2]), np.sin(self.viewpoints[:, 2])], axis=1)[None, :, None, :]
        for start in range(0, len(states), _CHUNK):  # blocks of states, not single states
            out[start : start + _CHUNK] = self._faces_seen(obj_index, states[start : start + _CHUNK], cam, look)
        return out

    def faces_visible_from(self, obj_index: int, states: np.ndarray, cameras: np.ndarray) -> np.ndarray:
        """(N, S) bool: face s of object ``obj_index`` at ``states[n]`` is visible from the camera pose
        ``cameras[n]`` (paired; (N, 3) each, or one pose (3,) for all)."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        cameras = np.broadcast_to(np.asarray(cameras, dtype=float), states.shape)
        S = self.face_features[obj_index].shape[0]
        out = np.empty((len(states), S), dtype=bool)
        for start in range(0, len(states), _CHUNK):
            c = cameras[start : start + _CHUNK]
            look = np.stack([np.cos(c[:, 2]), np.sin(c[:, 2])], axis=1)[:, None, None, :]
            seen = self._faces_seen(obj_index, states[start : start + _CHUNK], c[:, None, None, :2], look)
            out[start : start + _CHUNK] = seen[:, 0]
        return out

    def _faces_seen(self, obj_index: int, q: np.ndarray, cam: np.ndarray, look: np.ndarray) -> np.ndarray:
        """(n, V, S) visibility of the faces of states q (n, 3) from cameras at ``cam`` looking along the unit
        vectors ``look``, both broadcastable to (n, V, 1, 2)."""
        S = self.face_features[obj_index].shape[0]
        cos_cone, cos_inc = np.cos(self.half_aperture), np.cos(self.max_incidence)
        ang = q[:, 2:3] + 2.0 * np.pi * np.arange(S) / S  # (n, S) normal directions
        normal = np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (n, S, 2)
        centre = q[:, None, :2] + self.apothems[obj_index] * normal  # (n, S, 2)
        d = centre[:, None, :, :] - cam  # (n, V, S, 2) camera -> face
        dist = np.sqrt((d**2).sum(-1))
        safe = np.maximum(dist, 1e-12)
        in_cone = (d * look).sum(-1) >= cos_cone * safe
        facing = -(d * normal[:, None, :, :]).sum(-1) >= cos_inc * safe
        return (dist <= self.max_range) & in_cone & facing

    def visible(self, obj_index: int, states: np.ndarray) -> np.ndarray:
        """(N, V, F) bool: some face of object ``obj_index`` carrying feature f is visible from viewpoint
        v.
        """
        faces = self.faces_visible(obj_index, states).astype(np.int32)
        return (faces @ self.face_features[obj_index].astype(np.int32)) > 0

    def visible_from(self, obj_index: int, states: np.ndarray, cameras: np.ndarray) -> np.ndarray:
        """(N, F) bool: some face of object ``obj_index`` at ``states[n]`` carrying feature f is visible from
        the camera pose ``cameras[n]`` (paired; a single pose (3,) is used for all). With the camera at the
        origin looking along +x, ``states`` are poses in the camera frame (`avp_cli.core.frames`)."""
        faces = self.faces_visible_from(obj_index, states, cameras).astype(np.int32)
        return (faces @ self.face_features[obj_index].astype(np.int32)) > 0

    def detection_probability_of(self, obj_index: int, states: np.ndarray) -> np.ndarray:
        """(N, V, F) true detection probability: d_f where visible, fp_f elsewhere."""
        return np.where(self.visible(obj_index, states), self.detection_probability, self.false_positive_probability)

    def observe(self, obj_index: int, state: np.ndarray, viewpoint: int, rng: np.random.Generator) -> np.ndarray:
        """(F,) bool: one Bernoulli draw per feature for object ``obj_index`` at ``state`` (3,) from
        ``viewpoint``.
        """
        p = self.detection_probability_of(obj_index, np.asarray(state, dtype=float)[None, :])[0, viewpoint]
        return rng.random(p.shape) < p
