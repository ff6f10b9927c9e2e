"""Solids on a table and the frustum camera that sees their faces: geometry only, no images.

A solid's faces, in its body frame (origin at its centre): a box [w, d, h] has lateral faces 0..3 with outward
normals +x, +y, −x, −y at w/2, d/2, w/2, d/2, then ``top`` (+z, h/2) and ``bottom`` (−z, h/2); a prism of S
sides has lateral face k's normal at 2πk/S at the apothem r·cos(π/S), then top and bottom at ±height/2.

Resting on face F turns the body by R_F (F's normal to −z: identity for ``bottom``, a half turn about x for
``top``, R_y(90°)·R_z(−a) for a lateral face of normal angle a); the centre is then at the table's height z plus
F's offset. A state q = (x, y, z, yaw) puts face s's centre at (x, y, z + h_F) + R_z(yaw) R_F c_s, normal
R_z(yaw) R_F n_s. A face is visible from a camera at C looking at the hemisphere's centre L when (1) its centre
p is within ``max_range``, (2) in the frustum: ahead of the camera and within half the horizontal and vertical
apertures of the axis L − C (horizon level, the right axis (L − C) × ẑ), (3) its normal faces the camera within
``max_incidence``: −n·(p − C) ≥ cos(max_incidence)·|p − C|, and (4) it is not the resting face. A feature is
visible when a face carrying it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi
_CHUNK = 4096  # states per block, bounds the (N, V, S, 3) temporaries


@dataclass(frozen=True)
class Solid:
    """A convex solid's faces in its body frame."""

    labels: tuple[str, ...]  # face names: "0", "1", …, "top", "bottom"
    normals: np.ndarray  # (S, 3) unit outward normals
    offsets: np.ndarray  # (S,) distance (m) of each face's plane from the centre
    vertices: np.ndarray  # (P, 3)

    @property
    def centres(self) -> np.ndarray:
        """(S, 3) face centres (the foot of the centre's perpendicular: exact for boxes and regular prisms)."""
        return self.normals * self.offsets[:, None]

    def rest_rotation(self, face: str) -> np.ndarray:
        """(3, 3) R_F turning the outward normal of ``face`` to −z."""
        if face == "bottom":
            return np.eye(3)
        if face == "top":
            return np.diag([1.0, -1.0, -1.0])
        n = self.normals[self.labels.index(face)]
        a = np.arctan2(n[1], n[0])
        rz = np.array([[np.cos(a), np.sin(a), 0.0], [-np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])  # R_z(−a)
        ry = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # R_y(90°)
        return ry @ rz

    def height_resting_on(self, face: str) -> float:
        """The solid's height (m) above the table when it rests on ``face``."""
        up = -self.normals[self.labels.index(face)]
        return float(self.offsets[self.labels.index(face)] + (self.vertices @ up).max())


def solid(obj) -> Solid:
    """The `Solid` of a config's object (`config.SolidObject`)."""
    if obj.box is not None:
        w, d, h = obj.box.size_m
        normals = np.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
        offsets = np.array([w, d, w, d, h, h]) / 2.0
        corners = np.array([[sx * w, sy * d, sz * h] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) / 2.0
        return Solid(("0", "1", "2", "3", "top", "bottom"), normals, offsets, corners)
    p = obj.prism
    a = TWO_PI * np.arange(p.sides) / p.sides
    lateral = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
    normals = np.concatenate([lateral, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    offsets = np.concatenate([np.full(p.sides, p.circumradius * np.cos(np.pi / p.sides)), [p.height / 2] * 2])
    va = a + np.pi / p.sides
    ring = np.stack([p.circumradius * np.cos(va), p.circumradius * np.sin(va)], axis=1)
    vertices = np.concatenate([np.column_stack([ring, np.full(p.sides, z)]) for z in (-p.height / 2, p.height / 2)])
    return Solid((*map(str, range(p.sides)), "top", "bottom"), normals, offsets, vertices)


@dataclass(frozen=True)
class Hypothesis:
    """One class × stable pose: its faces turned by R_F, the centre height and the face × feature incidence."""

    object_index: int
    face: str
    centres: np.ndarray  # (S, 3) rested face centres relative to the object centre (yaw 0)
    normals: np.ndarray  # (S, 3) rested outward normals (yaw 0)
    centre_height: float  # m above the table
    resting: int  # index of the resting face
    incidence: np.ndarray  # (S, F) bool


@dataclass
class TabletopSensor:
    """Binary feature detectors on solids on a table, seen by frustum cameras from fixed positions."""

    positions: np.ndarray  # (V, 3) camera positions, m
    ring: np.ndarray  # (V,) elevation ring of each viewpoint
    azimuth: np.ndarray  # (V,) rad
    look_at: np.ndarray  # (3,) the hemisphere's centre
    feature_names: list[str]
    detection_probability: np.ndarray  # (F,)
    false_positive_probability: np.ndarray  # (F,)
    hypotheses: list[Hypothesis]
    tan_half: np.ndarray  # (2,) tan of half the horizontal and vertical apertures
    max_range: float
    cos_incidence: float
    viewpoints: np.ndarray  # (V, 3) [x, y, heading]: the cameras on the table plane (rows, movement cost)

    @classmethod
    def from_config(cls, cfg) -> TabletopSensor:
        feats = cfg.feature_names
        hyps = []
        for i, face in cfg.hypotheses:
            o = cfg.objects[i]
            body = solid(o)
            rot = body.rest_rotation(face)
            inc = np.zeros((len(body.labels), len(feats)), dtype=bool)
            for label, names in o.faces.items():
                inc[body.labels.index(label), [feats.index(n) for n in names]] = True
            k = body.labels.index(face)
            hyps.append(Hypothesis(i, face, body.centres @ rot.T, body.normals @ rot.T, float(body.offsets[k]), k, inc))
        pos, ring, az = cfg.camera_positions()
        cam = cfg.camera
        return cls(
            positions=pos,
            ring=ring,
            azimuth=az,
            look_at=np.asarray(cfg.viewpoints.hemisphere.center, dtype=float),
            feature_names=list(feats),
            detection_probability=cfg.detection_probability,
            false_positive_probability=cfg.false_positive_probability,
            hypotheses=hyps,
            tan_half=np.tan(np.deg2rad(np.asarray(cam.aperture_deg, dtype=float)) / 2.0),
            max_range=float(cam.max_range),
            cos_incidence=float(np.cos(np.deg2rad(cam.max_incidence_deg))),
            viewpoints=cfg.viewpoint_poses(),
        )

    def face_geometry(self, h: int, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World face centres and normals (N, S, 3) of hypothesis ``h`` at ``states`` (N, 4)."""
        hyp = self.hypotheses[h]
        c, s = np.cos(states[:, 3]), np.sin(states[:, 3])
        rz = np.zeros((len(states), 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
        origin = states[:, :3] + np.array([0.0, 0.0, hyp.centre_height])
        centres = origin[:, None, :] + np.einsum("nij,sj->nsi", rz, hyp.centres)
        return centres, np.einsum("nij,sj->nsi", rz, hyp.normals)

    def _seen(self, h: int, centres: np.ndarray, normals: np.ndarray, cams: np.ndarray) -> np.ndarray:
        """(n, V', S) visibility of faces (n, 1, S, 3) from cameras ``cams`` broadcastable to (n, V', 1, 3)."""
        d = centres - cams  # camera -> face
        axis = self.look_at - cams
        axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
        right = np.cross(axis, [0.0, 0.0, 1.0])
        right = right / np.linalg.norm(right, axis=-1, keepdims=True)
        up = np.cross(right, axis)
        ahead = (d * axis).sum(-1)
        dist = np.linalg.norm(d, axis=-1)
        in_frustum = (
            (ahead > 0)
            & (np.abs((d * right).sum(-1)) <= self.tan_half[0] * ahead)
            & (np.abs((d * up).sum(-1)) <= self.tan_half[1] * ahead)
        )
        facing = -(d * normals).sum(-1) >= self.cos_incidence * dist
        out = (dist <= self.max_range) & in_frustum & facing
        out[..., self.hypotheses[h].resting] = False
        return out

    def faces_visible(self, h: int, states: np.ndarray) -> np.ndarray:
        """(N, V, S) bool: face s of hypothesis ``h`` at ``states`` (N, 4) is visible from viewpoint v."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        S = len(self.hypotheses[h].normals)
        out = np.empty((len(states), len(self.positions), S), dtype=bool)
        for a in range(0, len(states), _CHUNK):
            c, n = self.face_geometry(h, states[a : a + _CHUNK])
            out[a : a + _CHUNK] = self._seen(h, c[:, None], n[:, None], self.positions[None, :, None, :])
        return out

    def faces_visible_from(self, h: int, states: np.ndarray, cameras: np.ndarray) -> np.ndarray:
        """(N, S) bool: the faces of hypothesis ``h`` at ``states[n]`` visible from the camera position
        ``cameras[n]`` (paired; (N, 3) each, or one position (3,) for all)."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        cameras = np.broadcast_to(np.asarray(cameras, dtype=float), (len(states), 3))
        c, n = self.face_geometry(h, states)
        return self._seen(h, c[:, None], n[:, None], cameras[:, None, None, :])[:, 0]

    def visible(self, h: int, states: np.ndarray) -> np.ndarray:
        """(N, V, F) bool: some face of hypothesis ``h`` carrying feature f is visible from viewpoint v."""
        faces = self.faces_visible(h, states).astype(np.int32)
        return (faces @ self.hypotheses[h].incidence.astype(np.int32)) > 0

    def visible_from(self, h: int, states: np.ndarray, cameras: np.ndarray) -> np.ndarray:
        """(N, F) bool: `visible` from paired camera positions."""
        faces = self.faces_visible_from(h, states, cameras).astype(np.int32)
        return (faces @ self.hypotheses[h].incidence.astype(np.int32)) > 0

    def detection_probability_of(self, h: int, states: np.ndarray) -> np.ndarray:
        """(N, V, F) true detection probability: d_f where visible, fp_f elsewhere."""
        return np.where(self.visible(h, states), self.detection_probability, self.false_positive_probability)

    def observe(self, h: int, state: np.ndarray, viewpoint: int, rng: np.random.Generator) -> np.ndarray:
        """(F,) bool: one Bernoulli draw per feature of hypothesis ``h`` at ``state`` (4,) from ``viewpoint``."""
        p = self.detection_probability_of(h, np.asarray(state, dtype=float)[None, :])[0, viewpoint]
        return rng.random(p.shape) < p
