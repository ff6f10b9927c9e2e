"""The YAML of an image experiment (the paper's §VI.B): pydantic models, `load_image_config(path)`, errors.

An image config describes the objects (a rendered tin, or a user's folder of turntable photographs), the
camera, the training views, the SIFT and correspondence settings, the likelihood fit, the "bad viewing
conditions" of test views and the precomputed detection grid; the trial sections (viewpoints, prior, filter,
planner, trials, estimator) are those of `avp_cli.config.schema.Config`, with the same models and accessors.

Degrees appear only in the YAML; accessors return radians and metres. Relative paths (labels, textures, photo
folders) are relative to the config file's directory; every file is checked when the config loads
(`config_files.check_files`). A bad config raises `UserError` with one line per problem:
``<file>: <dotted.key.path>: <what is wrong / allowed>``.
"""

# Long on purpose (≈ 470 lines): one schema, read best beside itself (each model next to the models it nests),
# as `config/schema.py` is for the synthetic kind. (A comment, not the docstring: docs/config.md shows that.)

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, PrivateAttr, ValidationError
from pydantic_core import ErrorDetails

from avp_cli.config.messages import describe
from avp_cli.config.schema import (
    SYNTHETIC_DIMS,
    ConfigModel,
    Dim,
    Estimator,
    FilterConfig,
    Planner,
    Prior,
    State,
    Trials,
    TrialSections,
    Viewpoints,
)
from avp_cli.errors import UserError
from avp_cli.io.yaml_input import read_yaml
from avp_cli.sensors.image.config_files import check_files
from avp_cli.sensors.image.inputs import SHIPPED, file_digest, pattern_problems, texture_digests

Positive = Annotated[float, Field(gt=0.0)]
NonNegative = Annotated[float, Field(ge=0.0)]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]
Range = tuple[float, float]


class Intrinsics(ConfigModel):
    """A pinhole camera: image size (pixels) and focal length (pixels); the principal point is the centre."""

    width: int = Field(ge=16, le=8192)
    height: int = Field(ge=16, le=8192)
    focal_px: Positive


class ImageCamera(ConfigModel):
    """The camera's optical centre ``height_m`` above the table, tilted down by ``pitch_deg``; ``training``
    intrinsics for the training views (and a user's photographs), ``test`` for the running sensor."""

    height_m: Positive
    pitch_deg: float = Field(default=0.0, ge=-60.0, le=60.0)
    training: Intrinsics
    test: Intrinsics


class Tin(ConfigModel):
    """A rendered tin standing on the table: a body cylinder and a lid cylinder (radius + overhang) on top.

    The label (a grey PNG) wraps the body between ``label_bottom_m`` and ``label_top_m``; its column 0 (the
    seam) sits at object azimuth ``label_seam_deg``, its columns running counter-clockwise seen from above.
    ``body_grey``/``lid_grey`` are the albedos (0..1) of the bare metal and the lid."""

    radius_m: Positive
    body_height_m: Positive
    lid_height_m: NonNegative = 0.01
    lid_overhang_m: NonNegative = 0.002
    label: str
    label_bottom_m: NonNegative
    label_top_m: Positive
    label_seam_deg: float = 0.0
    body_grey: Unit = 0.55
    lid_grey: Unit = 0.45


class ImageFolder(ConfigModel):
    """A user's turntable photographs of one object, taken from ``distance_m`` with the training intrinsics.

    ``azimuths_deg`` lists the azimuth of each image (the files of ``dir`` in name order, or the names
    ``pattern`` formats, e.g. ``view_{azimuth:03.0f}.png``); without it the azimuths are the training views'
    (``training.views`` evenly spaced from 0°), formatted into ``pattern``."""

    dir: str
    azimuths_deg: list[float] | None = None
    pattern: str | None = None
    distance_m: Positive


class TestPhotos(ConfigModel):
    """A photographed object's test views, the running sensor's detection grid: one photograph per grid cell
    (each azimuth and distance of ``detection``), taken with the ``camera.test`` intrinsics under the
    conditions the trials are to see, named by ``pattern`` from the cell's ``{azimuth}`` (degrees) and
    ``{distance}`` (m), e.g. ``test_{azimuth:05.1f}_{distance:.2f}.png``. Every condition variant of the
    grid uses the same photographs."""

    dir: str
    pattern: str


class ImageObject(ConfigModel):
    """One object class: exactly one of ``tin`` (rendered) or ``images`` (a user's photographs); a
    photographed object runs in trials with ``test_images``."""

    name: str
    tin: Tin | None = None
    images: ImageFolder | None = None
    test_images: TestPhotos | None = None


class Lighting(ConfigModel):
    """A distant light in the camera frame: azimuth (0° = from the camera, positive to its left) and
    elevation (degrees), diffuse and ambient strengths (Lambertian shading)."""

    azimuth_deg: float = 0.0
    elevation_deg: float = Field(default=30.0, ge=-90.0, le=90.0)
    diffuse: NonNegative = 0.75
    ambient: NonNegative = 0.3


class Training(ConfigModel):
    """``views`` training views evenly spaced in azimuth (the paper: 36, 10° steps) from ``distance_m``,
    lit by ``light``, with Gaussian pixel noise of ``noise_std`` grey levels, on a plain backdrop."""

    views: int = Field(default=36, ge=4, le=720)
    distance_m: Positive
    light: Lighting = Lighting()
    noise_std: NonNegative = 1.0
    backdrop_grey: Unit = 0.3


class Features(ConfigModel):
    """SIFT (``cv2.SIFT_create``) and the grouping into physical features and feature types.

    ``surface_tolerance_m``: two keypoints of neighbouring rendered views are the same physical feature when
    their back-projected surface points are this close (and their descriptors within
    ``descriptor_max_distance``, mutual nearest neighbours); ``ratio`` (Lowe) and ``ransac_px`` (the
    epipolar check) serve photographs. ``type_distance`` cuts the average-linkage tree of the mean
    descriptors (one per physical feature) into feature types; ``match_ratio`` is the test-time ratio test
    (nearest database keypoint against the nearest of another type)."""

    n_octave_layers: int = Field(default=3, ge=1, le=8)
    contrast_threshold: Positive = 0.04
    edge_threshold: Positive = 10.0
    sigma: Positive = 1.6
    surface_tolerance_m: Positive = 0.003
    descriptor_max_distance: Positive = 300.0
    ratio: float = Field(default=0.8, gt=0.0, le=1.0)
    ransac_px: Positive = 3.0
    type_distance: Positive = 180.0
    match_ratio: float = Field(default=0.8, gt=0.0, le=1.0)


class MinStd(ConfigModel):
    """Floors of the fitted standard deviations: azimuth (degrees), lateral offset (m), log keypoint size."""

    azimuth_deg: Positive = 3.0
    lateral_m: Positive = 0.001
    log_size: Positive = 0.15


class ImageLikelihood(ConfigModel):
    """Per feature type and class, EM (scikit-learn) fits up to ``max_components`` components over (azimuth,
    lateral offset, log size); ``min_std`` floors their spread. ``calibration_views`` degraded renders per
    tin (other azimuths and seeds than the detection grid) measure the detection probability and clutter
    rate per type, shrunk towards the global rates by ``shrinkage`` pseudo-counts. Without a rendered object
    (photographs only) the rates are ``detection_probability`` and ``clutter_per_view`` false matches per
    view, shared among the types by their numbers of keypoints."""

    max_components: int = Field(default=3, ge=1, le=16)
    min_std: MinStd = MinStd()
    calibration_views: int = Field(default=24, ge=1, le=720)
    shrinkage: Positive = 10.0
    detection_probability: float = Field(default=0.2, gt=0.0, le=1.0)
    clutter_per_view: Positive = 5.0


class Occluder(ConfigModel):
    """A textured card standing upright beside the object, fixed to it (so it persists over a trial's views):
    width and height (m) and its gap from the object's surface (m), each drawn uniformly from its range;
    ``texture`` a grey image file (default: the shipped data/labels/occluder.png)."""

    width_m: Range = (0.03, 0.06)
    height_m: Range = (0.05, 0.12)
    gap_m: Range = (0.01, 0.04)
    texture: str | None = None


class Degradation(ConfigModel):
    """The bad viewing conditions of test views: each quantity drawn uniformly from its range once per
    condition variant. A cluttered photograph backdrop (``backdrop``, the image file ``backdrop_texture``,
    default the shipped data/labels/backdrop.png, defocused by ``backdrop_blur_px``: it stands far behind the
    object) and one occluding card per variant."""

    light_azimuth_deg: Range = (-70.0, 70.0)
    light_elevation_deg: Range = (5.0, 60.0)
    diffuse: Range = (0.4, 0.8)
    ambient: Range = (0.1, 0.25)
    blur_px: Range = (0.8, 1.8)
    noise_std: Range = (3.0, 8.0)
    backdrop: bool = True
    backdrop_texture: str | None = None
    backdrop_blur_px: Range = (2.0, 4.0)
    occluder: Occluder | None = Occluder()


class DetectionGrid(ConfigModel):
    """Real detections precomputed on relative poses: azimuths every ``azimuth_step_deg`` from
    ``azimuth_offset_deg`` (off the training azimuths) × ``distances_m`` × ``variants`` condition variants,
    cached under data/detections/."""

    azimuth_step_deg: float = Field(default=2.5, gt=0.0, le=90.0)
    azimuth_offset_deg: float = 1.25
    distances_m: list[Positive] = Field(min_length=1)
    variants: int = Field(default=2, ge=1, le=64)


class Running(ConfigModel):
    """The running sensor's viewing conditions beyond the grid's renders: each real match of a view is
    reported with probability ``kept_matches`` (independently, from the trial's stream) — the paper's "very
    few features due to bad viewing conditions". It scales the correct and the false matches alike, so the
    likelihood of a match keeps its shape (the factor cancels in Bayes' rule); the planner's predicted
    detection probabilities are scaled by it."""

    kept_matches: float = Field(default=1.0, gt=0.0, le=1.0)


class ImagePlanning(ConfigModel):
    """The ``sparse_expected_entropy`` criterion (`avp_cli.planning.sparse_expected_entropy`): types predicted
    with probability ≤ ``type_epsilon`` are left out, at most ``max_types`` per candidate view enter; the
    belief's ``belief_components`` heaviest components per class and the ``product_components`` heaviest
    products per class of each predicted posterior are kept. ``stop_weight`` (nats): the score also rewards
    the chance that the next view stops the trial (κ of the module's step 4; 0: the expected entropy alone)."""

    type_epsilon: float = Field(default=0.005, ge=0.0, lt=1.0)
    max_types: int = Field(default=16, ge=1, le=1024)
    belief_components: int = Field(default=8, ge=1, le=64)
    product_components: int = Field(default=6, ge=1, le=256)
    stop_weight: float = Field(default=0.0, ge=0.0)


class ImageConfig(ConfigModel, TrialSections):
    """A whole image experiment. The trial sections are `Config`'s models, their accessors `TrialSections`'."""

    config_version: Literal[1]
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    seed: int = Field(ge=0)
    state: State = State(dims=[Dim(name=n, kind=k) for n, k in SYNTHETIC_DIMS])
    camera: ImageCamera
    objects: list[ImageObject] = Field(min_length=1)
    training: Training
    features: Features = Features()
    likelihood: ImageLikelihood = ImageLikelihood()
    test: Degradation = Degradation()
    detection: DetectionGrid
    viewpoints: Viewpoints
    prior: Prior
    filter: FilterConfig = FilterConfig()
    planner: Planner = Planner(criterion="sparse_expected_entropy")
    planning: ImagePlanning = ImagePlanning()
    running: Running = Running()
    trials: Trials
    estimator: Estimator = Estimator()
    workers: int = Field(default=2, ge=1, le=64)  # processes building the database and the grid (no effect on results)

    _source: Path = PrivateAttr(default=Path("<config>"))

    @property
    def source(self) -> Path:
        """The config file this was loaded from (names it in error messages)."""
        return self._source

    def path(self, value: str) -> Path:
        """A path of the config (label, photo folder) resolved against the config file's directory."""
        p = Path(value).expanduser()
        return p if p.is_absolute() else self._source.resolve().parent / p

    def texture_path(self, name: str) -> Path:
        """The file of texture `name` (``backdrop``, ``occluder``): its config key's path, else the shipped one."""
        value = self.test.backdrop_texture if name == "backdrop" else getattr(self.test.occluder, "texture", None)
        return SHIPPED / f"{name}.png" if value is None else self.path(value)

    @property
    def training_azimuths(self) -> np.ndarray:
        """(V,) training azimuths (rad), evenly spaced from 0."""
        return 2.0 * np.pi * np.arange(self.training.views) / self.training.views

    def _hash(self, keys: tuple[str, ...], extra: dict[str, Any] | None = None) -> str:
        d = self.model_dump(mode="json")
        for o in d["objects"]:  # a key added later counts only when set: the hashes of older configs stay
            if o.get("test_images") is None:
                o.pop("test_images", None)
        d["test"].pop("backdrop_texture")  # the textures count by their bytes, not their paths
        if d["test"]["occluder"] is not None:
            d["test"]["occluder"].pop("texture")
        payload = {k: d[k] for k in keys}
        payload["files"] = {str(i): _file_digest(self, o) for i, o in enumerate(self.objects)}
        textures = texture_digests(self)
        if textures:  # only textures whose bytes differ from the shipped ones: the older configs' hashes stay
            payload["textures"] = textures
        payload.update(extra or {})
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def likelihood_hash(self) -> str:
        """sha256 hex of what the feature database and likelihoods depend on (seed, camera, objects and the
        contents of their label or photo files, training, features, likelihood, test conditions and the bytes of
        their textures (`inputs.texture_digests`), and the detection grid's distances, whose range the
        calibration views span)."""
        return self._hash(
            ("seed", "camera", "objects", "training", "features", "likelihood", "test"),
            {"calibration_distances": self.detection.distances_m},
        )

    def grid_hash(self) -> str:
        """sha256 hex of what the detection grid depends on: the feature database's settings (seed, camera,
        objects and their files, training, features), the test conditions and their textures' bytes, and the
        grid's own; not the
        likelihood fit or its calibration, which read the database but do not change it."""
        return self._hash(("seed", "camera", "objects", "training", "features", "test", "detection"))


def _file_digest(cfg: ImageConfig, obj: ImageObject) -> str:
    """sha256 of an object's label PNG or of its photo folders' files (names and bytes); '' if unreadable
    (loading the files reports the problem)."""
    if obj.tin is not None:
        return file_digest([cfg.path(obj.tin.label)])
    return file_digest(
        [],
        [
            (d, cfg.path(d))
            for d in ([] if obj.images is None else [obj.images.dir])
            + ([] if obj.test_images is None else [obj.test_images.dir])
        ],
    )


# ---- loading and error messages ---------------------------------------------------------------------------
def _format(err: ErrorDetails) -> tuple[str, str]:
    """(dotted key path, message) of one pydantic error of `ImageConfig` (`avp_cli.config.messages`)."""
    return describe(err, ImageConfig)


def _check(cfg: ImageConfig) -> list[tuple[str, str]]:
    """Cross-field checks: (dotted path, message) pairs."""
    errs: list[tuple[str, str]] = []
    dims = tuple((d.name, d.kind) for d in cfg.state.dims)
    if dims != SYNTHETIC_DIMS:
        errs.append(
            (
                "state.dims",
                "the image sensor needs exactly the dims x (linear), y (linear), theta (angular) in this order",
            )
        )
        return errs
    for i, o in enumerate(cfg.objects):
        where = f"objects[{i}]"
        if o.name in [p.name for p in cfg.objects[:i]]:
            errs.append((f"{where}.name", f"duplicate object name '{o.name}' (object names must be unique)"))
        if (o.tin is None) == (o.images is None):
            errs.append((where, "needs exactly one of 'tin' (a rendered tin) or 'images' (a folder of photographs)"))
        if o.tin is not None:
            t = o.tin
            if not t.label_bottom_m < t.label_top_m <= t.body_height_m:
                errs.append(
                    (
                        f"{where}.tin.label_top_m",
                        f"the label band must satisfy label_bottom_m "
                        f"({t.label_bottom_m}) < label_top_m ({t.label_top_m}) <= body_height_m "
                        f"({t.body_height_m})",
                    )
                )
        if o.images is not None:
            im = o.images
            if im.azimuths_deg is None and im.pattern is None:
                errs.append(
                    (
                        f"{where}.images",
                        "needs 'azimuths_deg' (one per image file of dir, in name "
                        "order), 'pattern' (file names formatted from {azimuth}), or both",
                    )
                )
            if im.pattern is not None:
                errs += [(f"{where}.images.pattern", m) for m in pattern_problems(im.pattern, ("azimuth",))]
            if im.azimuths_deg is not None and len(im.azimuths_deg) < 2:
                errs.append((f"{where}.images.azimuths_deg", "needs at least 2 azimuths"))
            elif im.azimuths_deg is not None and len(set(np.round(np.mod(im.azimuths_deg, 360.0), 9))) < len(
                im.azimuths_deg
            ):
                errs.append((f"{where}.images.azimuths_deg", "an azimuth is listed twice (mod 360°)"))
        if o.test_images is not None:
            if o.images is None:
                errs.append(
                    (f"{where}.test_images", "is for a photographed object (images:); a tin's test views are rendered")
                )
            errs += [
                (f"{where}.test_images.pattern", m)
                for m in pattern_problems(o.test_images.pattern, ("azimuth", "distance"))
            ]
    for name, value in cfg.test.model_dump().items():
        if isinstance(value, list | tuple) and len(value) == 2 and not value[0] <= value[1]:
            errs.append((f"test.{name}", f"lower bound {value[0]} must not exceed upper bound {value[1]}"))
    if cfg.test.occluder is not None:
        for name, (lo, hi) in cfg.test.occluder.model_dump(exclude={"texture"}).items():
            if not 0 <= lo <= hi:
                errs.append((f"test.occluder.{name}", f"needs 0 <= lower bound <= upper bound (got [{lo}, {hi}])"))
    dist = cfg.detection.distances_m
    if sorted(dist) != dist or len(set(dist)) != len(dist):
        errs.append(("detection.distances_m", f"must be strictly increasing (got {dist})"))
    n_az = 360.0 / cfg.detection.azimuth_step_deg
    if abs(n_az - round(n_az)) > 1e-9:
        errs.append(("detection.azimuth_step_deg", f"must divide 360 (got {cfg.detection.azimuth_step_deg})"))
    linear = [n for n, k in SYNTHETIC_DIMS if k == "linear"]
    region = cfg.trials.true_pose_region
    if sorted(region) != sorted(linear):
        errs.append(("trials.true_pose_region", f"needs exactly the keys {', '.join(linear)}"))
    if cfg.planner.criterion != "sparse_expected_entropy":
        errs.append(
            (
                "planner.criterion",
                f"the image experiment plans with sparse_expected_entropy (got "
                f"{cfg.planner.criterion!r}): the paper's estimated observation is empty with thousands of "
                "rarely matched feature types",
            )
        )
    if cfg.estimator.kind != "gmm":
        errs.append(
            ("estimator.kind", f"the image experiment runs the gmm estimator only (got {cfg.estimator.kind!r})")
        )
    if cfg.filter.negative_information:
        errs.append(
            ("filter.negative_information", "the image filter multiplies in matches only (eq. 4); set it to false")
        )
    for where, values in (("prior.mean", cfg.prior.mean), ("prior.std", cfg.prior.std)):
        if sorted(values) != sorted(cfg.dim_names):
            errs.append((where, f"needs exactly the dims {', '.join(cfg.dim_names)} as keys"))
    return errs


def image_validated(data: Any, source: str | Path) -> ImageConfig:
    """`ImageConfig` of parsed YAML ``data`` after every check; `UserError` naming ``source`` and key paths.
    Relative paths of the config resolve against ``source``'s directory."""
    if not isinstance(data, dict):
        raise UserError(f"{source}: <top level>: the config must be a mapping of keys (see configs/jam_tin.yaml)")
    try:
        cfg = ImageConfig.model_validate(data)
    except ValidationError as exc:
        raise UserError("\n".join(": ".join((str(source), *_format(e))) for e in exc.errors())) from None
    errs = _check(cfg)
    if errs:
        raise UserError("\n".join(f"{source}: {p}: {m}" for p, m in errs))
    cfg._source = Path(source)
    check_files(cfg)
    return cfg


def load_image_config(path: str | Path) -> ImageConfig:
    """Read (`avp_cli.io.yaml_input.read_yaml`: repeated keys, alias bombs and oversized files refused) and
    validate an image-experiment YAML. Raises `UserError` (one line per problem, naming the file and the key
    path)."""
    return image_validated(read_yaml(path, "config file"), Path(path))
