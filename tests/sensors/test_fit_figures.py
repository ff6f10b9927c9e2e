"""The fit figures (`avp train-likelihoods --plot`): their true curves against the prism geometry worked out
pose by pose, their fitted curves against the scaled mixture's pdf, the MAE in their titles against a hand
computation over the trial region, and the PNG they write."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.tiny_run import trained_tiny

from avp_cli.config.load import load_config
from avp_cli.models.fit_plots import draw_fit
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.sensors.synthetic.fit import fit_curves, write_fit_figures
from avp_cli.sensors.synthetic.training import TRIAL_HOLDOUT_MIN, sample_states


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    cfg_path, lik = trained_tiny(tmp_path_factory)
    cfg = load_config(cfg_path)
    table = LikelihoodTable.load(lik)
    return cfg, table, fit_curves(cfg, table)


def true_probability(cfg, c: int, feature: str, pose, camera) -> float:
    """d or fp of `feature` on object c at `pose` (x, y, θ) seen from `camera` (x, y, heading), from the
    prism's faces one at a time (range, cone and incidence as the config states them)."""
    obj, cam = cfg.objects[c], cfg.camera
    sides = obj.prism.sides
    apothem = obj.prism.circumradius * math.cos(math.pi / sides)
    seen = False
    for k in range(sides):
        if feature not in obj.faces.get(k, []):
            continue
        a = pose[2] + 2 * math.pi * k / sides
        fx, fy = pose[0] + apothem * math.cos(a), pose[1] + apothem * math.sin(a)
        dx, dy = fx - camera[0], fy - camera[1]
        dist = math.hypot(dx, dy)
        off_axis = math.acos(max(-1.0, min(1.0, (dx * math.cos(camera[2]) + dy * math.sin(camera[2])) / dist)))
        incidence = math.acos(max(-1.0, min(1.0, -(dx * math.cos(a) + dy * math.sin(a)) / dist)))
        if (
            dist <= cam.max_range
            and off_axis <= math.radians(cam.aperture_deg) / 2
            and incidence <= math.radians(cam.max_incidence_deg)
        ):
            seen = True
    sensor = next(s for s in cfg.sensors if feature in s.detects)
    return sensor.detection_probability if seen else sensor.false_positive_probability


def fitted_probability(table: LikelihoodTable, c: int, v: int, f: int, states) -> np.ndarray:
    """floor + the scaled mixture's pdf (`GaussianMixture.pdf`, the wrapped Gaussian sum)."""
    return table.floor[f] + table.mixture(c, v, f).pdf(np.atleast_2d(states))


def test_one_figure_per_fitted_object_and_feature(tiny):
    cfg, table, curves = tiny
    carried = [(o.name, f) for o in cfg.objects for f in cfg.feature_names if any(f in n for n in o.faces.values())]
    assert sorted((cv.object, cv.feature) for cv in curves) == sorted(carried)


def test_true_curves_are_the_sensor_geometry_pose_by_pose(tiny):
    cfg, table, curves = tiny
    views = cfg.viewpoint_poses()
    checked = 0
    for cv in curves:
        c = cfg.object_names.index(cv.object)
        for i, v in enumerate(cv.viewpoints):
            for t in range(0, len(cv.theta), 37):  # every 37th θ: ~20 poses a curve
                pose = (cv.centre[0], cv.centre[1], cv.theta[t])
                assert cv.true_theta[i, t] == true_probability(cfg, c, cv.feature, pose, views[v])
                checked += 1
        for iy, ix in [(0, 0), (30, 90), (60, 60), (100, 17), (120, 120)]:
            pose = (cv.xs[ix], cv.ys[iy], cv.xy_theta)
            assert cv.true_xy[iy, ix] == true_probability(cfg, c, cv.feature, pose, views[cv.xy_viewpoint])
    assert checked > 200
    # not trivially flat: most fitted features are seen from some aspects and missed from others
    assert sum(cv.true_theta.max() > cv.true_theta.min() for cv in curves) >= len(curves) // 2


def test_fitted_curves_are_the_mixture_pdf(tiny):
    cfg, table, curves = tiny
    for cv in curves:
        c, f = cfg.object_names.index(cv.object), table.features.index(cv.feature)
        states = np.column_stack([np.full_like(cv.theta, cv.centre[0]), np.full_like(cv.theta, cv.centre[1]), cv.theta])
        for i, v in enumerate(cv.viewpoints):
            np.testing.assert_allclose(cv.fitted_theta[i], fitted_probability(table, c, v, f, states), rtol=1e-9)
        gx, gy = np.meshgrid(cv.xs, cv.ys)
        xy = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, cv.xy_theta)])
        want = fitted_probability(table, c, cv.xy_viewpoint, f, xy).reshape(gx.shape)
        np.testing.assert_allclose(cv.fitted_xy, want, rtol=1e-9)


def test_the_titles_mae_is_the_trial_region_error_by_hand(tiny):
    cfg, table, curves = tiny
    views = cfg.viewpoint_poses()
    n = max(math.ceil(cfg.likelihood.samples * cfg.likelihood.holdout / len(views)), TRIAL_HOLDOUT_MIN)
    cv = max(curves, key=lambda k: np.nanmax(k.region_mae))  # the worst fit of the tiny config
    c, f = cfg.object_names.index(cv.object), table.features.index(cv.feature)
    states = sample_states(np.random.default_rng([cfg.seed, 5, c]), n, cfg.trials.true_pose_region)
    for i, v in enumerate(cv.viewpoints):
        truth = np.array([true_probability(cfg, c, cv.feature, q, views[v]) for q in states])
        mae = float(np.mean(np.abs(fitted_probability(table, c, v, f, states) - truth)))
        assert cv.region_mae[i] == pytest.approx(mae, rel=1e-9, abs=1e-12)
    worst = int(np.argmax(cv.region_mae))
    assert f"trial-region MAE {cv.region_mae[worst]:.3f} (worst, viewpoint {cv.viewpoints[worst]})" in cv.title
    assert f"mean {cv.region_mae.mean():.3f}" in cv.title
    assert cv.xy_viewpoint == cv.viewpoints[worst]  # the x–y panels show the worst viewpoint ...
    gap = np.abs(cv.fitted_theta[worst] - cv.true_theta[worst])
    assert cv.xy_theta == cv.theta[int(np.argmax(gap))]  # ... at the θ where its curves differ most


def test_the_figures_are_written_as_pngs(tiny, tmp_path):
    import matplotlib.image

    cfg, table, curves = tiny
    paths = write_fit_figures(cfg, table, tmp_path / "fit")
    assert [p.name for p in paths] == [f"{cv.object}_{cv.feature}_fit.png" for cv in curves]
    image = matplotlib.image.imread(paths[0])
    assert image.shape[0] > 400 and image.shape[1] > 800
    assert image[..., :3].std() > 0.05  # drawn, not blank
    assert draw_fit(curves[0], tmp_path / "one.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_table_of_other_viewpoints_is_refused(tiny):
    cfg, table, _ = tiny
    other = table.at_poses(cfg.viewpoint_poses()[:3])
    with pytest.raises(ValueError, match="the likelihood table's viewpoints are not the config's"):
        fit_curves(cfg, other)
