"""Config loading (issue 3 §1): the shipped configs, derived quantities, and every bad-config message."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from avp_cli.cli import app
from avp_cli.config import load_config
from avp_cli.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
OCTAGON = ROOT / "configs" / "octagon.yaml"
BASE = yaml.safe_load(OCTAGON.read_text())


def test_octagon_config_loads_with_the_papers_experiment():
    cfg = load_config(OCTAGON)
    assert cfg.dim_names == ["x", "y", "theta"]
    assert cfg.periodic.tolist() == [False, False, True]
    assert cfg.feature_names == ["red", "green", "point", "cross"]
    assert cfg.object_names == ["octagon"]
    assert cfg.trials.count == 1000
    assert cfg.objects[0].faces[2] == ["red", "cross"]


def test_two_objects_config_shares_features_in_another_arrangement():
    cfg = load_config(ROOT / "configs" / "two_objects.yaml")
    assert len(cfg.objects) == 2
    a, b = cfg.objects
    assert {f for fs in a.faces.values() for f in fs} == {f for fs in b.faces.values() for f in fs}
    assert a.prism.sides != b.prism.sides or a.faces != b.faces


def test_viewpoint_poses_are_on_the_ring_looking_at_the_centre():
    poses = load_config(OCTAGON).viewpoint_poses()
    assert poses.shape == (10, 3)
    np.testing.assert_allclose(poses[0], [2.5, 0.0, np.pi], atol=1e-12)
    np.testing.assert_allclose(poses[5], [-2.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        poses[1, :2], [2.5 * np.cos(0.2 * np.pi), 2.5 * np.sin(0.2 * np.pi)], atol=1e-12
    )
    # the heading points from the camera to the centre
    to_centre = -poses[:, :2] / np.linalg.norm(poses[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], 1), to_centre, atol=1e-12)


def test_wide_angular_prior_is_eight_components_and_nearly_uniform_in_angle():
    gm = load_config(OCTAGON).prior_mixture()
    assert gm.n_components == 8
    np.testing.assert_allclose(gm.weights.sum(), 1.0)
    np.testing.assert_allclose(np.sort(gm.means[:, 2]), 2 * np.pi * np.arange(8) / 8, atol=1e-12)
    # the angular marginal at x = y = 0 varies by less than 5 % around the circle (a 180° wrapped normal is
    # almost flat) and integrates with the xy Gaussian N(0, 1) to 1/(2π·1·1) / (2π)
    th = np.linspace(0, 2 * np.pi, 73)
    p = gm.pdf(np.stack([np.zeros_like(th), np.zeros_like(th), th], 1))
    assert p.max() / p.min() < 1.05
    np.testing.assert_allclose(p.mean(), 1 / (2 * np.pi) / (2 * np.pi), rtol=0.05)


def test_narrow_angular_prior_is_one_gaussian(tmp_path):
    data = copy.deepcopy(BASE)
    data["prior"]["std"]["theta"] = 20
    data["prior"]["mean"]["theta"] = 350
    gm = _load(tmp_path, data).prior_mixture()
    assert gm.n_components == 1
    np.testing.assert_allclose(gm.means[0], [0, 0, np.deg2rad(350)])
    np.testing.assert_allclose(np.sqrt(np.diag(gm.covariances[0])), [1, 1, np.deg2rad(20)])


def test_likelihood_hash_ignores_trials_but_not_geometry(tmp_path):
    h = load_config(OCTAGON).likelihood_hash()
    more_trials = copy.deepcopy(BASE)
    more_trials["trials"]["count"] = 5
    more_trials["planner"]["criterion"] = "huber_upper_bound"
    assert _load(tmp_path, more_trials).likelihood_hash() == h
    for mutate in (
        lambda d: d.update(seed=1),
        lambda d: d["camera"].update(max_range=4.0),
        lambda d: d["objects"][0]["faces"].update({1: ["red"]}),
    ):
        data = copy.deepcopy(BASE)
        mutate(data)
        assert _load(tmp_path, data).likelihood_hash() != h


def test_resolved_yaml_round_trips(tmp_path):
    cfg = load_config(OCTAGON)
    p = tmp_path / "resolved.yaml"
    p.write_text(cfg.resolved_yaml())
    assert load_config(p) == cfg


def _load(tmp_path, data):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    return load_config(p)


def _set(path, value):
    """A mutation setting data[path] = value (path: tuple of keys / indices)."""

    def mutate(data):
        node = data
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value

    return mutate


BAD = [
    (
        "unknown key",
        _set(("camera", "fov"), 60),
        "camera.fov: unknown key 'fov' (allowed: aperture_deg, max_range, max_incidence_deg)",
    ),
    (
        "wrong type",
        _set(("camera", "max_range"), "far"),
        "camera.max_range: Input should be a valid number, unable to parse string as a number (got 'far')",
    ),
    (
        "probability above 1",
        _set(("sensors", 0, "detection_probability"), 1.5),
        "sensors[0].detection_probability: Input should be less than or equal to 1 (got 1.5)",
    ),
    (
        "probability below 0",
        _set(("sensors", 1, "false_positive_probability"), -0.1),
        "sensors[1].false_positive_probability: Input should be greater than or equal to 0 (got -0.1)",
    ),
    (
        "aperture 180",
        _set(("camera", "aperture_deg"), 180),
        "camera.aperture_deg: Input should be less than 180 (got 180)",
    ),
    (
        "aperture 0",
        _set(("camera", "aperture_deg"), 0),
        "camera.aperture_deg: Input should be greater than 0 (got 0)",
    ),
    ("negative std", _set(("prior", "std", "x"), -1), "prior.std.x: Input should be greater than 0 (got -1)"),
    (
        "negative radius",
        _set(("objects", 0, "prism", "circumradius"), -0.3),
        "objects[0].prism.circumradius: Input should be greater than 0 (got -0.3)",
    ),
    (
        "negative ring radius",
        _set(("viewpoints", "ring", "radius"), -2.5),
        "viewpoints.ring.radius: Input should be greater than 0 (got -2.5)",
    ),
    (
        "negative range",
        _set(("camera", "max_range"), -4.5),
        "camera.max_range: Input should be greater than 0 (got -4.5)",
    ),
    (
        "face index out of range",
        _set(("objects", 0, "faces", 9), ["red"]),
        "objects[0].faces.9: face index 9 is out of range for a prism with 8 sides (allowed 0..7)",
    ),
    (
        "undetected feature",
        _set(("objects", 0, "faces", 1), ["green", "blue"]),
        "objects[0].faces.1[1]: feature 'blue' is not detected by any sensor (detected: red, green, "
        "point, cross)",
    ),
    (
        "empty object list",
        _set(("objects",), []),
        "objects: the object list is empty (at least one object class is required)",
    ),
    (
        "feature detected twice",
        _set(("sensors", 1, "detects"), ["point", "cross", "red"]),
        "sensors[1].detects[2]: feature 'red' is already detected by sensor 'color' (each feature "
        "needs exactly one "
        "sensor)",
    ),
    (
        "unknown criterion",
        _set(("planner", "criterion"), "entropy"),
        "planner.criterion: 'entropy' is not allowed; input should be 'merged_upper_bound', "
        "'huber_upper_bound', "
        "'huber_lower_bound', 'parzen', 'mutual_information', 'expected_entropy' or 'lookahead_expected_entropy'",
    ),
    (
        "unknown strategy",
        _set(("trials", "strategies"), ["random", "greedy"]),
        "trials.strategies[1]: 'greedy' is not allowed; input should be 'random' or 'planned'",
    ),
    (
        "stop threshold 0",
        _set(("trials", "stop", "angular_std_deg"), [17.5, 0]),
        "trials.stop.angular_std_deg[1]: Input should be greater than 0 (got 0)",
    ),
    (
        "duplicate object",
        lambda d: d["objects"].append(copy.deepcopy(d["objects"][0])),
        "objects[1].name: duplicate object name 'octagon' (object names must be unique)",
    ),
    ("missing key", lambda d: d.pop("camera"), "camera: required key is missing"),
    (
        "wrong dims",
        _set(("state", "dims", 2, "kind"), "linear"),
        "state.dims: the synthetic sensor model needs exactly the dims x (linear), y (linear), "
        "theta (angular) in "
        "this order; got x (linear), y (linear), theta (linear)",
    ),
    (
        "region bounds",
        _set(("likelihood", "region", "x"), [2, -2]),
        "likelihood.region.x: lower bound 2.0 must be below upper bound -2.0",
    ),
]


@pytest.mark.parametrize(("mutate", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_config_stops_with_its_message_and_writes_nothing(tmp_path, mutate, message):
    data = copy.deepcopy(BASE)
    mutate(data)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out.npz"
    result = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr == f"error: {cfg}: {message}\n"
    assert "Traceback" not in result.output
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [cfg]


def test_unknown_top_level_key_lists_the_allowed_keys(tmp_path):
    data = copy.deepcopy(BASE)
    data["colour"] = "red"
    with pytest.raises(UserError) as err:
        _load(tmp_path, data)
    assert str(err.value).startswith(
        f"{tmp_path / 'c.yaml'}: colour: unknown key 'colour' (allowed: config_version, "
        "name, seed, state, sensors, camera, viewpoints, objects, likelihood, prior,"
    )


def test_yaml_syntax_error_names_the_line(tmp_path):
    cfg = tmp_path / "broken.yaml"
    cfg.write_text("config_version: 1\nname: x\ncamera: {aperture_deg: 90\nseed: 1\n")
    out = tmp_path / "out.npz"
    result = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(out)])
    assert result.exit_code == 2
    assert result.stderr.startswith(f"error: {cfg}: invalid YAML at line 4, column 5:")
    assert not out.exists()


def test_missing_file_says_so(tmp_path):
    result = CliRunner().invoke(app, ["train-likelihoods", str(tmp_path / "nope.yaml")])
    assert result.exit_code == 2
    assert result.stderr == f"error: {tmp_path / 'nope.yaml'}: no such config file\n"


def test_several_errors_are_reported_on_separate_lines(tmp_path):
    data = copy.deepcopy(BASE)
    data["camera"]["aperture_deg"] = 200
    data["sensors"][0]["detection_probability"] = 2
    with pytest.raises(UserError) as err:
        _load(tmp_path, data)
    lines = str(err.value).splitlines()
    assert len(lines) == 2
    assert all(line.startswith(f"{tmp_path / 'c.yaml'}: ") for line in lines)
