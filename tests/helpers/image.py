"""A tiny image experiment for the image-pipeline tests: small images, few views, shipped labels."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import yaml

from avp_cli.sensors.image.settings import load_image_config
from helpers import ROOT

LABELS = ROOT / "data" / "labels"
BASE = yaml.safe_load((ROOT / "configs" / "jam_tin.yaml").read_text())


def copied_jam_tin(tmp_path: Path) -> tuple[Path, str]:
    """configs/jam_tin.yaml copied to tmp_path/mine/ (the README's setup step), whose relative labels then
    resolve to tmp_path/data/labels/, missing: (the copy, the load error every command gives for it)."""
    (tmp_path / "mine").mkdir()
    cfg = tmp_path / "mine" / "jam_tin.yaml"
    shutil.copy(ROOT / "configs" / "jam_tin.yaml", cfg)
    message = (
        f"{cfg}: objects[0].tin.label: {tmp_path / 'data' / 'labels' / 'jam.png'}: no such file; relative "
        f"paths resolve against the config file's folder {tmp_path / 'mine'}"
    )
    return cfg, message


def tiny_dict(views: int = 12) -> dict:
    """configs/jam_tin.yaml at a quarter of the resolution, `views` training views, a coarse grid."""
    d = copy.deepcopy(BASE)
    d["camera"]["training"] = {"width": 320, "height": 240, "focal_px": 450}
    d["camera"]["test"] = {"width": 320, "height": 240, "focal_px": 400}
    d["training"]["views"] = views
    for o, name in zip(d["objects"], ("jam.png", "rocket.png"), strict=True):
        o["tin"]["label"] = str(LABELS / name)
    d["likelihood"]["calibration_views"] = 3
    d["detection"] = {"azimuth_step_deg": 30, "azimuth_offset_deg": 15, "distances_m": [0.5, 0.6], "variants": 1}
    d["workers"] = 1
    return d


def write_config(tmp_path: Path, d: dict, name: str = "tiny.yaml"):
    """Write `d` as YAML into tmp_path and load it."""
    path = tmp_path / name
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return load_image_config(path)
