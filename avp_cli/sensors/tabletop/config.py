"""The table-top config (a YAML with a ``tabletop:`` section): convex objects resting on a table in their
stable poses, a frustum camera on a hemisphere of viewpoints.

The state of every hypothesis is (x, y, z, θ): x, y the object's position on the table (m), z the height of
the table's surface (m; the object's centre is at z plus its stable pose's centre height), θ (``theta``) the yaw
about the vertical (degrees in YAML). The hypotheses (the belief's labels, `object_names`) are class × stable
pose, named ``<object>@<face>``. Degrees only in the YAML; accessors return radians and metres.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BeforeValidator, Field, model_validator

from avp_cli.config.checks import _check_planner, _check_prior, _check_sensors, _check_trials, _listed
from avp_cli.config.load import validated_as
from avp_cli.config.schema import (
    MAX_ITEMS,
    MAX_SAMPLES,
    MAX_SIDES,
    MAX_VIEWPOINTS,
    Config,
    ConfigModel,
    Dim,
    Float,
    Int,
    Name,
    Positive,
    State,
)

SECTION = "tabletop"  # the section that makes a YAML a table-top config
DIMS = (("x", "linear"), ("y", "linear"), ("z", "linear"), ("theta", "angular"))  # theta: the yaw about the vertical
SEPARATOR = "@"  # hypothesis label: <object>@<resting face>


def _face_label(value: Any) -> Any:
    """A face key as text: lateral faces by number (YAML ``0:`` is an int), ``top``, ``bottom``."""
    return str(value) if isinstance(value, int) and not isinstance(value, bool) else value


FaceLabel = Annotated[str, BeforeValidator(_face_label)]
Aperture = Annotated[Float, Field(gt=0.0, lt=180.0)]
Elevation = Annotated[Float, Field(ge=0.0, lt=90.0)]


class Frustum(ConfigModel):
    """A pinhole camera's view: full apertures [horizontal, vertical] (degrees, each in (0, 180)), range (m)
    and the largest angle (degrees) between a face's outward normal and the direction to the camera."""

    aperture_deg: tuple[Aperture, Aperture]
    max_range: Positive
    max_incidence_deg: Float = Field(gt=0.0, le=90.0)


class Hemisphere(ConfigModel):
    """``per_ring`` cameras on each ring of elevation (degrees above the table, in [0, 90)) at ``radius_m``
    from ``center`` (m), azimuth 360°·j/per_ring; each looks at ``center``."""

    radius_m: Positive
    elevations_deg: list[Elevation] = Field(min_length=1, max_length=16)
    per_ring: Int = Field(ge=1, le=MAX_VIEWPOINTS)
    center: tuple[Float, Float, Float] = (0.0, 0.0, 0.0)


class TabletopViewpoints(ConfigModel):
    hemisphere: Hemisphere


class Box(ConfigModel):
    """A box of size [w, d, h] (m): lateral faces 0..3 with outward normals +x, +y, −x, −y, then top, bottom."""

    size_m: tuple[Positive, Positive, Positive]


class TallPrism(ConfigModel):
    """A regular prism: lateral faces 0..sides−1 (face k's outward normal at 360°·k/sides), top, bottom."""

    sides: Int = Field(ge=3, le=MAX_SIDES)
    circumradius: Positive
    height: Positive


class SolidObject(ConfigModel):
    """One object class: exactly one shape, the features on its faces and the faces it may rest on."""

    name: Name
    box: Box | None = None
    prism: TallPrism | None = None
    faces: dict[FaceLabel, Annotated[list[Name], Field(max_length=MAX_ITEMS)]]
    rests_on: list[FaceLabel] = Field(min_length=1, max_length=MAX_SIDES + 2)

    @model_validator(mode="after")
    def _one_shape(self) -> SolidObject:
        given = [k for k in ("box", "prism") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of box, prism (got {', '.join(given) or 'none'})")
        return self

    @property
    def shape(self) -> str:
        return "box" if self.box is not None else "prism"


class TabletopLikelihood(ConfigModel):
    """Training (`avp_cli.sensors.tabletop.training`): ``samples`` camera-frame poses per elevation ring ×
    hypothesis (positions uniform on the disc of ``position_radius_m`` about the hemisphere's centre, default
    the trial region's farthest corner from it; z uniform in the trial region's; yaw uniform); EM fits
    1..``max_components`` per feature, by BIC; ``covariance_inflation`` κ tried on the EM covariances."""

    samples: Int = Field(ge=100, le=MAX_SAMPLES)
    max_components: Int = Field(ge=1, le=16)
    position_radius_m: Positive | None = None
    holdout: Float = Field(default=0.25, gt=0.0, le=1.0)
    covariance_inflation: list[Annotated[Float, Field(ge=1.0, le=10.0)]] = Field(
        default=[1.0, 1.5, 2.0], min_length=1, max_length=16
    )


class TabletopSection(ConfigModel):
    """The kind's marker (``tabletop: {}``)."""

    version: Literal[1] = 1


class TabletopConfig(Config):
    """A table-top experiment: the synthetic config's sections with a frustum camera, hemisphere viewpoints,
    solid objects with stable poses and their own likelihood training."""

    tabletop: TabletopSection
    state: State = State(dims=[Dim(name=n, kind=k) for n, k in DIMS])  # type: ignore[arg-type]
    camera: Frustum  # type: ignore[assignment]
    viewpoints: TabletopViewpoints  # type: ignore[assignment]
    objects: list[SolidObject] = Field(max_length=MAX_ITEMS)  # type: ignore[assignment]
    likelihood: TabletopLikelihood  # type: ignore[assignment]

    @property
    def hypotheses(self) -> list[tuple[int, str]]:
        """(object index, resting face) of every hypothesis, object by object in ``rests_on`` order."""
        return [(i, face) for i, o in enumerate(self.objects) for face in o.rests_on]

    @property
    def object_names(self) -> list[str]:
        """The hypotheses' labels ``<object>@<face>`` (the belief's classes)."""
        return [f"{self.objects[i].name}{SEPARATOR}{face}" for i, face in self.hypotheses]

    @property
    def n_viewpoints(self) -> int:
        h = self.viewpoints.hemisphere
        return len(h.elevations_deg) * h.per_ring

    def camera_positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(V, 3) camera positions (m), (V,) ring index, (V,) azimuth (rad); ring by ring."""
        h = self.viewpoints.hemisphere
        e = np.deg2rad(np.repeat(h.elevations_deg, h.per_ring))
        ring = np.repeat(np.arange(len(h.elevations_deg)), h.per_ring)
        az = np.tile(2.0 * np.pi * np.arange(h.per_ring) / h.per_ring, len(h.elevations_deg))
        pos = np.asarray(h.center) + h.radius_m * np.stack(
            [np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.sin(e)], 1
        )
        return pos, ring, az

    def viewpoint_poses(self) -> np.ndarray:
        """(V, 3) [x, y, heading] of the cameras projected on the table (heading towards the centre), for the
        steps CSV and the planners' movement cost."""
        pos, _, az = self.camera_positions()
        return np.column_stack([pos[:, :2], np.mod(az + np.pi, 2.0 * np.pi)])

    def viewpoint_set(self):
        raise NotImplementedError("a table-top config's viewpoints are camera_positions()")


def validated(data: Any, source: str | Path) -> TabletopConfig:
    """`TabletopConfig` of the parsed YAML ``data`` after every check; `UserError` naming ``source`` and the key
    paths (one line per problem)."""
    return validated_as(TabletopConfig, data, source, check, "configs/tabletop.yaml")


def check(cfg: TabletopConfig) -> list[tuple[str, str]]:
    """The cross-field checks: the fixed state, the sensors', the objects' faces and stable poses, the trial
    region, the prior, and that every object stays below the cameras."""
    from avp_cli.sensors.tabletop.geometry import solid

    dims = tuple((d.name, d.kind) for d in cfg.state.dims)
    if dims != DIMS:
        got = _listed(f"{n} ({k})" for n, k in dims)
        why = f"the table-top kind needs exactly x, y, z (linear), theta (angular, the yaw); got {got}"
        return [("state.dims", why)]
    errs = _check_sensors(cfg) + _check_prior(cfg) + _check_trials(cfg) + _check_planner(cfg)
    if not cfg.objects:
        errs.append(("objects", "the object list is empty (at least one object class is required)"))
    names = [o.name for o in cfg.objects]
    errs += [(f"objects[{i}].name", f"duplicate object name '{n}'") for i, n in enumerate(names) if n in names[:i]]
    detected = set(cfg.feature_names)
    radius = cfg.viewpoints.hemisphere.radius_m
    for i, o in enumerate(cfg.objects):
        body = solid(o)
        for face, feats in o.faces.items():
            if face not in body.labels:
                errs.append(
                    (f"objects[{i}].faces.{face}", f"not a face of a {_shape_text(o)} (faces: {_listed(body.labels)})")
                )
            errs += [
                (
                    f"objects[{i}].faces.{face}[{j}]",
                    f"feature '{f}' is not detected by any sensor (detected: {_listed(cfg.feature_names)})",
                )
                for j, f in enumerate(feats)
                if f not in detected
            ]
        if not any(o.faces.values()):
            errs.append((f"objects[{i}].faces", f"object '{o.name}' carries no feature; put one on a face"))
        for j, face in enumerate(o.rests_on):
            if face not in body.labels:
                errs.append(
                    (
                        f"objects[{i}].rests_on[{j}]",
                        f"'{face}' is not a face of a {_shape_text(o)} (faces: {_listed(body.labels)})",
                    )
                )
            elif face in o.rests_on[:j]:
                errs.append((f"objects[{i}].rests_on[{j}]", f"face '{face}' is listed twice"))
        heights = {face: body.height_resting_on(face) for face in o.rests_on if face in body.labels}
        if heights and (height := max(heights.values())) >= radius:
            face = max(heights, key=heights.__getitem__)  # the first tallest stable pose
            why = (
                f"object '{o.name}' resting on face {face} stands {height:.4g} m tall, not below "
                f"viewpoints.hemisphere.radius_m {radius:g}"
            )
            errs.append((f"objects[{i}].{o.shape}", why))
    region = cfg.trials.true_pose_region
    if sorted(region) != ["x", "y", "z"]:
        errs.append(
            (
                "trials.true_pose_region",
                f"needs exactly the keys x, y, z (z: the table's height); got {_listed(region)}",
            )
        )
    else:
        errs += [
            (f"trials.true_pose_region.{k}", f"lower bound {lo} must be below upper bound {hi}")
            for k, (lo, hi) in region.items()
            if not lo < hi
        ]
    return errs


def _shape_text(o: SolidObject) -> str:
    if o.box is not None:
        return "box"
    assert o.prism is not None  # an object is a box or a prism (validated)
    return f"{o.prism.sides}-sided prism"


def training_radius(cfg: TabletopConfig) -> float:
    """The radius (m) of the training disc of positions about the hemisphere's centre."""
    if cfg.likelihood.position_radius_m is not None:
        return float(cfg.likelihood.position_radius_m)
    c, r = cfg.viewpoints.hemisphere.center, cfg.trials.true_pose_region
    return max(math.hypot(x - c[0], y - c[1]) for x in r["x"] for y in r["y"])
