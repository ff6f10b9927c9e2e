"""The scenes an image config describes: its tins, the training conditions and the drawn bad test conditions.

A *condition variant* (test views) is drawn from ``test.*`` with ``default_rng([seed, 7, object, variant])``:
light azimuth/elevation, diffuse and ambient strengths, blur, noise, the backdrop's defocus, and an occluding
card standing beside the tin at a random azimuth, fixed to the object (so in a trial it hides the same part of
the tin from every viewpoint that looks past it). The backdrop (a photograph, ``test.backdrop_texture``) is
placed with an offset drawn per view; the card shows ``test.occluder.texture`` (both default to the shipped
data/labels/backdrop.png and occluder.png; their bytes enter the model's and the grid's hashes).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import cv2
import numpy as np

from avp_cli.sensors.image.render import Card, Conditions, Light, PinholeCamera, Tin, load_grey


def texture(cfg, name: str) -> np.ndarray:
    """The test views' texture `name` (``backdrop``, ``occluder``: `ImageConfig.texture_path`) as float32 grey."""
    path = cfg.texture_path(name)
    key = f"{cfg.source}: " + ("test.backdrop_texture" if name == "backdrop" else "test.occluder.texture")
    try:
        st = path.stat()
    except OSError:
        return load_grey(path, key)  # raises UserError naming it
    return _texture(path, st.st_size, st.st_mtime_ns, key)


@cache
def _texture(path: Path, size: int, mtime_ns: int, key: str) -> np.ndarray:  # an edited file is read again
    return load_grey(path, key)


def tins(cfg) -> list[Tin | None]:
    """The rendered tin of each object (None for a photographed object); labels loaded (UserError if not)."""
    out = []
    for i, o in enumerate(cfg.objects):
        out.append(
            None
            if o.tin is None
            else Tin.from_config(o.tin, load_grey(cfg.path(o.tin.label), f"{cfg.source}: objects[{i}].tin.label"))
        )
    return out


def decode_inputs(cfg) -> None:
    """Decode every label and texture `cfg` renders with, in this process: a file whose header passed the
    load-time check but whose pixels do not decode is named (`UserError`) before any worker starts."""
    tins(cfg)
    if cfg.test.backdrop:
        texture(cfg, "backdrop")
    if cfg.test.occluder is not None and any(o.tin is not None for o in cfg.objects):
        texture(cfg, "occluder")


def training_camera(cfg) -> PinholeCamera:
    return PinholeCamera.from_config(cfg.camera.training, cfg.camera)


def test_camera(cfg) -> PinholeCamera:
    return PinholeCamera.from_config(cfg.camera.test, cfg.camera)


def training_conditions(cfg) -> Conditions:
    """The training views' light, noise and plain backdrop."""
    t = cfg.training
    light = Light(
        float(np.deg2rad(t.light.azimuth_deg)),
        float(np.deg2rad(t.light.elevation_deg)),
        t.light.diffuse,
        t.light.ambient,
    )
    return Conditions(light=light, noise_std=t.noise_std, backdrop_grey=t.backdrop_grey)


def _uniform(rng: np.random.Generator, bounds) -> float:
    lo, hi = bounds
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def variant_conditions(cfg, obj: int, variant: int) -> Conditions:
    """Condition variant `variant` of object `obj` (see the module docstring); backdrop offset (0, 0)."""
    rng = np.random.default_rng([cfg.seed, 7, obj, variant])
    t = cfg.test
    light = Light(
        float(np.deg2rad(_uniform(rng, t.light_azimuth_deg))),
        float(np.deg2rad(_uniform(rng, t.light_elevation_deg))),
        _uniform(rng, t.diffuse),
        _uniform(rng, t.ambient),
    )
    blur, noise = _uniform(rng, t.blur_px), _uniform(rng, t.noise_std)
    card = None
    tin = cfg.objects[obj].tin
    if t.occluder is not None and tin is not None:
        at = float(rng.uniform(0.0, 2.0 * np.pi))
        radius = tin.radius_m + tin.lid_overhang_m + _uniform(rng, t.occluder.gap_m)
        card = Card(
            (radius * np.cos(at), radius * np.sin(at)),
            at + np.pi / 2,
            _uniform(rng, t.occluder.width_m),
            _uniform(rng, t.occluder.height_m),
            texture(cfg, "occluder"),
        )
    backdrop = None
    if t.backdrop:
        defocus = _uniform(rng, t.backdrop_blur_px)
        backdrop = texture(cfg, "backdrop")
        backdrop = cv2.GaussianBlur(backdrop, (0, 0), defocus) if defocus > 0 else backdrop
    return Conditions(light=light, blur_px=blur, noise_std=noise, backdrop=backdrop, card=card)


def with_backdrop_offset(conditions: Conditions, rng: np.random.Generator) -> Conditions:
    """The same conditions with the backdrop shifted by a random offset (pixels)."""
    if conditions.backdrop is None:
        return conditions
    h, w = conditions.backdrop.shape
    from dataclasses import replace

    return replace(conditions, backdrop_offset=(int(rng.integers(w)), int(rng.integers(h))))
