"""Every file an image config names, checked when it loads, before any training, rendering or grid: each tin's
label, the backdrop and occluder textures, the photographs of ``images`` and ``test_images`` (the checks
themselves are in `avp_cli.sensors.image.inputs`; relative paths resolve against the config file's folder)."""

from __future__ import annotations

from pathlib import Path

from avp_cli.errors import UserError
from avp_cli.sensors.image.inputs import SHIPPED, check_image, size_problem
from avp_cli.sensors.image.photos import grid_photo_files, photo_files


def _where(cfg) -> str:
    return f"relative paths resolve against the config file's folder {cfg.source.resolve().parent}"


def _file(cfg, key: str, value: str | None, default: Path | None = None) -> None:
    """Check the label or texture file `value` of `key` (None: the shipped `default`)."""
    path = default if value is None else cfg.path(value)
    assert path is not None  # a value, or the shipped default of a key that may be left out
    problem = size_problem(path)
    if problem:
        hint = (
            f"; the default is the shipped {default}"
            if value is None
            else f"; {_where(cfg)}"
            if not Path(value).expanduser().is_absolute()
            else ""
        )
        raise UserError(f"{cfg.source}: {key}: {path.resolve()}: {problem}{hint}")


def check_files(cfg) -> None:
    """Check every file `cfg` names (`avp_cli.sensors.image.inputs`); `UserError` at the first problem."""
    for i, o in enumerate(cfg.objects):
        if o.tin is not None:
            _file(cfg, f"objects[{i}].tin.label", o.tin.label)
    t = cfg.test
    if t.backdrop or t.backdrop_texture is not None:
        _file(cfg, "test.backdrop_texture", t.backdrop_texture, SHIPPED / "backdrop.png")
    if t.occluder is not None and (t.occluder.texture is not None or any(o.tin for o in cfg.objects)):
        _file(cfg, "test.occluder.texture", t.occluder.texture, SHIPPED / "occluder.png")
    want = (cfg.camera.training.height, cfg.camera.training.width)
    for i, o in enumerate(cfg.objects):
        if o.images is not None:
            files, _ = photo_files(cfg, i)
            for path in files:
                check_image(path, f"{cfg.source}: objects[{i}].images", want, "camera.training")
        if o.test_images is not None:
            grid_photo_files(cfg, i, decode=False)
