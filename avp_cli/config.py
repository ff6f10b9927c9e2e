"""YAML experiment configs (issue 3 §1): pydantic v2 models, `load_config(path)`, readable errors.

Degrees appear only in the YAML; every accessor on `Config` returns radians and metres. A bad config raises
`avp_cli.errors.UserError` with one line per problem: ``<file>: <dotted.key.path>: <what is wrong /
allowed>``.
"""

from __future__ import annotations

import hashlib
import json
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from avp_cli.errors import UserError

CRITERIA = (  # planner criteria: entropy bounds of the core, the particles' Parzen entropy, MC mutual information
    "merged_upper_bound",
    "huber_upper_bound",
    "huber_lower_bound",
    "parzen",
    "mutual_information",
    "expected_entropy",
    "lookahead_expected_entropy",
)
STRATEGIES = ("random", "planned")
SYNTHETIC_DIMS = (("x", "linear"), ("y", "linear"), ("theta", "angular"))

Probability = Annotated[float, Field(ge=0.0, le=1.0)]
Positive = Annotated[float, Field(gt=0.0)]
Range = tuple[float, float]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False)


class Dim(_Model):
    """One continuous state dimension: ``linear`` (metres) or ``angular`` (degrees in YAML, radians
    inside).
    """

    name: str
    kind: Literal["linear", "angular"]


class State(_Model):
    """The continuous part of the state, shared by every object class."""

    dims: list[Dim]


class SensorConfig(_Model):
    """A binary feature detector: reports each feature type in ``detects`` with ``detection_probability``
    when visible, with ``false_positive_probability`` when not."""

    name: str
    detects: list[str] = Field(min_length=1)
    detection_probability: Probability
    false_positive_probability: Probability


class Camera(_Model):
    """View cone (full aperture, degrees, in (0, 180)), range (m) and the largest angle (degrees) between a
    face's outward normal and the direction to the camera at which the face is still seen."""

    aperture_deg: float = Field(gt=0.0, lt=180.0)
    max_range: Positive
    max_incidence_deg: float = Field(gt=0.0, le=90.0)


class Ring(_Model):
    """``count`` viewpoints evenly spaced on a circle; viewpoint 0 at angle 0; each looks at the centre."""

    count: int = Field(ge=1)
    radius: Positive
    center: tuple[float, float] = (0.0, 0.0)


class Viewpoints(_Model):
    ring: Ring


class Prism(_Model):
    """A regular prism seen from above: ``sides`` faces, circumradius in metres."""

    sides: int = Field(ge=3)
    circumradius: Positive


class ObjectConfig(_Model):
    """One object class. ``faces`` maps face index (0..sides-1) to the feature names on that face; face k's
    outward normal points along theta + k·360°/sides."""

    name: str
    prism: Prism
    faces: dict[int, list[str]]


class LikelihoodConfig(_Model):
    """Offline training: ``samples`` (state, viewpoint) pairs per fitted mixture, drawn uniformly in
    ``region``
    (linear dims, metres) × [0°, 360°); EM fits 1..``max_components`` components, chosen by BIC.
    ``holdout`` (added key) is the share of extra samples drawn for the calibration figures.
    ``covariance_inflation`` (added key): factors κ ≥ 1 tried on the EM covariances, the one fitting the
    visibility indicator best kept; the default [1.0] is the paper's (the EM covariances as fitted) — wider
    likelihoods fit the indicator's plateau better but carry less information per detection."""

    samples: int = Field(ge=100)
    region: dict[str, Range]
    max_components: int = Field(ge=1, le=16)
    holdout: float = Field(default=0.25, gt=0.0, le=1.0)
    covariance_inflation: list[Annotated[float, Field(ge=1.0, le=10.0)]] = Field(default=[1.0], min_length=1)


class Prior(_Model):
    """Initial belief per class: mean and std per dimension (degrees for angles). ``angular_components``
    (added key): when an angular std is ≥ 60°, the angular part is that many components spread evenly around
    the circle (a "uniform" angle is badly served by one wide Gaussian)."""

    mean: dict[str, float]
    std: dict[str, Positive]
    angular_components: int = Field(default=8, ge=2, le=64)


class FilterConfig(_Model):
    """Mixture reduction after each real update (paper §IV.D). ``negative_information`` (added key): also
    multiply in 1 − P(f | q, a) for every feature not detected (`avp_cli.negative`); false is the paper's."""

    max_components: int = Field(default=20, ge=1)
    prune_below: float = Field(default=1.0e-4, ge=0.0, lt=1.0)
    merge_distance: Positive = 0.5
    negative_information: bool = False


class Planner(_Model):
    """Next-best-view criterion (eq. 13) and the penalty (nats per earlier visit) for revisiting a viewpoint.
    ``mc_samples`` (added key) is the number of belief samples of the ``mutual_information`` criterion on
    the Gaussian-mixture estimator (the particle estimator uses every particle); ``parzen`` is for particles.
    Added keys: ``movement_cost`` (nats per metre of straight-line travel between viewpoints, added to each
    candidate's score); ``enumerated_features`` (``expected_entropy``: most features whose detection outcomes
    are enumerated per candidate) and ``outcome_epsilon`` (features predicted with probability ≤ ε or ≥ 1 − ε
    are not enumerated); ``lookahead_candidates`` (``lookahead_expected_entropy``: first viewpoints tried, all
    when there are at most this many, else the best by the one-step score)."""

    criterion: Literal[CRITERIA] = "merged_upper_bound"  # type: ignore[valid-type]
    revisit_penalty: float = Field(default=1.0, ge=0.0)
    mc_samples: int = Field(default=200, ge=1)
    movement_cost: float = Field(default=0.0, ge=0.0)
    enumerated_features: int = Field(default=6, ge=1, le=12)
    outcome_epsilon: float = Field(default=1.0e-3, ge=0.0, lt=0.5)
    lookahead_candidates: int = Field(default=12, ge=1)


class Stop(_Model):
    """Stop when every angular std of the merged posterior (degrees, one experiment per threshold) is below
    the threshold and the best class probability reaches ``class_probability``."""

    angular_std_deg: list[Positive] = Field(min_length=1)
    class_probability: float = Field(default=0.95, gt=0.0, le=1.0)


class Trials(_Model):
    """Monte Carlo trials: true poses uniform in ``true_pose_region`` (linear dims, metres), angles
    uniform.
    """

    count: int = Field(ge=1)
    true_pose_region: dict[str, Range]
    max_views: int = Field(ge=1)
    stop: Stop
    strategies: list[Literal[STRATEGIES]] = Field(min_length=1)  # type: ignore[valid-type]


class Estimator(_Model):
    """State estimator (added key, issue 6): ``gmm`` (the paper's) or ``particles`` with ``count``
    particles.
    """

    kind: Literal["gmm", "particles"] = "gmm"
    count: int = Field(default=5000, ge=1)


class Config(_Model):
    """A whole experiment (issue 3 §1). Accessors convert to radians and metres."""

    config_version: Literal[1]
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    seed: int = Field(ge=0)
    state: State
    sensors: list[SensorConfig]
    camera: Camera
    viewpoints: Viewpoints
    objects: list[ObjectConfig]
    likelihood: LikelihoodConfig
    prior: Prior
    filter: FilterConfig = FilterConfig()
    planner: Planner = Planner()
    trials: Trials
    estimator: Estimator = Estimator()

    # ---- derived quantities (radians, metres) -------------------------------------------------------------
    @property
    def dim_names(self) -> list[str]:
        return [d.name for d in self.state.dims]

    @property
    def periodic(self) -> np.ndarray:
        """(D,) bool: True for angular dims."""
        return np.array([d.kind == "angular" for d in self.state.dims], dtype=bool)

    @property
    def feature_names(self) -> list[str]:
        """All feature types, in sensor order then ``detects`` order."""
        return [f for s in self.sensors for f in s.detects]

    @property
    def object_names(self) -> list[str]:
        return [o.name for o in self.objects]

    @property
    def detection_probability(self) -> np.ndarray:
        """(F,) detection probability of each feature (its sensor's)."""
        return np.array([s.detection_probability for s in self.sensors for _ in s.detects])

    @property
    def false_positive_probability(self) -> np.ndarray:
        """(F,) false-positive probability of each feature (its sensor's)."""
        return np.array([s.false_positive_probability for s in self.sensors for _ in s.detects])

    def viewpoint_poses(self) -> np.ndarray:
        """(V, 3) camera poses [x (m), y (m), heading (rad, in [0, 2π))]; viewpoint i at ring angle 2πi/V,
        heading towards the ring centre."""
        ring = self.viewpoints.ring
        a = 2.0 * np.pi * np.arange(ring.count) / ring.count
        cx, cy = ring.center
        return np.stack(
            [cx + ring.radius * np.cos(a), cy + ring.radius * np.sin(a), np.mod(a + np.pi, 2.0 * np.pi)],
            axis=1,
        )

    def _in_radians(self, values: dict[str, float]) -> np.ndarray:
        v = np.array([values[n] for n in self.dim_names], dtype=float)
        return np.where(self.periodic, np.deg2rad(v), v)

    def prior_mixture(self):
        """The configured prior of one class as a normalized `GaussianMixture` (radians for angles).

        Angular dims with std ≥ 60° become ``prior.angular_components`` components centred at 2πk/K, each
        with std = the spacing 2π/K, weighted by the wrapped-normal density of the configured mean/std at
        the centres; the components are the Cartesian product over such dims. Otherwise a single Gaussian.
        """
        from avp_cli.mixture import GaussianMixture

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

    def _training_dict(self) -> dict[str, Any]:
        d = self.model_dump(mode="json")
        keys = ("seed", "state", "sensors", "camera", "viewpoints", "objects", "likelihood")
        return {k: d[k] for k in keys}

    def likelihood_hash(self) -> str:
        """sha256 hex of the canonical JSON of what training depends on (seed, state, sensors, camera,
        viewpoints, objects, likelihood) — not trials, filter, planner or prior."""
        text = json.dumps(self._training_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def resolved_yaml(self) -> str:
        """The config with every default filled in, as YAML."""
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)


# ---- loading and error messages ---------------------------------------------------------------------------
def _fmt_path(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int) and out and not out.endswith("faces"):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "<top level>"


def _unwrap(annotation: Any) -> Any:
    while typing.get_origin(annotation) is Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The pydantic model class reached by following ``loc`` from `Config` (for listing allowed keys)."""
    ann: Any = Config
    for part in loc:
        ann = _unwrap(ann)
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            if part not in ann.model_fields:
                return None
            ann = ann.model_fields[part].annotation
        elif typing.get_origin(ann) in (list, dict, tuple):
            args = typing.get_args(ann)
            ann = args[-1] if args else None
        elif isinstance(ann, types.UnionType):
            return None
    ann = _unwrap(ann)
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


def _fmt_error(err: dict[str, Any]) -> tuple[str, str]:
    loc, kind, msg = tuple(err["loc"]), err["type"], err["msg"]
    if kind == "extra_forbidden":
        parent = _model_at(loc[:-1])
        allowed = ", ".join(parent.model_fields) if parent else "?"
        return _fmt_path(loc), f"unknown key '{loc[-1]}' (allowed: {allowed})"
    if kind == "missing":
        return _fmt_path(loc), "required key is missing"
    if kind.startswith("literal_error"):
        return _fmt_path(loc), f"{err['input']!r} is not allowed; {msg[0].lower() + msg[1:]}"
    msg = msg.removeprefix("Value error, ")
    shown = err.get("input")
    if isinstance(shown, dict | list):
        return _fmt_path(loc), msg
    return _fmt_path(loc), f"{msg} (got {shown!r})"


def _check(cfg: Config) -> list[tuple[str, str]]:
    """Cross-field checks pydantic cannot express field by field: (dotted path, message) pairs."""
    errs: list[tuple[str, str]] = []
    dims = [(d.name, d.kind) for d in cfg.state.dims]
    if tuple(dims) != SYNTHETIC_DIMS:
        got = ", ".join(f"{n} ({k})" for n, k in dims)
        errs.append(
            (
                "state.dims",
                f"the synthetic sensor model needs exactly the dims x (linear), y (linear), "
                f"theta (angular) in this order; got {got or 'none'}",
            )
        )
        return errs
    names = cfg.dim_names
    linear = [d.name for d in cfg.state.dims if d.kind == "linear"]
    if not cfg.sensors:
        errs.append(("sensors", "the sensor list is empty (at least one sensor is required)"))
    owner: dict[str, str] = {}
    for i, s in enumerate(cfg.sensors):
        if s.name in [t.name for t in cfg.sensors[:i]]:
            errs.append(
                (f"sensors[{i}].name", f"duplicate sensor name '{s.name}' (sensor names must be unique)")
            )
        for j, f in enumerate(s.detects):
            if f in owner:
                errs.append(
                    (
                        f"sensors[{i}].detects[{j}]",
                        f"feature '{f}' is already detected by sensor "
                        f"'{owner[f]}' (each feature needs exactly one sensor)",
                    )
                )
            else:
                owner[f] = s.name
        if s.false_positive_probability >= s.detection_probability:
            errs.append(
                (
                    f"sensors[{i}].false_positive_probability",
                    f"{s.false_positive_probability} must be below detection_probability "
                    f"{s.detection_probability}",
                )
            )
    if not cfg.objects:
        errs.append(("objects", "the object list is empty (at least one object class is required)"))
    detected = ", ".join(owner)
    for i, o in enumerate(cfg.objects):
        if o.name in [p.name for p in cfg.objects[:i]]:
            errs.append(
                (f"objects[{i}].name", f"duplicate object name '{o.name}' (object names must be unique)")
            )
        n = o.prism.sides
        for k, feats in o.faces.items():
            if not 0 <= k < n:
                errs.append(
                    (
                        f"objects[{i}].faces.{k}",
                        f"face index {k} is out of range for a prism with {n} sides (allowed 0..{n - 1})",
                    )
                )
            for j, f in enumerate(feats):
                if f not in owner:
                    errs.append(
                        (
                            f"objects[{i}].faces.{k}[{j}]",
                            f"feature '{f}' is not detected by any sensor (detected: {detected})",
                        )
                    )
    for where, region in (
        ("likelihood.region", cfg.likelihood.region),
        ("trials.true_pose_region", cfg.trials.true_pose_region),
    ):
        if sorted(region) != sorted(linear):
            errs.append(
                (
                    where,
                    f"needs exactly the linear dims {', '.join(linear)} as keys; "
                    f"got {', '.join(region) or 'none'}",
                )
            )
        for k, (lo, hi) in region.items():
            if not lo < hi:
                errs.append((f"{where}.{k}", f"lower bound {lo} must be below upper bound {hi}"))
    for where, values in (("prior.mean", cfg.prior.mean), ("prior.std", cfg.prior.std)):
        if sorted(values) != sorted(names):
            errs.append(
                (
                    where,
                    f"needs exactly the dims {', '.join(names)} as keys; got {', '.join(values) or 'none'}",
                )
            )
    if len(set(cfg.trials.strategies)) != len(cfg.trials.strategies):
        errs.append(
            ("trials.strategies", f"a strategy is listed twice (allowed once each: {', '.join(STRATEGIES)})")
        )
    return errs


def load_config(path: str | Path) -> Config:
    """Read and validate a YAML config. Raises `UserError` (one line per problem, naming file and key
    path).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"{path}: no such config file") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the config file ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "somewhere"
        problem = getattr(exc, "problem", None) or str(exc)
        raise UserError(f"{path}: invalid YAML at {where}: {problem}") from None
    if not isinstance(data, dict):
        raise UserError(
            f"{path}: <top level>: the config must be a mapping of keys (see configs/octagon.yaml)"
        )
    try:
        cfg = Config.model_validate(data)
    except ValidationError as exc:
        lines = [": ".join((str(path), *_fmt_error(e))) for e in exc.errors()]
        raise UserError("\n".join(lines)) from None
    errs = _check(cfg)
    if errs:
        raise UserError("\n".join(f"{path}: {p}: {m}" for p, m in errs))
    return cfg
