"""The CSV files of a run: their columns, sort keys, and the conversion of trial records into rows.

The trial loop (`avp_cli.run.trials`) returns records in SI units (metres, radians, seconds); this module is the
only place that knows the files' columns, their cell types and bounds (`SCHEMA`) and units (degrees for angles,
milliseconds for wall times), so the writer (`avp_cli.run.runner`) and the readers (`avp_cli.run.resume`,
`avp_cli.report`, the zoo) cannot drift apart.

* results CSV: one row per trial × method × stop threshold (`result_columns`);
* steps CSV (``--steps``): one row per view of each of those (`step_columns`); each row carries the
  run's `config_hash`, so steps can be matched to their results.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from avp_cli.config.schema import MAX_TRIALS, MAX_VIEWPOINTS, MAX_VIEWS, Config
from avp_cli.core.arrays import wrap_angle
from avp_cli.sensors.kinds import kind_of

#: Columns that hold wall times: they differ between runs; everything else is reproducible.
TIMING_COLUMNS = ("step_ms_median", "step_ms_max", "step_ms")

#: Sort keys (column, type) of the finished files.
RESULT_SORT = (("strategy", str), ("estimator", str), ("planner", str), ("stop_angular_std_deg", float), ("trial", int))
STEP_SORT = (
    ("estimator", str),
    ("strategy", str),
    ("planner", str),
    ("stop_angular_std_deg", float),
    ("trial", int),
    ("step", int),
)

#: Filled in when a file lacks the column; a missing `planner` is the strategy's name.
OPTIONAL_DEFAULTS = {"estimator": "gmm"}

#: The text of a boolean cell (`class_correct`): what `csv.writer` writes for Python's bools, nothing else.
BOOLEAN_TEXT = {"True": True, "False": False}


@dataclass(frozen=True)
class Bound:
    """The values a numeric column allows: finite numbers in [low, high] (low excluded if `low_open`),
    whole numbers only if `whole`; `what` says what they are (for messages)."""

    low: float = -np.inf
    high: float = np.inf
    whole: bool = False
    low_open: bool = False
    what: str = ""

    def allows(self, values: np.ndarray) -> np.ndarray:
        """(N,) bool: which of `values` (float, NaN for missing) are allowed."""
        v = np.asarray(values, dtype=float)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(v) & (v <= self.high) & ((v > self.low) if self.low_open else (v >= self.low))
            return ok & (v == np.round(v)) if self.whole else ok

    def describe(self, high: float | None = None, note: str = "") -> str:
        """``a whole number from 1 to 1000 (views of a trial)``; `high` replaces the upper bound, `note` is
        added in the parentheses."""
        high = self.high if high is None else high
        what = "; ".join(filter(None, (self.what, note)))
        kind = "whole number" if self.whole else "finite number"
        if np.isfinite(high):
            low = f"above {self.low:g}" if self.low_open else f"from {self.low:g}"
            text = f"a {kind} {low} to {high:g}"
        elif np.isfinite(self.low):
            text = f"a {kind} {'>' if self.low_open else '≥'} {self.low:g}"
        else:
            text = f"a {kind}"
        return f"{text} ({what})" if what else text


_STD = Bound(0, np.inf, what="a standard deviation")
_VALUE = Bound()


def dim_bound(column: str) -> Bound:
    """The bound of a column without an entry in `SCHEMA` (the dimension columns): standard deviations
    (`est_std_*`, `std_*`) ≥ 0, any other number (poses, viewpoint positions) finite."""
    return _STD if column.startswith(("est_std_", "std_")) else _VALUE


#: The kinds of cell: numbers (`int` whole, `float`), `bool` (`BOOLEAN_TEXT`), and text: `text` (any),
#: `json` (JSON within the column's `brackets`), `viewpoints` (viewpoint numbers joined by ``-``).
KINDS = ("int", "float", "bool", "text", "json", "viewpoints")
NUMBER_KINDS = ("int", "float")


@dataclass(frozen=True)
class Column:
    """What the cells of one column hold: their `kind` (`KINDS`), for numbers the values allowed (`bound`;
    whole numbers exactly for ``int``), for ``json`` the opening and closing bracket."""

    kind: str
    bound: Bound | None = None
    brackets: str = ""


_TEXT = Column("text")
_TIME = Bound(0, np.inf, what="a wall time, milliseconds")
_TRIAL = Bound(0, MAX_TRIALS - 1, whole=True, what="a trial index")
_THRESHOLD = Bound(0, np.inf, low_open=True, what="a stop threshold, degrees")
_DISTANCE = Bound(0, np.inf, what="a distance, metres")

#: Every column of the results and steps CSVs (`result_columns`, `step_columns`) but the dimension columns
#: (`true_*`, `est_*`, `est_std_*`, `mean_*`, `std_*`: floats within `dim_bound`), in output units; the one
#: schema that the writer's rows, `avp_cli.run.resume` and `avp_cli.report.load` share. A row outside it was
#: not written by `avp run-trials`.
SCHEMA: dict[str, Column] = {
    **dict.fromkeys(
        (
            "config",
            "config_hash",
            "estimator",
            "strategy",
            "planner",
            "true_object",
            "est_object",
            "stopped_by",
            "detected",
        ),
        _TEXT,
    ),
    "stop_angular_std_deg": Column("float", _THRESHOLD),
    "trial": Column("int", _TRIAL),
    "est_class_probability": Column("float", Bound(0, 1, what="a probability")),
    "class_correct": Column("bool"),
    "views": Column("int", Bound(1, MAX_VIEWS, whole=True, what="views of a trial")),
    "viewpoint_sequence": Column("viewpoints"),
    "translational_error_m": Column("float", _DISTANCE),
    "angular_error_deg": Column("float", Bound(0, 180, what="a wrapped angle difference, degrees")),
    "step_ms_median": Column("float", _TIME),
    "step_ms_max": Column("float", _TIME),
    "path_length_m": Column("float", _DISTANCE),
    "step": Column("int", Bound(1, MAX_VIEWS, whole=True, what="a step of a trial")),
    "viewpoint": Column("int", Bound(0, MAX_VIEWPOINTS - 1, whole=True, what="a viewpoint index")),
    "viewpoint_x": Column("float", _VALUE),
    "viewpoint_y": Column("float", _VALUE),
    "viewpoint_heading_deg": Column("float", _VALUE),
    "class_probabilities": Column("json", brackets="{}"),
    "entropy": Column("float", _VALUE),
    "step_ms": Column("float", _TIME),
    "posterior": Column("json", brackets="[]"),
}

#: The columns only some kinds write (`ExperimentKind.result_columns`): the table-top kind's class and stable
#: pose of the truth and the estimate, and whether the class alone is right.
KIND_COLUMNS: dict[str, Column] = {
    **dict.fromkeys(("true_class", "true_rest", "est_class", "est_rest"), _TEXT),
    "object_correct": Column("bool"),
}


def column(name: str) -> Column:
    """The schema of column `name`: its `SCHEMA` or `KIND_COLUMNS` entry, else (a dimension column) a float
    within `dim_bound`."""
    return SCHEMA.get(name) or KIND_COLUMNS.get(name) or Column("float", dim_bound(name))


_METHOD = ("config", "config_hash", "estimator", "strategy", "planner", "stop_angular_std_deg", "trial")


class _Dims(str):
    """A place in a column layout for one column per state dimension: PREFIX_NAME, PREFIX_NAME_deg for angles."""


#: the results CSV's columns in order (`result_columns`), `_Dims` standing for the dimension columns
_RESULT_LAYOUT = (
    *_METHOD,
    "true_object",
    _Dims("true"),
    "est_object",
    "est_class_probability",
    _Dims("est"),
    _Dims("est_std"),
    "class_correct",
    "views",
    "viewpoint_sequence",
    "translational_error_m",
    "angular_error_deg",
    "stopped_by",
    "step_ms_median",
    "step_ms_max",
    "path_length_m",
)
#: the per-step CSV's columns in order (`step_columns`)
_STEP_LAYOUT = (
    *_METHOD,
    "step",
    "viewpoint",
    "viewpoint_x",
    "viewpoint_y",
    "viewpoint_heading_deg",
    "detected",
    "class_probabilities",
    _Dims("mean"),
    _Dims("std"),
    "entropy",
    "step_ms",
    "posterior",
)


def _synthetic(layout: tuple[str, ...], leave_out: set[str]) -> tuple[str, ...]:
    """The layout's columns for the synthetic (x, y, θ) state, in order, without `leave_out`."""
    names = (n for c in layout for n in ((f"{c}_x", f"{c}_y", f"{c}_theta_deg") if isinstance(c, _Dims) else (c,)))
    return tuple(n for n in names if n not in leave_out)


#: Columns a results CSV must have whatever the config (the synthetic x, y, θ state); `estimator` and
#: `planner` may be missing in files of older versions (see `OPTIONAL_DEFAULTS`), as may the hash and path length.
RESULTS_COLUMNS = _synthetic(_RESULT_LAYOUT, {"config_hash", "estimator", "planner", "path_length_m"})
#: Columns of a steps CSV that the figures use (other columns are allowed and ignored).
STEPS_COLUMNS = _synthetic(
    _STEP_LAYOUT, {"config_hash", "estimator", "planner", "std_x", "std_y", "std_theta_deg", "entropy", "step_ms"}
)
_RESULT_FIXED = tuple(c for c in _RESULT_LAYOUT if not isinstance(c, _Dims))
_STEP_FIXED = tuple(c for c in _STEP_LAYOUT if not isinstance(c, _Dims))

#: Bounds of the numeric columns of a results CSV (of `SCHEMA`; the dimension columns by `dim_bound`).
RESULT_BOUNDS: dict[str, Bound] = {c: b for c in _RESULT_FIXED if (b := SCHEMA[c].bound) is not None}
#: Bounds of the numeric columns of a steps CSV (of `SCHEMA`; the dimension columns by `dim_bound`).
STEP_BOUNDS: dict[str, Bound] = {c: b for c in _STEP_FIXED if (b := SCHEMA[c].bound) is not None}


# ------------------------------------------------------------------------------------------------ records


@dataclass(frozen=True)
class StepRecord:
    """One view of a trial, after the update with its observation (SI units)."""

    step: int  # 1, 2, …
    viewpoint: int
    viewpoint_pose: np.ndarray  # (3,) x (m), y (m), heading (rad)
    detected: np.ndarray  # (F,) bool; for the image sensor its `Observation` (the view's matches)
    class_probabilities: np.ndarray  # (C,)
    mean: np.ndarray  # (D,) merged mean of the most probable class (eq. 9), radians in angles
    std: np.ndarray  # (D,) its standard deviations
    entropy: float  # nats, by the estimator's criterion
    posterior: list  # per class (weights (K,), means (K, D), covariances (K, D, D)), normalized
    seconds: float  # wall time of the update and the choice of the next view


@dataclass(frozen=True)
class Outcome:
    """The end of one trial of one method at one stop threshold (SI units apart from the threshold)."""

    trial: int
    estimator: str
    strategy: str
    planner: str
    threshold_deg: float  # the stop threshold as given (a key of the run, kept as typed)
    true_object: int
    true_pose: np.ndarray  # (D,)
    est_object: int
    est_class_probability: float
    est_pose: np.ndarray  # (D,) the mode of the most probable class
    est_std: np.ndarray  # (D,) merged standard deviations of that class
    sequence: tuple[int, ...]  # viewpoints, in order
    stopped_by: str  # "threshold" | "max_views"
    step_seconds: np.ndarray  # (views,) wall time per step
    steps: tuple[StepRecord, ...] = ()  # when recorded
    path_length_m: float = 0.0  # straight lines between consecutive viewpoint positions


# ------------------------------------------------------------------------------------------------ columns


def _dim_columns(cfg: Config, prefix: str) -> list[str]:
    return [f"{prefix}_{n}_deg" if p else f"{prefix}_{n}" for n, p in zip(cfg.dim_names, cfg.periodic, strict=True)]


def _to_output(cfg: Config, values: np.ndarray, is_std: bool = False) -> list[float]:
    """State-space values (radians) → output units (degrees for angles; means in [0, 360))."""
    out = np.where(cfg.periodic, np.rad2deg(values if is_std else np.mod(values, 2 * np.pi)), values)
    return [float(v) for v in out]


def _dims(cfg: Config, prefix: str, values: np.ndarray, is_std: bool = False) -> dict:
    return dict(zip(_dim_columns(cfg, prefix), _to_output(cfg, values, is_std), strict=True))


def _columns(cfg: Config, layout: tuple[str, ...]) -> list[str]:
    return [n for c in layout for n in (_dim_columns(cfg, c) if isinstance(c, _Dims) else [c])]


def result_columns(cfg: Config) -> list[str]:
    """The columns of the results CSV, in order."""
    return _columns(cfg, _RESULT_LAYOUT) + kind_of(cfg).result_columns(cfg)


def step_columns(cfg: Config) -> list[str]:
    """The columns of the per-step CSV (``--steps``), in order."""
    return _columns(cfg, _STEP_LAYOUT)


# ------------------------------------------------------------------------------------------------ rows


def translational_error(cfg: Config, outcome: Outcome) -> float:
    """Euclidean distance (m) between the estimated and the true position (the linear dimensions)."""
    lin = ~cfg.periodic
    return float(np.linalg.norm(outcome.est_pose[lin] - outcome.true_pose[lin]))


def angular_error(cfg: Config, outcome: Outcome) -> float:
    """|estimated − true| angle (rad) of the first angular dimension, wrapped to [0, π]."""
    ang = int(np.flatnonzero(cfg.periodic)[0])
    return float(np.abs(wrap_angle(outcome.est_pose[ang] - outcome.true_pose[ang])))


def _method_values(cfg: Config, o: Outcome, config_hash: str) -> dict:
    return {
        "config": cfg.name,
        "config_hash": config_hash,
        "estimator": o.estimator,
        "strategy": o.strategy,
        "planner": o.planner,
        "stop_angular_std_deg": o.threshold_deg,
        "trial": o.trial,
    }


def result_row(cfg: Config, o: Outcome, config_hash: str = "") -> dict:
    """The results row (column → value, output units) of one outcome."""
    names = cfg.object_names
    ms = 1e3 * np.asarray(o.step_seconds)
    return {
        **_method_values(cfg, o, config_hash),
        "true_object": names[o.true_object],
        **_dims(cfg, "true", o.true_pose),
        "est_object": names[o.est_object],
        "est_class_probability": float(o.est_class_probability),
        **_dims(cfg, "est", o.est_pose),
        **_dims(cfg, "est_std", o.est_std, is_std=True),
        "class_correct": o.est_object == o.true_object,
        "views": len(o.sequence),
        "viewpoint_sequence": "-".join(map(str, o.sequence)),
        "translational_error_m": translational_error(cfg, o),
        "angular_error_deg": float(np.rad2deg(angular_error(cfg, o))),
        "stopped_by": o.stopped_by,
        "step_ms_median": float(np.median(ms)),
        "step_ms_max": float(np.max(ms)),
        "path_length_m": float(o.path_length_m),
        **kind_of(cfg).result_values(cfg, o),
    }


def posterior_json(cfg: Config, s: StepRecord) -> str:
    """The step's posterior as JSON: per class {object, probability, weights, means, covariances}."""
    return json.dumps(
        [
            {
                "object": name,
                "probability": float(p),
                "weights": w.tolist(),
                "means": m.tolist(),
                "covariances": c.tolist(),
            }
            for name, p, (w, m, c) in zip(cfg.object_names, s.class_probabilities, s.posterior, strict=True)
        ]
    )


def step_rows(cfg: Config, o: Outcome, config_hash: str = "") -> list[dict]:
    """The steps rows (column → value, output units) of one outcome's recorded steps."""
    method = _method_values(cfg, o, config_hash)
    observed = kind_of(cfg).observation_text  # the `detected` cell: the kind's text of an observation
    return [
        {
            **method,
            "step": s.step,
            "viewpoint": s.viewpoint,
            "viewpoint_x": float(s.viewpoint_pose[0]),
            "viewpoint_y": float(s.viewpoint_pose[1]),
            "viewpoint_heading_deg": float(np.rad2deg(s.viewpoint_pose[2])),
            "detected": observed(cfg, s.detected),
            "class_probabilities": json.dumps(
                dict(zip(cfg.object_names, map(float, s.class_probabilities), strict=True))
            ),
            **_dims(cfg, "mean", s.mean),
            **_dims(cfg, "std", s.std, is_std=True),
            "entropy": s.entropy,
            "step_ms": 1e3 * s.seconds,
            "posterior": posterior_json(cfg, s),
        }
        for s in o.steps
    ]


def rows(cfg: Config, o: Outcome, config_hash: str = "") -> tuple[dict, list[dict]]:
    """(results row, steps rows) of one outcome."""
    return result_row(cfg, o, config_hash), step_rows(cfg, o, config_hash)


def csv_values(row: dict, columns: Sequence[str]) -> list:
    """A row's values in column order (for `csv.writer`)."""
    return [row[c] for c in columns]
