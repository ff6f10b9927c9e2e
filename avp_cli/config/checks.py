"""Cross-field checks of a `Config` that pydantic cannot express field by field, as named steps.

Each step takes the validated models and returns (dotted key path, what is wrong / allowed) pairs; `check`
runs them in order. Besides consistency (names unique, features detected, regions with the state's linear
dims), they refuse what cannot work: an object without features, a likelihood table over
`MAX_TABLE_COMPONENTS` components, a trial region outside the training region, an object that does not fit
inside the viewpoint ring or circle (or could enclose a listed camera), a trial region that no viewpoint can
see.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from avp_cli.config.schema import STRATEGIES, SYNTHETIC_DIMS, Config
from avp_cli.errors import MAX_SHOWN

MAX_TABLE_COMPONENTS = 1_000_000  # objects × viewpoints × features × likelihood.max_components (~100 MB)
VISIBILITY_GRID = 33  # points per side of the grid over trials.true_pose_region tested for visibility

Problems = list[tuple[str, str]]  # (dotted key path, what is wrong / allowed)


def _listed(names: Any) -> str:
    """Names joined by commas, at most `MAX_SHOWN` characters; "none" when there are none."""
    text = ", ".join(map(str, names))
    return "none" if not text else text if len(text) <= MAX_SHOWN else text[: MAX_SHOWN - 3] + "..."


def _check_dims(cfg: Config) -> Problems:
    """The synthetic sensor model's fixed state: x, y (linear), theta (angular)."""
    dims = [(d.name, d.kind) for d in cfg.state.dims]
    if tuple(dims) == SYNTHETIC_DIMS:
        return []
    got = _listed(f"{n} ({k})" for n, k in dims)
    return [
        (
            "state.dims",
            "the synthetic sensor model needs exactly the dims x (linear), y (linear), theta (angular) in "
            f"this order; got {got}",
        )
    ]


def _duplicates(names: list[str], where: str, what: str) -> Problems:
    """One problem per name that repeats an earlier one, at ``{where}[i].name``."""
    seen: set[str] = set()
    out: Problems = []
    for i, name in enumerate(names):
        if name in seen:
            out.append((f"{where}[{i}].name", f"duplicate {what} name '{name}' ({what} names must be unique)"))
        seen.add(name)
    return out


def _check_sensors(cfg: Config) -> Problems:
    """At least one sensor, unique names, each feature detected by exactly one sensor, fp < detection."""
    errs = [] if cfg.sensors else [("sensors", "the sensor list is empty (at least one sensor is required)")]
    errs += _duplicates([s.name for s in cfg.sensors], "sensors", "sensor")
    owner: dict[str, str] = {}
    for i, s in enumerate(cfg.sensors):
        for j, f in enumerate(s.detects):
            if f in owner:
                why = f"feature '{f}' is already detected by sensor '{owner[f]}'"
                errs.append((f"sensors[{i}].detects[{j}]", why + " (each feature needs exactly one sensor)"))
            owner.setdefault(f, s.name)
        if s.false_positive_probability >= s.detection_probability:
            errs.append(
                (
                    f"sensors[{i}].false_positive_probability",
                    f"{s.false_positive_probability} must be below detection_probability {s.detection_probability}",
                )
            )
    return errs


def _check_objects(cfg: Config) -> Problems:
    """At least one object, unique names, face indices in range, every feature detected, at least one."""
    errs = [] if cfg.objects else [("objects", "the object list is empty (at least one object class is required)")]
    errs += _duplicates(cfg.object_names, "objects", "object")
    detected = set(cfg.feature_names)
    for i, o in enumerate(cfg.objects):
        n = o.prism.sides
        for k, feats in o.faces.items():
            if not 0 <= k < n:
                why = f"face index {k} is out of range for a prism with {n} sides (allowed 0..{n - 1})"
                errs.append((f"objects[{i}].faces.{k}", why))
            for j, f in enumerate(feats):
                if f not in detected:
                    why = f"feature '{f}' is not detected by any sensor (detected: {_listed(cfg.feature_names)})"
                    errs.append((f"objects[{i}].faces.{k}[{j}]", why))
        if not any(o.faces.values()):
            why = (
                f"object '{o.name}' carries no feature, so no detection could tell anything about it; put at "
                f"least one of {_listed(cfg.feature_names)} on a face"
            )
            errs.append((f"objects[{i}].faces", why))
    return errs


def _check_regions(cfg: Config) -> Problems:
    """Both regions: exactly the linear dims, lower < upper; the trial region inside the training region."""
    errs: Problems = []
    linear = [d.name for d in cfg.state.dims if d.kind == "linear"]
    regions = {"likelihood.region": cfg.likelihood.region, "trials.true_pose_region": cfg.trials.true_pose_region}
    for where, region in regions.items():
        if sorted(region) != sorted(linear):
            why = f"needs exactly the linear dims {', '.join(linear)} as keys; got {_listed(region)}"
            errs.append((where, why))
        for k, (lo, hi) in region.items():
            if k in linear and not lo < hi:
                errs.append((f"{where}.{k}", f"lower bound {lo} must be below upper bound {hi}"))
    if errs:
        return errs
    for k, (lo, hi) in cfg.trials.true_pose_region.items():
        tlo, thi = cfg.likelihood.region[k]
        if lo < tlo or hi > thi:
            why = (
                f"[{lo:g}, {hi:g}] reaches outside likelihood.region.{k} [{tlo:g}, {thi:g}], where no "
                "likelihood is trained"
            )
            errs.append((f"trials.true_pose_region.{k}", why))
    return errs


def _check_prior(cfg: Config) -> Problems:
    """Mean and std name exactly the state's dims."""
    names = cfg.dim_names
    errs: Problems = []
    for where, values in (("prior.mean", cfg.prior.mean), ("prior.std", cfg.prior.std)):
        if sorted(values) != sorted(names):
            errs.append((where, f"needs exactly the dims {', '.join(names)} as keys; got {_listed(values)}"))
    return errs


def _check_trials(cfg: Config) -> Problems:
    """Each strategy at most once."""
    if len(set(cfg.trials.strategies)) == len(cfg.trials.strategies):
        return []
    return [("trials.strategies", f"a strategy is listed twice (allowed once each: {', '.join(STRATEGIES)})")]


def _check_planner(cfg: Config) -> Problems:
    """``planner.search_cells`` at most the number of candidate viewpoints."""
    cells = cfg.planner.search_cells
    if cells is None or cells <= cfg.n_viewpoints:
        return []
    return [
        (
            "planner.search_cells",
            f"{cells} cells for {cfg.n_viewpoints} candidate viewpoints (allowed: 1 to {cfg.n_viewpoints})",
        )
    ]


def _check_sizes(cfg: Config) -> Problems:
    """The likelihood table (objects × viewpoints × features × components) within `MAX_TABLE_COMPONENTS`."""
    shape = (len(cfg.objects), cfg.n_viewpoints, len(cfg.feature_names), cfg.likelihood.max_components)
    n = math.prod(shape)
    if n <= MAX_TABLE_COMPONENTS:
        return []
    why = (
        "the likelihood table would hold {} objects × {} viewpoints × {} features × {} components".format(*shape)
        + f" = {n:,} mixture components, above the limit {MAX_TABLE_COMPONENTS:,}"
    )
    return [("likelihood.max_components", why)]


def _check_geometry(cfg: Config) -> Problems:
    """No camera inside an object placed in ``trials.true_pose_region`` — for a ring or circle, every object
    stays inside the circle; for listed poses, each pose is farther from the region than the object's
    circumradius — and some point of that region is within range and aperture of some viewpoint (tested on
    a `VISIBILITY_GRID`² grid). Assumes `_check_regions` passed."""
    errs: Problems = []
    (x0, x1), (y0, y1) = cfg.trials.true_pose_region["x"], cfg.trials.true_pose_region["y"]
    circle = cfg.viewpoints.ring or cfg.viewpoints.circle
    kind = cfg.viewpoints.kind
    if circle is not None:
        reach = max(math.hypot(x - circle.center[0], y - circle.center[1]) for x in (x0, x1) for y in (y0, y1))
        for i, o in enumerate(cfg.objects):
            r = o.prism.circumradius
            if reach + r >= circle.radius:
                why = (
                    f"object '{o.name}' placed in trials.true_pose_region reaches {reach + r:.4g} m from the "
                    f"{kind} centre (farthest corner {reach:.4g} m + circumradius {r:g} m), not inside the "
                    f"viewpoint {kind} (viewpoints.{kind}.radius {circle.radius:g} m)"
                )
                errs.append((f"objects[{i}].prism.circumradius", why))
    else:
        assert cfg.viewpoints.poses is not None  # exactly one of ring, circle, poses (`Viewpoints`)
        r_max = max(o.prism.circumradius for o in cfg.objects)
        for j, p in enumerate(cfg.viewpoints.poses):
            gap = math.hypot(max(x0 - p.x, 0.0, p.x - x1), max(y0 - p.y, 0.0, p.y - y1))
            if gap <= r_max:
                why = (
                    f"the camera at ({p.x:g}, {p.y:g}) is {gap:.4g} m from trials.true_pose_region, within the "
                    f"largest object circumradius {r_max:g} m: an object placed there could enclose it"
                )
                errs.append((f"viewpoints.poses[{j}]", why))
    g = np.linspace(0.0, 1.0, VISIBILITY_GRID)
    gx, gy = np.meshgrid(x0 + (x1 - x0) * g, y0 + (y1 - y0) * g)
    poses = cfg.viewpoint_poses()
    d = np.stack([gx.ravel(), gy.ravel()], axis=1)[None, :, :] - poses[:, None, :2]  # (V, G², 2)
    dist = np.hypot(d[..., 0], d[..., 1])
    ahead = d[..., 0] * np.cos(poses[:, 2, None]) + d[..., 1] * np.sin(poses[:, 2, None])
    half = np.deg2rad(cfg.camera.aperture_deg) / 2.0
    if not np.any((dist <= cfg.camera.max_range) & (ahead >= np.cos(half) * dist)):
        why = (
            f"no viewpoint sees trials.true_pose_region: none of its points is within max_range "
            f"{cfg.camera.max_range:g} m (the nearest is {dist.min():.4g} m from a viewpoint) and inside the "
            f"{cfg.camera.aperture_deg:g}° aperture of a viewpoint"
        )
        errs.append(("camera", why))
    return errs


def check(cfg: Config) -> Problems:
    """Cross-field checks pydantic cannot express field by field, in order; the geometry only when the
    sensors, objects and regions it relies on passed."""
    errs = _check_dims(cfg)
    if errs:
        return errs
    steps = (_check_sensors, _check_objects, _check_regions, _check_prior, _check_trials, _check_planner, _check_sizes)
    for step in steps:
        errs += step(cfg)
    return errs or _check_geometry(cfg)
