"""The checks of the files an image config names (`avp_cli.sensors.image.config_files` applies them when the
config loads, before any training, rendering or grid), and their digests.

The files: each tin's ``label``, the test views' backdrop and occluder textures (``test.backdrop_texture``,
``test.occluder.texture``; by default the shipped ``data/labels/backdrop.png`` and ``occluder.png``), and the
photographs of ``images`` and ``test_images``. Relative paths resolve against the config file's folder. Each
must exist and be readable, and its header (PNG IHDR, JPEG SOF, other formats by Pillow's lazy open) must
declare at most `MAX_PIXELS` pixels — and, for a photograph, its camera's size — before anything is decoded.
File-name patterns may use only their documented fields with a bounded float format (`pattern_problems`).
A problem raises `UserError`: ``<config>: <key path>: <resolved path>: <what is wrong> (<what is allowed>)``.
"""

from __future__ import annotations

import re
import string
import struct
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from avp_cli.errors import UserError, shown

MAX_SIDE = 8192  # the largest camera a config allows (`settings.Intrinsics`)
MAX_PIXELS = MAX_SIDE * MAX_SIDE  # the most pixels a label, texture or photograph may declare
SHIPPED = Path(__file__).resolve().parents[3] / "data" / "labels"  # the default textures' folder
MAX_WIDTH, MAX_PRECISION = 32, 12  # bounds of a pattern field's format spec
_PNG = b"\x89PNG\r\n\x1a\n"
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}  # JPEG start-of-frame
_FLOAT_SPEC = re.compile(r"(?:[^{}]?[<>=^])?[-+ ]?z?#?0?(?P<width>\d+)?[,_]?(?:\.(?P<precision>\d+))?[eEfFgGn%]?")


class _Bad(Exception):
    """A file problem (message without the file and key, added by the caller)."""


def _png_size(head: bytes) -> tuple[int, int]:
    if len(head) < 24 or head[12:16] != b"IHDR":
        raise _Bad("not a readable image (a PNG without its IHDR header)")
    return struct.unpack(">II", head[16:24])


def _jpeg_size(f) -> tuple[int, int]:
    """(width, height) of the first start-of-frame segment of a JPEG whose first 2 bytes are read."""
    for _ in range(4096):  # bounded: segments before the frame header (APPn, DQT, DHT, ...)
        b = f.read(1)
        while b == b"\xff":
            b = f.read(1)
        if not b:
            break
        marker = b[0]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # markers without a length
            continue
        seg = f.read(2)
        if len(seg) < 2:
            break
        length = struct.unpack(">H", seg)[0]
        if marker in _SOF:
            body = f.read(5)
            if len(body) < 5:
                break
            height, width = struct.unpack(">HH", body[1:5])
            return width, height
        if length < 2:
            break
        f.seek(length - 2, 1)
    raise _Bad("not a readable image (a JPEG without a frame header)")


def declared_size(path: Path) -> tuple[int, int]:
    """(width, height) in pixels as the image file's header declares it, nothing decoded; `_Bad` if the file
    is not an image or cannot be read."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
            if head.startswith(_PNG):
                return _png_size(head)
            if head.startswith(b"\xff\xd8"):
                f.seek(2)
                return _jpeg_size(f)
    except IsADirectoryError:
        raise _Bad("is a folder, not an image file") from None
    except FileNotFoundError:
        raise _Bad("no such file") from None
    except OSError as exc:
        raise _Bad(f"cannot be read ({exc.strerror or exc})") from None
    import warnings

    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:  # lazy: reads the header only
                return im.size
    except Image.DecompressionBombError:
        assert Image.MAX_IMAGE_PIXELS is not None  # the error is raised only under a limit
        raise _Bad(
            f"declares more than {Image.MAX_IMAGE_PIXELS * 2} pixels (at most {MAX_PIXELS} = "
            f"{MAX_SIDE}×{MAX_SIDE} allowed)"
        ) from None
    except (OSError, ValueError, SyntaxError):
        raise _Bad("not a readable image (PNG, JPEG, TIFF, BMP, ...)") from None


def _checked_size(path: Path, want: tuple[int, int] | None, camera: str | None) -> tuple[int, int]:
    """Header size of `path` within `MAX_PIXELS` (and equal to `want` (height, width) when given)."""
    width, height = declared_size(path)
    if width < 1 or height < 1 or width * height > MAX_PIXELS:
        raise _Bad(
            f"the image declares {width}×{height} pixels (allowed: 1 to {MAX_PIXELS} = {MAX_SIDE}×{MAX_SIDE} pixels)"
        )
    if want is not None and (height, width) != tuple(want):
        raise _Bad(f"the image is {width}×{height} pixels but {camera} is {want[1]}×{want[0]}")
    return width, height


def size_problem(path: Path, want: tuple[int, int] | None = None, camera: str | None = None) -> str | None:
    """What is wrong with the image file's header or its declared size (`want` (height, width): the size
    `camera` takes), or None when it is readable and allowed; nothing is decoded."""
    try:
        _checked_size(path, want, camera)
    except _Bad as exc:
        return str(exc)
    return None


def check_image(path: Path, key: str, want: tuple[int, int] | None = None, camera: str | None = None) -> None:
    """`UserError` ``<key>: <path>: <problem>`` unless `size_problem` finds nothing."""
    problem = size_problem(path, want, camera)
    if problem:
        raise UserError(f"{key}: {path}: {problem}")


def read_image(path: Path, key: str, want: tuple[int, int] | None = None, camera: str | None = None) -> np.ndarray:
    """The grey uint8 image at `path` after `check_image` (its size read from the header before decoding);
    `UserError` ``<key>: <path>: ...`` if it cannot be decoded."""
    check_image(path, key, want, camera)
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None or (want is not None and img.shape != tuple(want)):
        raise UserError(f"{key}: {path}: not a readable image (its pixel data cannot be decoded)")
    return img


# ---- file-name patterns -----------------------------------------------------------------------------------
def _number(digits: str | None) -> int:
    """The value of a spec's digits (0 if none); more than 6 digits count as 10⁶ (never converted whole)."""
    return 0 if not digits else int(digits) if len(digits) <= 6 else 10**6


def _digits(digits: str) -> str:
    return digits if len(digits) <= 12 else f"{digits[:12]}... ({len(digits)} digits)"


def pattern_problems(pattern: str, fields: tuple[str, ...]) -> list[str]:
    """What is wrong with a file-name `pattern` whose replacement fields may be only `fields` (each required),
    each with at most a float format spec of width ≤ `MAX_WIDTH` and precision ≤ `MAX_PRECISION`."""
    allowed = (
        f"allowed: {' and '.join('{' + f + '}' for f in fields)}, each optionally with a float format such "
        f"as ':05.1f' of width <= {MAX_WIDTH} and precision <= {MAX_PRECISION}"
    )
    try:
        parts = list(string.Formatter().parse(pattern))
    except ValueError as exc:
        return [f"{shown(pattern)} is not a format string ({exc}; literal braces are written {{{{ and }}}})"]
    problems, seen = [], set()
    for literal, name, spec, conversion in parts:
        if "\0" in literal or "\0" in (spec or ""):
            problems.append("contains a NUL character")
        if name is None:
            continue
        field = "{" + name + (f"!{conversion}" if conversion else "") + (f":{spec}" if spec else "") + "}"
        seen.add(re.split(r"[.\[]", name)[0])
        if name not in fields:
            what = (
                "attribute access and indexing are not allowed"
                if name.split(".")[0].split("[")[0] in fields
                else "positional fields are not allowed"
                if name == "" or name.isdigit()
                else "unknown field"
            )
            problems.append(f"{shown(field)}: {what} ({allowed})")
            continue
        if conversion:
            problems.append(f"{shown(field)}: conversions (!r, !s, !a) are not allowed ({allowed})")
        m = _FLOAT_SPEC.fullmatch(spec or "")
        if m is None:
            problems.append(f"{shown(field)}: {shown(spec)} is not a float format spec ({allowed})")
        else:
            too_big = [
                f"{what} {_digits(m[what])} is more than {bound}"
                for what, bound in (("width", MAX_WIDTH), ("precision", MAX_PRECISION))
                if _number(m[what]) > bound
            ]
            if too_big:
                problems.append(f"{shown(field)}: {', '.join(too_big)} ({allowed})")
    for f in fields:
        if f not in seen:
            problems.append(f"must contain '{{{f}}}' or a formatted '{{{f}:...}}' (got {shown(pattern)})")
    if not problems:
        try:  # the longest values the names can take
            name = pattern.format(**dict.fromkeys(fields, -359.99999999))
        except (ValueError, KeyError, IndexError) as exc:
            return [f"{shown(pattern)} cannot format a number ({exc}; {allowed})"]
        if max(len(p.encode()) for p in Path(name).parts or [""]) > 255:
            problems.append(f"{shown(pattern)} makes file names longer than 255 bytes")
    return problems


def file_digest(files: list[Path], folders: Sequence[tuple[str, Path]] = ()) -> str:
    """sha256 hex of the bytes of `files` and of every file in `folders` ((config value, folder): the value,
    then each file's name and bytes in name order); '' if one cannot be read (checking reports it)."""
    import hashlib

    h = hashlib.sha256()
    try:
        for f in files:
            h.update(Path(f).read_bytes())
        for value, folder in folders:
            h.update(str(value).encode() + b"\0")
            for f in sorted(p for p in folder.iterdir() if p.is_file()):
                h.update(f.name.encode() + b"\0" + f.read_bytes())
    except OSError:
        return ""
    return h.hexdigest()


#: sha256 of the textures shipped in data/labels/ when the hashes began to cover the textures' bytes
SHIPPED_TEXTURES = {
    "backdrop": "6bea73e91651b56264cd6c255c84021e4b37e16e7c897e61088588231d0aec0d",
    "occluder": "230398afe58b060356319b7fdad2dd83e6e7c9403aa8faee5cd4726a04d27e95",
}


def texture_digests(cfg) -> dict[str, str]:
    """{name: sha256 hex} of the test views' textures in use (``backdrop`` if ``test.backdrop``, ``occluder``
    if ``test.occluder``) whose bytes differ from `SHIPPED_TEXTURES`: editing a texture, or naming another
    one, changes the hashes of the model and the grid; today's shipped bytes leave them as they were."""
    used = {"backdrop": cfg.test.backdrop, "occluder": cfg.test.occluder is not None}
    digests = {name: file_digest([cfg.texture_path(name)]) for name, on in used.items() if on}
    return {name: d for name, d in digests.items() if d != SHIPPED_TEXTURES[name]}
