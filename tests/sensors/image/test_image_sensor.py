"""The running sensor: type-level ratio test, grid lookup and the warp to the exact pose, the grid itself."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from helpers.image import tiny_dict, write_config

from avp_cli.core.frames import camera_to_world
from avp_cli.sensors.image import grid as gridm
from avp_cli.sensors.image.detect import TypeMatcher
from avp_cli.sensors.image.render import relative_pose
from avp_cli.sensors.image.sensor import ImageSensor


def test_the_ratio_test_compares_the_nearest_type_with_the_nearest_other_type():
    rng = np.random.default_rng(0)
    centres = rng.uniform(0, 100, (3, 128))
    db = np.vstack([centres[0], centres[0] + 2.0, centres[1], centres[2]])  # type 0 twice (two views)
    matcher = TypeMatcher(db, np.array([0, 0, 1, 2]), ratio=0.8, seed=0)
    queries = np.vstack([centres[0] + 1.0, (centres[0] + centres[1]) / 2, centres[2] + 0.5])
    q, idx = matcher.match(queries)
    # query 0: its two nearest are both type 0 — unambiguous as a type; query 1: halfway between two types
    assert q.tolist() == [0, 2] and matcher.types[idx].tolist() == [0, 2]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_config(tmp_path_factory.mktemp("tiny_sensor"), tiny_dict(views=12))


def hand_grid(cfg):
    """One detection per cell, 10 px right of the image centre, size 8 px, type = cell index."""
    az, dist, objs = gridm.grid_axes(cfg)
    n = len(objs) * cfg.detection.variants * len(az) * len(dist)
    cu, cv = (cfg.camera.test.width - 1) / 2, (cfg.camera.test.height - 1) / 2
    return gridm.DetectionGrid(
        az,
        dist,
        objs,
        np.arange(n + 1),
        np.arange(n, dtype=np.int32),
        np.full(n, cu + 10.0, np.float32),
        np.full(n, cv, np.float32),
        np.full(n, 8.0, np.float32),
        np.ones(n, bool),
    )


def test_a_lookup_takes_the_nearest_cell_and_moves_its_detections_to_the_exact_pose(tiny):
    grid = hand_grid(tiny)
    sensor = ImageSensor(tiny, None, grid)
    camera_pose = np.array([0.6, 0.0, np.pi])
    azimuth = np.deg2rad(15 + 30 * 3 + 4)  # 4° from grid azimuth 3
    rel = relative_pose(azimuth, 0.55, 0.1)
    obs = sensor.observe(1, camera_to_world(rel, camera_pose), camera_pose, 0)
    j = 1  # 0.55 m is nearer to 0.6 than to 0.5 in log distance
    assert obs.type.tolist() == [grid.cell_index(1, 0, 3, j)]
    cam = sensor.camera
    b_grid = cam.bearing(cam.centre[0] + 10.0, cam.centre[1])
    want_b = 0.1 + np.arctan(0.6 * np.tan(b_grid) / 0.55)
    # the reported pixel lies on the ray of that bearing (found here by bisection, not the closed form)
    lo, hi = 0.0, cam.width - 1.0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if cam.bearing(mid, obs.v[0]) < want_b else (mid, hi)
    assert np.isclose(obs.u[0], lo, atol=1e-6) and np.isclose(obs.v[0], cam.centre[1])
    assert np.isclose(obs.size[0], 8.0 * 0.6 / 0.55)


def test_objects_out_of_view_give_no_detections(tiny):
    sensor = ImageSensor(tiny, None, hand_grid(tiny))
    camera_pose = np.array([0.0, 0.0, 0.0])
    behind = camera_to_world(relative_pose(0.0, 0.5, np.pi), camera_pose)
    far_left = camera_to_world(relative_pose(0.0, 0.5, np.deg2rad(60.0)), camera_pose)
    assert len(sensor.observe(0, behind, camera_pose, 0)) == 0
    assert len(sensor.observe(0, far_left, camera_pose, 0)) == 0


@pytest.mark.slow
def test_the_model_and_grid_are_real_detections_and_do_not_depend_on_the_workers(tiny, tmp_path):
    """Trained and built in this process, then on 2 spawned workers of the local engine's pool (as `avp
    build` and `avp train-likelihoods` do): the same arrays, and what was saved is the same but for timings."""
    from avp_cli.run.engines import map_tasks
    from avp_cli.sensors.image.train import ImageModel, train_image_model

    model = train_image_model(tiny)
    one = gridm.build_grid(tiny, model)
    d = tiny_dict(views=12)
    d["workers"] = 2
    cfg2 = write_config(tmp_path, d)
    model2 = train_image_model(cfg2, map_tasks=map_tasks)
    two = gridm.build_grid(cfg2, model, map_tasks=map_tasks)
    for name in gridm.ARRAYS:
        assert np.array_equal(getattr(one, name), getattr(two, name)), name
    assert (one.metadata["workers"], two.metadata["workers"]) == (1, 2)
    model.save(tmp_path / "one.npz")
    model2.save(tmp_path / "two.npz")
    saved = [np.load(tmp_path / f"{n}.npz") for n in ("one", "two")]
    assert sorted(saved[0].files) == sorted(saved[1].files) and len(saved[0].files) > 5
    for name in saved[0].files:
        if name != "metadata":  # its timings differ
            assert np.array_equal(saved[0][name], saved[1][name]), name
    assert ImageModel.load(tmp_path / "two.npz").database.n_types == model.database.n_types
    assert one.offsets[-1] > 0 and one.correct.any() and (~one.correct).any()
    sensor = ImageSensor(tiny, model, one)
    pose = sensor.viewpoints[0]
    obs = sensor.observe(0, np.array([0.0, 0.0, 1.0]), pose, 0)
    liks = sensor.likelihoods(obs, pose)
    assert len(liks) == len(obs) and all(len(row) == 2 for row in liks)


def test_a_trial_draws_its_condition_once_and_thins_each_view_from_its_stream(tiny):
    from avp_cli.run.trials import Truth
    from avp_cli.sensors.image.trials import ImageTrialSetup

    grid = hand_grid(tiny)
    sensor = ImageSensor(tiny, None, grid)
    setup = ImageTrialSetup(tiny, sensor)
    truth = Truth(0, np.array([0.01, -0.02, 1.0]), 0)
    rng = np.random.default_rng([7, 3])
    observe = setup.observer(truth, rng)
    first = [observe(v) for v in range(3)]
    again = ImageTrialSetup(tiny, sensor).observer(truth, np.random.default_rng([7, 3]))
    assert all(np.array_equal(a.type, again(v).type) for v, a in enumerate(first))  # a pure function of the stream
    o = sensor.observe(0, truth.pose, sensor.viewpoints[0], 0)
    many = type(o)(*(np.tile(x, 5000) for x in (o.type, o.u, o.v, o.size, o.correct)))
    kept = len(sensor.thinned(many, np.random.default_rng(0), 0.2)) / len(many)
    assert abs(kept - 0.2) < 4 * np.sqrt(0.2 * 0.8 / len(many))
    assert sensor.thinned(o, np.random.default_rng(0), 1.0) is o


@pytest.mark.slow
def test_run_trials_runs_the_image_experiment_resumes_and_reports(tmp_path):
    """Through the CLI on configs/jam_tin.yaml, when its trained model and grid are cached (make experiment-b)."""
    from pathlib import Path

    from typer.testing import CliRunner

    from avp_cli.cli.main import app
    from avp_cli.sensors.image.grid import grid_path
    from avp_cli.sensors.image.settings import load_image_config
    from avp_cli.sensors.image.train import default_path

    cfg = load_image_config(Path("configs/jam_tin.yaml"))
    if not (default_path(cfg).is_file() and grid_path(cfg).is_file()):
        pytest.skip("the jam tin's model and grid are not built (make experiment-b)")
    out = tmp_path / "b.csv"
    args = [
        "run-trials",
        "configs/jam_tin.yaml",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
        "--threshold",
        "17.5",
    ]
    res = CliRunner().invoke(app, [*args, "--trials", "2"])
    assert res.exit_code == 0, res.output
    first = out.read_text().splitlines()
    assert len(first) == 1 + 2 * 2  # header + 2 trials × (random, planned)
    import json

    assert json.loads(Path(f"{out}.provenance.json").read_text())["backend"] == "numba"  # the default
    res = CliRunner().invoke(app, [*args, "--trials", "3", "--resume"])
    assert res.exit_code == 0, res.output
    lines = out.read_text().splitlines()
    assert len(lines) == 1 + 3 * 2 and set(first) <= set(lines)
    res = CliRunner().invoke(app, ["report", str(out)])
    assert res.exit_code == 0 and "sparse_expected_entropy" in res.output


def test_a_jobs_config_data_gives_back_the_image_config_with_its_file(tiny):
    from avp_cli.sensors import kinds as experiment_kinds

    data = experiment_kinds.job_config(tiny)
    back = experiment_kinds.from_job(data)
    assert type(back) is type(tiny) and back.source == tiny.source
    assert back.likelihood_hash() == tiny.likelihood_hash() and back.grid_hash() == tiny.grid_hash()
    assert experiment_kinds.kind_of(tiny) is experiment_kinds.KINDS["image"]
    synthetic = experiment_kinds.load("configs/octagon.yaml")
    assert experiment_kinds.kind_of(synthetic) is experiment_kinds.KINDS["synthetic"]


def test_the_build_step_reports_a_bad_config_and_exits_2(tmp_path, capsys):
    from avp_cli.sensors.image.build import main

    path = tmp_path / "bad.yaml"
    write_config(tmp_path, tiny_dict(), "bad.yaml")
    path.write_text(path.read_text().replace("views: 12", "views: 2"))
    before = sorted(tmp_path.iterdir())
    assert main([str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: training.views:") and "greater than or equal to 4" in err
    assert sorted(tmp_path.iterdir()) == before


def test_the_grid_hash_follows_the_database_and_test_settings_not_the_calibration(tmp_path):
    """Retuning the likelihood calibration reuses the grid; the database, test or grid settings rebuild it."""
    from helpers.image import tiny_dict

    base = tiny_dict()
    ref = write_config(tmp_path, base)
    changed = {}
    for name, edit in {
        "calibration": lambda d: d["likelihood"].update(calibration_views=5, shrinkage=3.0),
        "features": lambda d: d["features"].update(type_distance=170),
        "test": lambda d: d["test"].update(noise_std=[2, 6]),
        "detection": lambda d: d["detection"].update(variants=2),
    }.items():
        d = tiny_dict()
        edit(d)
        cfg = write_config(tmp_path, d, f"{name}.yaml")
        assert cfg.likelihood_hash() != ref.likelihood_hash() or name == "detection"
        changed[name] = cfg.grid_hash() != ref.grid_hash()
    assert changed == {"calibration": False, "features": True, "test": True, "detection": True}


def test_train_likelihoods_trains_an_image_config_and_keeps_it_when_up_to_date(tmp_path):
    """`avp train-likelihoods` on an image config: the model file of that config, its counts printed, Figures 6
    and 7; with --if-needed an up-to-date file is kept byte for byte."""
    from typer.testing import CliRunner

    from avp_cli.cli.main import app
    from avp_cli.sensors.image.train import ImageModel, summary

    cfg = write_config(tmp_path, tiny_dict(views=8))
    out, figs = tmp_path / "model.npz", tmp_path / "figs"
    args = ["train-likelihoods", str(cfg.source), "--out", str(out)]
    res = CliRunner().invoke(app, [*args, "--plot", str(figs)])
    assert res.exit_code == 0, res.output
    model = ImageModel.load(out)
    assert model.metadata["config_hash"] == cfg.likelihood_hash()
    assert summary(model) in res.output and "physical features" in res.output
    assert sorted(p.name for p in figs.iterdir()) == ["figure6.png", "figure7.png"]
    before = out.read_bytes()
    res = CliRunner().invoke(app, [*args, "--if-needed"])
    assert res.exit_code == 0 and "is up to date" in res.output and out.read_bytes() == before
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2 and f"{out} already exists" in res.output and out.read_bytes() == before


@pytest.fixture(scope="module")
def tiny_built(tmp_path_factory):
    """The tiny config trained and its grid built, in a working directory of its own (data/ under it)."""
    import os

    from avp_cli.sensors.image.build import build

    root = tmp_path_factory.mktemp("tiny_built")
    d = tiny_dict(views=8)
    d["trials"]["count"] = 3
    cwd = os.getcwd()
    os.chdir(root)
    try:
        cfg = write_config(root, d)
        build(cfg.source)
    finally:
        os.chdir(cwd)
    return root, cfg


def _avp_in_process(command: str, config, *args: str) -> None:
    """`avp COMMAND CONFIG --workers 1 --no-progress ARGS` (in the current directory), asserted to succeed."""
    from typer.testing import CliRunner

    from avp_cli.cli.main import app

    res = CliRunner().invoke(app, [command, str(config), "--workers", "1", "--no-progress", *args])
    assert res.exit_code == 0, res.output


def test_a_sweep_of_an_image_config_gives_each_points_run_trials_rows(tiny_built, monkeypatch):
    import pandas as pd

    root, cfg = tiny_built
    monkeypatch.chdir(root)
    _avp_in_process("sweep", cfg.source, "--set", "planning.stop_weight=0,3", "--out", "sweep.csv")
    swept = pd.read_csv(root / "sweep.csv")
    timing = ["step_ms_median", "step_ms_max"]
    for weight in (0, 3):
        d = yaml.safe_load(cfg.source.read_text())
        d["planning"]["stop_weight"] = weight
        own = write_config(root, d, f"w{weight}.yaml").source
        lik = f"data/likelihoods/{cfg.name}.npz"
        _avp_in_process("run-trials", own, "--out", f"w{weight}.csv", "--likelihoods", lik)
        alone = pd.read_csv(root / f"w{weight}.csv").drop(columns=[*timing, "config_hash"])
        point = swept[swept["planning.stop_weight"] == weight].drop(
            columns=[*timing, "config_hash", "planning.stop_weight"]
        )
        pd.testing.assert_frame_equal(point.reset_index(drop=True), alone.reset_index(drop=True))
    assert len(swept) == 2 * 3 * 2 * 2  # points × trials × strategies × thresholds


def test_an_image_sweep_refuses_a_key_that_changes_the_trained_model(tiny_built, monkeypatch):
    from typer.testing import CliRunner

    from avp_cli.cli.main import app

    root, cfg = tiny_built
    monkeypatch.chdir(root)
    before = sorted(root.rglob("*"))
    res = CliRunner().invoke(app, ["sweep", str(cfg.source), "--set", "training.noise_std=2,3", "--out", "s.csv"])
    assert res.exit_code == 2
    assert (
        f"--set: sweep run 1 changes what the trained model or the detection grid of {cfg.source} depend on"
        in " ".join(res.output.split())
    )
    assert sorted(root.rglob("*")) == before


def test_bench_times_an_image_configs_planned_step_on_both_backends(tiny_built, monkeypatch):
    import json

    from typer.testing import CliRunner

    from avp_cli.cli.main import app
    from avp_cli.sensors.image.train import ImageModel

    root, cfg = tiny_built
    monkeypatch.chdir(root)
    res = CliRunner().invoke(app, ["bench", str(cfg.source), "--steps", "6", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    n_types = ImageModel.load(root / "data" / "likelihoods" / f"{cfg.name}.npz").likelihoods.log_weights.shape[1]
    assert (out["steps"], out["types"], out["candidates"]) == (6, n_types, cfg.n_viewpoints)
    for backend in ("numba", "numpy"):
        r = out[backend]
        assert 0 < r["update_ms"] <= r["step_ms"] <= r["step_ms_p90"] and r["scores_ms"] > 0
    res = CliRunner().invoke(app, ["bench", str(cfg.source), "--compare"])
    assert res.exit_code == 2 and "--compare runs the synthetic sensor's peers" in res.output


def test_run_trials_writes_an_image_configs_steps_and_the_report_draws_them(tiny_built, monkeypatch):
    import re

    import pandas as pd
    from typer.testing import CliRunner

    from avp_cli.cli.main import app

    root, cfg = tiny_built
    monkeypatch.chdir(root)
    choice = ["--strategy", "planned", "--threshold", "27.5"]
    _avp_in_process("run-trials", cfg.source, *choice, "--out", "r.csv", "--steps", "s.csv")
    results, steps = pd.read_csv(root / "r.csv"), pd.read_csv(root / "s.csv", keep_default_na=False)
    match = re.compile(r"type \d+@\(-?\d+, -?\d+\)/\d+\.\dpx")
    for _, r in results.iterrows():
        own = steps[steps.trial == r.trial].sort_values("step")
        assert len(own) == r.views and own.step.tolist() == list(range(1, r.views + 1))
        last = own.iloc[-1]
        assert (last.mean_x, last.mean_y) == pytest.approx((r.est_x, r.est_y), abs=1e-9)  # estimator.point: mean
        assert all(match.fullmatch(d) for text in own.detected for d in text.split(";") if d)
    assert steps.detected.str.len().gt(0).any()
    res = CliRunner().invoke(app, ["report", "r.csv", "--steps", "s.csv", "--out", "rep"])
    assert res.exit_code == 0, res.output
    assert (root / "rep" / "figure4.png").is_file() and (root / "rep" / "figure5.png").is_file()


@pytest.mark.parametrize(("above_midpoint_deg", "cell"), [(0.01, 4), (-0.01, 3)])
def test_a_lookup_takes_the_nearer_grid_azimuth_just_past_the_midpoint(tiny, above_midpoint_deg, cell):
    """Grid azimuths 15° + 30° i: 120° is the midpoint of cells 3 (105°) and 4 (135°); just above it the nearer
    cell is the upper one, just below it the lower one."""
    grid = hand_grid(tiny)
    sensor = ImageSensor(tiny, None, grid)
    camera_pose = np.array([0.6, 0.0, np.pi])
    rel = relative_pose(np.deg2rad(120.0 + above_midpoint_deg), 0.5)
    obs = sensor.observe(0, camera_to_world(rel, camera_pose), camera_pose, 0)
    assert obs.type.tolist() == [grid.cell_index(0, 0, cell, 0)]
