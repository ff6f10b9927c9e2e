"""Rebuild the label and texture PNGs in data/labels/ from photographs shipped inside scikit-image's wheel.

Only this script needs scikit-image (``pip install scikit-image``); the tool reads the PNGs it wrote.
Every source image is CC0 or public domain (see data/labels/README.md, which quotes the sources):

- ``jam.png`` (2048×512): coffee | chelsea | astronaut, the label of the first tin;
- ``rocket.png`` (1280×512): rocket | camera, the label of the second tin;
- ``backdrop.png`` (512×512): brick, the cluttered backdrop of test views;
- ``occluder.png`` (512×512): gravel, the texture of the occluding card in test views.

Grey levels only: the renderer and SIFT work on grey images. Run: ``python scripts/build_labels.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "data" / "labels"
HEIGHT = 512


def _grey(img: np.ndarray) -> np.ndarray:
    """uint8 grey (ITU-R 601 luma) of an RGB(A) or grey image."""
    if img.ndim == 3:
        img = img[..., :3].astype(float) @ np.array([0.299, 0.587, 0.114])
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _strip(images: list[np.ndarray], width: int) -> np.ndarray:
    """The images scaled to HEIGHT rows, side by side, then scaled to `width` columns."""
    import cv2

    parts = [
        cv2.resize(im, (round(im.shape[1] * HEIGHT / im.shape[0]), HEIGHT), interpolation=cv2.INTER_AREA)
        for im in images
    ]
    return cv2.resize(np.concatenate(parts, axis=1), (width, HEIGHT), interpolation=cv2.INTER_AREA)


def main() -> int:
    try:
        import cv2
        from skimage import data
    except ImportError as exc:
        print(f"error: {exc.name} is needed to rebuild the labels (pip install scikit-image)", file=sys.stderr)
        return 2
    OUT.mkdir(parents=True, exist_ok=True)
    outputs = {
        "jam.png": _strip([_grey(data.coffee()), _grey(data.chelsea()), _grey(data.astronaut())], 2048),
        "rocket.png": _strip([_grey(data.rocket()), _grey(data.camera())], 1280),
        "backdrop.png": _grey(data.brick()),
        "occluder.png": _grey(data.gravel()),
    }
    for name, img in outputs.items():
        cv2.imwrite(str(OUT / name), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"wrote {OUT / name} {img.shape[1]}x{img.shape[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
