"""The constant-guess baseline: the error of always answering the prior mean, on the same trials.

A method whose mean translational (angular) error is not below the constant guess's has not learned the
position (angle) at all. The guess is the `prior.mean` of the resolved config written beside the results
(degrees for angles); the errors are measured as `avp_cli.run.records` measures the methods': the Euclidean
distance over the linear dimensions (m) and the wrapped difference of the first angular dimension (°).
For true positions uniform on a square of side a around the guess the expected translational error is
a·(√2 + asinh 1)/6 ≈ 0.383 a; for a uniform angle the angular error is 90° whatever the guess.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from avp_cli.report.load import BASE, config_path, point_configs
from avp_cli.report.stats import wrapped_deg

GUESS_COLUMNS = ("guess_translational_error_m", "guess_angular_error_deg")
"""Per-row (and, averaged, Table I) columns of the constant guess."""


@dataclass(frozen=True)
class PriorGuess:
    """The prior mean of one config, as result columns: linear `true_*` column → m, angular column → °."""

    linear: dict[str, float]
    angular: tuple[str, float] | None

    def describe(self) -> str:
        parts = [f"{c.removeprefix('true_')} = {v:g}" for c, v in self.linear.items()]
        if self.angular is not None:
            parts.append(f"{self.angular[0].removeprefix('true_').removesuffix('_deg')} = {self.angular[1]:g}°")
        return ", ".join(parts)


@dataclass(frozen=True)
class ConstantGuess:
    """Per-row errors of the constant guess (`GUESS_COLUMNS`, NaN for configs without a known prior;
    None when no config's prior is known) and notes per config saying what was guessed or, for those in
    `left_out` too, why the baseline is left out."""

    errors: pd.DataFrame | None
    notes: tuple[str, ...]
    left_out: tuple[str, ...] = ()


def prior_guess(cfg: Mapping) -> PriorGuess | str:
    """The prior mean of a resolved config (a dict read from `<name>.config.yaml`), or what is missing."""
    try:
        dims = cfg["state"]["dims"]
        mean = cfg["prior"]["mean"]
        names = [(str(d["name"]), str(d.get("kind", "linear"))) for d in dims]
    except (KeyError, TypeError, AttributeError):
        return "it has no state.dims and prior.mean"
    linear: dict[str, float] = {}
    angular = None
    for name, kind in names:
        try:
            value = float(mean[name])
        except (KeyError, TypeError, ValueError):
            return f"its prior.mean has no number for {name}"
        if not math.isfinite(value):
            return f"its prior.mean.{name} is {value}"
        if kind == "angular":
            angular = angular or (f"true_{name}_deg", value)
        else:
            linear[f"true_{name}"] = value
    return PriorGuess(linear=linear, angular=angular)


def guess_errors(df: pd.DataFrame, guess: PriorGuess) -> pd.DataFrame:
    """(rows, 2) translational (m) and angular (°) error of answering `guess` on each row of `df`."""
    transl = np.sqrt(sum((df[c].to_numpy(dtype=float) - v) ** 2 for c, v in guess.linear.items()))
    if guess.angular is None:
        angular = np.full(len(df), math.nan)
    else:
        col, value = guess.angular
        angular = np.abs(wrapped_deg(df[col].to_numpy(dtype=float) - value))
    return pd.DataFrame({GUESS_COLUMNS[0]: transl, GUESS_COLUMNS[1]: angular}, index=df.index)


def constant_guess(df: pd.DataFrame, configs: Mapping[str, dict]) -> ConstantGuess:
    """The constant guess of every row of `df` (loaded results) from the resolved configs by name."""
    errors = pd.DataFrame(math.nan, index=df.index, columns=list(GUESS_COLUMNS))
    configs = point_configs(df, configs)
    notes, left_out, known = [], [], False
    guessed: dict[str, list[str]] = {}  # the prior mean described → the configs guessing it (one note)
    for config in sorted(set(df["config"])):
        rows = df["config"] == config
        cfg = configs.get(config)
        guess = prior_guess(cfg) if cfg is not None else None
        if isinstance(guess, PriorGuess):
            missing = [c for c in [*guess.linear, *(guess.angular or ())[:1]] if c not in df.columns]
            if missing:
                guess = f"the results lack the column{'s' * (len(missing) > 1)} {', '.join(missing)}"
        if isinstance(guess, PriorGuess):
            errors.loc[rows] = guess_errors(df[rows], guess).to_numpy()
            known = True
            if guess.describe() not in guessed:
                notes.append(guess.describe())  # replaced by its note below
            guessed.setdefault(guess.describe(), []).append(config)
            continue
        if cfg is None:
            sources = sorted(set(df.loc[rows, "source"])) if "source" in df.columns else []
            where = ", ".join(str(config_path(s)) for s in sources)
            why = (
                f"no readable resolved config of that name beside its results (looked for {where})"
                if where
                else "its resolved config was not given"
            )
        else:
            why = f"the resolved config's prior cannot be used: {guess}"
        left_out.append(f"no constant guess for config {config}: {why}, so the baseline is left out")
        notes.append(left_out[-1])
    for i, note in enumerate(notes):
        if note in guessed:
            notes[i] = (
                f"constant guess ({_names(df, guessed[note])}): always answering the prior mean ({note}) on the "
                "same trials; an error not below it means that part of the pose was not learned"
            )
    return ConstantGuess(errors=errors if known else None, notes=tuple(notes), left_out=tuple(left_out))


def _names(df: pd.DataFrame, configs: list[str]) -> str:
    """The configs of a note, a sweep's points all among them as `NAME: its N sweep points`."""
    points = df.groupby(BASE)["config"].unique() if BASE in df.columns else pd.Series(dtype=object)
    names = []
    for config in configs:
        base = df.loc[df["config"] == config, BASE].iloc[0] if BASE in df.columns else config
        ours = set(points.get(base, [config]))
        if base == config or len(ours) < 2 or not ours <= set(configs):
            names.append(config)
        elif f"{base}: its {len(ours)} sweep points" not in names:
            names.append(f"{base}: its {len(ours)} sweep points")
    return ", ".join(names)
