"""A textured tin seen by a pinhole camera: vectorized ray casting, Lambertian shading, blur and noise.

Frames (metres, radians). The *camera-planar* frame has its origin on the table under the camera, x along the
camera's heading, y to its left, z up; the optical centre is at (0, 0, ``height_m``) and the optical axis is
tilted down by ``pitch``. A pixel (u, v) (OpenCV convention: the centre of the top-left pixel is (0, 0)) looks
along ``fwd + a·left + b·up`` with a = −(u − c_u)/f, b = −(v − c_v)/f, fwd = (cos p, 0, −sin p),
up = (sin p, 0, cos p), left = (0, 1, 0). The *object* frame has its origin on the table at the tin's axis,
z up, x along the object's orientation θ. An object at relative pose (x', y', θ') (its pose in the
camera-planar frame, see `avp_cli.core.frames`) is seen from azimuth α = β + π − θ' (β = atan2(y', x')): the
direction of the camera in the object frame.

The tin is a body cylinder (radius R, height H) under a lid cylinder (radius R + overhang, height h_lid) with
its top disc. The label wraps the body between two heights; label column u_tex = ((ψ − seam) mod 2π)/2π·W at
object azimuth ψ = atan2(y, x), row 0 at the top of the band. Shading: albedo·(ambient + diffuse·max(0, n·l))
for a distant light l given in the camera frame. Optional extras of test views: a textured card standing
beside the tin (fixed in the object frame: an occluder that persists over views) and a photograph backdrop.
Rays are cast only inside the image box of the scene's bounding cylinder; the label is pre-filtered to about
one texel per pixel (a one-level mip map) so that minified texture does not alias.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import cast

import cv2
import numpy as np

from avp_cli.sensors.image.inputs import read_image

BODY, LID_SIDE, LID_TOP, CARD = 1, 2, 3, 4
OPTICS_BLUR_PX = 0.6  # every render: the lens' point spread (Gaussian σ, pixels)


def load_grey(path, key: str = "image") -> np.ndarray:
    """A PNG/JPEG file as float32 grey in [0, 1] (its header's size bounded before decoding,
    `inputs.read_image`); an unreadable file raises `UserError` naming `key` and the file."""
    return read_image(Path(path), key).astype(np.float32) / 255.0


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics (pixels) and the mounting: optical centre ``height_m`` above the table, pitched down by
    ``pitch`` (rad)."""

    width: int
    height: int
    focal_px: float
    height_m: float
    pitch: float = 0.0

    @classmethod
    def from_config(cls, intrinsics, camera) -> PinholeCamera:
        """From `settings.Intrinsics` and `settings.ImageCamera`."""
        return cls(
            intrinsics.width,
            intrinsics.height,
            float(intrinsics.focal_px),
            float(camera.height_m),
            float(np.deg2rad(camera.pitch_deg)),
        )

    @property
    def centre(self) -> tuple[float, float]:
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0

    @cached_property
    def _axes(self) -> np.ndarray:
        """(3, 3) rows fwd, left, up of the camera in the camera-planar frame."""
        cp, sp = np.cos(self.pitch), np.sin(self.pitch)
        return np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])

    def rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(..., 3) unnormalized ray directions (camera-planar frame) of pixels u, v (...)."""
        cu, cv = self.centre
        a = -(np.asarray(u, dtype=float) - cu) / self.focal_px
        b = -(np.asarray(v, dtype=float) - cv) / self.focal_px
        fwd, left, up = self._axes
        return fwd + a[..., None] * left + b[..., None] * up

    def bearing(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Horizontal bearing (rad, positive to the left) of the rays through pixels u, v (exact)."""
        d = self.rays(u, v)
        return np.arctan2(d[..., 1], d[..., 0])

    def bearing_per_pixel(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """|∂ bearing / ∂u| (rad per pixel) at pixels u, v (central difference)."""
        return np.abs(self.bearing(np.asarray(u) + 0.5, v) - self.bearing(np.asarray(u) - 0.5, v))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-planar points (N, 3) → pixels (N, 2) and depth along the optical axis (N,)."""
        rel = np.asarray(points, dtype=float) - np.array([0.0, 0.0, self.height_m])
        fwd, left, up = self._axes
        depth = rel @ fwd
        cu, cv = self.centre
        uv = np.stack([cu - self.focal_px * (rel @ left) / depth, cv - self.focal_px * (rel @ up) / depth], -1)
        return uv, depth


@dataclass(frozen=True)
class Tin:
    """Tin geometry (m, rad) and its label (float32 grey in [0, 1], rows × columns)."""

    radius: float
    body_height: float
    lid_height: float
    lid_radius: float
    label: np.ndarray = field(repr=False)
    label_bottom: float
    label_top: float
    seam: float
    body_grey: float = 0.55
    lid_grey: float = 0.45

    @classmethod
    def from_config(cls, tin, label: np.ndarray) -> Tin:
        """From a `settings.Tin` and its loaded label."""
        return cls(
            tin.radius_m,
            tin.body_height_m,
            tin.lid_height_m,
            tin.radius_m + tin.lid_overhang_m,
            label,
            tin.label_bottom_m,
            tin.label_top_m,
            float(np.deg2rad(tin.label_seam_deg)),
            tin.body_grey,
            tin.lid_grey,
        )

    @property
    def top(self) -> float:
        return self.body_height + self.lid_height

    def label_coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Object-frame body points (N, 3) → label (column, row) in texel units (float, texel centres at
        integers); rows outside [0, rows) are off the band."""
        rows, cols = self.label.shape
        psi = np.mod(np.arctan2(points[..., 1], points[..., 0]) - self.seam, 2.0 * np.pi)
        col = psi / (2.0 * np.pi) * cols - 0.5
        row = (self.label_top - points[..., 2]) / (self.label_top - self.label_bottom) * rows - 0.5
        return col, row


@dataclass(frozen=True)
class Card:
    """An upright textured rectangle in the object frame: centre (x, y) (m), width direction (rad), size (m)."""

    centre: tuple[float, float]
    direction: float
    width: float
    height: float
    texture: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class Light:
    """A distant light in the camera frame: azimuth (rad, 0 = from the camera, positive to its left),
    elevation (rad), diffuse and ambient strengths."""

    azimuth: float = 0.0
    elevation: float = np.deg2rad(30.0)
    diffuse: float = 0.75
    ambient: float = 0.3

    def direction(self) -> np.ndarray:
        """(3,) unit vector towards the light, camera-planar frame."""
        ce = np.cos(self.elevation)
        return np.array([-ce * np.cos(self.azimuth), ce * np.sin(self.azimuth), np.sin(self.elevation)])


@dataclass(frozen=True)
class Conditions:
    """How a view is taken: light, extra blur (σ px, on top of the optics), noise (σ grey levels), the
    backdrop (a texture placed in the image with an offset, or a uniform grey) and an optional card."""

    light: Light = Light()
    blur_px: float = 0.0
    noise_std: float = 1.0
    backdrop_grey: float = 0.3
    backdrop: np.ndarray | None = field(default=None, repr=False)
    backdrop_offset: tuple[int, int] = (0, 0)
    card: Card | None = None


def relative_pose(azimuth: float, distance: float, bearing: float = 0.0) -> np.ndarray:
    """(3,) object pose (x', y', θ') in the camera-planar frame seen from `azimuth` at `distance` and
    `bearing` (rad, m)."""
    return np.array(
        [distance * np.cos(bearing), distance * np.sin(bearing), np.mod(bearing + np.pi - azimuth, 2.0 * np.pi)]
    )


def _to_object(rel_pose: np.ndarray, camera: PinholeCamera, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The optical centre (3,) and ray directions (..., 3) in the object frame of an object at `rel_pose`."""
    x, y, th = rel_pose
    c, s = np.cos(th), np.sin(th)
    rot = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # R(−θ')
    origin = rot @ np.array([-x, -y, camera.height_m])
    return origin, dirs @ rot.T


def _cylinder_entry(o: np.ndarray, d: np.ndarray, radius: float, z0: float, z1: float) -> np.ndarray:
    """Ray parameter (...) where rays o + t·d enter the side of a vertical cylinder between z0 and z1 (inf
    if they miss)."""
    a = d[..., 0] ** 2 + d[..., 1] ** 2
    b = 2.0 * (o[0] * d[..., 0] + o[1] * d[..., 1])
    c = o[0] ** 2 + o[1] ** 2 - radius**2
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2.0 * a)
    z = o[2] + t * d[..., 2]
    return np.where((disc >= 0) & (t > 0) & (z >= z0) & (z <= z1), t, np.inf)


def intersect(tin: Tin, origin: np.ndarray, dirs: np.ndarray, card: Card | None = None):
    """Nearest hits of rays (object frame) → (t (...), surface id (...) in {0, BODY, LID_SIDE, LID_TOP, CARD},
    the card's (across, height) coordinates (..., 2) or None)."""
    cands = [
        _cylinder_entry(origin, dirs, tin.radius, 0.0, tin.body_height),
        _cylinder_entry(origin, dirs, tin.lid_radius, tin.body_height, tin.top),
    ]
    with np.errstate(invalid="ignore", divide="ignore"):
        t_top = (tin.top - origin[2]) / dirs[..., 2]
        px, py = origin[0] + t_top * dirs[..., 0], origin[1] + t_top * dirs[..., 1]
    cands.append(np.where((t_top > 0) & (px * px + py * py <= tin.lid_radius**2), t_top, np.inf))
    card_st = None
    if card is not None:
        t_card, cs, cz = _card_hit(card, origin, dirs)
        cands.append(t_card)
        card_st = np.stack([cs, cz], -1)
    t_all = np.stack(cands)
    best = np.argmin(t_all, axis=0)
    t = np.take_along_axis(t_all, best[None], 0)[0]
    surface = np.where(np.isfinite(t), best + 1, 0)
    return t, surface, card_st


def surface_points(
    tin: Tin, camera: PinholeCamera, rel_pose: np.ndarray, uv: np.ndarray, card: Card | None = None
) -> np.ndarray:
    """Back-projection: the object-frame points (N, 3) of the tin seen through pixels uv (N, 2) of a view of
    the tin at `rel_pose`; NaN where the ray misses the tin or meets the card first."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    origin, dirs = _to_object(rel_pose, camera, camera.rays(uv[:, 0], uv[:, 1]))
    t, surface, _ = intersect(tin, origin, dirs, card)
    p = origin + t[:, None] * dirs
    p[(surface == 0) | (surface == CARD)] = np.nan
    return p


def _card_hit(card: Card, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, s, z) of rays hitting the card: t (inf on a miss), s in [0, 1] across, z height (m)."""
    e = np.array([np.cos(card.direction), np.sin(card.direction)])
    n = np.array([-e[1], e[0]])
    c = np.asarray(card.centre)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = ((c - origin[:2]) @ n) / (dirs[..., :2] @ n)
    p = origin[:2] + t[..., None] * dirs[..., :2]
    s = (p - c) @ e / card.width + 0.5
    z = origin[2] + t * dirs[..., 2]
    ok = (t > 0) & (s >= 0) & (s <= 1) & (z >= 0) & (z <= card.height)
    return np.where(ok, t, np.inf), s, z


def scene_box(tin: Tin, camera: PinholeCamera, rel_pose: np.ndarray, card: Card | None) -> tuple[int, ...] | None:
    """Pixel box (u0, u1, v0, v1) (exclusive ends) holding the tin and the card, None if outside the image."""
    reach = tin.lid_radius
    height = tin.top
    if card is not None:
        reach = max(reach, float(np.hypot(*card.centre)) + card.width / 2)
        height = max(height, card.height)
    ang = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    x, y, _ = rel_pose
    ring = np.stack([x + reach * np.cos(ang), y + reach * np.sin(ang)], -1)
    pts = np.concatenate([np.c_[ring, np.zeros(32)], np.c_[ring, np.full(32, height)]])
    uv, depth = camera.project(pts)
    if np.any(depth <= 1e-6):
        return 0, camera.width, 0, camera.height
    u0, v0 = np.floor(uv.min(0)).astype(int) - 2
    u1, v1 = np.ceil(uv.max(0)).astype(int) + 3
    u0, u1 = max(u0, 0), min(u1, camera.width)
    v0, v1 = max(v0, 0), min(v1, camera.height)
    return (u0, u1, v0, v1) if u0 < u1 and v0 < v1 else None


def _label_level(tin: Tin, camera: PinholeCamera, rel_pose: np.ndarray) -> np.ndarray:
    """The label pre-scaled to about one texel per pixel at the tin's distance (never enlarged; scales rounded
    to quarter octaves and cached)."""
    dist = max(float(np.hypot(rel_pose[0], rel_pose[1])), 1e-6)
    pixels_around = 2.0 * np.pi * tin.radius * camera.focal_px / dist
    octaves = np.log2(tin.label.shape[1] / pixels_around)
    if octaves < 0.33:
        return tin.label
    return _scaled(tin.label, round(4 * octaves) / 4)


_MIPS: dict[tuple[int, float], np.ndarray] = {}


def _scaled(label: np.ndarray, octaves: float) -> np.ndarray:
    key = (id(label), octaves)
    if key not in _MIPS:
        if len(_MIPS) > 64:
            _MIPS.clear()
        k = 2.0**-octaves
        size = (max(2, round(label.shape[1] * k)), max(2, round(label.shape[0] * k)))
        _MIPS[key] = cv2.resize(label, size, interpolation=cv2.INTER_AREA)
    return _MIPS[key]


def render(
    tin: Tin, camera: PinholeCamera, rel_pose: np.ndarray, conditions: Conditions, rng: np.random.Generator
) -> np.ndarray:
    """(height, width) uint8 grey image of `tin` at `rel_pose` (x', y', θ') under `conditions`."""
    img = _backdrop(camera, conditions)
    box = scene_box(tin, camera, rel_pose, conditions.card)
    if box is not None:
        u0, u1, v0, v1 = box
        uu, vv = np.meshgrid(np.arange(u0, u1, dtype=float), np.arange(v0, v1, dtype=float))
        origin, dirs = _to_object(rel_pose, camera, camera.rays(uu, vv))
        t, surface, card_st = intersect(tin, origin, dirs, conditions.card)
        hit = surface > 0
        if hit.any():
            patch = img[v0:v1, u0:u1]
            patch[hit] = _shade(
                tin,
                camera,
                rel_pose,
                conditions,
                origin,
                dirs[hit],
                t[hit],
                surface[hit],
                None if card_st is None else card_st[hit],
            )
    sigma = float(np.hypot(OPTICS_BLUR_PX, conditions.blur_px))
    img = cast(np.ndarray, cv2.GaussianBlur(img, (0, 0), sigma))  # float32 (opencv's stubs say integer)
    if conditions.noise_std > 0:
        img += np.float32(conditions.noise_std / 255.0) * rng.standard_normal(img.shape, dtype=np.float32)
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def _backdrop(camera: PinholeCamera, conditions: Conditions) -> np.ndarray:
    """float32 (H, W) background: the backdrop texture tiled from an offset, or a uniform grey."""
    h, w = camera.height, camera.width
    if conditions.backdrop is None:
        return np.full((h, w), conditions.backdrop_grey, dtype=np.float32)
    tex = conditions.backdrop
    du, dv = conditions.backdrop_offset
    rows = (np.arange(h) + dv) % tex.shape[0]
    cols = (np.arange(w) + du) % tex.shape[1]
    return (0.15 + 0.6 * tex[np.ix_(rows, cols)]).astype(np.float32)


def _sample(tex: np.ndarray, col: np.ndarray, row: np.ndarray, border: int) -> np.ndarray:
    """Bilinear texture values (n,) at texel coordinates col, row (n,) (cv2.remap, maps folded into rows of
    1024: remap takes at most 32767 columns)."""
    n = len(col)
    pad = -n % 1024
    mx = np.concatenate([col, np.zeros(pad)]).astype(np.float32).reshape(-1, 1024)
    my = np.concatenate([row, np.zeros(pad)]).astype(np.float32).reshape(-1, 1024)
    return cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=border).reshape(-1)[:n]


def _shade(
    tin: Tin,
    camera: PinholeCamera,
    rel_pose: np.ndarray,
    conditions: Conditions,
    origin: np.ndarray,
    dirs: np.ndarray,
    t: np.ndarray,
    surface: np.ndarray,
    card_st: np.ndarray | None,
) -> np.ndarray:
    """Grey values (n,) of the n hit rays (dirs (n, 3), t (n,), surface (n,) > 0, card coordinates (n, 2)):
    albedo × (ambient + diffuse · max(0, n·l)); the card is lit from either side."""
    th = rel_pose[2]
    c, s = np.cos(th), np.sin(th)
    lc = conditions.light.direction()
    light = np.array([c * lc[0] + s * lc[1], -s * lc[0] + c * lc[1], lc[2]])  # into the object frame
    p = origin + t[:, None] * dirs
    albedo = np.full(len(p), tin.lid_grey, dtype=np.float32)
    normal = np.zeros((len(p), 3))
    rad = np.hypot(p[:, 0], p[:, 1])
    side = (surface == BODY) | (surface == LID_SIDE)
    normal[side, :2] = p[side, :2] / rad[side, None]
    body = surface == BODY
    if body.any():
        col, row = tin.label_coordinates(p[body])
        label = _label_level(tin, camera, rel_pose)
        kc, kr = label.shape[1] / tin.label.shape[1], label.shape[0] / tin.label.shape[0]
        col, row = (col + 0.5) * kc - 0.5, (row + 0.5) * kr - 0.5
        on = (row >= -0.5) & (row <= label.shape[0] - 0.5)
        tex = _sample(label, col, np.clip(row, 0, label.shape[0] - 1), cv2.BORDER_WRAP)
        albedo[body] = np.where(on, 0.05 + 0.9 * tex, tin.body_grey)
    top = surface == LID_TOP
    normal[top, 2] = 1.0
    if top.any():  # pressed concentric rings on the lid
        albedo[top] = tin.lid_grey * (0.85 + 0.15 * np.cos(2 * np.pi * 6 * rad[top] / tin.lid_radius))
    card = surface == CARD
    lam = np.maximum(0.0, normal @ light)
    if card.any():
        cd = conditions.card
        assert cd is not None and card_st is not None  # rays hit a card only when there is one
        cs, cz = card_st[card, 0], card_st[card, 1]
        tex = cd.texture
        col = (np.clip(cs, 0, 1) * (tex.shape[1] - 1)).astype(np.float32)
        row = ((1 - np.clip(cz / cd.height, 0, 1)) * (tex.shape[0] - 1)).astype(np.float32)
        albedo[card] = 0.1 + 0.8 * _sample(tex, col, row, cv2.BORDER_REPLICATE)
        lam[card] = abs(-np.sin(cd.direction) * light[0] + np.cos(cd.direction) * light[1])
    return albedo * (conditions.light.ambient + conditions.light.diffuse * lam)
