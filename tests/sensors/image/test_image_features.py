"""SIFT pipeline pieces against hand-built cases, and the feature database of small rendered views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from helpers.image import tiny_dict, write_config

from avp_cli.errors import UserError
from avp_cli.sensors.image import database as dbm
from avp_cli.sensors.image import features as ft
from avp_cli.sensors.image.render import relative_pose, render, surface_points
from avp_cli.sensors.image.scenes import tins, training_camera, training_conditions


def fake_keypoints(n, descriptors, size=None):
    size = np.full(n, 4.0) if size is None else np.asarray(size, float)
    return ft.Keypoints(
        np.zeros((n, 2)), size, np.zeros(n), np.zeros(n), np.zeros(n, np.int32), np.asarray(descriptors, np.float32)
    )


def test_suppression_removes_exactly_the_single_view_features():
    # features: 0 seen in views 0,1; 1 only in view 2 (twice: two orientations); 2 in view 3 only;
    # 3 in views 1, 2, 3; 4 in view 0 only
    feature = np.array([0, 0, 1, 1, 2, 3, 3, 3, 4])
    view = np.array([0, 1, 2, 2, 3, 1, 2, 3, 0])
    assert ft.single_view_mask(feature, view).tolist() == [False, False, True, True, True, False, False, False, True]


def test_chains_of_correspondences_are_the_physical_features():
    offsets = np.array([0, 3, 5, 8])  # views of 3, 2, 3 keypoints
    edges = [(np.array([0, 2]), np.array([3, 4])), (np.array([3]), np.array([7]))]  # 0–3–7 and 2–4
    assert ft.chain_features(offsets, edges).tolist() == [0, 1, 2, 0, 2, 3, 4, 0]


def test_mutual_best_keeps_only_pairs_that_choose_each_other():
    i = np.array([0, 0, 1, 1, 2])
    j = np.array([0, 1, 0, 1, 1])
    d = np.array([1.0, 2.0, 0.5, 3.0, 0.1])
    # 0→0 (1.0), 1→0 (0.5), 2→1 (0.1); 0←1 (0.5), 1←2 (0.1): mutual are (1, 0) and (2, 1)
    a, b = ft.mutual_best(i, j, d)
    assert sorted(zip(a.tolist(), b.tolist(), strict=True)) == [(1, 0), (2, 1)]


def test_surface_matching_gates_on_position_scale_and_descriptor():
    rng = np.random.default_rng(0)
    desc = rng.uniform(0, 100, (4, 128))
    surf_a = np.array([[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0], [np.nan] * 3])
    surf_b = surf_a + [0.001, 0, 0]
    surf_b[3] = [0.03, 0, 0]
    b_desc = desc.copy()
    b_desc[1] += 400.0  # too far in descriptor space
    kp_a = fake_keypoints(4, desc)
    kp_b = fake_keypoints(4, b_desc, size=[4.0, 4.0, 9.0, 4.0])  # keypoint 2 twice as large: scale rejects it
    ia, ib = ft.match_by_surface(surf_a, surf_b, kp_a, kp_b, 0.003, 300.0)
    assert ia.tolist() == [0] and ib.tolist() == [0]


def test_feature_types_cluster_well_separated_descriptors_deterministically():
    rng = np.random.default_rng(1)
    centres = rng.uniform(0, 200, (3, 128))
    member = np.array([0, 1, 2, 0, 1, 2, 2, 0])
    means = centres[member] + rng.normal(0, 3.0, (8, 128))
    types = ft.feature_types(means, distance=100.0)
    # same centre ⇔ same type, numbered by first appearance
    assert types.tolist() == [0, 1, 2, 0, 1, 2, 2, 0]
    perm = rng.permutation(8)
    again = ft.feature_types(means[perm], distance=100.0)
    assert np.array_equal(types[perm][:, None] == types[perm][None], again[:, None] == again[None])
    assert np.array_equal(ft.feature_types(means, 100.0), types)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_config(tmp_path_factory.mktemp("tiny"), tiny_dict(views=12))


def test_database_of_small_renders_is_deterministic_and_consistent(tiny):
    a = dbm.build_database(tiny)
    b = dbm.build_database(tiny)
    assert a.counts == b.counts
    for name in dbm.ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    c = a.counts
    assert c["keypoints"] == c["suppressed"] + c["kept_keypoints"] > 0
    assert 0 < c["physical_features"] and 0 < c["types"] <= c["physical_features"]
    # every kept physical feature is seen in at least two views; its keypoints lie near its surface point
    pairs = np.unique(np.stack([a.feature, a.view], 1), axis=0)
    assert np.bincount(pairs[:, 0]).min() >= 2
    assert np.isfinite(a.feature_surface).all()
    assert a.keypoint_type.max() < a.n_types


def test_turntable_correspondences_agree_with_the_surface_truth(tiny):
    """Photograph-style matching (ratio test + RANSAC) of neighbouring renders: on the label facing the camera,
    its pairs are the same surface points (back-projection). The silhouette and the lid's rings look the same
    from every azimuth, so there the check cannot tell (see `match_turntable`)."""
    good = total = 0
    for obj in (0, 1):
        tin, cam, cond = tins(tiny)[obj], training_camera(tiny), training_conditions(tiny)
        sift = ft.make_sift(tiny.features)
        for a0 in (0.0, 40.0, 200.0):
            views = []
            for k, az in enumerate(np.deg2rad([a0, a0 + 10.0])):
                pose = relative_pose(az, tiny.training.distance_m)
                kp = ft.detect(render(tin, cam, pose, cond, np.random.default_rng(k)), sift)
                views.append((kp, surface_points(tin, cam, pose, kp.xy)))
            ia, ib = ft.match_turntable(views[0][0], views[1][0], 0.8, 2.0, seed=0)
            s = views[0][1][ia]
            facing = np.cos(np.arctan2(s[:, 1], s[:, 0]) - np.deg2rad(a0)) > 0.5
            on_label = (s[:, 2] > tin.label_bottom) & (s[:, 2] < tin.label_top) & facing
            d = np.linalg.norm(s - views[1][1][ib], axis=1)
            good += int((d[on_label] < 0.003).sum())
            total += int(on_label.sum())
    assert total >= 150 and good / total >= 0.95


def test_a_folder_of_photographs_goes_through_the_same_pipeline(tmp_path, tiny):
    """Renders saved as PNG 'photographs' of the second object: the turntable path finds physical features."""
    tin, cam, cond = tins(tiny)[1], training_camera(tiny), training_conditions(tiny)
    folder = tmp_path / "photos"
    folder.mkdir()
    for k, az in enumerate(tiny.training_azimuths):
        img = render(tin, cam, relative_pose(az, tiny.training.distance_m), cond, np.random.default_rng(k))
        cv2.imwrite(str(folder / f"v{k:02d}.png"), img)
    d = tiny_dict(views=12)
    d["objects"][1] = {
        "name": "rocket_photos",
        "images": {"dir": str(folder), "azimuths_deg": list(range(0, 360, 30)), "distance_m": 0.35},
    }
    db = dbm.build_database(write_config(tmp_path, d))
    per = {o["object"]: o for o in db.counts["per_object"]}
    assert per["rocket_photos"]["physical_features"] > 20
    assert np.isnan(db.feature_surface[db.feature_object == 1]).all()
    assert np.isfinite(db.feature_surface[db.feature_object == 0]).all()


def test_feature_types_are_average_linkage_not_single_linkage():
    """Four features on a line at 0, 100, 210 and 330 (descriptor units), cut at 150. Single linkage chains
    them into one type (every gap ≤ 120); average linkage (by hand): {0, 1} at 100, {2, 3} at 120, then the
    groups' mean distance (330 + 230 + 210 + 110) / 4 = 220 > 150 — two types."""
    from scipy.cluster.hierarchy import fcluster, linkage

    means = np.full((4, 128), 40.0)
    means[:, 5] += [0.0, 100.0, 210.0, 330.0]
    types = ft.feature_types(means, distance=150.0)
    assert types.tolist() == [0, 0, 1, 1]
    assert len(set(fcluster(linkage(means, "single"), 150.0, "distance"))) == 1  # the two linkages differ here
    assert types.tolist() == (fcluster(linkage(means, "average"), 150.0, "distance") - 1).tolist()


def test_an_object_left_with_no_feature_after_suppression_is_named_before_anything_is_fitted(tmp_path, monkeypatch):
    """Independent noise photographs: keypoints in each, none matched in a neighbouring view, so suppression
    leaves nothing. `avp train-likelihoods` names the object and the counts, exits 2 and writes nothing."""
    from typer.testing import CliRunner

    from avp_cli.cli.main import app

    folder = tmp_path / "photos"
    folder.mkdir()
    rng = np.random.default_rng(3)
    images = [cv2.GaussianBlur(rng.integers(0, 255, (240, 320), dtype=np.uint8), (0, 0), 2.0) for _ in range(4)]
    for k, img in enumerate(images):
        cv2.imwrite(str(folder / f"v{k}.png"), img)
    d = tiny_dict()
    d["objects"] = [
        {"name": "noise", "images": {"dir": "photos", "azimuths_deg": [0, 90, 180, 270], "distance_m": 0.4}}
    ]
    cfg = write_config(tmp_path, d)
    sift = ft.make_sift(cfg.features)
    found = sum(len(ft.detect(img, sift)) for img in images)
    assert found > 0
    want = (
        f"{cfg.source}: objects[0] (noise): no feature is left after single-view suppression: {found} keypoints "
        f"found in 4 training views, {found} physical features, 0 kept (a feature must be matched in two "
        "neighbouring views: closer azimuths, a more textured or sharper object, or a lower "
        "features.contrast_threshold)"
    )
    with pytest.raises(UserError) as err:
        dbm.build_database(cfg)
    assert str(err.value) == want
    monkeypatch.chdir(tmp_path)
    before = sorted(tmp_path.rglob("*"))
    res = CliRunner().invoke(app, ["train-likelihoods", str(cfg.source)])
    assert res.exit_code == 2 and res.output.endswith(f"\nerror: {want}\n")  # after the SIFT progress bar
    assert sorted(tmp_path.rglob("*")) == before  # nothing written: no file, no lock, no empty data/ folder
