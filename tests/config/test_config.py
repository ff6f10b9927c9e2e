"""Config loading: the shipped configs, derived quantities, and every bad-config message (exit 2, file and
key path, nothing written).

Long on purpose: most of it is one table of (bad config, exact message) pairs, a row per validated key,
which reads best in one place next to the schema it mirrors (`avp_cli/config/schema.py`)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import ROOT
from helpers.mutations import assert_training_refused
from helpers.mutations import set_at as _set
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config, validated
from avp_cli.errors import UserError
from avp_cli.planning.methods import criterion_names

OCTAGON = ROOT / "configs" / "octagon.yaml"
BASE = yaml.safe_load(OCTAGON.read_text())


IMAGE_CONFIGS = ("jam_tin.yaml",)  # the image experiment's schema (`avp_cli.sensors.image.settings`)
OTHER_KINDS = (*IMAGE_CONFIGS, "tabletop.yaml")  # tabletop: tests/sensors/tabletop/test_tabletop_config.py


@pytest.mark.parametrize(
    "path", sorted(p for p in (ROOT / "configs").glob("*.yaml") if p.name not in OTHER_KINDS), ids=lambda p: p.name
)
def test_every_shipped_config_loads(path):
    cfg = load_config(path)
    assert cfg.name == path.stem
    assert load_config(path).likelihood_hash() == cfg.likelihood_hash()


@pytest.mark.parametrize("name", IMAGE_CONFIGS)
def test_every_shipped_image_config_loads(name):
    from avp_cli.sensors.image.settings import load_image_config

    assert load_image_config(ROOT / "configs" / name).name == Path(name).stem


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
    np.testing.assert_allclose(poses[1, :2], [2.5 * np.cos(0.2 * np.pi), 2.5 * np.sin(0.2 * np.pi)], atol=1e-12)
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


def _bound(name: str, key: str, value, relation: str) -> tuple:
    """A row of `BAD`: the key path `key` (dots and [i]) set to a number outside its bound, and pydantic's
    message for it (\"Input should be `relation` (got value)\")."""
    path = tuple(int(k) if k.isdigit() else k for k in key.replace("[", ".").replace("]", "").split("."))
    return name, _set(path, value), f"{key}: Input should be {relation} (got {value!r})"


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
    _bound("probability above 1", "sensors[0].detection_probability", 1.5, "less than or equal to 1"),
    _bound("probability below 0", "sensors[1].false_positive_probability", -0.1, "greater than or equal to 0"),
    _bound("aperture 180", "camera.aperture_deg", 180, "less than 180"),
    _bound("aperture 0", "camera.aperture_deg", 0, "greater than 0"),
    _bound("negative std", "prior.std.x", -1, "greater than or equal to 0.001"),
    _bound("negative radius", "objects[0].prism.circumradius", -0.3, "greater than 0"),
    _bound("negative ring radius", "viewpoints.ring.radius", -2.5, "greater than 0"),
    _bound("negative range", "camera.max_range", -4.5, "greater than 0"),
    (
        "face index out of range",
        _set(("objects", 0, "faces", 9), ["red"]),
        "objects[0].faces.9: face index 9 is out of range for a prism with 8 sides (allowed 0..7)",
    ),
    (
        "undetected feature",
        _set(("objects", 0, "faces", 1), ["green", "blue"]),
        "objects[0].faces.1[1]: feature 'blue' is not detected by any sensor (detected: red, green, point, cross)",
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
        "'huber_lower_bound', 'mutual_information', 'expected_entropy', 'lookahead_expected_entropy', "
        "'stop_expected_entropy', 'sparse_expected_entropy' or 'parzen'",
    ),
    (
        "unknown strategy",
        _set(("trials", "strategies"), ["random", "greedy"]),
        "trials.strategies[1]: 'greedy' is not allowed; input should be 'random', 'planned' or 'oracle'",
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
    # ---- no NaN or inf anywhere, no booleans as numbers
    (
        "NaN prior mean",
        _set(("prior", "mean", "x"), float("nan")),
        "prior.mean.x: Input should be a finite number (got nan)",
    ),
    (
        "inf prior std",
        _set(("prior", "std", "x"), float("inf")),
        "prior.std.x: Input should be a finite number (got inf)",
    ),
    (
        "inf threshold",
        _set(("trials", "stop", "angular_std_deg"), [17.5, float("inf")]),
        "trials.stop.angular_std_deg[1]: Input should be a finite number (got inf)",
    ),
    (
        "NaN ring radius",
        _set(("viewpoints", "ring", "radius"), float("nan")),
        "viewpoints.ring.radius: Input should be a finite number (got nan)",
    ),
    (
        "inf ring centre",
        _set(("viewpoints", "ring", "center"), [float("-inf"), 0]),
        "viewpoints.ring.center[0]: Input should be a finite number (got -inf)",
    ),
    ("seed true", _set(("seed",), True), "seed: a number is required, not true/false (got True)"),
    (
        "count false",
        _set(("trials", "count"), False),
        "trials.count: a number is required, not true/false (got False)",
    ),
    (
        "probability true",
        _set(("sensors", 0, "detection_probability"), True),
        "sensors[0].detection_probability: a number is required, not true/false (got True)",
    ),
    (
        "version true",
        _set(("config_version",), True),
        "config_version: a number is required, not true/false (got True)",
    ),
    _bound("huge magnitude", "camera.max_range", 1e300, "less than or equal to 1000000"),
    # ---- sizes with an upper bound
    _bound("trials", "trials.count", 10**12, "less than or equal to 1000000"),
    _bound("samples", "likelihood.samples", 10**10, "less than or equal to 2000000"),
    (
        "particles",
        _set(("estimator",), {"kind": "particles", "count": 10**10}),
        "estimator.count: Input should be less than or equal to 100000 (got 10000000000)",
    ),
    _bound("components", "likelihood.max_components", 17, "less than or equal to 16"),
    _bound("filter components", "filter.max_components", 5000, "less than or equal to 1000"),
    (
        "thresholds",
        _set(("trials", "stop", "angular_std_deg"), [10.0] * 17),
        "trials.stop.angular_std_deg: List should have at most 16 items after validation, not 17",
    ),
    _bound("max views", "trials.max_views", 10**6, "less than or equal to 1000"),
    _bound("viewpoints", "viewpoints.ring.count", 1000, "less than or equal to 360"),
    _bound("mc samples", "planner.mc_samples", 10**7, "less than or equal to 100000"),
    (
        "likelihood table",
        lambda d: (
            d["viewpoints"]["ring"].update(count=360),
            d["likelihood"].update(max_components=16),
            d["sensors"][1].update(detects=["point", "cross", *(f"f{i}" for i in range(60))]),
            d["objects"].extend(dict(copy.deepcopy(d["objects"][0]), name=f"o{i}") for i in range(3)),
        ),
        "likelihood.max_components: the likelihood table would hold 4 objects × 360 viewpoints × 64 features × "
        "16 components = 1,474,560 mixture components, above the limit 1,000,000",
    ),
    # ---- geometry that cannot work
    _bound("one viewpoint", "viewpoints.ring.count", 1, "greater than or equal to 2"),
    (
        "object without features",
        _set(("objects", 0, "faces"), {0: [], 3: []}),
        "objects[0].faces: object 'octagon' carries no feature, so no detection could tell anything about it; "
        "put at least one of red, green, point, cross on a face",
    ),
    (
        "prism larger than the ring",
        _set(("objects", 0, "prism", "circumradius"), 2.0),
        "objects[0].prism.circumradius: object 'octagon' placed in trials.true_pose_region reaches 2.707 m from "
        "the ring centre (farthest corner 0.7071 m + circumradius 2 m), not inside the viewpoint ring "
        "(viewpoints.ring.radius 2.5 m)",
    ),
    (
        "ring out of range",
        _set(("viewpoints", "ring", "radius"), 10.0),
        # nearest: corner (0.5, 0.5) and the viewpoint at 36°, (8.090, 5.878): √(7.590² + 5.378²) = 9.302 m
        "camera: no viewpoint sees trials.true_pose_region: none of its points is within max_range 4.5 m (the "
        "nearest is 9.302 m from a viewpoint) and inside the 90° aperture of a viewpoint",
    ),
    (
        "ring centre elsewhere",
        _set(("viewpoints", "ring", "center"), [0.0, 2.5]),  # corner (±0.5, −0.5) is √(0.25 + 9) m away
        "objects[0].prism.circumradius: object 'octagon' placed in trials.true_pose_region reaches 3.341 m from "
        "the ring centre (farthest corner 3.041 m + circumradius 0.3 m), not inside the viewpoint ring "
        "(viewpoints.ring.radius 2.5 m)",
    ),
    (
        "trial region outside the training region",
        _set(("trials", "true_pose_region", "y"), [-0.5, 4.0]),
        "trials.true_pose_region.y: [-0.5, 4] reaches outside likelihood.region.y [-3.5, 3.5], where no "
        "likelihood is trained",
    ),
    (
        "unknown search",
        _set(("planner", "search"), "beam"),
        "planner.search: 'beam' is not allowed; input should be 'exhaustive' or 'coarse_to_fine'",
    ),
    (
        "more search cells than candidates",
        _set(("planner", "search_cells"), 11),
        "planner.search_cells: 11 cells for 10 candidate viewpoints (allowed: 1 to 10)",
    ),
    # ---- empty names
    (
        "empty object name",
        _set(("objects", 0, "name"), ""),
        "objects[0].name: a name is 1 to 64 letters, digits, '_', '.' or '-' (got '')",
    ),
    (
        "blank sensor name",
        _set(("sensors", 1, "name"), "  "),
        "sensors[1].name: a name is 1 to 64 letters, digits, '_', '.' or '-' (got '  ')",
    ),
    (
        "empty feature",
        _set(("sensors", 0, "detects"), ["red", ""]),
        "sensors[0].detects[1]: a name is 1 to 64 letters, digits, '_', '.' or '-' (got '')",
    ),
    (
        "empty feature on a face",
        _set(("objects", 0, "faces", 1), [""]),
        "objects[0].faces.1[0]: a name is 1 to 64 letters, digits, '_', '.' or '-' (got '')",
    ),
    (
        "empty dim",
        _set(("state", "dims", 0, "name"), ""),
        "state.dims[0].name: a name is 1 to 64 letters, digits, '_', '.' or '-' (got '')",
    ),
    ("empty config name", _set(("name",), ""), "name: a name is 1 to 64 letters, digits, '_', '.' or '-' (got '')"),
    (
        "name with a slash",
        _set(("objects", 0, "name"), "../oct"),
        "objects[0].name: a name is 1 to 64 letters, digits, '_', '.' or '-' (got '../oct')",
    ),
    (
        "unquoted no as a name",
        _set(("sensors", 0, "name"), False),
        "sensors[0].name: Input should be a valid string; YAML reads unquoted yes/no/on/off/true/false as "
        "booleans: quote the name (got False)",
    ),
]


@pytest.mark.parametrize(("mutate", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_config_stops_with_its_message_and_writes_nothing(tmp_path, mutate, message):
    assert_training_refused(tmp_path, BASE, mutate, message.replace("{", "{{").replace("}", "}}"))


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


# ---- every number of the model: finite, never a boolean ----------------------------------------------------
def _numeric_leaves(node, path=()):
    """(key path, value) of every int/float in a parsed config, with the message's dotted spelling."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _numeric_leaves(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numeric_leaves(v, (*path, i))
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield path, node


RESOLVED = yaml.safe_load(load_config(OCTAGON).resolved_yaml())  # every key, defaults filled in
LEAVES = [p for p, _ in _numeric_leaves(RESOLVED)]


def _dotted(path):
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) and out and not out.endswith("faces") else f".{part}"
    return out.lstrip(".")


def test_the_walk_covers_every_section():
    assert len(LEAVES) > 40
    sections = {"config_version", "seed", "sensors", "camera", "viewpoints", "objects", "likelihood", "prior"}
    assert {p[0] for p in LEAVES} >= sections | {"filter", "planner", "trials", "estimator"}


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")], ids=["nan", "inf", "-inf"])
def test_no_number_of_the_model_accepts_nan_or_inf(bad):
    for path in LEAVES:
        data = copy.deepcopy(RESOLVED)
        _set(path, bad)(data)
        with pytest.raises(UserError) as err:
            validated(data, "c.yaml")  # what the YAML reader returns for `.nan` / `.inf`
        first = str(err.value).splitlines()[0]
        assert first.startswith(f"c.yaml: {_dotted(path)}: "), first
        assert repr(bad) in first, first


def test_no_number_of_the_model_accepts_a_boolean():
    for path in LEAVES:
        data = copy.deepcopy(RESOLVED)
        _set(path, True)(data)
        with pytest.raises(UserError) as err:
            validated(data, "c.yaml")
        assert str(err.value) == f"c.yaml: {_dotted(path)}: a number is required, not true/false (got True)"


def test_a_boolean_face_index_is_refused(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(OCTAGON.read_text().replace("      1: [green]\n", "      true: [green]\n"))  # would be face 1
    with pytest.raises(UserError) as err:
        load_config(cfg)
    assert str(err.value) == f"{cfg}: objects[0].faces.1 (key): a number is required, not true/false (got True)"


# ---- the YAML file itself: bytes, keys, aliases, special files -----------------------------------------------
def _invoke_train(tmp_path, cfg):
    """`avp train-likelihoods cfg --out tmp/out.npz` → (result, files of tmp_path before, after)."""
    before = sorted(tmp_path.rglob("*"))
    result = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(tmp_path / "out.npz")])
    assert "Traceback" not in result.output
    return result, before, sorted(tmp_path.rglob("*"))


OCTAGON_TEXT = OCTAGON.read_text()
CAMERA_LINE = OCTAGON_TEXT.splitlines().index("camera: {aperture_deg: 90, max_range: 4.5, max_incidence_deg: 60}") + 1
FACE1_LINE = OCTAGON_TEXT.splitlines().index("      1: [green]") + 1
TEXT_CASES = [
    (
        "duplicate key",
        OCTAGON_TEXT.replace("seed: 2008 ", "seed: 2008\nseed: 7 "),
        "invalid YAML at line 6, column 1: duplicate key 'seed' (first at line 5)",
    ),
    (
        "duplicate nested key",
        OCTAGON_TEXT.replace("max_range: 4.5,", "max_range: 4.5, max_range: 9,"),
        f"invalid YAML at line {CAMERA_LINE}, column 44: duplicate key 'max_range' (first at line {CAMERA_LINE})",
    ),
    (
        "duplicate face index",
        OCTAGON_TEXT.replace("      1: [green]\n", "      1: [green]\n      1: [red]\n"),
        f"invalid YAML at line {FACE1_LINE + 1}, column 7: duplicate key 1 (first at line {FACE1_LINE})",
    ),
    (
        "recursive alias",
        "a: &a [1, *a]\n",
        "invalid YAML at line 1, column 4: an alias refers to a node that contains it (a recursive structure)",
    ),
    (
        "nested too deeply",
        "a: " + "[" * 150 + "]" * 150 + "\n",
        "invalid YAML at line 1, column 103: lists or mappings nested more than 100 levels deep",
    ),
    (
        "control character",
        "name: a\x00b\n",
        "invalid YAML at character 7: unacceptable character #x0000: special characters are not allowed",
    ),
    (
        "huge integer",
        "seed: " + "9" * 5000 + "\n",
        "invalid YAML: Exceeds the limit (4300 digits) for integer string conversion: value has 5000 digits; use "
        "sys.set_int_max_str_digits() to increase the limit",
    ),
    ("a list", "- 1\n- 2\n", "<top level>: the config must be a mapping of keys (see configs/octagon.yaml)"),
    ("two documents", "a: 1\n---\nb: 2\n", "invalid YAML at line 2, column 1: but found another document"),
]


@pytest.mark.parametrize(("text", "message"), [c[1:] for c in TEXT_CASES], ids=[c[0] for c in TEXT_CASES])
def test_unreadable_yaml_is_refused_with_file_and_line(tmp_path, text, message):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text)
    result, before, after = _invoke_train(tmp_path, cfg)
    assert result.exit_code == 2, result.output
    assert result.stderr == f"error: {cfg}: {message}\n"
    assert after == before


def test_undecodable_bytes_are_refused_with_the_line(tmp_path):
    cfg = tmp_path / "latin1.yaml"
    cfg.write_bytes(OCTAGON_TEXT.replace("octagon", "octagön", 2).encode("latin-1"))
    result, before, after = _invoke_train(tmp_path, cfg)
    assert result.exit_code == 2
    offset = OCTAGON_TEXT.replace("octagon", "octagön", 2).index("ö")
    assert result.stderr == (
        f"error: {cfg}: line 1: not UTF-8 text (byte 0xf6 at offset {offset}); save the config file as UTF-8\n"
    )
    assert after == before


def test_a_directory_as_the_config_is_named_a_directory(tmp_path):
    folder = tmp_path / "configs"
    folder.mkdir()
    result, before, after = _invoke_train(tmp_path, folder)
    assert result.exit_code == 2
    assert result.stderr == f"error: {folder}: is a directory, not a config file\n"
    assert after == before


def test_an_unreadable_config_says_permission_denied(tmp_path, monkeypatch):
    # the tests run as root, for whom chmod 000 still reads: make the read itself raise as it would
    cfg = tmp_path / "locked.yaml"
    cfg.write_text(OCTAGON_TEXT)
    real_open = Path.open

    def guarded(self, *args, **kwargs):
        if self == cfg:
            raise PermissionError(13, "Permission denied", str(self))
        return real_open(self, *args, **kwargs)

    monkeypatch.setattr(Path, "open", guarded)
    result, before, after = _invoke_train(tmp_path, cfg)
    assert result.exit_code == 2
    assert result.stderr == f"error: {cfg}: cannot read the config file (permission denied)\n"
    assert after == before


def test_a_config_larger_than_the_limit_is_refused_unread(tmp_path):
    cfg = tmp_path / "big.yaml"
    cfg.write_text(OCTAGON_TEXT + "#" * 1_000_000 + "\n")
    result, _, _ = _invoke_train(tmp_path, cfg)
    assert result.exit_code == 2
    assert result.stderr == f"error: {cfg}: larger than 1,000,000 bytes; a config file is a few kilobytes of YAML\n"


def _alias_bomb(levels: int, width: int = 10) -> str:
    """A YAML fragment whose anchor ``&b{levels}`` expands to width**levels strings."""
    rows = [f"  b0: &b0 [{', '.join(['lol'] * width)}]"]
    rows += [f"  b{i}: &b{i} [{', '.join([f'*b{i - 1}'] * width)}]" for i in range(1, levels + 1)]
    return "\n".join(rows)


def test_an_alias_bomb_is_refused_at_once_with_a_short_message(tmp_path):
    # 10^9 values once expanded, as the value of a key with a fixed set of allowed values
    planner = f"planner:\n  revisit_penalty: 1.0\n  bomb:\n{_alias_bomb(8)}\n  criterion: *b8"
    text = OCTAGON_TEXT.replace("planner: {criterion: merged_upper_bound, revisit_penalty: 1.0}", planner)
    cfg = tmp_path / "bomb.yaml"
    cfg.write_text(text)
    result, before, after = _invoke_train(tmp_path, cfg)
    assert result.exit_code == 2
    line = OCTAGON_TEXT.splitlines().index("config_version: 1") + 1
    assert result.stderr == (
        f"error: {cfg}: invalid YAML at line {line}, column 1: more than 100,000 values once the aliases (*name) "
        "are expanded\n"
    )
    assert after == before


def test_aliases_under_the_limit_reach_pydantic_but_the_message_stays_short(tmp_path):
    # 10^4 values: accepted by the reader, refused as a criterion with a bounded representation
    text = OCTAGON_TEXT.replace("planner: {criterion: merged_upper_bound, revisit_penalty: 1.0}\n", "")
    cfg = tmp_path / "small_bomb.yaml"
    cfg.write_text(f"{text}bomb:\n{_alias_bomb(3)}\nplanner: {{criterion: *b3}}\n")
    with pytest.raises(UserError) as err:
        load_config(cfg)
    lines = str(err.value).splitlines()
    criterion = next(line for line in lines if ": planner.criterion: " in line)
    assert criterion.startswith(f"{cfg}: planner.criterion: [[[[...], [...], [...], [...], [...], [...], ...], ")
    names = [repr(c) for c in criterion_names()]
    allowed = f"is not allowed; input should be {', '.join(names[:-1])} or {names[-1]}"
    assert criterion.endswith(allowed)
    assert len(criterion) < len(str(cfg)) + len(allowed) + 250  # the key and 10^4 values shown in under 250 characters


def test_a_long_value_is_shown_elided(tmp_path):
    data = copy.deepcopy(BASE)
    data["planner"]["criterion"] = "x" * 100_000
    with pytest.raises(UserError) as err:
        _load(tmp_path, data)
    message = str(err.value)
    assert message.startswith(f"{tmp_path / 'c.yaml'}: planner.criterion: 'xxxxxxxxxxxx")
    names = [repr(c) for c in criterion_names()]
    allowed = f"is not allowed; input should be {', '.join(names[:-1])} or {names[-1]}"
    assert message.endswith(allowed)
    assert "..." in message and len(message) < len(str(tmp_path / "c.yaml")) + len(allowed) + 120  # 10^5 x's elided


def test_anchors_and_merge_keys_within_the_limit_still_work(tmp_path):
    text = OCTAGON_TEXT.replace(
        "  - {name: shape, detects: [point, cross], detection_probability: 0.85, false_positive_probability: 0.05}",
        "  - {<<: *colour, name: shape, detects: [point, cross], detection_probability: 0.85}",
    ).replace("  - {name: color,", "  - &colour {name: color,")
    cfg = tmp_path / "anchors.yaml"
    cfg.write_text(text)
    assert load_config(cfg) == load_config(OCTAGON)


def test_many_problems_are_capped_with_a_count(tmp_path):
    data = copy.deepcopy(BASE)
    data["trials"]["stop"]["angular_std_deg"] = [-1.0] * 16
    data["seed"], data["camera"]["aperture_deg"] = -1, 900
    data["trials"].update(count=-1, max_views=-1)
    data["viewpoints"]["ring"]["radius"] = -1  # 21 problems
    with pytest.raises(UserError) as err:
        _load(tmp_path, data)
    lines = str(err.value).splitlines()
    assert len(lines) == 21
    assert lines[-1] == f"{tmp_path / 'c.yaml'}: ... and 1 more problems"


def test_a_camera_aimed_away_from_the_trial_region_is_refused(tmp_path):
    # two viewpoints at (±2.5, 0) looking at the centre with a 1° cone; the trial region around (0, 1.95) is
    # 38–40° off both axes; its nearest point (±0.1, 1.9) is √(2.4² + 1.9²) = 3.061 m away
    data = copy.deepcopy(BASE)
    data["viewpoints"]["ring"]["count"] = 2
    data["camera"]["aperture_deg"] = 1.0
    data["trials"]["true_pose_region"] = {"x": [-0.1, 0.1], "y": [1.9, 2.0]}
    with pytest.raises(UserError) as err:
        _load(tmp_path, data)
    assert str(err.value) == (
        f"{tmp_path / 'c.yaml'}: camera: no viewpoint sees trials.true_pose_region: none of its points is within "
        "max_range 4.5 m (the nearest is 3.061 m from a viewpoint) and inside the 1° aperture of a viewpoint"
    )
    data["camera"]["aperture_deg"] = 80.0  # at most atan(2.0 / 2.4) = 39.8° off axis: inside an 80° cone
    assert _load(tmp_path, data).camera.aperture_deg == 80.0


def test_the_command_line_overrides_are_validated_like_the_file(tmp_path):
    from avp_cli.run.runner import effective_config

    cfg = load_config(OCTAGON)
    with pytest.raises(UserError) as err:
        effective_config(cfg, 10**7, ["random"], [17.5], ["gmm"], ["merged_upper_bound"])
    assert str(err.value) == (
        "the config with the command-line options: trials.count: Input should be less than or equal to 1000000 "
        "(got 10000000)"
    )
