"""Statistics, tables and figures from the CSVs that `avp run-trials` writes.

Everything here reads CSV (and, if present, the resolved config YAML next to a results file); it knows
nothing of the filter's internals. The functions are pure apart from `write_figures`, which writes PNGs:

    df = load_results([Path("results/octagon.csv")])
    print(render({"table1": table1(df), "accuracy": accuracy_table(df), "paired": paired_comparison(df)}))

A *method* is the triple (estimator, strategy, planner); a *group* is (config, method, threshold).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from avp_cli.errors import UserError

# --------------------------------------------------------------------------------------------- schema

RESULTS_COLUMNS: tuple[str, ...] = (
    "config", "strategy", "stop_angular_std_deg", "trial",
    "true_object", "true_x", "true_y", "true_theta_deg",
    "est_object", "est_class_probability", "est_x", "est_y", "est_theta_deg",
    "est_std_x", "est_std_y", "est_std_theta_deg",
    "class_correct", "views", "viewpoint_sequence", "translational_error_m", "angular_error_deg",
    "stopped_by", "step_ms_median", "step_ms_max",
)  # fmt: skip
"""Columns a results CSV must have. `estimator` and `planner` are optional (see `OPTIONAL_DEFAULTS`)."""

STEPS_COLUMNS: tuple[str, ...] = (
    "config", "strategy", "stop_angular_std_deg", "trial", "step",
    "viewpoint", "viewpoint_x", "viewpoint_y", "viewpoint_heading_deg", "detected",
    "class_probabilities", "mean_x", "mean_y", "mean_theta_deg", "posterior",
)  # fmt: skip
"""Columns of a steps CSV that the figures use (other columns are allowed and ignored)."""

OPTIONAL_DEFAULTS = {"estimator": "gmm"}
"""Filled in when a file lacks the column; a missing `planner` is the strategy's name."""

GROUP = ["config", "estimator", "strategy", "planner", "stop_angular_std_deg"]
METHOD = ["estimator", "strategy", "planner"]
RANDOM = "random"

_NUMERIC_RESULTS = (
    "stop_angular_std_deg", "trial", "true_x", "true_y", "true_theta_deg", "est_class_probability",
    "est_x", "est_y", "est_theta_deg", "est_std_x", "est_std_y", "est_std_theta_deg", "views",
    "translational_error_m", "angular_error_deg", "step_ms_median", "step_ms_max",
)  # fmt: skip
_NUMERIC_STEPS = (
    "stop_angular_std_deg", "trial", "step", "viewpoint", "viewpoint_x", "viewpoint_y",
    "viewpoint_heading_deg", "mean_x", "mean_y", "mean_theta_deg",
)  # fmt: skip

PAPER_TABLE1 = pd.DataFrame(
    {
        "strategy": ["random", "planned", "random", "planned"],
        "stop_angular_std_deg": [17.5, 17.5, 27.5, 27.5],
        "paper_mean_views": [8.03, 6.92, 6.08, 4.88],
        "paper_translational_error_m": [0.44, 0.47, 0.45, 0.44],
        "paper_angular_error_deg": [5.48, 5.93, 5.96, 6.01],
    }
)
"""Table I of the paper (1000 trials, octagon, thresholds on the merged angular spread)."""

FLIP_DEG = 90.0
"""An angular error above this counts as a flipped estimate."""


# --------------------------------------------------------------------------------------------- loading


def _read_csv(path: Path, what: str) -> pd.DataFrame:
    path = Path(path)
    if not path.exists():
        raise UserError(f"{what} file {path} does not exist; give the CSV that `avp run-trials` wrote")
    if path.is_dir():
        raise UserError(f"{what} file {path} is a directory, not a CSV")
    try:
        df = pd.read_csv(path, keep_default_na=False, na_values=["", "nan", "NaN"], dtype={"detected": str})
    except pd.errors.EmptyDataError:
        raise UserError(f"{what} file {path} is empty; run `avp run-trials` to fill it") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise UserError(f"{what} file {path} is not a readable CSV: {exc}") from None
    if df.empty:
        raise UserError(f"{what} file {path} has a header but no rows; run `avp run-trials` to fill it")
    return df


def _check_columns(df: pd.DataFrame, required: Sequence[str], path: Path, what: str) -> None:
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise UserError(
            f"{what} file {path} lacks the required column{'s' if len(missing) > 1 else ''} "
            f"{', '.join(missing)}; was it written by `avp run-trials`"
            f"{' --steps' if what == 'steps' else ''}?"
        )


def _coerce_numeric(df: pd.DataFrame, columns: Iterable[str], path: Path) -> None:
    for col in columns:
        converted = pd.to_numeric(df[col], errors="coerce")
        bad = converted.isna() & df[col].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise UserError(
                f"{path}: column {col} must be numeric, row {row + 2} has {df[col].iloc[row]!r}"
            )
        df[col] = converted


def _fill_method_columns(df: pd.DataFrame) -> None:
    for col, default in OPTIONAL_DEFAULTS.items():
        if col not in df.columns:
            df[col] = default
    if "planner" not in df.columns:
        df["planner"] = df["strategy"]
    for col in ("config", "estimator", "strategy", "planner"):
        df[col] = df[col].astype(str)
    df.loc[df["strategy"] == RANDOM, "planner"] = RANDOM


def _parse_bool(series: pd.Series, path: Path) -> pd.Series:
    if series.dtype == bool:
        return series
    text = series.astype(str).str.strip().str.lower()
    mapping = {"true": True, "1": True, "1.0": True, "yes": True, "false": False, "0": False,
               "0.0": False, "no": False}  # fmt: skip
    parsed = text.map(mapping)
    if parsed.isna().any():
        bad = series[parsed.isna()].iloc[0]
        raise UserError(f"{path}: column class_correct must be True or False, found {bad!r}")
    return parsed.astype(bool)


def load_results(paths: Sequence[Path]) -> pd.DataFrame:
    """Read and validate one or more results CSVs into one DataFrame (grouped later by `config`).

    Raises `UserError` for a missing file, an empty file, missing columns (all named), non-numeric values
    and a (config, method, threshold, trial) that appears twice.
    """
    if not paths:
        raise UserError("give at least one results CSV")
    frames = []
    for path in paths:
        df = _read_csv(path, "results")
        _check_columns(df, RESULTS_COLUMNS, path, "results")
        _coerce_numeric(df, _NUMERIC_RESULTS, path)
        _fill_method_columns(df)
        df["class_correct"] = _parse_bool(df["class_correct"], path)
        df["trial"] = df["trial"].astype(int)
        df["source"] = str(path)
        frames.append(df)
    df = pd.concat(frames, ignore_index=True)
    key = GROUP + ["trial"]
    dup = df.duplicated(key, keep=False)
    if dup.any():
        first = df[dup].iloc[0]
        sources = sorted(set(df[dup & (df[key] == first[key]).all(axis=1)]["source"]))
        raise UserError(
            f"trial {first['trial']} of config {first['config']}, {_method_label(first)}, threshold "
            f"{first['stop_angular_std_deg']:g}° appears more than once (in {', '.join(sources)}); "
            "give each run once, or rename the config of a second run"
        )
    return df


def load_configs(paths: Sequence[Path]) -> dict[str, dict]:
    """The resolved configs `<stem>.config.yaml` next to the results files, by config name (if present)."""
    import yaml

    configs: dict[str, dict] = {}
    for path in paths:
        candidate = Path(path).with_name(f"{Path(path).stem}.config.yaml")
        if not candidate.is_file():
            continue
        try:
            cfg = yaml.safe_load(candidate.read_text())
        except (yaml.YAMLError, OSError):
            continue
        if isinstance(cfg, dict) and "name" in cfg:
            configs.setdefault(str(cfg["name"]), cfg)
    return configs


def load_steps(path: Path, results: pd.DataFrame) -> pd.DataFrame:
    """Read a steps CSV and check that it belongs to `results`: same configs, methods and trials."""
    df = _read_csv(path, "steps")
    _check_columns(df, STEPS_COLUMNS, path, "steps")
    _coerce_numeric(df, _NUMERIC_STEPS, path)
    _fill_method_columns(df)
    df["trial"] = df["trial"].astype(int)
    df["step"] = df["step"].astype(int)
    df["viewpoint"] = df["viewpoint"].astype(int)
    df["detected"] = df["detected"].fillna("").astype(str)

    configs = set(results["config"])
    other = sorted(set(df["config"]) - configs)
    if other:
        raise UserError(
            f"steps file {path} is of config {', '.join(other)} but the results are of "
            f"{', '.join(sorted(configs))}; give the --steps file written by the same `avp run-trials`"
        )
    key = GROUP + ["trial"]
    known = set(map(tuple, _round_thresholds(results)[key].itertuples(index=False)))
    keys = _round_thresholds(df)[key].drop_duplicates()
    unknown = [k for k in map(tuple, keys.itertuples(index=False)) if k not in known]
    if unknown:
        c, e, s, p, t, n = unknown[0]
        raise UserError(
            f"steps file {path} has {len(unknown)} trial(s) that are not in the results, e.g. trial {n} of "
            f"config {c}, {e} {s}{'' if s == p else '/' + p}, threshold {t:g}°; "
            "give the --steps file written by the same `avp run-trials`"
        )
    return df


def _round_thresholds(df: pd.DataFrame) -> pd.DataFrame:
    out = df.copy()
    out["stop_angular_std_deg"] = out["stop_angular_std_deg"].round(6)
    return out


# --------------------------------------------------------------------------------------------- statistics


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the two-sided Student-t confidence interval (nan bounds for fewer than two values)."""
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    n = x.size
    if n == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if n < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    return mean, mean - half, mean + half


def wilcoxon_p(differences: Sequence[float]) -> float:
    """Two-sided Wilcoxon signed-rank p-value; 1.0 when every difference is zero, nan when there are none."""
    d = np.asarray(differences, dtype=float)
    d = d[~np.isnan(d)]
    if d.size == 0:
        return math.nan
    if np.all(d == 0):
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(stats.wilcoxon(d).pvalue)


def wrapped_deg(delta: np.ndarray | pd.Series) -> np.ndarray:
    """An angle difference in degrees wrapped to [-180, 180)."""
    return (np.asarray(delta, dtype=float) + 180.0) % 360.0 - 180.0


def _groups(df: pd.DataFrame):
    order = df.assign(_random_first=df["strategy"] != RANDOM).sort_values(
        ["config", "stop_angular_std_deg", "estimator", "_random_first", "strategy", "planner"]
    )
    keys = order[GROUP].drop_duplicates()
    for key in keys.itertuples(index=False):
        mask = (df[GROUP] == pd.Series(tuple(key), index=GROUP)).all(axis=1)
        yield dict(zip(GROUP, key, strict=True)), df[mask]


def table1(df: pd.DataFrame, paper: bool = False) -> pd.DataFrame:
    """Table I, one row per (config, method, threshold): views with a 95 % t-interval, mean errors,
    class accuracy, share stopped by `max_views`, median step time; with `paper`, the paper's figures."""
    rows = []
    for key, g in _groups(df):
        mean, low, high = mean_ci(g["views"])
        rows.append(
            {
                **key,
                "trials": len(g),
                "mean_views": mean,
                "views_ci_low": low,
                "views_ci_high": high,
                "mean_translational_error_m": g["translational_error_m"].mean(),
                "mean_angular_error_deg": g["angular_error_deg"].mean(),
                "class_accuracy": g["class_correct"].mean(),
                "share_max_views": (g["stopped_by"].astype(str) == "max_views").mean(),
                "step_ms_median": g["step_ms_median"].median(),
                "step_ms_max": g["step_ms_max"].max(),
            }
        )
    out = pd.DataFrame(rows)
    return _with_paper(out) if paper else out


def _with_paper(out: pd.DataFrame) -> pd.DataFrame:
    paper_cols = [c for c in PAPER_TABLE1.columns if c.startswith("paper_")]
    values = {c: [] for c in paper_cols}
    for _, row in out.iterrows():
        match = PAPER_TABLE1[
            (PAPER_TABLE1["strategy"] == row["strategy"])
            & np.isclose(PAPER_TABLE1["stop_angular_std_deg"], row["stop_angular_std_deg"])
        ]
        for c in paper_cols:
            values[c].append(float(match[c].iloc[0]) if len(match) else math.nan)
    return out.assign(**values)


def accuracy_table(df: pd.DataFrame) -> pd.DataFrame:
    """Median and 90th-percentile errors, the share of flipped angles (> 90°), and the calibration: the
    share of trials whose truth lies within 2σ of the final merged estimate, per dimension and jointly."""
    rows = []
    for key, g in _groups(df):
        within_x = (g["true_x"] - g["est_x"]).abs() <= 2 * g["est_std_x"]
        within_y = (g["true_y"] - g["est_y"]).abs() <= 2 * g["est_std_y"]
        within_t = np.abs(wrapped_deg(g["true_theta_deg"] - g["est_theta_deg"])) <= 2 * g["est_std_theta_deg"]
        rows.append(
            {
                **key,
                "trials": len(g),
                "median_translational_error_m": g["translational_error_m"].median(),
                "p90_translational_error_m": g["translational_error_m"].quantile(0.9),
                "median_angular_error_deg": g["angular_error_deg"].median(),
                "p90_angular_error_deg": g["angular_error_deg"].quantile(0.9),
                "share_flipped": (g["angular_error_deg"] > FLIP_DEG).mean(),
                "within_2sigma_x": within_x.mean(),
                "within_2sigma_y": within_y.mean(),
                "within_2sigma_theta": within_t.mean(),
                "within_2sigma_joint": (within_x & within_y & within_t).mean(),
            }
        )
    return pd.DataFrame(rows)


def paired_comparison(df: pd.DataFrame, paper: bool = False) -> pd.DataFrame:
    """Each non-random method against random, per config and threshold, on the trials both ran.

    The baseline is the random strategy with the same estimator if there is one, else the random rows of
    another estimator (gmm first). Difference = method − random in views: mean with a paired-t 95 % CI,
    the Wilcoxon signed-rank p-value, and the ratio of mean views method / random.
    """
    rows = []
    for (config, thr), g in df.groupby(["config", "stop_angular_std_deg"], sort=True):
        randoms = g[g["strategy"] == RANDOM]
        if randoms.empty:
            continue
        random_estimators = sorted(set(randoms["estimator"]), key=lambda e: (e != "gmm", e))
        methods = g[g["strategy"] != RANDOM][METHOD].drop_duplicates().sort_values(METHOD)
        for est, strategy, planner in methods.itertuples(index=False):
            base_est = est if est in random_estimators else random_estimators[0]
            m = g[(g["estimator"] == est) & (g["strategy"] == strategy) & (g["planner"] == planner)]
            b = randoms[randoms["estimator"] == base_est]
            pairs = m[["trial", "views"]].merge(b[["trial", "views"]], on="trial", suffixes=("", "_random"))
            if pairs.empty:
                continue
            d = (pairs["views"] - pairs["views_random"]).to_numpy(dtype=float)
            mean_d, low, high = mean_ci(d)
            mean_m, mean_r = pairs["views"].mean(), pairs["views_random"].mean()
            rows.append(
                {
                    "config": config,
                    "stop_angular_std_deg": thr,
                    "estimator": est,
                    "strategy": strategy,
                    "planner": planner,
                    "baseline_estimator": base_est,
                    "pairs": len(pairs),
                    "mean_views": mean_m,
                    "mean_views_random": mean_r,
                    "mean_difference": mean_d,
                    "difference_ci_low": low,
                    "difference_ci_high": high,
                    "wilcoxon_p": wilcoxon_p(d),
                    "ratio": mean_m / mean_r if mean_r else math.nan,
                }
            )
    out = pd.DataFrame(rows)
    if paper and not out.empty:
        diff, ratio = [], []
        for _, row in out.iterrows():
            ref = PAPER_TABLE1[np.isclose(PAPER_TABLE1["stop_angular_std_deg"], row["stop_angular_std_deg"])]
            planned = ref[ref["strategy"] == row["strategy"]]["paper_mean_views"]
            rnd = ref[ref["strategy"] == RANDOM]["paper_mean_views"]
            ok = len(planned) and len(rnd)
            diff.append(float(planned.iloc[0] - rnd.iloc[0]) if ok else math.nan)
            ratio.append(float(planned.iloc[0] / rnd.iloc[0]) if ok else math.nan)
        out = out.assign(paper_mean_difference=diff, paper_ratio=ratio)
    return out


def report_tables(df: pd.DataFrame, paper: bool = False) -> dict[str, pd.DataFrame]:
    """The three tables of the report, in the order they are printed."""
    return {
        "table1": table1(df, paper=paper),
        "accuracy": accuracy_table(df),
        "paired": paired_comparison(df, paper=paper),
    }


# --------------------------------------------------------------------------------------------- rendering

TITLES = {
    "table1": "Table I: views and errors per method and threshold",
    "accuracy": "Accuracy: error quantiles, flipped angles, calibration (truth within 2σ)",
    "paired": "Paired comparison with random (same trials): method − random",
}


def _method_label(row: Mapping) -> str:
    label = f"{row['estimator']} {row['strategy']}"
    if row["strategy"] != RANDOM and row["planner"] != row["strategy"]:
        label += f"/{row['planner']}"
    return label


def _num(x: float, digits: int = 2) -> str:
    return "–" if pd.isna(x) else f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return "–" if pd.isna(x) else f"{100 * x:.1f} %"


def _p(x: float) -> str:
    if pd.isna(x):
        return "–"
    return f"{x:.3f}" if x >= 1e-3 else f"{x:.1e}"


def _ci(mean: float, low: float, high: float, digits: int = 2) -> str:
    if pd.isna(low):
        return _num(mean, digits)
    return f"{_num(mean, digits)} [{_num(low, digits)}, {_num(high, digits)}]"


def _markdown_rows(name: str, t: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    lead = ["config", "method", "threshold (°)"]

    def key(r):
        return [str(r["config"]), _method_label(r), f"{r['stop_angular_std_deg']:g}"]

    rows = []
    if name == "table1":
        header = lead + ["trials", "mean views (95 % CI)", "transl. error (m)", "angular error (°)",
                         "class accuracy", "stopped by max_views", "step ms (median)"]  # fmt: skip
        has_paper = "paper_mean_views" in t.columns
        if has_paper:
            header += ["paper views", "paper transl. (m)", "paper angular (°)"]
        for _, r in t.iterrows():
            row = key(r) + [str(r["trials"]), _ci(r["mean_views"], r["views_ci_low"], r["views_ci_high"]),
                            _num(r["mean_translational_error_m"]), _num(r["mean_angular_error_deg"]),
                            _pct(r["class_accuracy"]), _pct(r["share_max_views"]),
                            _num(r["step_ms_median"], 3)]  # fmt: skip
            if has_paper:
                row += [_num(r["paper_mean_views"]), _num(r["paper_translational_error_m"]),
                        _num(r["paper_angular_error_deg"])]  # fmt: skip
            rows.append(row)
    elif name == "accuracy":
        header = lead + ["trials", "transl. median (m)", "transl. p90 (m)", "angular median (°)",
                         "angular p90 (°)", "flipped > 90°", "x within 2σ", "y within 2σ", "θ within 2σ",
                         "all within 2σ"]  # fmt: skip
        for _, r in t.iterrows():
            rows.append(key(r) + [str(r["trials"]), _num(r["median_translational_error_m"]),
                                  _num(r["p90_translational_error_m"]), _num(r["median_angular_error_deg"]),
                                  _num(r["p90_angular_error_deg"]), _pct(r["share_flipped"]),
                                  _pct(r["within_2sigma_x"]), _pct(r["within_2sigma_y"]),
                                  _pct(r["within_2sigma_theta"]),
                                  _pct(r["within_2sigma_joint"])])  # fmt: skip
    elif name == "paired":
        header = lead + ["baseline", "pairs", "views", "views (random)", "Δ views (95 % CI)",
                         "Wilcoxon p", "ratio"]  # fmt: skip
        has_paper = "paper_mean_difference" in t.columns
        if has_paper:
            header += ["paper Δ views", "paper ratio"]
        for _, r in t.iterrows():
            row = key(r) + [f"{r['baseline_estimator']} random", str(r["pairs"]), _num(r["mean_views"]),
                            _num(r["mean_views_random"]),
                            _ci(r["mean_difference"], r["difference_ci_low"], r["difference_ci_high"]),
                            _p(r["wilcoxon_p"]), _num(r["ratio"], 3)]  # fmt: skip
            if has_paper:
                row += [_num(r["paper_mean_difference"]), _num(r["paper_ratio"], 3)]
            rows.append(row)
    else:
        header = [str(c) for c in t.columns]
        rows = [[str(v) for v in r] for r in t.itertuples(index=False)]
    return header, rows


def _markdown_table(header: list[str], rows: list[list[str]]) -> str:
    def esc(s: str) -> str:
        return s.replace("|", "\\|")

    lines = ["| " + " | ".join(map(esc, header)) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(lines)


def _json_ready(t: pd.DataFrame) -> list[dict]:
    records = []
    for rec in t.to_dict(orient="records"):
        clean = {}
        for k, v in rec.items():
            if isinstance(v, np.generic):
                v = v.item()
            if isinstance(v, float) and math.isnan(v):
                v = None
            clean[k] = v
        records.append(clean)
    return records


def merged_table(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Table I and the accuracy table side by side, one row per (config, method, threshold)."""
    t1 = tables["table1"]
    acc = tables.get("accuracy")
    if acc is None or acc.empty or t1.empty:
        return t1
    return t1.merge(acc.drop(columns=["trials"]), on=GROUP, how="left")


def render(tables: Mapping[str, pd.DataFrame], fmt: str = "markdown") -> str:
    """The tables as text: `markdown` (titled tables), `csv` (Table I merged with the accuracy columns,
    one CSV) or `json` (one object, a list of records per table; NaN → null)."""
    if fmt == "markdown":
        parts = []
        for name, t in tables.items():
            parts.append(f"## {TITLES.get(name, name)}\n")
            if t.empty:
                parts.append(
                    "(no planned method with a random baseline on the same trials)\n"
                    if name == "paired"
                    else "(empty)\n"
                )
                continue
            parts.append(_markdown_table(*_markdown_rows(name, t)) + "\n")
        return "\n".join(parts)
    if fmt == "csv":
        return merged_table(tables).to_csv(index=False)
    if fmt == "json":
        return json.dumps({name: _json_ready(t) for name, t in tables.items()}, indent=2) + "\n"
    raise UserError(f"unknown format {fmt!r}; use markdown, csv or json")


def write_tables(tables: Mapping[str, pd.DataFrame], out_dir: Path) -> list[Path]:
    """Write `table1.md` (all tables), `table1.csv` (merged Table I) and `paired.csv`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "table1.md", out_dir / "table1.csv"]
    paths[0].write_text(render(tables, "markdown"))
    paths[1].write_text(render(tables, "csv"))
    if "paired" in tables:
        paths.append(out_dir / "paired.csv")
        tables["paired"].to_csv(paths[-1], index=False)
    return paths


# --------------------------------------------------------------------------------------------- one trial


@dataclass(frozen=True)
class TrialSteps:
    """The steps of one trial of one method and threshold, with the posteriors parsed."""

    key: dict
    steps: pd.DataFrame
    result: pd.Series
    posteriors: list[list[dict]]
    best: list[str]


def select_trial(results: pd.DataFrame, steps: pd.DataFrame, trial: int | None = None) -> TrialSteps:
    """Pick the trial drawn in Figures 4 and 5: `trial` (default the first trial of the first planned
    method in the steps file), preferring planned methods and the first config and threshold."""
    s = steps.assign(_random=steps["strategy"] == RANDOM).sort_values(
        ["config", "_random", "estimator", "strategy", "planner", "stop_angular_std_deg", "trial", "step"]
    )
    if trial is not None:
        s = s[s["trial"] == trial]
        if s.empty:
            have = sorted(set(steps["trial"]))
            shown = ", ".join(map(str, have[:10])) + (" …" if len(have) > 10 else "")
            raise UserError(f"trial {trial} is not in the steps file; it has trials {shown}")
    first = s.iloc[0]
    key = {c: first[c] for c in GROUP + ["trial"]}
    mask = (s[list(key)] == pd.Series(key)).all(axis=1)
    rows = s[mask].sort_values("step").reset_index(drop=True)
    rmask = (_round_thresholds(results)[list(key)] == pd.Series(_rounded(key))).all(axis=1)
    result = results[rmask.to_numpy()].iloc[0]

    posteriors, best = [], []
    for _, row in rows.iterrows():
        where = f"steps file, trial {key['trial']} step {row['step']}"
        try:
            probs = json.loads(row["class_probabilities"])
            post = json.loads(row["posterior"])
        except (TypeError, json.JSONDecodeError) as exc:
            raise UserError(f"{where}: class_probabilities or posterior is not JSON ({exc})") from None
        if not isinstance(probs, dict) or not probs or not isinstance(post, list):
            raise UserError(f"{where}: class_probabilities must be an object and posterior a list")
        name = max(probs, key=lambda k: probs[k])
        entry = next((e for e in post if isinstance(e, dict) and e.get("object") == name), None)
        if entry is None:
            raise UserError(f"{where}: the posterior has no entry for the most probable class {name!r}")
        try:
            w = np.asarray(entry["weights"], dtype=float)
            mu = np.asarray(entry["means"], dtype=float)
            cov = np.asarray(entry["covariances"], dtype=float)
        except (KeyError, ValueError, TypeError) as exc:
            raise UserError(
                f"{where}: posterior of {name!r} needs weights, means and covariances ({exc})"
            ) from None
        k = w.size
        if mu.ndim != 2 or mu.shape[0] != k or mu.shape[1] < 3 or cov.shape != (k, mu.shape[1], mu.shape[1]):
            raise UserError(
                f"{where}: posterior of {name!r} must have K weights, K×D means and K×D×D covariances with "
                f"D ≥ 3 (x, y, theta); got {w.shape}, {mu.shape}, {cov.shape}"
            )
        posteriors.append(post)
        best.append(name)
    return TrialSteps(key=key, steps=rows, result=result, posteriors=posteriors, best=best)


def _rounded(key: dict) -> dict:
    return {**key, "stop_angular_std_deg": round(float(key["stop_angular_std_deg"]), 6)}


def _class_mixture(ts: TrialSteps, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    entry = next(e for e in ts.posteriors[i] if e.get("object") == ts.best[i])
    w = np.asarray(entry["weights"], dtype=float)
    return w / w.sum(), np.asarray(entry["means"], dtype=float), np.asarray(entry["covariances"], dtype=float)


def xy_marginal(weights: np.ndarray, means: np.ndarray, covs: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Density of a Gaussian mixture's x–y marginal (dims 0, 1) at `points` (P×2): the posterior
    integrated over the other dimensions, which for a mixture is the mixture of the marginals."""
    mu = means[:, :2]
    S = covs[:, :2, :2]
    diff = points[None, :, :] - mu[:, None, :]  # K×P×2
    L = np.linalg.cholesky(S)  # K×2×2
    z = np.linalg.solve(L[:, None], diff[..., None])[..., 0]  # K×P×2
    maha = np.sum(z**2, axis=-1)
    norm = 2 * np.pi * L[:, 0, 0] * L[:, 1, 1]
    return np.sum(weights[:, None] * np.exp(-0.5 * maha) / norm[:, None], axis=0)


def angular_marginal(
    weights: np.ndarray, means: np.ndarray, covs: np.ndarray, theta: np.ndarray, wraps: int = 6
) -> np.ndarray:
    """Density on the circle of the last dimension (radians): a wrapped-Gaussian mixture."""
    mu = means[:, -1]
    sd = np.sqrt(covs[:, -1, -1])
    shifts = 2 * np.pi * np.arange(-wraps, wraps + 1)
    d = theta[None, :, None] - mu[:, None, None] + shifts[None, None, :]
    dens = np.exp(-0.5 * (d / sd[:, None, None]) ** 2) / (np.sqrt(2 * np.pi) * sd[:, None, None])
    return np.sum(weights[:, None] * dens.sum(axis=-1), axis=0)


# --------------------------------------------------------------------------------------------- figures


def _figure(**kw):
    from matplotlib.figure import Figure

    return Figure(**kw)


def _group_label(key: Mapping) -> str:
    return f"{_method_label(key)} @ {key['stop_angular_std_deg']:g}°"


def _method_colors(df: pd.DataFrame) -> dict[str, str]:
    labels = [_method_label(k) for k, _ in _groups(df)]
    unique = list(dict.fromkeys(labels))
    palette = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"]
    return {m: palette[i % len(palette)] for i, m in enumerate(unique)}


def figure_views(df: pd.DataFrame, path: Path) -> Path:
    """Distribution of the number of views: one panel per config × threshold, bars per method."""
    configs = sorted(set(df["config"]))
    thresholds = sorted(set(df["stop_angular_std_deg"]))
    colors = _method_colors(df)
    fig = _figure(figsize=(5.2 * len(thresholds), 3.6 * len(configs) + 0.6), layout="constrained")
    axes = fig.subplots(len(configs), len(thresholds), squeeze=False)
    vmax = int(df["views"].max())
    for i, config in enumerate(configs):
        for j, thr in enumerate(thresholds):
            ax = axes[i][j]
            sub = df[(df["config"] == config) & (df["stop_angular_std_deg"] == thr)]
            groups = list(_groups(sub))
            width = 0.8 / max(len(groups), 1)
            for n, (key, g) in enumerate(groups):
                counts = g["views"].value_counts(normalize=True).sort_index()
                label = _method_label(key)
                ax.bar(counts.index + (n - (len(groups) - 1) / 2) * width, counts.to_numpy(), width=width,
                       color=colors[label], label=f"{label} (mean {g['views'].mean():.2f})")  # fmt: skip
                ax.axvline(g["views"].mean(), color=colors[label], ls="--", lw=1)
            ax.set_title(f"{config}: stop at σθ ≤ {thr:g}°")
            ax.set_xlabel("number of views")
            ax.set_ylabel("share of trials")
            ax.set_xticks(range(1, vmax + 1))
            ax.set_xlim(0.4, vmax + 0.6)
            if groups:
                ax.set_ylim(0, ax.get_ylim()[1] * (1.15 + 0.08 * len(groups)))
                ax.legend(fontsize=8, loc="upper left")
    fig.suptitle("Number of views until the stop rule, per method and threshold (dashed: mean)")
    fig.savefig(path, dpi=110)
    return path


def figure_errors(df: pd.DataFrame, path: Path) -> Path:
    """Translational and angular error distributions, one box per method × threshold."""
    configs = sorted(set(df["config"]))
    colors = _method_colors(df)
    n_groups = max(len(list(_groups(df[df["config"] == c]))) for c in configs)
    fig = _figure(figsize=(12, (0.45 * n_groups + 1.4) * len(configs) + 0.6), layout="constrained")
    axes = fig.subplots(len(configs), 2, squeeze=False)
    for i, config in enumerate(configs):
        groups = list(_groups(df[df["config"] == config]))[::-1]
        labels = [_group_label(k) for k, _ in groups]
        for j, (col, unit) in enumerate((("translational_error_m", "translational error (m)"),
                                         ("angular_error_deg", "angular error (°)"))):  # fmt: skip
            ax = axes[i][j]
            data = [g[col].dropna().to_numpy() for _, g in groups]
            box = ax.boxplot(data, orientation="horizontal", showmeans=True, patch_artist=True,
                             tick_labels=labels, widths=0.6,
                             meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "k"},
                             flierprops={"marker": ".", "markersize": 3, "alpha": 0.5})  # fmt: skip
            for patch, (key, _) in zip(box["boxes"], groups, strict=True):
                patch.set_facecolor(colors[_method_label(key)])
                patch.set_alpha(0.6)
            ax.set_xlabel(unit)
            ax.set_title(f"{config}: {unit.split(' (')[0]}")
            if col == "angular_error_deg":
                if any(len(x) and x.max() > FLIP_DEG for x in data):
                    ax.set_xscale("symlog", linthresh=10.0, linscale=1.0)
                    ax.axvline(FLIP_DEG, color="grey", ls=":", lw=1)
                    ax.set_xlim(0, 200)
                    ax.set_xlabel(f"{unit}; linear below 10°, log above")
                    ax.set_title(f"{config}: angular error (dotted: {FLIP_DEG:g}° flip)")
                else:
                    ax.set_xlim(left=0)
            ax.grid(axis="x", alpha=0.3)
            if j == 1:
                ax.tick_params(labelleft=False)
    fig.suptitle("Error distributions per method and threshold (box: quartiles, line: median, ◇: mean)")
    fig.savefig(path, dpi=110)
    return path


def _prism_outline(cfg: Mapping | None, obj: str, x: float, y: float, theta_deg: float) -> np.ndarray | None:
    """Vertices of the object's prism at the pose (face 0's outward normal along theta), if configured."""
    if not cfg:
        return None
    for o in cfg.get("objects") or []:
        if isinstance(o, dict) and str(o.get("name")) == str(obj) and isinstance(o.get("prism"), dict):
            try:
                n = int(o["prism"]["sides"])
                r = float(o["prism"]["circumradius"])
            except (KeyError, TypeError, ValueError):
                return None
            a = np.deg2rad(theta_deg) + np.pi / n + 2 * np.pi * np.arange(n + 1) / n
            return np.column_stack([x + r * np.cos(a), y + r * np.sin(a)])
    return None


def _viewpoints(steps: pd.DataFrame, config: str, cfg: Mapping | None) -> pd.DataFrame:
    """Viewpoint index → position and heading: those seen in the steps file, completed from the config ring
    (viewpoint i at angle 2πi/count around the centre, looking at it) when that agrees with what was seen."""
    seen = (
        steps[steps["config"] == config]
        .groupby("viewpoint")[["viewpoint_x", "viewpoint_y", "viewpoint_heading_deg"]]
        .first()
    )
    ring = (cfg or {}).get("viewpoints", {}).get("ring") if isinstance(cfg, Mapping) else None
    if not isinstance(ring, dict):
        return seen
    try:
        count, radius = int(ring["count"]), float(ring["radius"])
        cx, cy = (float(v) for v in ring.get("center", [0, 0]))
    except (KeyError, TypeError, ValueError):
        return seen
    a = 2 * np.pi * np.arange(count) / count
    full = pd.DataFrame(
        {
            "viewpoint_x": cx + radius * np.cos(a),
            "viewpoint_y": cy + radius * np.sin(a),
            "viewpoint_heading_deg": np.rad2deg(a + np.pi) % 360,
        },
        index=pd.Index(range(count), name="viewpoint"),
    )
    common = seen.index.intersection(full.index)
    agrees = len(common) == len(seen) and np.allclose(
        full.loc[common, ["viewpoint_x", "viewpoint_y"]], seen.loc[common, ["viewpoint_x", "viewpoint_y"]],
        atol=1e-3,
    )
    return full.combine_first(seen) if agrees else seen


def _extent(vps: pd.DataFrame, ts: TrialSteps) -> tuple[float, float, float, float]:
    xs = np.r_[vps["viewpoint_x"].to_numpy(), ts.result["true_x"], ts.result["est_x"]]
    ys = np.r_[vps["viewpoint_y"].to_numpy(), ts.result["true_y"], ts.result["est_y"]]
    pad = 0.12 * max(np.ptp(xs), np.ptp(ys), 1.0)
    cx, cy = (xs.max() + xs.min()) / 2, (ys.max() + ys.min()) / 2
    half = max(np.ptp(xs), np.ptp(ys)) / 2 + pad
    return cx - half, cx + half, cy - half, cy + half


def _trial_title(ts: TrialSteps) -> str:
    k, r = ts.key, ts.result
    return (
        f"{k['config']}, {_method_label(k)}, stop at σθ ≤ {k['stop_angular_std_deg']:g}°, "
        f"trial {k['trial']}: "
        f"true {r['true_object']} at ({r['true_x']:.2f}, {r['true_y']:.2f}, {r['true_theta_deg']:.1f}°), "
        f"estimate {r['est_object']} at ({r['est_x']:.2f}, {r['est_y']:.2f}, {r['est_theta_deg']:.1f}°)"
    )


def figure_posteriors(ts: TrialSteps, steps: pd.DataFrame, cfg: Mapping | None, path: Path) -> Path:
    """The paper's Figure 4: per step, x–y contours of the most probable class's posterior integrated over
    the angle (top) and the angular marginal as a polar plot (bottom); the true pose in red."""
    n = len(ts.steps)
    ncols = min(n, 6)
    nrows = math.ceil(n / ncols)
    fig = _figure(figsize=(2.7 * ncols, 5.6 * nrows + 0.8), layout="constrained")
    grid = fig.add_gridspec(2 * nrows, ncols, height_ratios=[1.15, 1] * nrows)
    vps = _viewpoints(steps, ts.key["config"], cfg)
    x0, x1, y0, y1 = _extent(vps, ts)
    gx, gy = np.meshgrid(np.linspace(x0, x1, 160), np.linspace(y0, y1, 160))
    points = np.column_stack([gx.ravel(), gy.ravel()])
    theta = np.linspace(0, 2 * np.pi, 361)
    r = ts.result
    tx, ty, tt = float(r["true_x"]), float(r["true_y"]), np.deg2rad(float(r["true_theta_deg"]))
    arrow = 0.08 * (x1 - x0)
    for i, (_, row) in enumerate(ts.steps.iterrows()):
        w, mu, cov = _class_mixture(ts, i)
        top = fig.add_subplot(grid[2 * (i // ncols), i % ncols])
        dens = xy_marginal(w, mu, cov, points).reshape(gx.shape)
        if dens.max() > 0:
            top.contourf(gx, gy, dens, levels=np.linspace(0.1, 1.0, 7) * dens.max(), cmap="Blues", alpha=0.8)
            top.contour(gx, gy, dens, levels=np.linspace(0.1, 0.9, 5) * dens.max(), colors="navy",
                        linewidths=0.6)  # fmt: skip
        top.scatter(vps["viewpoint_x"], vps["viewpoint_y"], marker="s", s=10, c="lightgrey")
        top.scatter([row["viewpoint_x"]], [row["viewpoint_y"]], marker="s", s=30, c="k")
        top.plot([tx], [ty], "rx", ms=7, mew=2)
        top.arrow(tx, ty, arrow * np.cos(tt), arrow * np.sin(tt), color="r", width=0.0, head_width=arrow / 3)
        outline = _prism_outline(cfg, str(r["true_object"]), tx, ty, float(r["true_theta_deg"]))
        if outline is not None:
            top.plot(outline[:, 0], outline[:, 1], "r-", lw=0.8)
        top.set_xlim(x0, x1)
        top.set_ylim(y0, y1)
        top.set_aspect("equal")
        top.tick_params(labelsize=7)
        detected = row["detected"].replace(";", ", ") or "nothing"
        top.set_title(f"step {row['step']}: viewpoint {row['viewpoint']}\nsaw {detected}\n"
                      f"P({ts.best[i]}) = {_best_prob(row):.2f}", fontsize=8)  # fmt: skip
        if i % ncols == 0:
            top.set_ylabel("y (m)", fontsize=8)
        top.set_xlabel("x (m)", fontsize=8)

        pol = fig.add_subplot(grid[2 * (i // ncols) + 1, i % ncols], projection="polar")
        p = angular_marginal(w, mu, cov, theta)
        pol.plot(theta, p, color="navy", lw=1)
        pol.fill(theta, p, color="tab:blue", alpha=0.35)
        pmax = float(p.max()) if p.max() > 0 else 1.0
        pol.plot([tt, tt], [0, 1.05 * pmax], color="r", lw=1.5)
        pol.set_ylim(0, 1.1 * pmax)
        pol.set_yticklabels([])
        pol.tick_params(labelsize=7)
        pol.set_title(f"θ marginal, σθ = {row.get('std_theta_deg', math.nan):.1f}°"
                      if "std_theta_deg" in row else "θ marginal", fontsize=8)  # fmt: skip
    fig.suptitle(
        "Figure 4 — posterior of the most probable class after each step: x–y integrated over θ (top, "
        "■ current viewpoint) and θ marginal (polar, radius scaled per step); true pose in red\n"
        + _trial_title(ts),
        fontsize=9,
    )
    fig.savefig(path, dpi=110)
    return path


def _best_prob(row: pd.Series) -> float:
    probs = json.loads(row["class_probabilities"])
    return float(max(probs.values()))


def figure_viewpoints(ts: TrialSteps, steps: pd.DataFrame, cfg: Mapping | None, path: Path) -> Path:
    """The paper's Figure 5: the viewpoint ring numbered, the chosen sequence as numbered arrows, the true
    pose and the final estimate (object outlines when the config is available)."""
    fig = _figure(figsize=(7.2, 7.6), layout="constrained")
    ax = fig.add_subplot()
    vps = _viewpoints(steps, ts.key["config"], cfg)
    x0, x1, y0, y1 = _extent(vps, ts)
    size = x1 - x0
    cx, cy = vps["viewpoint_x"].mean(), vps["viewpoint_y"].mean()
    ring = (cfg or {}).get("viewpoints", {}).get("ring") if isinstance(cfg, Mapping) else None
    if isinstance(ring, dict) and "radius" in ring:
        c = ring.get("center", [0, 0])
        ax.add_patch(_circle((float(c[0]), float(c[1])), float(ring["radius"])))
    for idx, vp in vps.iterrows():
        h = np.deg2rad(vp["viewpoint_heading_deg"])
        ax.plot(vp["viewpoint_x"], vp["viewpoint_y"], marker=(3, 0, np.rad2deg(h) - 90), ms=13,
                color="dimgrey", ls="none")  # fmt: skip
        out = np.array([vp["viewpoint_x"] - cx, vp["viewpoint_y"] - cy])
        out = out / (np.linalg.norm(out) or 1.0)
        label_at = (vp["viewpoint_x"] + 0.07 * size * out[0], vp["viewpoint_y"] + 0.07 * size * out[1])
        ax.annotate(str(idx), label_at, ha="center", va="center", fontsize=11, fontweight="bold")
    seq = ts.steps["viewpoint"].to_list()
    pos = ts.steps[["viewpoint_x", "viewpoint_y"]].to_numpy(dtype=float)
    first = pos[0]
    ax.plot(*first, "o", ms=20, mfc="none", mec="tab:green", mew=2, label="viewpoint of step 1")
    inward = np.array([cx, cy]) - first
    inward = inward / (np.linalg.norm(inward) or 1.0)
    badge = {"boxstyle": "circle,pad=0.25", "fc": "tab:green", "ec": "none"}
    ax.annotate("1", first + 0.09 * size * inward, ha="center", va="center", fontsize=9, color="white",
                fontweight="bold", bbox=badge)  # fmt: skip
    for k in range(1, len(seq)):
        a, b = pos[k - 1], pos[k]
        if np.allclose(a, b):
            ax.annotate(f"{k + 1}", b, xytext=(12, 12), textcoords="offset points", color="tab:blue")
            continue
        ax.annotate("", xy=b, xytext=a, arrowprops={"arrowstyle": "-|>", "color": "tab:blue", "lw": 1.5,
                                                    "shrinkA": 9, "shrinkB": 9,
                                                    "connectionstyle": "arc3,rad=0.15"})  # fmt: skip
        mid = (a + b) / 2
        normal = np.array([-(b - a)[1], (b - a)[0]])
        mid = mid - 0.075 * normal
        ax.annotate(str(k + 1), mid, ha="center", va="center", fontsize=9, color="white", fontweight="bold",
                    bbox={"boxstyle": "circle,pad=0.25", "fc": "tab:blue", "ec": "none"})  # fmt: skip
    r = ts.result
    for label, obj, x, y, t, color, ls in (
        ("true pose", r["true_object"], r["true_x"], r["true_y"], r["true_theta_deg"], "tab:red", "-"),
        ("final estimate", r["est_object"], r["est_x"], r["est_y"], r["est_theta_deg"], "tab:orange", "--"),
    ):
        x, y, t = float(x), float(y), float(t)
        outline = _prism_outline(cfg, str(obj), x, y, t)
        if outline is not None:
            ax.plot(outline[:, 0], outline[:, 1], color=color, ls=ls, lw=1.5)
        ax.plot([x], [y], marker="o" if ls == "-" else "x", color=color, ms=6, ls="none",
                label=f"{label}: {obj} ({x:.2f}, {y:.2f}, {t:.1f}°)")  # fmt: skip
        length = 0.1 * size
        ax.annotate("", xy=(x + length * np.cos(np.deg2rad(t)), y + length * np.sin(np.deg2rad(t))),
                    xytext=(x, y),
                    arrowprops={"arrowstyle": "->", "color": color, "lw": 1.5, "ls": ls})  # fmt: skip
    ax.set_xlim(x0 - 0.05 * size, x1 + 0.05 * size)
    ax.set_ylim(y0 - 0.05 * size, y1 + 0.05 * size)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.2)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=8, ncols=1, frameon=False)
    fig.suptitle(
        "Figure 5 — viewpoint sequence " + " → ".join(map(str, seq)) + "\n"
        f"{ts.key['config']}, {_method_label(ts.key)}, σθ ≤ {ts.key['stop_angular_std_deg']:g}°, "
        f"trial {ts.key['trial']}\nbold: viewpoint index; numbered arrow n: the move to step n's viewpoint; "
        "short arrows: object heading θ",
        fontsize=9,
    )
    fig.savefig(path, dpi=110)
    return path


def _circle(center: tuple[float, float], radius: float):
    from matplotlib.patches import Circle

    return Circle(center, radius, fill=False, ls=":", color="grey")


def write_figures(
    df: pd.DataFrame,
    steps_df: pd.DataFrame | None,
    out_dir: Path,
    trial: int | None = None,
    configs: Mapping[str, dict] | None = None,
) -> list[Path]:
    """Write `views.png` and `errors.png`; with a steps table also `figure4.png` (posterior sequence) and
    `figure5.png` (viewpoint sequence) of one trial (see `select_trial`). Returns the paths written."""
    out_dir = Path(out_dir)
    ts = select_trial(df, steps_df, trial) if steps_df is not None else None  # validate before writing
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [figure_views(df, out_dir / "views.png"), figure_errors(df, out_dir / "errors.png")]
    if ts is not None:
        cfg = (configs or {}).get(str(ts.key["config"]))
        paths.append(figure_posteriors(ts, steps_df, cfg, out_dir / "figure4.png"))
        paths.append(figure_viewpoints(ts, steps_df, cfg, out_dir / "figure5.png"))
    return paths
