"""The HTML report (`avp report --html`), read back with the standard library's `html.parser`: every table's
numbers are the CSV's, every figure is there (the PNGs byte for byte, each interactive figure with a point per
trial whose hover data is that trial's row), nothing is fetched when it is viewed, and its size is bounded."""

from __future__ import annotations

import base64
import gzip
import json
import re
from html.parser import HTMLParser
from importlib.resources import files
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import ROOT
from helpers.report_data import make_run, row
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.report.html import HTML_FILE, MAX_BYTES

runner = CliRunner()


class Page(HTMLParser):
    """The tables (id → rows of cell texts, the header first), images, scripts and linking attributes."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.tables: dict[str, list[list[str]]] = {}
        self.images: list[dict] = []
        self.scripts: list[tuple[dict, str]] = []
        self.links: list[str] = []  # every src and href
        self.sections: list[str] = []
        self._table = self._row = self._cell = self._script = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.links += [v for k, v in attrs if k in ("src", "href") and v is not None]
        if tag == "table":
            self._table = self.tables.setdefault(a.get("id", f"anonymous-{len(self.tables)}"), [])
        elif tag == "tr" and self._table is not None:
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "img":
            self.images.append(a)
        elif tag == "script":
            self._script = (a, [])
        elif tag == "section":
            self.sections.append(a["id"])

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self._table.append(self._row)
            self._row = None
        elif tag == "table":
            self._table = None
        elif tag == "script" and self._script is not None:
            self.scripts.append((self._script[0], "".join(self._script[1])))
            self._script = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        if self._script is not None:
            self._script[1].append(data)

    def table(self, table_id: str) -> pd.DataFrame:
        rows = self.tables[table_id]
        return pd.DataFrame(rows[1:], columns=rows[0])

    def figures(self) -> dict[str, dict]:
        return {a["data-avp-figure"]: json.loads(t) for a, t in self.scripts if "data-avp-figure" in a}


def values(v) -> np.ndarray:
    """An array of a figure's JSON: a list, or plotly's typed array ({"dtype", "bdata": base64[, "shape"]})."""
    if isinstance(v, dict):
        a = np.frombuffer(base64.b64decode(v["bdata"]), dtype=v["dtype"])
        return a.reshape([int(n) for n in str(v["shape"]).split(",")]) if "shape" in v else a
    return np.asarray(v)


def _report(tmp_path: Path, *extra: str, trials: int = 12) -> tuple[Page, Path, Path, Path]:
    results, steps = make_run(tmp_path / "run", trials=trials)
    out = tmp_path / "out"
    res = runner.invoke(
        app, ["report", str(results), "--steps", str(steps), "--paper", "--out", str(out), "--html", *extra]
    )
    assert res.exit_code == 0, res.output
    assert f"wrote {out / HTML_FILE}" in res.stderr
    return Page((out / HTML_FILE).read_text(encoding="utf-8")), out, results, steps


def _zoo(directory: Path) -> Path:
    """A zoo run of one object: random needs 10, 8, 6, 12 views, the paper's planner 8, 8, 5, 9."""
    directory.mkdir(parents=True)
    rows = [row("zoo_x.base", "gmm", "random", "random", 17.5, t, v) for t, v in enumerate([10, 8, 6, 12])]
    rows += [row("zoo_x.base", "gmm", "planned", "merged_upper_bound", 17.5, t, v) for t, v in enumerate([8, 8, 5, 9])]
    pd.DataFrame(rows).assign(path_length_m=3.0).to_csv(directory / "zoo_x.base.csv", index=False)
    return directory


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[Page, Path, Path, Path]:
    """One page of a small run with steps, the paper's figures and a zoo run (drawn once for the module)."""
    tmp = tmp_path_factory.mktemp("html")
    return _report(tmp, "--zoo", str(_zoo(tmp / "zoo")))


def _fmt(x, digits=2) -> str:
    return "–" if pd.isna(x) else f"{x:.{digits}f}"


def _pct(x) -> str:
    return "–" if pd.isna(x) else f"{100 * x:.1f} %"


def _ci(mean, low, high, digits=2) -> str:
    return _fmt(mean, digits) if pd.isna(low) else f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


# columns of the page's tables → (CSV column, formatter): what a reader sees against the CSV's numbers
TABLE1 = {
    "trials": ("trials", str),
    "transl. error (m)": ("mean_translational_error_m", _fmt),
    "angular error (°)": ("mean_angular_error_deg", _fmt),
    "guess transl. (m)": ("guess_translational_error_m", _fmt),
    "guess angular (°)": ("guess_angular_error_deg", _fmt),
    "class accuracy": ("class_accuracy", _pct),
    "stopped by max_views": ("share_max_views", _pct),
    "step ms (median)": ("step_ms_median", lambda x: _fmt(x, 3)),
    "paper views": ("paper_mean_views", _fmt),
    "paper angular (°)": ("paper_angular_error_deg", _fmt),
}
ACCURACY = {
    "transl. median (m)": ("median_translational_error_m", _fmt),
    "angular p90 (°)": ("p90_angular_error_deg", _fmt),
    "flipped > 90°": ("share_flipped", _pct),
    "θ within 2σ": ("within_2sigma_theta", _pct),
    "all within 2σ": ("within_2sigma_joint", _pct),
}
PAIRED = {
    "pairs": ("pairs", str),
    "views": ("mean_views", _fmt),
    "views (random)": ("mean_views_random", _fmt),
    "ratio": ("ratio", lambda x: _fmt(x, 3)),
    "paper Δ views": ("paper_mean_difference", _fmt),
}


def _assert_cells(html: pd.DataFrame, csv: pd.DataFrame, spec: dict) -> None:
    assert len(html) == len(csv) > 0
    for header, (column, fmt) in spec.items():
        assert html[header].tolist() == [fmt(v) for v in csv[column]], header


def test_every_table_of_the_page_shows_the_numbers_of_the_csv(report):
    page, out, _, _ = report
    t1, paired = pd.read_csv(out / "table1.csv"), pd.read_csv(out / "paired.csv")
    html = page.table("table-table1")
    assert html["method"].tolist() == [
        f"{e} {s}" + ("" if s == "random" else f"/{p}") for e, s, p in t1[["estimator", "strategy", "planner"]].values
    ]
    assert html["threshold (°)"].tolist() == [f"{t:g}" for t in t1["stop_angular_std_deg"]]
    assert html["mean views (95 % CI)"].tolist() == [
        _ci(m, lo, hi) for m, lo, hi in t1[["mean_views", "views_ci_low", "views_ci_high"]].values
    ]
    _assert_cells(html, t1, TABLE1)
    _assert_cells(page.table("table-accuracy"), t1, ACCURACY)  # table1.csv holds the accuracy columns too
    hp = page.table("table-paired")
    _assert_cells(hp, paired, PAIRED)
    assert hp["Δ views (95 % CI)"].tolist() == [
        _ci(m, lo, hi) for m, lo, hi in paired[["mean_difference", "difference_ci_low", "difference_ci_high"]].values
    ]
    assert page.sections[:4] == ["overview", "table1", "paired", "accuracy"]
    assert {"distributions", "trial", "config", "provenance"} <= set(page.sections)


def test_every_figure_is_in_the_page_and_each_point_is_its_trial(report):
    page, out, results, _ = report
    images = {i["alt"]: i["src"] for i in page.images}
    assert sorted(images) == ["errors.png", "figure4.png", "figure5.png", "views.png"]
    for name, src in images.items():  # the PNGs written beside the page, byte for byte
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == (out / name).read_bytes()
    figures = page.figures()
    assert list(figures) == ["plot-trials-0"]  # one config
    df = pd.read_csv(results)
    traces = figures["plot-trials-0"]["data"]
    assert len(traces) == df.groupby(["strategy", "stop_angular_std_deg"]).ngroups == 4
    points = [(t["name"], c) for t in traces for c in t["customdata"]]
    assert len(points) == len(df)
    by_key = df.set_index(["strategy", "stop_angular_std_deg", "trial"])
    for name, (trial, sequence, views, transl, angular, *_) in points:
        strategy = "random" if name.startswith("gmm random") else "planned"
        threshold = float(re.search(r"@ ([\d.]+)°", name).group(1))
        r = by_key.loc[(strategy, threshold, int(trial))]
        assert (sequence, int(views)) == (r["viewpoint_sequence"], r["views"])
        assert float(transl) == pytest.approx(r["translational_error_m"], abs=1e-4)
        assert float(angular) == pytest.approx(r["angular_error_deg"], abs=1e-3)
    steps = page.table("table-trial-steps")
    assert steps["step"].tolist() == [str(i) for i in range(1, len(steps) + 1)]


def test_the_page_needs_nothing_but_itself(report):
    page, out, results, _ = report
    text = (out / HTML_FILE).read_text(encoding="utf-8")
    assert all(link.startswith(("#", "data:")) for link in page.links), [x[:60] for x in page.links]
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text)
    assert not [a for a, _ in page.scripts if "src" in a]
    assert "<link" not in text and "@import" not in text
    packed = next(t for a, t in page.scripts if a.get("id") == "avp-plotly")
    library = files("plotly").joinpath("package_data", "plotly.min.js").read_bytes()
    assert gzip.decompress(base64.b64decode(packed)) == library  # the whole library, once
    assert sum(a.get("id") == "avp-plotly" for a, _ in page.scripts) == 1
    config = (results.parent / "results.csv.config.yaml").read_text()
    assert "prior:" in config and "prior:" in text  # the resolved config is shown
    assert "No readable provenance record" in text  # the synthetic run has none, and the page says so


@pytest.mark.slow
def test_a_table1_sized_report_with_steps_stays_under_the_bound(tmp_path):
    """1000 trials × 2 strategies × 2 thresholds, Figures 4 and 5 of one trial."""
    _, out, _, _ = _report(tmp_path, trials=1000)
    size = (out / HTML_FILE).stat().st_size
    assert size <= MAX_BYTES, size


def _sweep(tmp_path: Path) -> Path:
    results, _ = make_run(tmp_path / "run", trials=8)
    df = pd.read_csv(results)
    points = [
        df.assign(**{"planner.revisit_penalty": v})[["planner.revisit_penalty", *df.columns]] for v in ("0", "1.5")
    ]
    path = tmp_path / "sweep.csv"
    pd.concat(points, ignore_index=True).to_csv(path, index=False)
    return path


def test_a_sweep_page_shows_the_sweep_table_and_its_curves(tmp_path):
    path, out = _sweep(tmp_path), tmp_path / "out"
    res = runner.invoke(app, ["report", str(path), "--out", str(out), "--html"])
    assert res.exit_code == 0, res.output
    page = Page((out / HTML_FILE).read_text(encoding="utf-8"))
    csv = pd.read_csv(out / "sweep.csv", dtype={"planner.revisit_penalty": str})
    html = page.table("table-sweep")
    assert html["planner.revisit_penalty"].tolist() == csv["planner.revisit_penalty"].tolist()
    assert html["views (95 % CI)"].tolist() == [
        _ci(m, lo, hi) for m, lo, hi in csv[["mean_views", "views_ci_low", "views_ci_high"]].values
    ]
    assert html["angular error (°)"].tolist() == [
        _ci(m, lo, hi, 1)
        for m, lo, hi in csv[["mean_angular_error_deg", "angular_error_ci_low", "angular_error_ci_high"]].values
    ]
    figures = page.figures()
    assert "plot-sweep-0" in figures and page.sections[1] == "sweep"
    views = [t for t in figures["plot-sweep-0"]["data"] if t.get("xaxis", "x") == "x"]
    assert len(views) == len(csv) // 2  # a line per method × threshold, a point per swept value
    for t in views:
        strategy, thr = (
            ("random" if "random" in t["name"] else "planned"),
            float(re.search(r"≤([\d.]+)°", t["name"]).group(1)),
        )
        rows = csv[(csv["strategy"] == strategy) & (csv["stop_angular_std_deg"] == thr)]
        assert values(t["x"]).tolist() == [0.0, 1.5]
        assert values(t["y"]) == pytest.approx(rows["mean_views"].tolist())
    assert "sweep.png" in {i["alt"] for i in page.images}


def test_a_zoo_run_adds_the_zoo_table(report):
    """The ratio of the paper's planner to random is 7.5 / 9 views (`_zoo`)."""
    page = report[0]
    table = page.table("table-zoo-0-1")
    planned = table[table["planner"] == "merged_upper_bound"].iloc[0]
    assert planned["trials"] == "4" and planned["views"] == "7.50"
    assert planned["× random (95 % CI)"].startswith(f"{7.5 / 9:.3f} [")
    assert "zoo" in page.sections


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--html"], "error: --html writes report.html into the --out directory; add --out DIR\n"),
        (["--zoo", "z"], "error: --zoo adds the zoo table to report.html and needs --html\n"),
    ],
)
def test_html_options_without_what_they_need_are_refused(tmp_path, args, message):
    results, _ = make_run(tmp_path / "run", trials=3)
    before = sorted(tmp_path.rglob("*"))
    res = runner.invoke(app, ["report", str(results), *args])
    assert res.exit_code == 2 and res.stderr == message and res.stdout == ""
    assert sorted(tmp_path.rglob("*")) == before


def test_an_existing_page_is_replaced_only_with_force(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=3)
    out = tmp_path / "out"
    out.mkdir()
    (out / HTML_FILE).write_text("mine")
    res = runner.invoke(app, ["report", str(results), "--out", str(out), "--html"])
    assert res.exit_code == 2 and str(out / HTML_FILE) in res.stderr and "--force" in res.stderr
    assert (out / HTML_FILE).read_text() == "mine" and sorted(p.name for p in out.iterdir()) == [HTML_FILE]
    res = runner.invoke(app, ["report", str(results), "--out", str(out), "--html", "--force"])
    assert res.exit_code == 0 and (out / HTML_FILE).read_text().startswith("<!DOCTYPE html>")
    assert "table-table1" in Page((out / HTML_FILE).read_text()).tables


@pytest.mark.slow  # the fit figures take about a minute each time they are drawn (twice here)
def test_a_likelihood_file_adds_the_fit_figures_train_likelihoods_draws(tiny_two_objects, tmp_path):
    from avp_cli.sensors.synthetic.fit import write_fit_figures

    results, _ = make_run(tmp_path / "run", trials=3, with_config=False)
    (results.parent / "results.csv.config.yaml").write_text(tiny_two_objects.config_path.read_text())
    out = tmp_path / "out"
    args = ["report", str(results), "--out", str(out), "--html", "--likelihoods", str(tiny_two_objects.likelihoods)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    page = Page((out / HTML_FILE).read_text(encoding="utf-8"))
    drawn = write_fit_figures(tiny_two_objects.config, tiny_two_objects.table, tmp_path / "plot")
    assert len(drawn) > 1  # one per fitted object × feature
    images = {i["alt"]: base64.b64decode(i["src"].split(",", 1)[1]) for i in page.images if "_fit" in i["alt"]}
    assert images == {p.name: p.read_bytes() for p in drawn}
    assert "likelihoods" in page.sections
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["errors.png", HTML_FILE, "paired.csv", "table1.csv", "table1.md", "views.png"]
    )


def test_a_missing_likelihood_file_is_refused_before_anything_is_written(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=3, with_config=False)
    (results.parent / "results.csv.config.yaml").write_text((ROOT / "configs" / "octagon.yaml").read_text())
    missing = tmp_path / "nope.npz"
    out = tmp_path / "out"
    res = runner.invoke(app, ["report", str(results), "--out", str(out), "--html", "--likelihoods", str(missing)])
    assert res.exit_code == 2 and res.stdout == ""
    assert res.stderr.startswith(f"error: likelihood file {missing} does not exist; run: avp train-likelihoods ")
    assert not out.exists()


def test_likelihoods_without_a_resolved_config_are_refused(tmp_path):
    results, _ = make_run(tmp_path / "run", trials=3, with_config=False)
    out = tmp_path / "out"
    res = runner.invoke(app, ["report", str(results), "--out", str(out), "--html", "--likelihoods", "x.npz"])
    assert res.exit_code == 2 and not out.exists()
    assert res.stderr == (
        "error: --likelihoods x.npz: the fit figures need the run's resolved config beside its results "
        f"(looked for {results.parent / 'results.csv.config.yaml'})\n"
    )
