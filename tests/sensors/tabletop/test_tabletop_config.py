"""The table-top config: the shipped one loads as its kind; bad configs are refused with the file and key path,
exit 2, nothing written."""

from __future__ import annotations

import copy

import pytest
import yaml
from helpers import ROOT
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.sensors import kinds
from avp_cli.sensors.tabletop.config import TabletopConfig

TABLETOP = ROOT / "configs" / "tabletop.yaml"
BASE = yaml.safe_load(TABLETOP.read_text())


def test_the_shipped_config_is_a_tabletop_config_with_class_times_pose_hypotheses():
    cfg = kinds.load(TABLETOP)
    assert type(cfg) is TabletopConfig and kinds.kind_of(cfg).name == "tabletop"
    assert cfg.object_names == [
        "box@bottom", "box@1", "box@0", "can@bottom", "can@top", "can@0", "wedge@2", "wedge@bottom"
    ]  # fmt: skip
    assert cfg.dim_names == ["x", "y", "z", "theta"] and cfg.periodic.tolist() == [False, False, False, True]
    assert cfg.n_viewpoints == 36 and cfg.viewpoint_poses().shape == (36, 3)
    assert kinds.from_job(kinds.job_config(cfg)) == cfg


def _set(path: str, value):
    """A mutation setting the dotted key `path` (list indices as numbers) to `value`."""

    def mutate(data):
        *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        node = data
        for p in parents:
            node = node[p]
        node[last] = value

    return mutate


BAD = [
    (
        "rests-on-a-face-the-box-lacks",
        _set("objects.0.rests_on", ["bottom", 5]),
        "objects[0].rests_on[1]: '5' is not a face of a box (faces: 0, 1, 2, 3, top, bottom)",
    ),
    (
        "rests-on-a-face-the-prism-lacks",
        _set("objects.2.rests_on", ["side"]),
        "objects[2].rests_on[0]: 'side' is not a face of a 3-sided prism (faces: 0, 1, 2, top, bottom)",
    ),
    (
        "elevation-90",
        _set("viewpoints.hemisphere.elevations_deg", [15, 90]),
        "viewpoints.hemisphere.elevations_deg[1]: Input should be less than 90 (got 90)",
    ),
    (
        "elevation-below-the-table",
        _set("viewpoints.hemisphere.elevations_deg", [-5, 40]),
        "viewpoints.hemisphere.elevations_deg[0]: Input should be greater than or equal to 0 (got -5)",
    ),
    (
        "frustum-over-180",
        _set("camera.aperture_deg", [200, 45]),
        "camera.aperture_deg[0]: Input should be less than 180 (got 200)",
    ),
    (
        "object-taller-than-the-camera-radius",
        _set("objects.1.prism", {"sides": 6, "circumradius": 0.05, "height": 1.5}),
        "objects[1].prism: object 'can' resting on face bottom stands 1.5 m tall, not below "
        "viewpoints.hemisphere.radius_m 1",
    ),
    (
        "a-face-the-shape-lacks",
        _set("objects.0.faces", {7: ["dot"]}),
        "objects[0].faces.7: not a face of a box (faces: 0, 1, 2, 3, top, bottom)",
    ),
    (
        "trial-region-without-z",
        _set("trials.true_pose_region", {"x": [-0.2, 0.2], "y": [-0.2, 0.2]}),
        "trials.true_pose_region: needs exactly the keys x, y, z (z: the table's height); got x, y",
    ),
]


@pytest.mark.parametrize(("mutate", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_tabletop_config_stops_with_its_message_and_writes_nothing(tmp_path, mutate, message):
    data = copy.deepcopy(BASE)
    mutate(data)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out.npz"
    result = CliRunner().invoke(app, ["train-likelihoods", str(cfg), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert result.stderr == f"error: {cfg}: {message}\n"
    assert list(tmp_path.iterdir()) == [cfg]


def test_a_taller_object_names_each_stable_pose_it_is_too_tall_in(tmp_path):
    data = copy.deepcopy(BASE)
    data["objects"][0]["box"] = {"size_m": [1.2, 0.1, 0.1]}  # on its end (face 0) it stands 1.2 m tall
    with pytest.raises(Exception) as exc:
        kinds.KINDS["tabletop"].validated(data, "t.yaml")
    assert str(exc.value) == (
        "t.yaml: objects[0].box: object 'box' resting on face 0 stands 1.2 m tall, not below "
        "viewpoints.hemisphere.radius_m 1"
    )


@pytest.mark.parametrize("path", sorted((ROOT / "configs" / "zoo3d").glob("*.yaml")), ids=lambda p: p.name)
def test_every_zoo3d_config_loads_as_a_tabletop_config(path):
    cfg = kinds.load(path)
    assert type(cfg) is TabletopConfig and cfg.name == path.stem
