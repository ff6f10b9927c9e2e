"""The report as one self-contained HTML page (`report.html`): what `avp report --html --out DIR` writes.

    df = load_results(paths)
    tables = report_tables(df, paper=True, guess=guess)
    written = write_tables(tables, out, notes) + write_figures(df, steps_df, out, trial, configs)
    write_html(out / HTML_FILE, ReportPage(paths, df, tables, notes, figures=written))

The page holds the tables the markdown report prints (their cells formatted by `render.markdown_rows`, so
the numbers are those of `table1.csv`, `paired.csv` and `sweep.csv`), the PNG figures `write_figures` drew
(embedded, not drawn again), every trial of each config as an interactive scatter, a sweep's curves,
optionally the zoo's tables and the likelihood fit figures, the resolved config and the provenance of each
results file (version, commit, backend, machine, the command lines that made the run) and of the report.
Nothing is fetched when it is viewed (`html_page`).
"""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from avp_cli.io.outputs import sidecar_paths, write_atomic
from avp_cli.io.provenance import environment, now
from avp_cli.report import html_page as h
from avp_cli.report.html_plots import sweep_figures, trials_figure
from avp_cli.report.load import BASE, config_path, method_label
from avp_cli.report.render import EMPTY, TITLES, markdown_rows
from avp_cli.report.trial import TrialSteps

HTML_FILE = "report.html"
"""What `avp report --html` writes into --out."""
MAX_BYTES = 5_000_000
"""The size the page stays under for Table I (1000 trials × 4 methods and thresholds) with steps."""
TABLE_IDS = {"table1": "table-table1", "accuracy": "table-accuracy", "paired": "table-paired", "sweep": "table-sweep"}
"""The id of each report table in the page."""
FIGURE_CAPTIONS = {
    "views.png": "Number of views until the stop rule, per method and threshold (dashed: the mean).",
    "errors.png": "Translational and angular error per method and threshold (box: quartiles, line: median, ◇: mean).",
    "sweep.png": "The sweep's means with 95 % CI against each swept value (static; the interactive curves above).",
    "figure4.png": "Figure 4: the posterior of the most probable class after each step (x–y integrated over θ, "
    "and the θ marginal); the true pose in red.",
    "figure5.png": "Figure 5: the viewpoint sequence, the true pose and the final estimate.",
}


@dataclass(frozen=True)
class ReportPage:
    """What the page shows: the results files and their loaded rows, the report's tables and notes, the PNG
    figures written beside it, the trial of Figures 4 and 5, the zoo's markdown sections (title, markdown)
    and likelihood fit figures (PNG paths), and the report's own command line."""

    results: Sequence[Path]
    df: pd.DataFrame
    tables: Mapping[str, pd.DataFrame]
    notes: Mapping[str, Sequence[str]] = field(default_factory=dict)
    figures: Sequence[Path] = ()
    trial: TrialSteps | None = None
    zoo: Sequence[tuple[str, str]] = ()
    likelihood_figures: Sequence[Path] = ()
    command: Sequence[str] = ()


# ------------------------------------------------------------------------------------------------ sections


def _table_section(name: str, t: pd.DataFrame, notes: Sequence[str]) -> str:
    if t.empty:
        return f"<p>{h.esc(EMPTY.get(name, '(empty)'))}</p>" + h.notes(notes)
    header, rows = markdown_rows(name, t)
    return h.table(header, rows, TABLE_IDS.get(name)) + h.notes(notes)


def _png(path: Path, caption: str | None = None) -> str:
    name = Path(path).name
    return h.image(Path(path).read_bytes(), "image/png", name, caption or FIGURE_CAPTIONS.get(name, name), name)


def _overview(page: ReportPage) -> str:
    df = page.df
    methods = sorted({method_label(r) for _, r in df[["estimator", "strategy", "planner"]].iterrows()})
    thresholds = ", ".join(f"{t:g}°" for t in sorted(set(df["stop_angular_std_deg"])))
    facts = {
        "results": ", ".join(map(str, page.results)),
        "rows": f"{len(df)} ({df['trial'].nunique()} trials)",
        "configs": ", ".join(sorted(set(df["config"].astype(str)))),
        "methods": ", ".join(methods),
        "stop thresholds": thresholds,
    }
    how = (
        "<p>Table I gives the mean number of views with its 95 % confidence interval and the mean errors, beside "
        "those of always answering the prior mean (the constant guess) and, where asked, the paper's figures. "
        "The paired comparison takes each planned method against random on the same trials. Hover a point of an "
        "interactive figure to see its trial; click a legend entry to hide or show a method.</p>"
    )
    return _facts(facts) + how


def _facts(facts: Mapping[str, object]) -> str:
    rows = "".join(f"<dt>{h.esc(k)}</dt><dd>{h.esc(v)}</dd>" for k, v in facts.items() if v not in (None, ""))
    return f'<dl class="facts">{rows}</dl>'


def _distributions(page: ReportPage, figures: Mapping[str, Path]) -> tuple[str, int]:
    parts, n = [], 0
    for name in ("views.png", "errors.png"):
        if name in figures:
            parts.append(_png(figures[name]))
    for i, config in enumerate(sorted(set(page.df["config"].astype(str)))):
        parts.append(f"<h3>{h.esc(config)}: every trial</h3>")
        parts.append(
            h.plot(
                trials_figure(page.df, config),
                f"plot-trials-{i}",
                "Each point is one trial: its translational and angular error; the hover shows its viewpoint sequence.",
                height=520,
            )
        )
        n += 1
    return "\n".join(parts), n


def _trial_section(page: ReportPage, figures: Mapping[str, Path]) -> str:
    ts = page.trial
    parts = []
    if ts is not None:
        k, r = ts.key, ts.result
        parts.append(
            _facts(
                {
                    "trial": f"{k['trial']} of {k['config']}, {method_label(k)}, stop at σθ ≤ "
                    f"{k['stop_angular_std_deg']:g}°",
                    "viewpoints": " → ".join(map(str, ts.steps["viewpoint"])),
                    "true pose": f"{r['true_object']} at ({r['true_x']:.2f}, {r['true_y']:.2f}, "
                    f"{r['true_theta_deg']:.1f}°)",
                    "final estimate": f"{r['est_object']} at ({r['est_x']:.2f}, {r['est_y']:.2f}, "
                    f"{r['est_theta_deg']:.1f}°)",
                    "errors": f"{r['translational_error_m']:.3f} m, {r['angular_error_deg']:.2f}°",
                }
            )
        )
        rows = [
            [
                str(s["step"]),
                str(s["viewpoint"]),
                ", ".join(d for d in str(s["detected"]).split(";") if d) or "nothing",
                b,
            ]
            for (_, s), b in zip(ts.steps.iterrows(), ts.best, strict=True)
        ]
        parts.append(h.table(["step", "viewpoint", "saw", "most probable class"], rows, "table-trial-steps"))
    for name in ("figure4.png", "figure5.png"):
        if name in figures:
            parts.append(_png(figures[name]))
    return "\n".join(parts)


def _config_section(page: ReportPage) -> str:
    parts = []
    for path in page.results:
        cfg = config_path(Path(path))
        if cfg.is_file():
            parts.append(
                f"<details open><summary>{h.esc(cfg)}</summary><pre>{h.esc(cfg.read_text(encoding='utf-8'))}</pre>"
                "</details>"
            )
        else:
            parts.append(f"<p>No resolved config beside {h.esc(path)} (looked for {h.esc(cfg)}).</p>")
    return "\n".join(parts)


def _command(record: Mapping) -> str:
    import shlex

    cmd = record.get("command") or []
    return shlex.join(map(str, cmd)) if isinstance(cmd, list) else str(cmd)


def _run_facts(record: Mapping) -> dict[str, object]:
    libs = record.get("libraries") or {}
    dirty = record.get("git_dirty")
    return {
        "version": record.get("version") or record.get("avp_version"),
        "commit": f"{record.get('git_commit')}{' (dirty)' if dirty else ''}" if record.get("git_commit") else None,
        "backend": record.get("backend"),
        "machine": record.get("platform"),
        "python": record.get("python"),
        "libraries": ", ".join(f"{k} {v}" for k, v in libs.items()) if isinstance(libs, dict) else libs,
        "config": record.get("config"),
        "config file": record.get("config_file"),
        "seed": record.get("seed"),
        "trials": record.get("trials"),
        "workers": record.get("workers"),
        "scheduler": record.get("scheduler"),
        "likelihood file": record.get("likelihood_file"),
        "started": record.get("started"),
        "ended": record.get("ended"),
        "wall time": f"{record['wall_s']} s" if record.get("wall_s") is not None else None,
        "complete": record.get("complete"),
    }


def _provenance_section(page: ReportPage) -> str:
    parts = []
    for path in page.results:
        prov = sidecar_paths(Path(path))[1]
        try:
            record = json.loads(prov.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            parts.append(f"<h3>{h.esc(path)}</h3><p>No readable provenance record (looked for {h.esc(prov)}).</p>")
            continue
        runs = [*(record.get("previous_runs") or []), record]
        commands = "\n".join(f"# started {r.get('started', '?')}\n{_command(r)}" for r in runs if isinstance(r, dict))
        parts.append(f"<h3>{h.esc(path)}</h3>" + _facts(_run_facts(record)))
        parts.append(
            f"<p>The command lines that made it (earlier runs it resumed first):</p><pre>{h.esc(commands)}</pre>"
        )
    env = environment()
    report = {
        "made": now(),
        "version": env["version"],
        "machine": f"{env['platform']} ({platform.machine()}, {os.cpu_count()} CPUs)",
        "python": env["python"],
        "plotly": h.plotly_version(),
    }
    cmd = _command({"command": [Path(page.command[0]).name, *page.command[1:]]} if page.command else env)
    parts.append("<h3>This report</h3>" + _facts(report) + f"<pre>{h.esc(cmd)}</pre>")
    return "\n".join(parts)


# ------------------------------------------------------------------------------------------------ the page


def build_html(page: ReportPage) -> str:
    """The report page as text (see the module docstring)."""
    figures = {Path(p).name: Path(p) for p in page.figures if str(p).endswith(".png")}
    sections: list[tuple[str, str, str]] = [("overview", "Overview", _overview(page))]
    plots = 0
    tables = page.tables
    if "sweep" in tables:
        body = _table_section("sweep", tables["sweep"], page.notes.get("sweep", ()))
        for i, (key, fig) in enumerate(sweep_figures(tables["sweep"])):
            body += h.plot(fig, f"plot-sweep-{i}", f"Sweep over {key}.", height=480)
            plots += 1
        if "sweep.png" in figures:
            body += _png(figures["sweep.png"])
        sections.append(("sweep", "Sweep", body))
    for name in ("table1", "paired", "accuracy", "headroom"):
        if name in tables:
            notes = page.notes.get(name, ())
            sections.append((name, TITLES[name].split(":")[0], _table_section(name, tables[name], notes)))
    body, n = _distributions(page, figures)
    sections.append(("distributions", "Views and errors", body))
    plots += n
    if page.trial is not None or "figure4.png" in figures:
        sections.append(("trial", "Figures 4 and 5: one trial", _trial_section(page, figures)))
    if page.zoo:
        zoo = "\n".join(
            f"<h3>{h.esc(t)}</h3>\n{h.markdown_blocks(md, f'table-zoo-{i}')}" for i, (t, md) in enumerate(page.zoo)
        )
        sections.append(("zoo", "Zoo", zoo))
    if page.likelihood_figures:
        body = "\n".join(
            _png(
                p,
                f"{Path(p).stem.removesuffix('_fit')}: the fitted detection probability (line) against the "
                "sensor's true one (dashed) over θ per viewpoint, and over x–y at one θ.",
            )
            for p in page.likelihood_figures
        )
        sections.append(("likelihoods", "Likelihood fits", body))
    sections.append(("config", "Config", _config_section(page)))
    sections.append(("provenance", "Provenance", _provenance_section(page)))
    names = ", ".join(sorted(set(page.df[BASE if BASE in page.df else "config"].astype(str))))
    return h.page(
        f"avp report: {names}", f"{len(page.df)} rows from {len(page.results)} results file(s)", sections, plots > 0
    )


def write_html(path: Path, page: ReportPage) -> Path:
    """Write the page to `path` atomically (`io.outputs.write_atomic`; the caller checked the output)."""
    write_atomic(Path(path), build_html(page))
    return Path(path)
