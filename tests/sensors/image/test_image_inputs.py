"""Every file an image config names is checked when it loads, before any training, rendering or grid: labels,
the backdrop and occluder textures (config keys whose bytes enter the hashes), photographs (sizes read from the
header, nothing decoded), file-name patterns; a bad one names the config, the key and the file, exit 2, nothing
written."""

from __future__ import annotations

import shutil
import struct
import zlib

import cv2
import numpy as np
import pytest
import yaml
from helpers import ROOT
from helpers.image import LABELS, copied_jam_tin, tiny_dict, write_config
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.errors import UserError
from avp_cli.sensors.image import scenes
from avp_cli.sensors.image import settings as settings_module
from avp_cli.sensors.image.grid import grid_path
from avp_cli.sensors.image.settings import load_image_config

LIMIT = "(allowed: 1 to 67108864 = 8192×8192 pixels)"
SHIPPED_HASHES = (
    "4ed97b114cf65d41cb7e3454994192eb78408ca100aacc2d1b8ba5ceecd6d1eb",  # likelihood_hash
    "8b24a12b27ab332403537d74a32a96d2c1ea8b4e98ed4894ebf2fc1177f118da",
)  # grid_hash


def png_header(width: int, height: int) -> bytes:
    """A PNG signature and a valid IHDR chunk (grey, 8 bit, CRC correct) declaring width × height: no pixels."""
    data = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + data + struct.pack(">I", zlib.crc32(b"IHDR" + data))


def png_iend() -> bytes:
    return struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))


def jpeg_header(width: int, height: int) -> bytes:
    """SOI, an APP0 (JFIF) segment and a baseline SOF0 frame header declaring width × height (one component)."""
    app0 = b"\xff\xe0" + struct.pack(">H", 16) + b"JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00"
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, height, width, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + app0 + sof + b"\xff\xd9"


def snapshot(root):
    return sorted((str(p.relative_to(root)), p.stat().st_size) for p in root.rglob("*"))


def run_cli(args, cwd, monkeypatch):
    monkeypatch.chdir(cwd)
    return CliRunner().invoke(app, args)


# ---- labels: a copied config, relative paths ---------------------------------------------------------------
def test_a_copied_config_whose_labels_are_missing_is_refused_at_load_by_every_command(tmp_path, monkeypatch):
    """The README's setup step: copy configs/jam_tin.yaml elsewhere. Its relative labels resolve against the
    copy's folder; each command refuses it at load, naming the key and the resolved path, before any work."""
    cfg, want = copied_jam_tin(tmp_path)
    before = snapshot(tmp_path)
    for args in (
        ["train-likelihoods", str(cfg)],
        ["run-trials", str(cfg), "--trials", "1"],
        ["bench", str(cfg)],
        ["sweep", str(cfg), "--set", "prior.std.x=0.05,0.1"],
    ):
        res = run_cli(args, tmp_path, monkeypatch)
        assert (res.exit_code, res.output) == (2, f"error: {want}\n"), args
    from avp_cli.sensors.image.build import main

    assert main([str(cfg)]) == 2
    assert snapshot(tmp_path) == before  # nothing written: no data/, no results/


def test_the_shipped_config_resolves_its_labels_from_its_own_folder_whatever_the_working_directory(
    tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    cfg = load_image_config(ROOT / "configs" / "jam_tin.yaml")
    assert cfg.path(cfg.objects[0].tin.label).resolve() == LABELS / "jam.png"
    assert (cfg.likelihood_hash(), cfg.grid_hash()) == SHIPPED_HASHES  # the cached model and grid stay valid


@pytest.mark.parametrize(
    ("make", "problem"),
    [
        (lambda p: p.mkdir(), "is a folder, not an image file"),
        (lambda p: p.write_bytes(b"plain text, not an image"), "not a readable image (PNG, JPEG, TIFF, BMP, ...)"),
        (
            lambda p: p.write_bytes(png_header(100000, 100000) + png_iend()),
            f"the image declares 100000×100000 pixels {LIMIT}",
        ),
        (
            lambda p: p.write_bytes(png_header(30000, 30000) + png_iend()),
            f"the image declares 30000×30000 pixels {LIMIT}",
        ),
        (lambda p: p.write_bytes(jpeg_header(65000, 65000)), f"the image declares 65000×65000 pixels {LIMIT}"),
        (lambda p: p.write_bytes(b"\x89PNG\r\n\x1a\n"), "not a readable image (a PNG without its IHDR header)"),
    ],
)
def test_a_bad_label_is_named_with_its_key_and_resolved_path(tmp_path, make, problem):
    make(tmp_path / "label.png")
    d = tiny_dict()
    d["objects"][1]["tin"]["label"] = "label.png"
    with pytest.raises(UserError) as err:
        write_config(tmp_path, d)
    assert str(err.value) == (
        f"{tmp_path / 'tiny.yaml'}: objects[1].tin.label: {tmp_path / 'label.png'}: {problem}; "
        f"relative paths resolve against the config file's folder {tmp_path}"
    )


def test_header_sizes_are_refused_without_decoding(tmp_path, monkeypatch):
    """A header declaring 30000×30000 (an 875 KB PNG would decode to 0.9 GB) is refused from its header alone:
    no decoder is called."""

    def no_decoding(*args, **kwargs):
        raise AssertionError("an image was decoded")

    monkeypatch.setattr(cv2, "imread", no_decoding)
    (tmp_path / "big.png").write_bytes(png_header(30000, 30000) + png_iend())
    d = tiny_dict()
    d["objects"][0]["tin"]["label"] = str(tmp_path / "big.png")
    with pytest.raises(UserError, match=r"objects\[0\]\.tin\.label: .*big\.png: the image declares 30000×30000 pix"):
        write_config(tmp_path, d)


def test_a_bmp_declaring_a_huge_size_is_refused_by_pillows_lazy_open(tmp_path):
    bmp = (
        b"BM"
        + struct.pack("<IHHI", 1078, 0, 0, 1078)
        + struct.pack("<IiiHHIIiiII", 40, 100000, 100000, 1, 8, 0, 0, 2835, 2835, 256, 0)
    )
    (tmp_path / "label.bmp").write_bytes(bmp)
    d = tiny_dict()
    d["objects"][0]["tin"]["label"] = "label.bmp"
    with pytest.raises(UserError) as err:
        write_config(tmp_path, d)
    assert (
        f"objects[0].tin.label: {tmp_path / 'label.bmp'}: declares more than 178956970 pixels (at most "
        "67108864 = 8192×8192 allowed)" in str(err.value)
    )


# ---- the backdrop and occluder textures ----------------------------------------------------------------------
def test_the_textures_default_to_the_shipped_files_and_keep_the_shipped_hashes():
    cfg = load_image_config(ROOT / "configs" / "jam_tin.yaml")
    assert cfg.texture_path("backdrop") == LABELS / "backdrop.png"
    assert cfg.texture_path("occluder") == LABELS / "occluder.png"
    d = yaml.safe_load((ROOT / "configs" / "jam_tin.yaml").read_text())
    d["test"]["backdrop_texture"] = "../data/labels/backdrop.png"  # named explicitly: the same bytes, the same hash
    d["test"]["occluder"]["texture"] = str(LABELS / "occluder.png")
    named = settings_module.image_validated(d, ROOT / "configs" / "jam_tin.yaml")
    assert (named.likelihood_hash(), named.grid_hash()) == SHIPPED_HASHES


def test_the_renders_use_the_configured_textures(tmp_path):
    cv2.imwrite(str(tmp_path / "flat.png"), np.full((40, 60), 200, np.uint8))
    cv2.imwrite(str(tmp_path / "card.png"), np.full((30, 20), 50, np.uint8))
    d = tiny_dict()
    d["test"]["backdrop_texture"] = "flat.png"
    d["test"]["occluder"]["texture"] = "card.png"
    cond = scenes.variant_conditions(write_config(tmp_path, d), 0, 0)
    assert cond.backdrop.shape == (40, 60) and np.allclose(cond.backdrop, 200 / 255, atol=1e-6)  # blur of a flat image
    assert cond.card.texture.shape == (30, 20) and np.all(cond.card.texture == np.float32(50 / 255))


def test_editing_a_textures_bytes_changes_the_model_and_grid_hashes(tmp_path, monkeypatch):
    """The shipped folder relocated to a copy: the same bytes keep the hashes; one changed pixel of either
    texture changes both hashes and the grid's cache file (so a stale grid is rebuilt, or refused by run-trials
    as not built)."""
    shipped = tmp_path / "labels"
    shutil.copytree(LABELS, shipped)
    monkeypatch.setattr(settings_module, "SHIPPED", shipped)
    d = tiny_dict()
    d["test"]["backdrop_blur_px"] = [0, 0]
    ref = write_config(tmp_path, d)
    same = (ref.likelihood_hash(), ref.grid_hash(), grid_path(ref))
    for name in ("backdrop", "occluder"):
        original = (shipped / f"{name}.png").read_bytes()
        img = cv2.imread(str(shipped / f"{name}.png"), cv2.IMREAD_GRAYSCALE)
        img[0, 0] ^= 1
        cv2.imwrite(str(shipped / f"{name}.png"), img)
        cfg = write_config(tmp_path, d)
        assert cfg.likelihood_hash() != same[0] and cfg.grid_hash() != same[1] and grid_path(cfg) != same[2], name
        assert scenes.texture(cfg, name)[0, 0] == np.float32(img[0, 0] / 255)  # the edit is what renders see
        (shipped / f"{name}.png").write_bytes(original)
        back = write_config(tmp_path, d)
        assert (back.likelihood_hash(), back.grid_hash(), grid_path(back)) == same


def test_a_missing_texture_is_named_by_its_key(tmp_path):
    d = tiny_dict()
    d["test"]["occluder"]["texture"] = "cards/none.png"
    with pytest.raises(UserError) as err:
        write_config(tmp_path, d)
    assert str(err.value) == (
        f"{tmp_path / 'tiny.yaml'}: test.occluder.texture: {tmp_path / 'cards' / 'none.png'}: "
        f"no such file; relative paths resolve against the config file's folder {tmp_path}"
    )


# ---- photographs and patterns ----------------------------------------------------------------------------------
def photo_dict(tmp_path, n=4, size=(320, 240)) -> dict:
    (tmp_path / "photos").mkdir()
    rng = np.random.default_rng(0)
    for k in range(n):
        cv2.imwrite(str(tmp_path / "photos" / f"view_{k * 90:03d}.png"), rng.integers(0, 255, size[::-1], np.uint8))
    d = tiny_dict()
    d["objects"][1] = {"name": "mug", "images": {"dir": "photos", "distance_m": 0.4, "azimuths_deg": [0, 90, 180, 270]}}
    return d


def test_a_photograph_declaring_a_huge_size_is_refused_at_load(tmp_path, monkeypatch):
    d = photo_dict(tmp_path)
    (tmp_path / "photos" / "view_180.png").write_bytes(png_header(100000, 100000) + png_iend())
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(d))
    before = snapshot(tmp_path)
    res = run_cli(["train-likelihoods", str(tmp_path / "tiny.yaml")], tmp_path, monkeypatch)
    assert res.exit_code == 2
    assert res.output == (
        f"error: {tmp_path / 'tiny.yaml'}: objects[1].images: {tmp_path / 'photos' / 'view_180.png'}"
        f": the image declares 100000×100000 pixels {LIMIT}\n"
    )
    assert snapshot(tmp_path) == before


def test_a_photograph_whose_pixels_do_not_decode_is_named_before_training(tmp_path):
    from avp_cli.sensors.image.train import train_image_model

    d = photo_dict(tmp_path)
    broken = png_header(320, 240) + struct.pack(">I", 4) + b"IDAT" + b"junk" + b"\0\0\0\0" + png_iend()
    (tmp_path / "photos" / "view_090.png").write_bytes(broken)
    cfg = write_config(tmp_path, d)  # the header is fine: the load-time check passes
    with pytest.raises(UserError) as err:
        train_image_model(cfg)
    assert str(err.value) == (
        f"{cfg.source}: objects[1].images: {tmp_path / 'photos' / 'view_090.png'}: not a "
        "readable image (its pixel data cannot be decoded)"
    )


ALLOWED_T = (
    "(allowed: {azimuth} and {distance}, each optionally with a float format such as ':05.1f' of width <= 32 "
    "and precision <= 12)"
)
ALLOWED_I = (
    "(allowed: {azimuth}, each optionally with a float format such as ':05.1f' of width <= 32 and precision <= 12)"
)


@pytest.mark.parametrize(
    ("where", "pattern", "message"),
    [
        ("images", "{azimuth:0300.0f}.png", f"'{{azimuth:0300.0f}}': width 300 is more than 32 {ALLOWED_I}"),
        ("images", "{azimuth:>900000000}", f"'{{azimuth:>900000000}}': width 900000000 is more than 32 {ALLOWED_I}"),
        (
            "images",
            "{azimuth.__class__}",
            f"'{{azimuth.__class__}}': attribute access and indexing are not allowed {ALLOWED_I}",
        ),
        ("images", "v{azimuth}_{distance}.png", f"'{{distance}}': unknown field {ALLOWED_I}"),
        ("images", "v{azimuth!r}.png", f"'{{azimuth!r}}': conversions (!r, !s, !a) are not allowed {ALLOWED_I}"),
        ("images", "v{azimuth:d}.png", f"'{{azimuth:d}}': 'd' is not a float format spec {ALLOWED_I}"),
        ("images", "v{0}{azimuth}.png", f"'{{0}}': positional fields are not allowed {ALLOWED_I}"),
        (
            "images",
            "view_{azimuth",
            "'view_{azimuth' is not a format string (expected '}' before end of string; "
            "literal braces are written {{ and }})",
        ),
        ("images", "x" * 300 + "{azimuth}", "makes file names longer than 255 bytes"),
        (
            "test_images",
            "t{azimuth}_{distance[0]}.png",
            f"'{{distance[0]}}': attribute access and indexing are not allowed {ALLOWED_T}",
        ),
        (
            "test_images",
            "t{azimuth:.1f}_{distance:.20f}.png",
            f"'{{distance:.20f}}': precision 20 is more than 12 {ALLOWED_T}",
        ),
    ],
)
def test_patterns_are_validated_at_load(tmp_path, where, pattern, message):
    d = photo_dict(tmp_path)
    if where == "images":
        d["objects"][1]["images"]["pattern"] = pattern
    else:
        d["objects"][1]["test_images"] = {"dir": "test", "pattern": pattern}
    with pytest.raises(UserError) as err:
        write_config(tmp_path, d)
    assert str(err.value).startswith(f"{tmp_path / 'tiny.yaml'}: objects[1].{where}.pattern: ")
    assert message in str(err.value)


def test_documented_patterns_are_accepted(tmp_path):
    d = photo_dict(tmp_path)
    d["objects"][1]["images"]["pattern"] = "view_{azimuth:03.0f}.png"
    assert write_config(tmp_path, d).objects[1].images.pattern == "view_{azimuth:03.0f}.png"
    from avp_cli.sensors.image.inputs import pattern_problems

    assert pattern_problems("{{x}}test_{azimuth:05.1f}_{distance:.2f}.png", ("azimuth", "distance")) == []
