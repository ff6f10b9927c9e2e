"""The zoo: every planner on several objects, one table (`make zoo`).

A zoo config (``configs/zoo/*.yaml``) is an ordinary experiment config. `zoo_steps` writes, per config, the
variants of the filter and the chooser into ``<out>/configs/`` — ``<name>.base`` (the paper's filter),
``<name>.neg`` (`filter.negative_information`), ``<name>.move`` (`planner.movement_cost`) and
``<name>.neg_move`` — and returns the steps that train each config once (`Training`: ``avp train-likelihoods
--if-needed``) and run the planners of each variant (`ZooRun`: ``avp run-trials … --resume`` into
``<out>/<name>.<variant>.csv``; `VARIANT_PLANNERS`; random in the two filters, since the random chooser ignores
the movement cost). ``avp zoo run`` executes them in-process, ``avp zoo plan`` prints them as shell commands
(`plan_commands`). The variants share the trained likelihoods (training does not depend on the filter or
planner keys) and the trials: trial i has the same truth in every variant, so every row is paired with random
on the paper's filter.

`zoo_table` reads the results CSVs (and the resolved configs next to them) and gives one row per object ×
threshold × variant × planner: mean views and the ratio to random's views on the same trials with a
paired 95 % interval (delta method: d_i = m_i − R r_i), the translational and angular errors beside those
of the constant guess (the prior mean), the share of flipped estimates (angular error > 90°), the 2σ
coverage (truth within 2 merged standard deviations in every dimension), class accuracy, path length and
the median step time. Below it `table` prints the targets (`targets`: per object × threshold the best
non-lookahead planner whose flipped share and coverage are sound against random's) and the effect of negative
information (`negative_information_effect`). `diagnose` replays paper-planned trials (`avp_cli.studies.diagnosis`);
``--save``/``--load`` keep the replay so that the figure can be redrawn with a later table.

    avp zoo run configs/zoo/*.yaml --out results/zoo
    avp zoo table results/zoo/*.csv

The commands are `avp_cli.cli.commands.zoo` (``python -m avp_cli.zoo`` is the same app).

Long on purpose (≈ 470 lines): the zoo's variants, its steps and its two tables are one study and use the
same variant and column names; its statistics are `report.stats`'.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import yaml

from avp_cli.errors import UserError
from avp_cli.planning.methods import RANDOM, own_choosers
from avp_cli.report.baseline import GUESS_COLUMNS, constant_guess, guess_errors, prior_guess
from avp_cli.report.load import load_configs, read_typed
from avp_cli.report.stats import FLIP_DEG, ratio_ci, within_2sigma

#: Planned criteria run in each variant (random runs in "base" and "neg").
VARIANT_PLANNERS = {
    "base": ("merged_upper_bound", "expected_entropy", "mutual_information"),
    "neg": ("merged_upper_bound", "expected_entropy", "mutual_information"),
    "move": ("merged_upper_bound", "expected_entropy"),
    "neg_move": ("expected_entropy",),
}
WITH_RANDOM = ("base", "neg")
_KEY = ["object", "stop_angular_std_deg"]
#: The prior mean of the zoo configs (configs/zoo/*.yaml): the constant guess of a file without a resolved
#: config beside it.
ZOO_PRIOR = {
    "state": {"dims": [{"name": "x"}, {"name": "y"}, {"name": "theta", "kind": "angular"}]},
    "prior": {"mean": {"x": 0.0, "y": 0.0, "theta": 180.0}},
}


def variant_config(cfg, variant: str, movement_cost: float):
    """The config `cfg` as variant `variant` (named ``<name>.<variant>``)."""
    negative = variant in ("neg", "neg_move")
    cost = movement_cost if variant in ("move", "neg_move") else 0.0
    return cfg.model_copy(
        update={
            "name": f"{cfg.name}.{variant}",
            "filter": cfg.filter.model_copy(update={"negative_information": negative}),
            "planner": cfg.planner.model_copy(update={"movement_cost": cost}),
        }
    )


@dataclass(frozen=True)
class Training:
    """``avp train-likelihoods CONFIG --if-needed``: the likelihoods that every variant of `config` shares."""

    config: Path

    def command(self, avp: str = "avp", workers: int = 2) -> str:
        return shlex.join([avp, "train-likelihoods", str(self.config), "--if-needed"])


@dataclass(frozen=True)
class ZooRun:
    """One ``avp run-trials … --resume`` of the zoo: `planners` × `strategies` on `trials` trials of the
    variant config `config`, with the likelihoods `likelihoods`, into the results CSV `out`."""

    config: Path
    likelihoods: Path
    planners: tuple[str, ...]
    strategies: tuple[str, ...]
    trials: int
    out: Path

    def command(self, avp: str = "avp", workers: int = 2) -> str:
        args = [
            avp,
            "run-trials",
            str(self.config),
            "--likelihoods",
            str(self.likelihoods),
            "--trials",
            str(self.trials),
        ]
        args += [a for s in self.strategies for a in ("--strategy", s)]
        args += [a for p in self.planners for a in ("--planner", p)]
        args += ["--workers", str(workers), "--out", str(self.out), "--resume", "--no-progress"]
        return shlex.join(args)


def zoo_steps(
    config_paths: Sequence[Path],
    out: Path,
    trials: int,
    movement_cost: float,
    workers: int = 1,
    lookahead: Sequence[str] = (),
    lookahead_trials: int = 60,
    lookahead_candidates: int = 4,
) -> list[Training | ZooRun]:
    """Write the variant configs into ``out/configs`` and return the zoo's steps in order: per config its
    `Training`, then the `ZooRun` of each variant; the lookahead runs last.

    `lookahead`: config names (e.g. ``zoo_octagon``) whose base variant also runs the two-step lookahead on
    its first `lookahead_trials` trials, searching the `lookahead_candidates` best first viewpoints (its own
    config file, same config name; a step costs about candidates × outcomes expected-entropy evaluations).
    Every config is loaded (and a bad one refused) before anything is written.
    """
    from avp_cli.config.load import load_config
    from avp_cli.models.likelihood import default_path

    if movement_cost < 0 or trials < 1 or workers < 1:
        raise UserError("--movement-cost must be ≥ 0, --trials and --workers ≥ 1")
    cfgs = [(Path(path), load_config(path)) for path in config_paths]
    (out / "configs").mkdir(parents=True, exist_ok=True)
    steps: list[Training | ZooRun] = []
    last: list[ZooRun] = []  # the lookahead runs go last
    for path, cfg in cfgs:
        lik = default_path(cfg)
        steps.append(Training(path))
        for variant, planners in VARIANT_PLANNERS.items():
            v = variant_config(cfg, variant, movement_cost)
            vpath = out / "configs" / f"{v.name}.yaml"
            vpath.write_text(v.resolved_yaml())
            strategies = ("random", "planned") if variant in WITH_RANDOM else ("planned",)
            steps.append(ZooRun(vpath, lik, planners, strategies, trials, out / f"{v.name}.csv"))
            if variant == "base" and cfg.name in lookahead:
                la = v.model_copy(
                    update={"planner": v.planner.model_copy(update={"lookahead_candidates": lookahead_candidates})}
                )
                la_path = out / "configs" / f"{v.name}.lookahead.yaml"
                la_path.write_text(la.resolved_yaml())
                last.append(
                    ZooRun(
                        la_path,
                        lik,
                        ("lookahead_expected_entropy",),
                        ("planned",),
                        min(trials, lookahead_trials),
                        out / f"{v.name}.lookahead.csv",
                    )
                )
    return steps + last


def plan_commands(
    config_paths: Sequence[Path],
    out: Path,
    trials: int,
    movement_cost: float,
    workers: int,
    avp: str = "avp",
    lookahead: Sequence[str] = (),
    lookahead_trials: int = 60,
    lookahead_candidates: int = 4,
) -> list[str]:
    """Write the variant configs into ``out/configs`` and return the shell commands of the zoo's steps
    (`zoo_steps`), each run with `workers` worker processes."""
    steps = zoo_steps(
        config_paths, out, trials, movement_cost, workers, lookahead, lookahead_trials, lookahead_candidates
    )
    return [s.command(avp, workers) for s in steps]


# ------------------------------------------------------------------------------------------------ the table


def _settings(csv: Path, config_name: str) -> tuple[bool, float]:
    """(negative information, movement cost) of a run, from its resolved config (`outputs.sidecar_paths`, or
    the ``<stem>.config.yaml`` of earlier runs), else from its name."""
    from avp_cli.io.outputs import sidecar_paths

    side = next((p for p in (sidecar_paths(csv)[0], csv.with_name(f"{csv.stem}.config.yaml")) if p.is_file()), None)
    if side is not None:
        d = yaml.safe_load(side.read_text())
        return bool(d["filter"].get("negative_information", False)), float(d["planner"].get("movement_cost", 0.0))
    variant = config_name.rsplit(".", 1)[-1]
    return variant in ("neg", "neg_move"), math.nan if variant in ("move", "neg_move") else 0.0


def load_zoo(paths: Sequence[Path]) -> pd.DataFrame:
    """The rows of every results CSV, read with the records schema's cell types
    (`avp_cli.report.load.read_typed`), with `object` (the config name before its variant), `negative` and
    `movement_cost` columns and the errors of the constant guess (`avp_cli.report.baseline`: the prior mean
    of the resolved config beside each file, `ZOO_PRIOR` for a config without one, which
    `df.attrs["guess_notes"]` then names)."""
    frames = []
    for p in map(Path, paths):
        if not p.is_file():
            raise UserError(f"results file {p} does not exist; run `make zoo` first")
        df = read_typed(p)
        df["source"] = str(p)
        for name in df["config"].unique():
            neg, cost = _settings(p, name)
            part = df[df["config"] == name].copy()
            part["object"] = name.rsplit(".", 1)[0] if "." in name else name
            part["negative"] = neg
            part["movement_cost"] = cost
            frames.append(part)
    if not frames:
        raise UserError("no results files given")
    out = pd.concat(frames, ignore_index=True)
    guess = constant_guess(out, load_configs(paths))
    out[list(GUESS_COLUMNS)] = guess.errors if guess.errors is not None else math.nan
    assumed = out[list(GUESS_COLUMNS)].isna().all(axis=1)
    default = prior_guess(ZOO_PRIOR)
    assert not isinstance(default, str)
    if assumed.any():
        out.loc[assumed, list(GUESS_COLUMNS)] = guess_errors(out[assumed], default).to_numpy()
    configs = sorted(set(out.loc[assumed, "config"]))
    out.attrs["guess_notes"] = tuple(
        f"no resolved config with a prior beside the results of config {c}: its "
        f"constant guess is the zoo's prior mean ({default.describe()})"
        for c in configs
    )
    return out


def _within_all(g: pd.DataFrame) -> pd.Series:
    """Per row: the truth within 2 merged standard deviations in every dimension (`within_2sigma`)."""
    x, y, t = within_2sigma(g)
    return x & y & t


def zoo_table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per object × threshold × (filter, movement cost, planner): see the module docstring."""
    rows = []
    for (obj, thr), g in df.groupby(_KEY, sort=True):
        base = g[(g["strategy"] == "random") & ~g["negative"]].drop_duplicates("trial").set_index("trial")
        if base.empty:
            continue
        guess_t, guess_a = (float(base[c].mean()) for c in GUESS_COLUMNS)  # the prior mean's errors
        methods = g[["negative", "movement_cost", "planner"]].drop_duplicates()
        for neg, cost, planner in methods.itertuples(index=False):
            m = g[(g["negative"] == neg) & (g["movement_cost"] == cost) & (g["planner"] == planner)]
            m = m.drop_duplicates("trial").set_index("trial")
            common = m.index.intersection(base.index)
            mm, bb = m.loc[common], base.loc[common]
            r, lo, hi = ratio_ci(mm["views"].to_numpy(float), bb["views"].to_numpy(float))
            rows.append(
                {
                    "object": obj,
                    "stop_angular_std_deg": thr,
                    "negative_information": bool(neg),
                    "movement_cost": cost,
                    "planner": planner,
                    "trials": len(common),
                    "views": mm["views"].mean(),
                    "views_random": bb["views"].mean(),
                    "ratio": r,
                    "ratio_ci_low": lo,
                    "ratio_ci_high": hi,
                    "translational_error_m": mm["translational_error_m"].mean(),
                    "guess_translational_m": guess_t,
                    "angular_error_deg": mm["angular_error_deg"].mean(),
                    "guess_angular_deg": guess_a,
                    "flipped": (mm["angular_error_deg"] > FLIP_DEG).mean(),
                    "within_2sigma": _within_all(mm).mean(),
                    "class_accuracy": mm["class_correct"].mean(),
                    "path_length_m": mm["path_length_m"].mean() if "path_length_m" in mm else math.nan,
                    "step_ms": mm["step_ms_median"].median(),
                }
            )
    out = pd.DataFrame(rows)
    if out.empty:
        raise UserError("no object has random rows on the paper's filter to compare with")
    order = {"random": 0, "merged_upper_bound": 1}
    out["_o"] = out["planner"].map(lambda p: order.get(p, 2))
    return (
        out.sort_values(["object", "stop_angular_std_deg", "negative_information", "movement_cost", "_o", "planner"])
        .drop(columns="_o")
        .reset_index(drop=True)
    )


#: The targets of the zoo: the best planner's views ratio, and how far its flipped share and 2σ coverage may
#: fall behind random's.
TARGET_RATIO, FLIP_SLACK, COVERAGE_SLACK = 0.80, 0.005, 0.02
_NOT_GREEDY = (RANDOM, *own_choosers())  # the random rows and the criteria that choose by themselves


def targets(t: pd.DataFrame) -> pd.DataFrame:
    """Per object × threshold × scope, the best non-lookahead planner of the zoo table `t` and the targets.

    Scope "any filter" picks among every planned row, "paper's filter" among those without negative
    information. The best is the lowest views ratio among the rows whose flipped share is ≤ random's +
    `FLIP_SLACK` and whose 2σ coverage is ≥ random's − `COVERAGE_SLACK` — random on the paper's filter,
    the reference of the ratios; random on the row's own filter is shown beside it — or, when no row meets
    both, the lowest ratio overall (then `meets` is False whatever its ratio).
    """
    rows = []
    for (obj, thr), g in t.groupby(["object", "stop_angular_std_deg"], sort=True):
        rnd = g[g["planner"] == "random"].set_index("negative_information")
        if False not in rnd.index:
            continue
        ref = rnd.loc[False]
        planned = g[~g["planner"].isin(_NOT_GREEDY)]
        for scope, cand in (("any filter", planned), ("paper's filter", planned[~planned["negative_information"]])):
            if cand.empty:
                continue
            sound = (cand["flipped"] <= ref["flipped"] + FLIP_SLACK) & (
                cand["within_2sigma"] >= ref["within_2sigma"] - COVERAGE_SLACK
            )
            pool = cand[sound] if sound.any() else cand
            best = pool.loc[pool["ratio"].idxmin()]
            own = (
                rnd.loc[bool(best["negative_information"])] if bool(best["negative_information"]) in rnd.index else ref
            )
            rows.append(
                {
                    "object": obj,
                    "stop_angular_std_deg": thr,
                    "scope": scope,
                    "planner": best["planner"],
                    "negative_information": bool(best["negative_information"]),
                    "movement_cost": best["movement_cost"],
                    "ratio": best["ratio"],
                    "ratio_ci_high": best["ratio_ci_high"],
                    "flipped": best["flipped"],
                    "flipped_random": ref["flipped"],
                    "within_2sigma": best["within_2sigma"],
                    "within_2sigma_random": ref["within_2sigma"],
                    "within_2sigma_random_own_filter": own["within_2sigma"],
                    "meets": bool(sound.any()) and best["ratio"] <= TARGET_RATIO,
                }
            )
    return pd.DataFrame(rows)


def render_targets(tt: pd.DataFrame) -> str:
    """The targets table as markdown."""
    header = [
        "object",
        "stop (°)",
        "scope",
        "best planner",
        "× random",
        "flipped (random)",
        "within 2σ (random; random, same filter)",
        "≤ 0.80 and sound",
    ]
    cells = []
    for r in tt.itertuples(index=False):
        label = (
            f"{r.planner}{' + negative' if r.negative_information else ''}"
            f"{f' + λ {r.movement_cost:g}' if r.movement_cost else ''}"
        )
        cells.append(
            [
                r.object,
                f"{r.stop_angular_std_deg:g}",
                r.scope,
                label,
                f"{r.ratio:.3f}",
                f"{100 * r.flipped:.1f} % ({100 * r.flipped_random:.1f} %)",
                f"{100 * r.within_2sigma:.1f} % ({100 * r.within_2sigma_random:.1f} %; "
                f"{100 * r.within_2sigma_random_own_filter:.1f} %)",
                "yes" if r.meets else "**no**",
            ]
        )
    return markdown_table(header, cells)


def negative_information_effect(t: pd.DataFrame) -> pd.DataFrame:
    """Per object × threshold × planner (no movement cost): views, errors and 2σ coverage on the paper's
    filter and with negative information, from the zoo table `t` (rows present in both filters only)."""
    cols = ["views", "ratio", "translational_error_m", "angular_error_deg", "flipped", "within_2sigma"]
    still = t[t["movement_cost"] == 0]
    key = ["object", "stop_angular_std_deg", "planner"]
    paper = still[~still["negative_information"]].set_index(key)[cols]
    neg = still[still["negative_information"]].set_index(key)[cols]
    both = paper.merge(neg, left_index=True, right_index=True, suffixes=("_paper", "_negative"))
    return both.reset_index()


def render_negative(e: pd.DataFrame) -> str:
    """`negative_information_effect` as markdown: each figure as paper's filter → negative information."""
    header = ["object", "stop (°)", "planner", "views", "× random", "transl. m", "angular °", "flipped", "within 2σ"]

    def pair(row, name, fmt, scale=1.0, unit=""):
        return f"{scale * row[name + '_paper']:{fmt}} → {scale * row[name + '_negative']:{fmt}}{unit}"

    cells = []
    for _, r in e.iterrows():
        cells.append(
            [
                r["object"],
                f"{r['stop_angular_std_deg']:g}",
                r["planner"],
                pair(r, "views", ".2f"),
                pair(r, "ratio", ".3f"),
                pair(r, "translational_error_m", ".2f"),
                pair(r, "angular_error_deg", ".1f"),
                pair(r, "flipped", ".1f", 100, " %"),
                pair(r, "within_2sigma", ".1f", 100, " %"),
            ]
        )
    return markdown_table(header, cells)


def render_markdown(t: pd.DataFrame) -> str:
    """The zoo table as markdown."""
    header = [
        "object",
        "stop (°)",
        "filter",
        "λ (nats/m)",
        "planner",
        "trials",
        "views",
        "× random (95 % CI)",
        "transl. m (guess)",
        "angular ° (guess)",
        "flipped",
        "within 2σ",
        "class acc.",
        "path m",
        "step ms",
    ]
    cells = []
    for r in t.itertuples(index=False):
        cells.append(
            [
                r.object,
                f"{r.stop_angular_std_deg:g}",
                "negative" if r.negative_information else "paper",
                f"{r.movement_cost:g}",
                r.planner,
                str(r.trials),
                f"{r.views:.2f}",
                f"{r.ratio:.3f} [{r.ratio_ci_low:.3f}, {r.ratio_ci_high:.3f}]",
                f"{r.translational_error_m:.2f} ({r.guess_translational_m:.2f})",
                f"{r.angular_error_deg:.1f} ({r.guess_angular_deg:.1f})",
                f"{100 * r.flipped:.1f} %",
                f"{100 * r.within_2sigma:.1f} %",
                f"{100 * r.class_accuracy:.1f} %",
                f"{r.path_length_m:.1f}",
                f"{r.step_ms:.1f}",
            ]
        )
    return markdown_table(header, cells)


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table: the header, its rule, a line per row of cells."""
    lines = [header, *rows]
    out = ["| " + " | ".join(cells) + " |" for cells in lines]
    out.insert(1, "|" + "---|" * len(header))
    return "\n".join(out) + "\n"
