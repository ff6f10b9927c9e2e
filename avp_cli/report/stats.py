"""Statistics of the loaded results: confidence intervals (of means and of ratios of paired means), the
Wilcoxon tests, the 2σ coverage, Table I, the accuracy table and the paired comparison of each planned
method with random on the same trials; the zoo (`avp_cli.studies.zoo`) and the peer comparison
(`avp_cli.studies.compare`) use them too.

Pure functions of DataFrames (as `avp_cli.report.load` returns them); nothing here reads or writes files.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator, Sequence

import numpy as np
import pandas as pd
from scipy import stats

from avp_cli.planning.methods import ORACLE, PLANNED
from avp_cli.report.load import BASE, GROUP, RANDOM, swept_keys
from avp_cli.run.records import RESULT_BOUNDS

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
MIN_CI_N = 5
"""The fewest values (trials, pairs) for which the report gives a confidence interval: with fewer the
t-interval is too wide to say anything (±12.7 s/√2 for two) and the tables say "n too small" (NaN bounds:
null in JSON, empty cells in CSV)."""


def mean_ci(
    values: Sequence[float] | np.ndarray,
    level: float = 0.95,
    bounds: tuple[float, float] | None = None,
    min_n: int = 2,
) -> tuple[float, float, float]:
    """Mean and the two-sided Student-t confidence interval, clipped to `bounds` (low, high) when the
    quantity cannot leave them (views ≥ 1, errors ≥ 0, angles ≤ 180°); NaN bounds for fewer than `min_n`
    values (at least 2)."""
    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    n = x.size
    if n == 0:
        return math.nan, math.nan, math.nan
    mean = float(x.mean())
    if n < max(min_n, 2):
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * x.std(ddof=1) / math.sqrt(n))
    low, high = mean - half, mean + half
    if bounds is not None:
        low, high = max(low, bounds[0]), min(high, bounds[1])
    return mean, low, high


def _bounded_ci(values: Sequence[float], column: str) -> tuple[float, float, float]:
    """`mean_ci` of a results column: clipped to the column's bound in the records schema, NaN bounds for
    fewer than `MIN_CI_N` values."""
    bound = RESULT_BOUNDS[column]
    return mean_ci(values, bounds=(bound.low, bound.high), min_n=MIN_CI_N)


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


def wilcoxon_greater_p(differences: np.ndarray) -> float:
    """One-sided Wilcoxon signed-rank p-value of "the differences are positive"; zeros are dropped first (so
    that small samples without them get the exact distribution), 1.0 when every difference is zero."""
    d = np.asarray(differences)
    d = d[d != 0]
    if d.size == 0:
        return 1.0
    return float(stats.wilcoxon(d, alternative="greater").pvalue)


def ratio_ci(method: np.ndarray, baseline: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Ratio R of the means method / baseline of paired values (N,) and its delta-method t-interval: the
    interval of the mean of d_i = m_i − R b_i, divided by the baseline's mean; NaN bounds for N < 2."""
    n = method.size
    r = method.mean() / baseline.mean()
    if n < 2:
        return r, math.nan, math.nan
    d = method - r * baseline
    half = stats.t.ppf(0.5 + level / 2, n - 1) * d.std(ddof=1) / math.sqrt(n) / baseline.mean()
    return r, r - half, r + half


def wrapped_deg(delta: np.ndarray | pd.Series) -> np.ndarray:
    """An angle difference in degrees wrapped to [-180, 180)."""
    return (np.asarray(delta, dtype=float) + 180.0) % 360.0 - 180.0


def within_2sigma(g: pd.DataFrame) -> tuple[pd.Series, pd.Series, pd.Series]:
    """Per row of results `g`: whether the truth lies within 2 merged standard deviations of the final
    estimate in x, in y and in θ (the wrapped difference)."""
    within_x = (g["true_x"] - g["est_x"]).abs() <= 2 * g["est_std_x"]
    within_y = (g["true_y"] - g["est_y"]).abs() <= 2 * g["est_std_y"]
    within_t = np.abs(wrapped_deg(g["true_theta_deg"] - g["est_theta_deg"])) <= 2 * g["est_std_theta_deg"]
    return within_x, within_y, within_t


def iter_groups(df: pd.DataFrame) -> Iterator[tuple[dict, pd.DataFrame]]:
    """(key, rows) per (config, method, threshold): by config and threshold, random first."""
    order = df.assign(_random_first=df["strategy"] != RANDOM).sort_values(
        ["config", "stop_angular_std_deg", "estimator", "_random_first", "strategy", "planner"]
    )
    keys = order[GROUP].drop_duplicates()
    positions = df.groupby(GROUP, sort=False, dropna=False).indices  # one pass over the rows
    for key in keys.itertuples(index=False):
        yield dict(zip(GROUP, key, strict=True)), df.iloc[positions[tuple(key)]]


def table1(df: pd.DataFrame, paper: bool = False, guess: pd.DataFrame | None = None) -> pd.DataFrame:
    """Table I, one row per (config, method, threshold): views with a 95 % t-interval (`_bounded_ci`), mean errors,
    class accuracy, share stopped by `max_views`, median step time; with `guess` (per-row errors of the
    constant guess, `avp_cli.report.baseline`) its mean errors beside the method's; with `paper`, the
    paper's figures."""
    rows = []
    for key, g in iter_groups(df):
        mean, low, high = _bounded_ci(g["views"], "views")
        row = {
            **key,
            "trials": len(g),
            "mean_views": mean,
            "views_ci_low": low,
            "views_ci_high": high,
            "mean_translational_error_m": g["translational_error_m"].mean(),
            "mean_angular_error_deg": g["angular_error_deg"].mean(),
        }
        if guess is not None:
            row.update(guess.loc[g.index].mean().to_dict())
        row.update(
            {
                "class_accuracy": g["class_correct"].mean(),
                # a kind whose classes are hypotheses (the table-top's class × stable pose): the class alone
                **({"object_accuracy": g["object_correct"].mean()} if "object_correct" in g else {}),
                "share_max_views": (g["stopped_by"].astype(str) == "max_views").mean(),
                "step_ms_median": g["step_ms_median"].median(),
                "step_ms_max": g["step_ms_max"].max(),
            }
        )
        rows.append(row)
    out = pd.DataFrame(rows)
    return _with_paper(out) if paper else out


def _paper_rows(strategy: str, threshold: float) -> pd.DataFrame:
    same = PAPER_TABLE1["strategy"] == strategy
    return PAPER_TABLE1[same & np.isclose(PAPER_TABLE1["stop_angular_std_deg"], threshold)]


def _with_paper(out: pd.DataFrame) -> pd.DataFrame:
    paper_cols = [c for c in PAPER_TABLE1.columns if c.startswith("paper_")]
    values: dict[str, list[float]] = {c: [] for c in paper_cols}
    for _, row in out.iterrows():
        match = _paper_rows(row["strategy"], row["stop_angular_std_deg"])
        for c in paper_cols:
            values[c].append(float(match[c].iloc[0]) if len(match) else math.nan)
    return out.assign(**values)


def accuracy_table(df: pd.DataFrame) -> pd.DataFrame:
    """Median and 90th-percentile errors, the share of flipped angles (> 90°), and the calibration: the
    share of trials whose truth lies within 2σ of the final merged estimate, per dimension and jointly."""
    rows = []
    for key, g in iter_groups(df):
        within_x, within_y, within_t = within_2sigma(g)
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
    by_point: dict[tuple, dict[tuple, pd.DataFrame]] = {}  # (config, threshold) → method → rows: one pass
    for (config, est, strategy, planner, thr), g in df.groupby(GROUP, sort=False):
        by_point.setdefault((config, thr), {})[(est, strategy, planner)] = g
    rows = []
    for config, thr in sorted(by_point):
        methods = by_point[(config, thr)]
        random_estimators = sorted({e for e, s, _ in methods if s == RANDOM}, key=lambda e: (e != "gmm", e))
        if not random_estimators:
            continue
        for est, strategy, planner in sorted(k for k in methods if k[1] != RANDOM):
            base_est = est if est in random_estimators else random_estimators[0]
            m, b = methods[(est, strategy, planner)], methods[(base_est, RANDOM, RANDOM)]
            _, i, j = np.intersect1d(m["trial"].to_numpy(), b["trial"].to_numpy(), return_indices=True)
            if not i.size:
                continue
            views, views_random = m["views"].to_numpy()[i], b["views"].to_numpy()[j]
            d = (views - views_random).astype(float)
            mean_d, low, high = mean_ci(d, min_n=MIN_CI_N)
            mean_m, mean_r = float(np.mean(views)), float(np.mean(views_random))
            rows.append(
                {
                    "config": config,
                    "stop_angular_std_deg": thr,
                    "estimator": est,
                    "strategy": strategy,
                    "planner": planner,
                    "baseline_estimator": base_est,
                    "pairs": int(i.size),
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
            planned = _paper_rows(row["strategy"], row["stop_angular_std_deg"])["paper_mean_views"]
            rnd = _paper_rows(RANDOM, row["stop_angular_std_deg"])["paper_mean_views"]
            ok = len(planned) and len(rnd)
            diff.append(float(planned.iloc[0] - rnd.iloc[0]) if ok else math.nan)
            ratio.append(float(planned.iloc[0] / rnd.iloc[0]) if ok else math.nan)
        out = out.assign(paper_mean_difference=diff, paper_ratio=ratio)
    return out


MEASURES = {"views": "views", "translational_error_m": "translational_error", "angular_error_deg": "angular_error"}
"""The sweep table's measures: results column → prefix of its CI columns."""


def sweep_table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per sweep point × method × threshold of the sweeps' rows of `df`, in file order: the base
    config, the swept keys' values, trials, and views and both errors as mean with a 95 % t-interval
    (`<prefix>_ci_low`, `<prefix>_ci_high`), the median angular error and the class accuracy. Empty when no
    file is a sweep's."""
    swept = swept_keys(df)
    if not swept:
        return pd.DataFrame()
    keys = [BASE, *swept, *GROUP[1:]]
    values = df[swept].fillna("")  # a key of another sweep, or a run that is no sweep's
    points = df[values.ne("").any(axis=1)].assign(**values)
    rows = []
    for key, g in points.groupby(keys, sort=False):
        row = {**dict(zip(keys, key, strict=True)), "trials": len(g)}
        for col, prefix in MEASURES.items():
            row[f"mean_{col}"], row[f"{prefix}_ci_low"], row[f"{prefix}_ci_high"] = _bounded_ci(g[col], col)
        row["median_angular_error_deg"] = g["angular_error_deg"].median()
        row["class_accuracy"] = g["class_correct"].mean()
        rows.append(row)
    return pd.DataFrame(rows)


def headroom(df: pd.DataFrame) -> pd.DataFrame:
    """How much of what any planner could save each planned method takes: per config and threshold where the
    oracle ran (`avp_cli.planning.oracle`, it knows the truth), each planned method of the oracle's estimator
    beside the random strategy and the oracle of that estimator, on the trials all three ran: their mean
    views, the oracle × random ratio and the method's share of the oracle's gain, (random − method) /
    (random − oracle), each with its delta-method 95 % CI (`ratio_ci`). Empty without oracle rows."""
    rows = []
    keys = ["config", "stop_angular_std_deg", "estimator"]
    for (config, thr, est), g in df[df["strategy"] == ORACLE].groupby(keys, sort=True):
        point = df[(df["config"] == config) & (df["stop_angular_std_deg"] == thr) & (df["estimator"] == est)]
        rnd = point[point["strategy"] == RANDOM]
        for planner, m in point[point["strategy"] == PLANNED].groupby("planner", sort=True):
            common = np.intersect1d(np.intersect1d(g["trial"], rnd["trial"]), m["trial"])
            if not common.size:
                continue
            r, o, p = (x.set_index("trial").loc[common, "views"].to_numpy(dtype=float) for x in (rnd, g, m))
            ratio, ratio_low, ratio_high = ratio_ci(o, r)
            share, share_low, share_high = ratio_ci(r - p, r - o) if (r - o).mean() > 0 else (math.nan,) * 3
            rows.append(
                {
                    "config": config,
                    "stop_angular_std_deg": thr,
                    "estimator": est,
                    "strategy": PLANNED,
                    "planner": planner,
                    "pairs": int(common.size),
                    "mean_views_random": float(r.mean()),
                    "mean_views_oracle": float(o.mean()),
                    "mean_views": float(p.mean()),
                    "oracle_ratio": ratio,
                    "oracle_ratio_ci_low": ratio_low,
                    "oracle_ratio_ci_high": ratio_high,
                    "ratio": float(p.mean() / r.mean()),
                    "share": share,
                    "share_ci_low": share_low,
                    "share_ci_high": share_high,
                }
            )
    return pd.DataFrame(rows)


def report_tables(df: pd.DataFrame, paper: bool = False, guess=None) -> dict[str, pd.DataFrame]:
    """The three tables of the report, in the order they are printed, and for a sweep's rows the sweep
    table first, with an oracle's rows the headroom table last; `guess` (from
    `avp_cli.report.baseline.constant_guess`) adds the constant-guess columns to Table I."""
    sweep = sweep_table(df)
    return {
        **({"sweep": sweep} if not sweep.empty else {}),
        "table1": table1(df, paper=paper, guess=guess.errors if guess is not None else None),
        "accuracy": accuracy_table(df),
        "paired": paired_comparison(df, paper=paper),
        **({"headroom": room} if not (room := headroom(df)).empty else {}),
    }
