"""A user's turntable photographs of one object, loaded into the same pipeline as the rendered views.

``objects[i].images`` names a folder, the azimuth of each image and the camera distance; the images must
have the training intrinsics' size. ``objects[i].test_images`` names the test photographs, one per cell of
the detection grid, of the test intrinsics' size. The turntable axis is taken to project onto the image's
centre column (the object stands on the optical axis), as the training views of a rendered tin do. Every problem raises
`UserError` naming the config, the key and the file; nothing is read past the first problem and nothing is
written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avp_cli.errors import UserError
from avp_cli.sensors.image.inputs import check_image, read_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


@dataclass(frozen=True)
class PhotoSet:
    """Grey images (uint8, H × W) in azimuth order, their azimuths (rad) and the camera distance (m)."""

    images: list[np.ndarray]
    azimuths: np.ndarray
    distance: float
    paths: list[Path]


def read_grey(path: Path, key: str, want: tuple[int, int], camera: str) -> np.ndarray:
    """The grey image at `path`, of shape `want` (height, width) as the `camera` key says (its header's size
    checked before it is decoded, `inputs.read_image`); `UserError` prefixed by `key` otherwise."""
    return read_image(path, key, want, camera)


def _is_file(path: Path, key: str) -> bool:
    """`path.is_file()`; `UserError` naming `key` if the name cannot be looked up (too long, say)."""
    try:
        return path.is_file()
    except (OSError, ValueError) as exc:
        raise UserError(f"{key}: {path}: cannot be looked up ({getattr(exc, 'strerror', None) or exc})") from None


def photo_files(cfg, index: int) -> tuple[list[Path], np.ndarray]:
    """The files and azimuths (degrees) of ``objects[index].images`` (checks that they exist)."""
    im = cfg.objects[index].images
    key = f"{cfg.source}: objects[{index}].images"
    folder = cfg.path(im.dir)
    if not folder.is_dir():
        raise UserError(f"{key}.dir: {folder}: no such folder")
    if im.azimuths_deg is not None:
        az = np.asarray(im.azimuths_deg, dtype=float)
    else:
        az = np.rad2deg(cfg.training_azimuths)
    if im.pattern is None:
        try:
            files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        except OSError as exc:
            raise UserError(f"{key}.dir: {folder}: cannot be listed ({exc.strerror or exc})") from None
        if len(files) != len(az):
            raise UserError(
                f"{key}.azimuths_deg: {folder} holds {len(files)} image files but azimuths_deg "
                f"lists {len(az)} azimuths (image files end in {', '.join(IMAGE_SUFFIXES)})"
            )
        return files, az
    files = []
    for a in az:
        try:
            name = im.pattern.format(azimuth=a)
        except (ValueError, KeyError, IndexError) as exc:
            raise UserError(f"{key}.pattern: {im.pattern!r} cannot format azimuth {a:g} ({exc})") from None
        path = folder / name
        if not _is_file(path, key):
            raise UserError(f"{key}: {path}: missing image for azimuth {a:g}°")
        files.append(path)
    return files, az


def load_photos(cfg, index: int) -> PhotoSet:
    """Read ``objects[index].images``: grey images sorted by azimuth, checked against the training
    intrinsics."""
    files, az = photo_files(cfg, index)
    key = f"{cfg.source}: objects[{index}].images"
    want = (cfg.camera.training.height, cfg.camera.training.width)
    if len(np.unique(np.round(np.mod(az, 360.0), 9))) != len(az):
        raise UserError(f"{key}.azimuths_deg: an azimuth is listed twice (mod 360°)")
    images = [read_grey(path, key, want, "camera.training") for path in files]
    order = np.argsort(np.mod(az, 360.0), kind="stable")
    return PhotoSet(
        [images[i] for i in order],
        np.deg2rad(np.mod(az[order], 360.0)),
        float(cfg.objects[index].images.distance_m),
        [files[i] for i in order],
    )


def grid_azimuths_deg(cfg) -> np.ndarray:
    """(A,) the detection grid's azimuths in degrees, [0, 360), as the test photographs' names carry them."""
    d = cfg.detection
    n = round(360.0 / d.azimuth_step_deg)
    return np.round(np.mod(d.azimuth_offset_deg + d.azimuth_step_deg * np.arange(n), 360.0), 9)


def grid_photo_files(cfg, index: int, decode: bool = True) -> list[Path]:
    """The files of ``objects[index].test_images`` in grid order (azimuth-major, then distance), each checked
    against the ``camera.test`` size (from its header; with `decode` also decoded): `UserError` naming the key
    and the file at the first problem."""
    t = cfg.objects[index].test_images
    key = f"{cfg.source}: objects[{index}].test_images"
    folder = cfg.path(t.dir)
    if not folder.is_dir():
        raise UserError(f"{key}.dir: {folder}: no such folder")
    want = (cfg.camera.test.height, cfg.camera.test.width)
    files = []
    for a in grid_azimuths_deg(cfg):
        for r in cfg.detection.distances_m:
            try:
                path = folder / t.pattern.format(azimuth=float(a), distance=float(r))
            except (ValueError, KeyError, IndexError) as exc:
                raise UserError(
                    f"{key}.pattern: {t.pattern!r} cannot format azimuth {a:g}, distance {r:g} ({exc})"
                ) from None
            if not _is_file(path, key):
                raise UserError(f"{key}: {path}: missing test photograph for azimuth {a:g}°, distance {r:g} m")
            (read_grey if decode else check_image)(path, key, want, "camera.test")
            files.append(path)
    return files
