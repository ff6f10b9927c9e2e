"""Reading the steps CSV of a run (`avp run-trials --steps`, `avp sweep --steps`) and checking that it
belongs to the results: the same run (`config_hash`), and only their configs, methods, thresholds and
trials; each cell checked against the records schema as `load.load_results` checks the results'."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from avp_cli.errors import UserError
from avp_cli.report.load import (
    GROUP,
    HASH,
    NUMERIC_STEPS,
    Rows,
    check_columns,
    coerce_numeric,
    fill_method_columns,
    first_hit,
    label_points,
)
from avp_cli.run.records import STEPS_COLUMNS

_THRESHOLD = "stop_angular_std_deg"


def load_steps(path: Path, results: pd.DataFrame) -> pd.DataFrame:
    """Read a steps CSV (of `avp run-trials --steps` or `avp sweep --steps`) and check that it belongs to
    `results`: the same run (`config_hash` of each config or sweep point), and only configs, methods,
    thresholds and trials that the results have. Adds `source` and
    `source_line` as `load_results` does."""
    rows = Rows(Path(path), "steps")
    check_columns(rows, STEPS_COLUMNS)
    coerce_numeric(rows, NUMERIC_STEPS)
    fill_method_columns(rows.df)
    label_points(rows.df, rows.swept)  # a sweep's steps: `config` is the point, as in its results
    df = rows.df
    df["detected"] = df["detected"].fillna("").astype(str)
    df["source"], df["source_line"] = str(path), rows.lines

    configs = set(results["config"])
    other = sorted(set(df["config"]) - configs)
    if other:
        raise UserError(
            f"steps file {path} is of config {', '.join(other)} but the results are of "
            f"{', '.join(sorted(configs))}; give the --steps file written by the same `avp run-trials`"
        )
    _check_same_run(rows, results)
    key = GROUP + ["trial"]
    known = set(map(tuple, round_thresholds(results)[key].itertuples(index=False)))
    keys = round_thresholds(df)[key].drop_duplicates()
    unknown = [k for k in map(tuple, keys.itertuples(index=False)) if k not in known]
    if unknown:
        c, e, s, p, t, n = unknown[0]
        raise UserError(
            f"steps file {path} has {len(unknown)} trial(s) that are not in the results, e.g. trial {n} of "
            f"config {c}, {e} {s}{'' if s == p else '/' + p}, threshold {t:g}°; "
            "give the --steps file written by the same `avp run-trials`"
        )
    return df


def _check_same_run(rows: Rows, results: pd.DataFrame) -> None:
    """Each steps row's `config_hash` must be one the results have for its config."""
    again = "run `avp run-trials` with --steps again to record steps that match the results"
    if HASH not in rows.df.columns:
        raise UserError(
            f"steps file {rows.path} has no {HASH} column: it is from an older run of avp, whose steps cannot "
            f"be matched to results; {again}"
        )
    hashes = results[HASH] if HASH in results.columns else pd.Series(np.nan, index=results.index)
    steps = rows.df[["config", HASH]].astype(str)
    for config in sorted(set(steps["config"])):
        if hashes[results["config"] == config].isna().all():
            of = results["config"] == config
            sources = ", ".join(sorted(set(results.loc[of, "source"]))) if "source" in results else "of " + config
            raise UserError(
                f"results file {sources} has no {HASH} column: it is from an older run of avp, so the steps "
                f"file {rows.path} cannot be matched to it; {again}"
            )
    known = pd.DataFrame({"config": results["config"], HASH: hashes})[hashes.notna()].astype(str)
    pairs = set(map(tuple, known.drop_duplicates().itertuples(index=False)))
    bad = first_hit([pair not in pairs for pair in steps.itertuples(index=False)])
    if bad is not None:
        config = steps["config"].iloc[bad]
        theirs = ", ".join(sorted(set(known[known["config"] == config][HASH])))
        raise rows.error(
            bad,
            HASH,
            f"must be that of the results of config {config} ({theirs})",
            "these steps are from another run (another config, seed or likelihood file): give the --steps "
            "file written by the same `avp run-trials`",
        )


def round_thresholds(df: pd.DataFrame) -> pd.DataFrame:
    """A copy with the thresholds rounded to 6 decimals, to match rows of two files."""
    out = df.copy()
    out[_THRESHOLD] = out[_THRESHOLD].round(6)
    return out
