"""A user's folder of turntable photographs and the image config: bad input names the path, exits 2 and
writes nothing."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pytest
import typer
import yaml
from helpers.image import tiny_dict, write_config
from typer.testing import CliRunner

from avp_cli.errors import UserError, reported_as_exit
from avp_cli.sensors.image.photos import grid_azimuths_deg, load_photos
from avp_cli.sensors.image.settings import load_image_config


def folder_yaml(tmp_path, images: dict, n_files: int = 4, size=(320, 240)):
    """A tiny config file (written, not loaded) whose second object is a folder of `n_files` grey PNGs named
    view_000.png, …"""
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for k in range(n_files):
        cv2.imwrite(str(photos / f"view_{k * 90:03d}.png"), rng.integers(0, 255, size[::-1], dtype=np.uint8))
    d = tiny_dict()
    d["objects"][1] = {"name": "mug", "images": {"dir": "photos", "distance_m": 0.4, **images}}
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(d, sort_keys=False))
    return tmp_path / "tiny.yaml", photos


def folder_config(tmp_path, images: dict, n_files: int = 4, size=(320, 240)):
    """`folder_yaml`, loaded."""
    path, photos = folder_yaml(tmp_path, images, n_files, size)
    return load_image_config(path), photos


def break_photo(victim, how):
    if how == "delete":
        victim.unlink()
    elif how == "garble":
        victim.write_bytes(b"this is not a PNG")
    elif how == "resize":
        cv2.imwrite(str(victim), np.zeros((80, 100), np.uint8))


def snapshot(folder):
    return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in folder.iterdir())


def test_a_folder_with_a_listed_azimuth_per_file_loads_in_azimuth_order(tmp_path):
    cfg, _ = folder_config(tmp_path, {"azimuths_deg": [270, 0, 90, 180]})
    photos = load_photos(cfg, 1)
    assert np.allclose(np.rad2deg(photos.azimuths), [0, 90, 180, 270])
    # files are taken in name order (view_000, view_090, view_180, view_270) → azimuths 270, 0, 90, 180
    assert [p.name for p in photos.paths] == ["view_090.png", "view_180.png", "view_270.png", "view_000.png"]
    assert photos.images[0].shape == (240, 320) and photos.distance == 0.4


def test_a_pattern_names_the_files(tmp_path):
    cfg, _ = folder_config(tmp_path, {"azimuths_deg": [0, 90, 180, 270], "pattern": "view_{azimuth:03.0f}.png"})
    assert [p.name for p in load_photos(cfg, 1).paths] == [f"view_{a:03d}.png" for a in (0, 90, 180, 270)]


@pytest.mark.parametrize(
    ("images", "break_it", "expected"),
    [
        ({"azimuths_deg": [0, 90, 180]}, None, "holds 4 image files but azimuths_deg lists 3 azimuths"),
        (
            {"azimuths_deg": [0, 90, 180, 270], "pattern": "view_{azimuth:03.0f}.png"},
            "delete",
            "view_180.png: missing image for azimuth 180°",
        ),
        ({"azimuths_deg": [0, 90, 180, 270]}, "garble", "view_180.png: not a readable image"),
        (
            {"azimuths_deg": [0, 90, 180, 270]},
            "resize",
            "view_180.png: the image is 100×80 pixels but camera.training is 320×240",
        ),
        ({"azimuths_deg": [0, 90, 90, 270]}, None, "an azimuth is listed twice"),
    ],
)
def test_folder_problems_name_the_file_exit_2_and_write_nothing(tmp_path, monkeypatch, images, break_it, expected):
    """Found when the config loads: `avp train-likelihoods` exits 2 before any work."""
    from avp_cli.cli.main import app

    path, photos = folder_yaml(tmp_path, images)
    break_photo(photos / "view_180.png", break_it)
    before = snapshot(tmp_path), snapshot(photos)
    with pytest.raises(UserError) as err:
        load_image_config(path)
    assert expected in str(err.value) and str(path) in str(err.value) and "objects[1].images" in str(err.value)
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["train-likelihoods", str(path)])
    assert result.exit_code == 2 and expected in result.output
    assert (snapshot(tmp_path), snapshot(photos)) == before


@pytest.mark.parametrize(
    ("break_it", "expected"),
    [
        ("delete", "view_180.png: missing image for azimuth 180°"),
        ("garble", "view_180.png: not a readable image"),
        ("resize", "view_180.png: the image is 100×80 pixels but camera.training is 320×240"),
    ],
)
def test_a_photo_broken_after_the_config_loaded_is_named_when_read(tmp_path, break_it, expected):
    cfg, photos = folder_config(tmp_path, {"azimuths_deg": [0, 90, 180, 270], "pattern": "view_{azimuth:03.0f}.png"})
    break_photo(photos / "view_180.png", break_it)
    before = snapshot(tmp_path), snapshot(photos)
    with pytest.raises(UserError) as err:
        load_photos(cfg, 1)
    assert expected in str(err.value) and f"{tmp_path / 'tiny.yaml'}: objects[1].images" in str(err.value)
    # through the CLI's error handling: exit code 2, the message on stderr
    app = typer.Typer()

    @app.command()
    def main() -> None:
        with reported_as_exit():
            load_photos(cfg, 1)

    result = CliRunner().invoke(app, [])
    assert result.exit_code == 2 and expected in result.output
    assert (snapshot(tmp_path), snapshot(photos)) == before


def test_a_missing_folder_is_named(tmp_path):
    d = tiny_dict()
    d["objects"][1] = {"name": "mug", "images": {"dir": "nowhere", "azimuths_deg": [0, 90], "distance_m": 0.4}}
    with pytest.raises(UserError, match=r"objects\[1\]\.images\.dir: .*nowhere: no such folder"):
        write_config(tmp_path, d)


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (
            lambda d: d["objects"][0].update(images={"dir": "x", "distance_m": 1, "azimuths_deg": [0, 1]}),
            "objects[0]: needs exactly one of 'tin' (a rendered tin) or 'images'",
        ),
        (
            lambda d: d["objects"][0]["tin"].update(colour=3),
            "objects[0].tin.colour: unknown key 'colour' (allowed: radius_m, body_height_m",
        ),
        (
            lambda d: d["camera"].update(lens=1),
            "camera.lens: unknown key 'lens' (allowed: height_m, pitch_deg, training, test)",
        ),
        (lambda d: d["objects"][0]["tin"].update(label_top_m=0.5), "objects[0].tin.label_top_m: the label band"),
        (lambda d: d["detection"].update(distances_m=[0.6, 0.5]), "detection.distances_m: must be strictly increasing"),
        (lambda d: d["detection"].update(azimuth_step_deg=7), "detection.azimuth_step_deg: must divide 360"),
        (lambda d: d["test"].update(blur_px=[2, 1]), "test.blur_px: lower bound 2"),
        (lambda d: d["objects"][1].update(name="jam_tin"), "objects[1].name: duplicate object name 'jam_tin'"),
        (
            lambda d: d["objects"][1].pop("tin") and d["objects"][1].update(images={"dir": "p", "distance_m": 1}),
            "objects[1].images: needs 'azimuths_deg'",
        ),
        (
            lambda d: d["objects"][1].update(test_images={"dir": "t", "pattern": "{azimuth}_{distance}.png"}),
            "objects[1].test_images: is for a photographed object (images:); a tin's test views are rendered",
        ),
        (
            lambda d: (
                d["objects"][1].pop("tin")
                and d["objects"][1].update(
                    images={"dir": "p", "distance_m": 1, "azimuths_deg": [0, 90]},
                    test_images={"dir": "t", "pattern": "a{azimuth}.png"},
                )
            ),
            "objects[1].test_images.pattern: must contain '{distance}' or a formatted '{distance:...}' "
            "(got 'a{azimuth}.png')",
        ),
    ],
)
def test_config_errors_name_the_key_path(tmp_path, edit, expected):
    d = tiny_dict()
    edit(d)
    with pytest.raises(UserError) as err:
        write_config(tmp_path, d)
    assert expected in str(err.value) and "tiny.yaml" in str(err.value)


def test_the_shipped_config_loads_and_its_trial_accessors_work():
    from helpers import ROOT

    cfg = load_image_config(ROOT / "configs" / "jam_tin.yaml")
    assert cfg.path(cfg.objects[0].tin.label).is_file()
    assert cfg.viewpoint_poses().shape == (10, 3) and cfg.prior_mixture().dim == 3
    assert len(cfg.training_azimuths) == 36 and cfg.likelihood_hash() != cfg.grid_hash()


PATTERN = "test_{azimuth:05.1f}_{distance:.2f}.png"


@pytest.fixture(scope="module")
def rendered_and_photographed(tmp_path_factory):
    """The tiny config (A) and its copy (B) whose second object is photographed: B's test photographs are
    A's grid renders of that object saved as PNG (lossless), so B's grid must hold A's matches."""
    from avp_cli.sensors.image import grid as gridm
    from avp_cli.sensors.image import scenes
    from avp_cli.sensors.image.render import render
    from avp_cli.sensors.image.train import train_image_model

    root = tmp_path_factory.mktemp("photographed")
    d = tiny_dict(views=8)
    d["detection"]["variants"] = 1
    cfg_a = write_config(root, d, "a.yaml")
    model = train_image_model(cfg_a)
    tins, camera = scenes.tins(cfg_a), scenes.test_camera(cfg_a)
    (root / "test").mkdir()
    (root / "train").mkdir()
    for a in (0, 180):  # B's training photographs (B is not trained: its grid uses A's model)
        cv2.imwrite(str(root / "train" / f"view_{a:03d}.png"), np.full((240, 320), 128, np.uint8))
    az, dist = grid_azimuths_deg(cfg_a), cfg_a.detection.distances_m
    cells = [(a, r) for a in az for r in dist]
    for k, (_, pose, g, seed, _) in enumerate(it for it in gridm.grid_items(cfg_a) if it[0] == 1):
        rng = np.random.default_rng(seed)
        cond = scenes.with_backdrop_offset(scenes.variant_conditions(cfg_a, 1, g), rng)
        a, r = cells[k]
        image = render(tins[1], camera, pose, cond, rng)
        cv2.imwrite(str(root / "test" / PATTERN.format(azimuth=a, distance=r)), image)
    d["objects"][1] = {
        "name": "rocket_tin",
        "images": {"dir": "train", "azimuths_deg": [0, 180], "distance_m": 0.35},
        "test_images": {"dir": "test", "pattern": PATTERN},
    }
    return cfg_a, write_config(root, d, "b.yaml"), model, root


def test_test_photographs_of_the_renders_give_the_rendered_grid(rendered_and_photographed):
    from avp_cli.sensors.image import grid as gridm

    cfg_a, cfg_b, model, _ = rendered_and_photographed
    ga, gb = gridm.build_grid(cfg_a, model), gridm.build_grid(cfg_b, model)
    assert gb.objects.tolist() == ga.objects.tolist() == [0, 1]
    for i in range(len(ga.azimuths)):
        for j in range(len(ga.distances)):
            for obj in (0, 1):
                ca, cb = ga.cell_index(obj, 0, i, j), gb.cell_index(obj, 0, i, j)
                sa, sb = slice(ga.offsets[ca], ga.offsets[ca + 1]), slice(gb.offsets[cb], gb.offsets[cb + 1])
                for name in ("type", "u", "v", "size"):
                    assert np.array_equal(getattr(ga, name)[sa], getattr(gb, name)[sb]), (obj, i, j, name)
                correct_b = gb.correct[sb]
                assert np.array_equal(ga.correct[sa], correct_b) if obj == 0 else not correct_b.any()
    assert ga.offsets[-1] > 0 and ga.correct.any()


def test_a_photographed_object_runs_in_trials(rendered_and_photographed):
    from avp_cli.planning.methods import Method
    from avp_cli.run.trials import run_trial_thresholds
    from avp_cli.sensors.image import grid as gridm
    from avp_cli.sensors.image.trials import ImageTrialSetup

    _, cfg_b, model, root = rendered_and_photographed
    grid = gridm.build_grid(cfg_b, model)
    grid.save(root / "grid.npz")
    setup = ImageTrialSetup.build(cfg_b, model, root / "grid.npz")
    outcomes = [run_trial_thresholds(setup, t, Method("gmm", "random"), [27.5])[0] for t in range(8)]
    assert {o.true_object for o in outcomes} == {0, 1}
    assert all(1 <= len(o.sequence) <= cfg_b.trials.max_views for o in outcomes)


def test_a_missing_test_photograph_is_named_before_anything_is_built(
    rendered_and_photographed, tmp_path, monkeypatch, capsys
):
    from avp_cli.sensors.image import grid as gridm

    _, cfg_b, model, root = rendered_and_photographed
    d = yaml.safe_load(cfg_b.source.read_text())
    shutil.copytree(root / "train", tmp_path / "train")
    shutil.copytree(root / "test", tmp_path / "test")
    first = sorted((root / "test").iterdir())[0]
    cfg = write_config(tmp_path, d)
    (tmp_path / "test" / first.name).unlink()  # the first cell's photograph, after the config loaded
    before = sorted(tmp_path.rglob("*"))
    want = (
        f"{cfg.source}: objects[1].test_images: {tmp_path / 'test' / first.name}: missing test photograph "
        "for azimuth 15°, distance 0.5 m"
    )
    with pytest.raises(UserError) as err:
        gridm.build_grid(cfg, model)
    assert str(err.value) == want
    from avp_cli.sensors.image.build import main

    monkeypatch.chdir(tmp_path)  # the build step refuses it when the config loads (nothing written under data/)
    assert main([str(cfg.source)]) == 2
    assert capsys.readouterr().err == f"error: {want}\n"
    assert sorted(tmp_path.rglob("*")) == before
