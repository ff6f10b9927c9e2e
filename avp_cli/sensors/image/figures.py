"""The paper's Figures 6 and 7 for an image experiment.

Figure 6: (a) a training view of the first object with its database features (circles of the keypoint size,
coloured by feature type; grey crosses: suppressed single-view keypoints), (b) a test view under drawn bad
conditions with its matches (green: correct, red: clutter). Figure 7: how many feature types have a given
number of physical features (and of keypoints).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from avp_cli.sensors.image import detect, scenes
from avp_cli.sensors.image.render import relative_pose, render
from avp_cli.sensors.image.train import CALIBRATION_VARIANTS


def figure6(cfg, model, path: str | Path, view: int = 3) -> Path:
    """Write Figure 6 as a PNG (first rendered object; training view `view`); returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    db = model.database
    obj = int(next(c for c, o in enumerate(cfg.objects) if o.tin is not None))
    tin = scenes.tins(cfg)[obj]
    assert tin is not None  # a rendered object
    train_img = render(
        tin,
        scenes.training_camera(cfg),
        relative_pose(cfg.training_azimuths[view], cfg.training.distance_m),
        scenes.training_conditions(cfg),
        np.random.default_rng([cfg.seed, 10, obj, view]),
    )
    detect.init_detector(*detect.detector_args(cfg, db))
    pose = relative_pose(cfg.training_azimuths[view] + np.deg2rad(5.0), float(np.mean(cfg.detection.distances_m)))
    seed = [cfg.seed, 9, obj, view]
    dets = detect.detect_item((obj, pose, CALIBRATION_VARIANTS - 1, seed))
    conditions = scenes.with_backdrop_offset(
        scenes.variant_conditions(cfg, obj, CALIBRATION_VARIANTS - 1), np.random.default_rng(seed)
    )
    test_img = render(tin, scenes.test_camera(cfg), pose, conditions, np.random.default_rng(seed))

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.6), gridspec_kw={"width_ratios": [1, 1]})
    ax = axes[0]
    ax.imshow(train_img, cmap="gray", vmin=0, vmax=255)
    sel = (db.object_index == obj) & (db.view == view)
    types = db.keypoint_type[sel]
    colours = plt.get_cmap("hsv")((types * 0.618034) % 1.0)
    for (x, y), s, col in zip(db.xy[sel], db.size[sel], colours, strict=True):
        ax.add_patch(plt.Circle((x, y), max(s / 2, 2.0), fill=False, color=col, lw=0.8))
    sup = (db.suppressed_object == obj) & (db.suppressed_view == view)
    ax.plot(db.suppressed_xy[sup, 0], db.suppressed_xy[sup, 1], "x", color="0.7", ms=3, mew=0.6)
    c = db.counts
    ax.set_title(
        f"(a) training view {view} of {cfg.objects[obj].name}: {sel.sum()} database features "
        f"(colour = type), {sup.sum()} suppressed (×)\nall views: {c['keypoints']} keypoints, "
        f"{c['suppressed_share']:.0%} suppressed, {c['physical_features']} physical features, "
        f"{c['types']} types",
        fontsize=9,
    )
    ax = axes[1]
    ax.imshow(test_img, cmap="gray", vmin=0, vmax=255)
    for ok, colour in ((False, "red"), (True, "lime")):
        m = dets.correct == ok
        for x, y, s in zip(dets.u[m], dets.v[m], dets.size[m], strict=True):
            ax.add_patch(plt.Circle((x, y), max(s / 2, 2.0), fill=False, color=colour, lw=1.0))
    ax.set_title(
        f"(b) a test view under bad conditions: {int(dets.correct.sum())} correct (green) and "
        f"{int((~dets.correct).sum())} false (red) matches",
        fontsize=9,
    )
    for ax in axes:
        ax.set_axis_off()
    return _saved(fig, path, 110)


def figure7(model, path: str | Path) -> Path:
    """Write Figure 7 (histogram of type sizes) as a PNG; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    db = model.database
    per_type = np.bincount(db.feature_type, minlength=db.n_types)
    kp_per_type = np.bincount(db.keypoint_type, minlength=db.n_types)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, sizes, what in ((axes[0], per_type, "physical features"), (axes[1], kp_per_type, "keypoints")):
        top = int(sizes.max())
        bins = np.unique(np.round(np.logspace(0, np.log10(top + 1), 30)).astype(int))
        ax.hist(sizes, bins=np.r_[bins, bins[-1] + 1] - 0.5, color="tab:blue", edgecolor="white")
        ax.set(xscale="log", yscale="log", xlabel=f"{what} in the type", ylabel="number of feature types")
        ax.set_title(f"{db.n_types} types; median {np.median(sizes):.0f}, largest {top} {what}", fontsize=9)
    fig.suptitle("Feature types of the database by size (the paper's Figure 7)", fontsize=10)
    return _saved(fig, path, 100)


def _saved(fig, path: str | Path, dpi: int) -> Path:
    """Write `fig` as PNG to `path` (its folder made if needed), close it, return the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
