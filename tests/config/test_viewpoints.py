"""Viewpoint sets (`avp_cli.config.viewpoints`): ring, circle/arc and listed poses by hand; draws from their
support; the random strategy over the set; bad sets stop with exit 2, the key path and nothing written."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from helpers import ROOT
from helpers.mutations import assert_training_refused
from helpers.mutations import set_at as _set
from scipy import stats

from avp_cli.config.load import load_config
from avp_cli.config.schema import Config
from avp_cli.config.viewpoints import ViewpointSet, viewpoint_set
from avp_cli.planning.choosers import RandomChooser
from avp_cli.planning.methods import Method
from avp_cli.run.trials import TrialSetup, run_trial

BASE = yaml.safe_load((ROOT / "configs" / "octagon.yaml").read_text())


def config_with(viewpoints: dict, **likelihood) -> Config:
    d = copy.deepcopy(BASE)
    d["viewpoints"] = viewpoints
    d["likelihood"].update(likelihood)
    return Config.model_validate(d)


def heading_towards(poses: np.ndarray, point) -> np.ndarray:
    """(V,) cosine between each pose's heading and the direction from the pose to ``point``."""
    d = np.asarray(point) - poses[:, :2]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d[:, 0] * np.cos(poses[:, 2]) + d[:, 1] * np.sin(poses[:, 2])


def test_ring_poses_by_hand():
    poses = config_with({"ring": {"count": 4, "radius": 2.0, "center": [1.0, -1.0]}}).viewpoint_poses()
    expected = [[3.0, -1.0, np.pi], [1.0, 1.0, 1.5 * np.pi], [-1.0, -1.0, 0.0], [1.0, -3.0, 0.5 * np.pi]]
    np.testing.assert_allclose(poses, expected, atol=1e-12)


def test_full_circle_spaces_its_candidates_evenly_and_looks_at_the_centre():
    vs = viewpoint_set(config_with({"circle": {"count": 72, "radius": 2.5}}).viewpoints)
    assert vs.kind == "circle" and len(vs) == 72
    ang = np.arctan2(vs.poses[:, 1], vs.poses[:, 0])
    np.testing.assert_allclose(np.diff(np.unwrap(ang)), np.deg2rad(5.0), atol=1e-12)
    np.testing.assert_allclose(np.hypot(vs.poses[:, 0], vs.poses[:, 1]), 2.5, atol=1e-12)
    np.testing.assert_allclose(heading_towards(vs.poses, [0.0, 0.0]), 1.0, atol=1e-12)
    # a ring and a full circle of the same count are the same poses
    ring = config_with({"ring": {"count": 72, "radius": 2.5}}).viewpoint_poses()
    d = np.abs(ring - vs.poses)
    d[:, 2] = np.minimum(d[:, 2], 2 * np.pi - d[:, 2])
    assert d.max() < 1e-12


def test_an_arc_puts_its_ends_at_the_first_and_last_candidate_and_looks_at_look_at():
    vs = viewpoint_set(
        config_with({"circle": {"count": 4, "radius": 3.0, "arc_deg": [0, 90], "look_at": [0.5, 0.0]}}).viewpoints
    )
    np.testing.assert_allclose(np.rad2deg(np.arctan2(vs.poses[:, 1], vs.poses[:, 0])), [0, 30, 60, 90], atol=1e-9)
    np.testing.assert_allclose(heading_towards(vs.poses, [0.5, 0.0]), 1.0, atol=1e-12)


def test_listed_poses_keep_their_headings():
    poses = [{"x": 3.0, "y": 0.0, "heading_deg": 180}, {"x": 0.0, "y": -3.0, "heading_deg": -270}]
    got = config_with({"poses": poses}).viewpoint_poses()
    np.testing.assert_allclose(got, [[3.0, 0.0, np.pi], [0.0, -3.0, 0.5 * np.pi]], atol=1e-12)


def test_draws_from_a_circle_are_uniform_along_the_arc_and_look_at_its_point():
    vs = viewpoint_set(
        config_with({"circle": {"count": 5, "radius": 2.0, "center": [1, 1], "arc_deg": [-45, 135]}}).viewpoints
    )
    draws = vs.sample(np.random.default_rng(0), 4000)
    np.testing.assert_allclose(np.hypot(draws[:, 0] - 1, draws[:, 1] - 1), 2.0, atol=1e-12)
    np.testing.assert_allclose(heading_towards(draws, [1.0, 1.0]), 1.0, atol=1e-12)
    angles = np.rad2deg(np.arctan2(draws[:, 1] - 1, draws[:, 0] - 1))
    assert stats.kstest(angles, stats.uniform(-45, 180).cdf).pvalue > 0.01


def test_draws_from_listed_poses_are_those_poses_equally_often():
    poses = np.array([[3.0, 0.0, np.pi], [0.0, 3.0, 1.5 * np.pi], [-3.0, 0.0, 0.0]])
    draws = ViewpointSet("poses", poses).sample(np.random.default_rng(1), 3000)
    index = np.argmin(np.abs(draws[:, None, :] - poses[None]).sum(-1), axis=1)
    np.testing.assert_array_equal(draws, poses[index])
    assert stats.chisquare(np.bincount(index, minlength=3)).pvalue > 0.01


def test_the_random_strategy_draws_from_the_same_set(tmp_path):
    poses = [
        {"x": 2.5 * np.cos(a), "y": 2.5 * np.sin(a), "heading_deg": float(np.rad2deg(a) + 180)}
        for a in np.deg2rad([0.0, 100.0, 200.0, 290.0])
    ]
    cfg = config_with({"poses": poses}, frame="camera", samples=3000, max_components=2)
    from avp_cli.sensors.synthetic.training import train_likelihoods

    setup = TrialSetup.build(cfg, train_likelihoods(cfg))
    seen = set()
    for trial in range(6):
        out = run_trial(setup, trial, Method("gmm", "random"), 17.5)
        assert all(0 <= v < 4 for v in out.sequence)
        assert all(a != b for a, b in zip(out.sequence, out.sequence[1:], strict=False))
        seen |= set(out.sequence)
    assert seen == {0, 1, 2, 3}
    chooser = RandomChooser(cfg.n_viewpoints)
    rng = np.random.default_rng(2)
    picks = [chooser.choose(None, np.zeros(4), 1, rng) for _ in range(600)]
    assert sorted(set(picks)) == [0, 2, 3]


BAD_SETS = [
    (
        "empty pose list",
        _set(("viewpoints",), {"poses": []}),
        "viewpoints.poses: List should have at least 2 items after validation, not 0",
    ),
    (
        "circle count 0",
        _set(("viewpoints",), {"circle": {"count": 0, "radius": 2.5}}),
        "viewpoints.circle.count: Input should be greater than or equal to 2 (got 0)",
    ),
    (
        "NaN coordinate",
        _set(
            ("viewpoints",),
            {"poses": [{"x": float("nan"), "y": 0, "heading_deg": 0}, {"x": 3, "y": 0, "heading_deg": 180}]},
        ),
        "viewpoints.poses[0].x: Input should be a finite number (got nan)",
    ),
    (
        "unknown circle key",
        _set(("viewpoints",), {"circle": {"count": 8, "radius": 2.5, "radus": 2}}),
        "viewpoints.circle.radus: unknown key 'radus' (allowed: count, radius, center, arc_deg, look_at)",
    ),
    (
        "unknown pose key",
        _set(("viewpoints",), {"poses": [{"x": 3, "y": 0, "heading": 180}, {"x": -3, "y": 0, "heading_deg": 0}]}),
        "viewpoints.poses[0].heading_deg: required key is missing\n{cfg}: viewpoints.poses[0].heading: unknown key "
        "'heading' (allowed: x, y, heading_deg)",
    ),
    (
        "two kinds",
        _set(("viewpoints", "circle"), {"count": 8, "radius": 2.5}),
        "viewpoints: give exactly one of ring, circle, poses (got ring, circle)",
    ),
    ("no kind", _set(("viewpoints",), {}), "viewpoints: give exactly one of ring, circle, poses (got none)"),
    (
        "backwards arc",
        _set(("viewpoints",), {"circle": {"count": 8, "radius": 2.5, "arc_deg": [90, 10]}}),
        "viewpoints.circle: arc_deg [90, 10] needs start < end <= start + 360",
    ),
    (
        "camera inside the region",
        _set(("viewpoints",), {"poses": [{"x": 0.6, "y": 0, "heading_deg": 0}, {"x": -3, "y": 0, "heading_deg": 0}]}),
        "viewpoints.poses[0]: the camera at (0.6, 0) is 0.1 m from trials.true_pose_region, within the largest "
        "object circumradius 0.3 m: an object placed there could enclose it",
    ),
    (
        "no camera sees the region",
        _set(("viewpoints",), {"poses": [{"x": 3, "y": 0, "heading_deg": 0}, {"x": -3, "y": 0, "heading_deg": 180}]}),
        "camera: no viewpoint sees trials.true_pose_region: none of its points is within max_range 4.5 m (the "
        "nearest is 2.5 m from a viewpoint) and inside the 90° aperture of a viewpoint",
    ),
]


@pytest.mark.parametrize(("mutate", "message"), [b[1:] for b in BAD_SETS], ids=[b[0] for b in BAD_SETS])
def test_a_bad_viewpoint_set_stops_with_its_key_path_and_writes_nothing(tmp_path, mutate, message):
    assert_training_refused(tmp_path, BASE, mutate, message)


def test_shipped_circle_config_has_72_candidates():
    cfg = load_config(ROOT / "configs" / "octagon_circle.yaml")
    assert cfg.n_viewpoints == 72 and cfg.viewpoint_poses().shape == (72, 3)
    assert cfg.likelihood.frame == "camera"
