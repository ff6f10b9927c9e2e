"""YAML experiment configs: pydantic v2 models, `load_config(path)`, readable errors.

Degrees appear only in the YAML; every accessor on `Config` returns radians and metres. A bad config raises
`avp_cli.errors.UserError` with one line per problem: ``<file>: <dotted.key.path>: <what is wrong /
allowed>``.

Beyond each key's own range: every number is finite (no ``.nan`` or ``.inf``) and at most `MAX_MAGNITUDE`
in size, ``true``/``false`` never stand for a number, names are 1–64 letters, digits, ``_ . -``, sizes have
upper bounds (the ``MAX_*`` constants: far above any real experiment, low enough that a typo cannot ask for
terabytes), and the cross-field checks of `avp_cli.config.checks` refuse geometry that cannot work. The YAML
itself is read by `avp_cli.io.yaml_input.read_yaml` (no repeated keys, no alias bombs).
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated, Any, Literal, Protocol

import numpy as np
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    model_serializer,
    model_validator,
)

from avp_cli.planning import methods
from avp_cli.planning.search import SEARCHES

CRITERIA = methods.criterion_names()  # every planner criterion of any estimator (the registry's)
STRATEGIES = methods.STRATEGIES
ESTIMATOR_KINDS = methods.estimator_names()
SYNTHETIC_DIMS: tuple[tuple[str, Literal["linear", "angular"]], ...] = (
    ("x", "linear"),
    ("y", "linear"),
    ("theta", "angular"),
)

# ---- bounds -----------------------------------------------------------------------------------------------
MAX_MAGNITUDE = 1.0e6  # any number (metres, degrees, nats): squares and products stay far from overflow
MAX_TRIALS = 1_000_000  # trials.count (Table I: 1000)
MAX_VIEWS = 1_000  # trials.max_views (Table I: 20)
MAX_THRESHOLDS = 16  # trials.stop.angular_std_deg entries (Table I: 2)
MAX_SAMPLES = 2_000_000  # likelihood.samples (octagon: 40 000; memory ≈ 200 bytes per sample)
MAX_PARTICLES = 100_000  # estimator.count, per class
MAX_MC_SAMPLES = 100_000  # planner.mc_samples
MAX_VIEWPOINTS = 360  # viewpoints.ring.count, viewpoints.circle.count, len(viewpoints.poses)
MAX_SIDES = 64  # objects[].prism.sides
MAX_ITEMS = 64  # objects, sensors, features of one sensor, features on one face
MAX_FILTER_COMPONENTS = 1_000  # filter.max_components, per class
MIN_PRIOR_STD = 1.0e-3  # prior.std (m or degrees): narrower is a singular covariance in practice
NAME_PATTERN = re.compile(r"[\w.-]{1,64}")


def _not_bool(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError("a number is required, not true/false")
    return value


def _name(value: str) -> str:
    if not NAME_PATTERN.fullmatch(value):
        raise ValueError("a name is 1 to 64 letters, digits, '_', '.' or '-'")
    return value


_NO_BOOL = BeforeValidator(_not_bool)
Int = Annotated[int, _NO_BOOL]
Float = Annotated[float, _NO_BOOL, Field(ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE)]
Name = Annotated[str, AfterValidator(_name)]
Probability = Annotated[Float, Field(ge=0.0, le=1.0)]
Positive = Annotated[Float, Field(gt=0.0)]
Range = tuple[Float, Float]


class ConfigModel(BaseModel):
    """The base of every config model (any kind's): unknown keys, ``.nan`` and ``.inf`` are refused."""

    model_config = ConfigDict(extra="forbid", strict=False, allow_inf_nan=False)


class Dim(ConfigModel):
    """One continuous state dimension: ``linear`` (metres) or ``angular`` (degrees in YAML, radians
    inside).
    """

    name: Name
    kind: Literal["linear", "angular"]


class State(ConfigModel):
    """The continuous part of the state, shared by every object class."""

    dims: list[Dim] = Field(max_length=MAX_ITEMS)


class SensorConfig(ConfigModel):
    """A binary feature detector: reports each feature type in ``detects`` with ``detection_probability``
    when visible, with ``false_positive_probability`` when not."""

    name: Name
    detects: list[Name] = Field(min_length=1, max_length=MAX_ITEMS)
    detection_probability: Probability
    false_positive_probability: Probability


class Camera(ConfigModel):
    """View cone (full aperture, degrees, in (0, 180)), range (m) and the largest angle (degrees) between a
    face's outward normal and the direction to the camera at which the face is still seen."""

    aperture_deg: Float = Field(gt=0.0, lt=180.0)
    max_range: Positive
    max_incidence_deg: Float = Field(gt=0.0, le=90.0)


class Ring(ConfigModel):
    """``count`` viewpoints evenly spaced on a circle; viewpoint 0 at angle 0; each looks at the centre. At
    least 2: the random baseline moves to another viewpoint, a planner chooses among them."""

    count: Int = Field(ge=2, le=MAX_VIEWPOINTS)
    radius: Positive
    center: Range = (0.0, 0.0)


class Circle(ConfigModel):
    """``count`` candidate poses on a circle or on an arc of it (``arc_deg`` [start, end], degrees
    counter-clockwise from +x; a full turn spaces them 360°/count apart, a shorter arc puts the first and last
    candidates at its ends), each looking at ``look_at`` (default ``center``). At least 2."""

    count: Int = Field(ge=2, le=MAX_VIEWPOINTS)
    radius: Positive
    center: Range = (0.0, 0.0)
    arc_deg: Range = (0.0, 360.0)
    look_at: Range | None = None

    @model_validator(mode="after")
    def _arc(self) -> Circle:
        start, end = self.arc_deg
        if not start < end <= start + 360.0:
            raise ValueError(f"arc_deg [{start:g}, {end:g}] needs start < end <= start + 360")
        return self


class Pose(ConfigModel):
    """One camera pose: position (m) and heading (degrees, counter-clockwise from +x)."""

    x: Float
    y: Float
    heading_deg: Float


VIEWPOINT_KINDS = ("ring", "circle", "poses")


class Viewpoints(ConfigModel):
    """The candidate camera poses: exactly one of ``ring`` (the paper's), ``circle`` (a circle or an arc) or
    ``poses`` (an explicit list, at least 2); see `avp_cli.config.viewpoints`."""

    ring: Ring | None = None
    circle: Circle | None = None
    poses: list[Pose] | None = Field(default=None, min_length=2, max_length=MAX_VIEWPOINTS)

    @model_validator(mode="after")
    def _exactly_one(self) -> Viewpoints:
        given = [k for k in VIEWPOINT_KINDS if getattr(self, k) is not None]
        if len(given) != 1:
            got = ", ".join(given) if given else "none"
            raise ValueError(f"give exactly one of {', '.join(VIEWPOINT_KINDS)} (got {got})")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in VIEWPOINT_KINDS if getattr(self, k) is not None)

    @model_serializer(mode="wrap")
    def _given_only(self, handler) -> dict[str, Any]:
        """Only the kind given (the resolved YAML and the training hash show no empty alternatives)."""
        return {k: v for k, v in handler(self).items() if v is not None}


class Prism(ConfigModel):
    """A regular prism seen from above: ``sides`` faces, circumradius in metres."""

    sides: Int = Field(ge=3, le=MAX_SIDES)
    circumradius: Positive


class ObjectConfig(ConfigModel):
    """One object class. ``faces`` maps face index (0..sides-1) to the feature names on that face; face k's
    outward normal points along theta + k·360°/sides. At least one face carries a feature."""

    name: Name
    prism: Prism
    faces: dict[Int, Annotated[list[Name], Field(max_length=MAX_ITEMS)]]


LIKELIHOOD_FRAMES = ("viewpoint", "camera")
#: covariance_inflation when the key is not given, per frame (the viewpoint frame's is the paper's)
DEFAULT_INFLATION = {"viewpoint": [1.0], "camera": [1.0, 1.5, 2.0, 3.0]}


class LikelihoodConfig(ConfigModel):
    """Offline training (`avp_cli.sensors.synthetic.training`): ``samples`` (state, viewpoint) pairs per fitted
    mixture; EM fits 1..``max_components`` components, chosen by BIC.

    ``frame`` (added key): ``viewpoint`` — the paper's: states uniform in ``region`` (linear dims, metres) ×
    [0°, 360°) seen from every candidate viewpoint; ``camera`` (the default) — relative poses of an object
    placed about the centre of ``trials.true_pose_region`` (normal, ``position_std`` metres per linear dim,
    kept inside ``region``; θ uniform) and a camera drawn from the viewpoint set's support, fitted once per
    object × feature in the camera frame and moved exactly to every candidate pose.
    ``holdout`` (added key) is the share of extra samples drawn for the calibration figures.
    ``covariance_inflation`` (added key): factors κ ≥ 1 tried on the EM covariances, the one fitting the
    visibility indicator best kept; default [1.0] in the viewpoint frame (the paper's EM covariances as
    fitted), [1, 1.5, 2, 3] in the camera frame — wider likelihoods fit the indicator's plateau better but
    carry less information per detection."""

    samples: Int = Field(ge=100, le=MAX_SAMPLES)
    region: dict[str, Range]
    max_components: Int = Field(ge=1, le=16)
    frame: Literal[LIKELIHOOD_FRAMES] = "camera"  # type: ignore[valid-type]
    position_std: Positive = 1.5
    holdout: Float = Field(default=0.25, gt=0.0, le=1.0)
    covariance_inflation: list[Annotated[Float, Field(ge=1.0, le=10.0)]] | None = Field(
        default=None, min_length=1, max_length=16
    )

    @model_validator(mode="after")
    def _default_inflation(self) -> LikelihoodConfig:
        if self.covariance_inflation is None:
            self.covariance_inflation = list(DEFAULT_INFLATION[self.frame])
        return self


class Prior(ConfigModel):
    """Initial belief per class: mean and std per dimension (degrees for angles). ``angular_components``
    (added key): when an angular std is ≥ 60°, the angular part is that many components spread evenly around
    the circle (a "uniform" angle is badly served by one wide Gaussian)."""

    mean: dict[str, Float]
    std: dict[str, Annotated[Float, Field(ge=MIN_PRIOR_STD)]]
    angular_components: Int = Field(default=8, ge=2, le=64)


class FilterConfig(ConfigModel):
    """Mixture reduction after each real update (paper §IV.D). ``negative_information`` (added key): also
    multiply in 1 − P(f | q, a) for every feature not detected (`avp_cli.filtering.negative`); false is the paper's."""

    max_components: Int = Field(default=20, ge=1, le=MAX_FILTER_COMPONENTS)
    prune_below: Float = Field(default=1.0e-4, ge=0.0, lt=1.0)
    merge_distance: Positive = 0.5
    negative_information: bool = False


class Planner(ConfigModel):
    """Next-best-view criterion (eq. 13; ``parzen``: particles only), revisit penalty (nats per earlier visit) and
    added keys: ``mc_samples`` (``mutual_information``'s belief samples on the GMM), ``movement_cost`` (nats per
    metre of straight-line travel), ``enumerated_features`` / ``outcome_epsilon`` (``expected_entropy``: most
    features enumerated per candidate; p ≤ ε or ≥ 1 − ε not), ``lookahead_candidates`` (first viewpoints the
    lookahead tries), ``search*`` (which candidates are scored: `avp_cli.planning.search`)."""

    criterion: Literal[CRITERIA] = "merged_upper_bound"  # type: ignore[valid-type]
    revisit_penalty: Float = Field(default=1.0, ge=0.0)
    mc_samples: Int = Field(default=200, ge=1, le=MAX_MC_SAMPLES)
    movement_cost: Float = Field(default=0.0, ge=0.0)
    enumerated_features: Int = Field(default=6, ge=1, le=12)
    outcome_epsilon: Float = Field(default=1.0e-3, ge=0.0, lt=0.5)
    lookahead_candidates: Int = Field(default=12, ge=1, le=MAX_VIEWPOINTS)
    search: Literal[SEARCHES] = "exhaustive"  # type: ignore[valid-type]
    search_cells: Int | None = Field(default=None, ge=1, le=MAX_VIEWPOINTS)  # default √(search_refine · V)
    search_refine: Int = Field(default=2, ge=1, le=MAX_VIEWPOINTS)


class Stop(ConfigModel):
    """Stop when every angular std of the merged posterior (degrees, one experiment per threshold) is below
    the threshold and the best class probability reaches ``class_probability``."""

    angular_std_deg: list[Positive] = Field(min_length=1, max_length=MAX_THRESHOLDS)
    class_probability: Float = Field(default=0.95, gt=0.0, le=1.0)


class Trials(ConfigModel):
    """Monte Carlo trials: true poses uniform in ``true_pose_region`` (linear dims, metres), angles uniform."""

    count: Int = Field(ge=1, le=MAX_TRIALS)
    true_pose_region: dict[str, Range]
    max_views: Int = Field(ge=1, le=MAX_VIEWS)
    stop: Stop
    strategies: list[Literal[STRATEGIES]] = Field(min_length=1, max_length=8)  # type: ignore[valid-type]


class Estimator(ConfigModel):
    """State estimator (added key): ``gmm`` (the paper's) or ``particles`` with ``count`` particles per class.
    ``point``: the pose reported for the most probable class, ``mean`` (its merged mean, eq. 9: the least-squares
    estimate) or ``mode`` (the maximum of its density, the paper's); see docs/estimate.md."""

    kind: Literal[ESTIMATOR_KINDS] = "gmm"  # type: ignore[valid-type]
    count: Int = Field(default=5000, ge=1, le=MAX_PARTICLES)
    point: Literal["mean", "mode"] = "mean"


class _Named(Protocol):
    @property
    def name(self) -> str: ...


class TrialSections:
    """The accessors of the sections every kind's config shares (``state``, ``objects``, ``viewpoints``,
    ``prior``, ``trials``), in radians and metres: mixed into `Config` and into each kind's config model."""

    if TYPE_CHECKING:  # the fields of the models it is mixed into (declared here they would become fields)
        state: State
        objects: Sequence[_Named]
        viewpoints: Viewpoints
        prior: Prior
        trials: Trials

        def model_dump(self, *, mode: str = ...) -> dict[str, Any]: ...

    @property
    def dim_names(self) -> list[str]:
        return [d.name for d in self.state.dims]

    @property
    def periodic(self) -> np.ndarray:
        """(D,) bool: True for angular dims."""
        return np.array([d.kind == "angular" for d in self.state.dims], dtype=bool)

    @property
    def object_names(self) -> list[str]:
        return [o.name for o in self.objects]

    def viewpoint_set(self):
        """The candidate camera poses and their support (`avp_cli.config.viewpoints.ViewpointSet`)."""
        from avp_cli.config.viewpoints import viewpoint_set

        return viewpoint_set(self.viewpoints)

    def viewpoint_poses(self) -> np.ndarray:
        """(V, 3) candidate camera poses [x (m), y (m), heading (rad, in [0, 2π))] (`avp_cli.config.viewpoints`)."""
        return self.viewpoint_set().poses

    @property
    def n_viewpoints(self) -> int:
        """V, the number of candidate viewpoints."""
        v = self.viewpoints
        if v.ring:
            return v.ring.count
        if v.circle:
            return v.circle.count
        assert v.poses is not None  # exactly one of ring, circle, poses (`Viewpoints`)
        return len(v.poses)

    def _in_radians(self, values: dict[str, float]) -> np.ndarray:
        v = np.array([values[n] for n in self.dim_names], dtype=float)
        return np.where(self.periodic, np.deg2rad(v), v)

    def prior_mixture(self):
        """The configured prior of one class as a normalized `GaussianMixture` (radians for angles).

        Angular dims with std ≥ 60° become ``prior.angular_components`` components centred at 2πk/K, each
        with std = the spacing 2π/K, weighted by the wrapped-normal density of the configured mean/std at
        the centres; the components are the Cartesian product over such dims. Otherwise a single Gaussian.
        """
        from avp_cli.core.mixture import GaussianMixture

        mean, std = self._in_radians(self.prior.mean), self._in_radians(self.prior.std)
        wide = self.periodic & (std >= np.deg2rad(60.0))
        K = self.prior.angular_components
        centres = 2.0 * np.pi * np.arange(K) / K
        # per wide dim: (K,) log weights of the wrapped normal at the centres
        grids = [np.zeros(1)] * len(mean)
        logw = [np.zeros(1)] * len(mean)
        for d in np.flatnonzero(wide):  # loop over (at most a few) angular dims, not components
            shifts = 2.0 * np.pi * np.arange(-4, 5)
            diff = centres[:, None] - mean[d] + shifts[None, :]
            dens = np.exp(-0.5 * (diff / std[d]) ** 2).sum(axis=1)
            grids[d] = centres
            logw[d] = np.log(dens)
        mesh = np.meshgrid(*grids, indexing="ij")
        offsets = np.stack([m.ravel() for m in mesh], axis=1)  # (M, D)
        means = np.where(wide, offsets, mean)
        lw = sum(np.meshgrid(*logw, indexing="ij")).ravel()
        w = np.exp(lw - lw.max())
        w /= w.sum()
        sd = np.where(wide, 2.0 * np.pi / K, std)
        covs = np.broadcast_to(np.diag(sd**2), (len(w), len(mean), len(mean))).copy()
        means = np.where(self.periodic, np.mod(means, 2.0 * np.pi), means)
        return GaussianMixture(w, means, covs, periodic=self.periodic)

    def resolved_yaml(self) -> str:
        """The config with every default filled in, as YAML."""
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)


class Config(ConfigModel, TrialSections):
    """A whole synthetic experiment. Accessors (those of `TrialSections` too) convert to radians and metres."""

    config_version: Annotated[Literal[1], _NO_BOOL]
    name: Name
    seed: Int = Field(ge=0)
    state: State
    sensors: list[SensorConfig] = Field(max_length=MAX_ITEMS)
    camera: Camera
    viewpoints: Viewpoints
    objects: list[ObjectConfig] = Field(max_length=MAX_ITEMS)
    likelihood: LikelihoodConfig
    prior: Prior
    filter: FilterConfig = FilterConfig()
    planner: Planner = Planner()
    trials: Trials
    estimator: Estimator = Estimator()

    # ---- derived quantities (radians, metres) -------------------------------------------------------------
    @property
    def feature_names(self) -> list[str]:
        """All feature types, in sensor order then ``detects`` order."""
        return [f for s in self.sensors for f in s.detects]

    @property
    def detection_probability(self) -> np.ndarray:
        """(F,) detection probability of each feature (its sensor's)."""
        return np.array([s.detection_probability for s in self.sensors for _ in s.detects])

    @property
    def false_positive_probability(self) -> np.ndarray:
        """(F,) false-positive probability of each feature (its sensor's)."""
        return np.array([s.false_positive_probability for s in self.sensors for _ in s.detects])

    def _training_dict(self) -> dict[str, Any]:
        d = self.model_dump(mode="json")
        keys = ("seed", "state", "sensors", "camera", "viewpoints", "objects", "likelihood")
        return {k: d[k] for k in keys} | {"true_pose_region": d["trials"]["true_pose_region"]}

    def likelihood_hash(self) -> str:
        """sha256 hex of the canonical JSON of what training depends on (seed, state, sensors, camera,
        viewpoints, objects, likelihood, and trials.true_pose_region: the camera frame samples about it and
        every file's fidelity figures are measured in it) — not the rest of trials, filter, planner or
        prior."""
        text = json.dumps(self._training_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()
