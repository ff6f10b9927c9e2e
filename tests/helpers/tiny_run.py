"""Helpers shared by the runner, output and engine tests: a tiny trained config and file comparisons.

`trained_tiny` trains once per test session (cached by the session's temp directory), whichever test module
asks first.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import shutil
from pathlib import Path

import yaml

from avp_cli.config.load import load_config
from avp_cli.run.records import TIMING_COLUMNS
from avp_cli.sensors.synthetic.training import train_likelihoods
from helpers import ROOT

_TRAINED: dict[Path, tuple[Path, Path]] = {}
_REFERENCE: dict[Path, tuple] = {}


def tiny_config_dict() -> dict:
    """Two classes, 4 viewpoints, at most 3 views, few training samples: a trial takes a few ms."""
    d = copy.deepcopy(yaml.safe_load((ROOT / "configs" / "two_objects.yaml").read_text()))
    d["name"] = "tiny"
    d["viewpoints"]["ring"]["count"] = 4
    d["likelihood"].update(samples=1500, max_components=2)
    d["filter"]["max_components"] = 6
    d["trials"].update(count=6, max_views=3)
    return d


def trained_tiny(tmp_path_factory) -> tuple[Path, Path]:
    """(config path, likelihood path) of the tiny config, trained once per session."""
    key = tmp_path_factory.getbasetemp()
    if key not in _TRAINED:
        base = tmp_path_factory.mktemp("tiny")
        cfg_path = base / "tiny.yaml"
        cfg_path.write_text(yaml.safe_dump(tiny_config_dict()))
        lik = base / "tiny.npz"
        train_likelihoods(load_config(cfg_path)).save(lik)
        _TRAINED[key] = (cfg_path, lik)
    return _TRAINED[key]


def reference_run(tmp_path_factory) -> tuple:
    """(results, steps, summary) of an uninterrupted run of the tiny config: trials 0..5, both strategies, both
    thresholds, with a steps file, 2 workers; once per session."""
    from avp_cli.run.runner import run_trials

    key = tmp_path_factory.getbasetemp()
    if key not in _REFERENCE:
        cfg_path, lik = trained_tiny(tmp_path_factory)
        out = tmp_path_factory.mktemp("ref") / "ref.csv"
        steps = out.with_name("ref_steps.csv")
        summary = run_trials(load_config(cfg_path), lik, config_path=cfg_path, workers=2, out=out, steps_out=steps)
        _REFERENCE[key] = (out, steps, summary)
    return _REFERENCE[key]


def tiny_work(tmp_path: Path, trained: tuple[Path, Path], monkeypatch) -> Path:
    """`tmp_path` as the working directory, with tiny.yaml and data/likelihoods/tiny.npz (the default paths)."""
    cfg_path, lik = trained
    shutil.copy(cfg_path, tmp_path / "tiny.yaml")
    (tmp_path / "data" / "likelihoods").mkdir(parents=True)
    shutil.copy(lik, tmp_path / "data" / "likelihoods" / "tiny.npz")
    monkeypatch.chdir(tmp_path)
    return tmp_path


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def without_timing(path: Path) -> str:
    """The CSV text with the timing columns removed (everything else must be reproducible)."""
    with open(path, newline="") as f:
        table = list(csv.reader(f))
    keep = [i for i, c in enumerate(table[0]) if c not in TIMING_COLUMNS]
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([[r[i] for i in keep] for r in table])
    return buf.getvalue()


def listing(directory: Path) -> set[str]:
    return {str(p.relative_to(directory)) for p in directory.rglob("*")}


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree_digests(directory: Path) -> dict[str, str]:
    """{relative path: sha256} of every regular file under `directory` (hidden ones included)."""
    return {str(p.relative_to(directory)): digest(p) for p in sorted(directory.rglob("*")) if p.is_file()}
