"""The registry of engines (`avp_cli.run.engines.ENGINES`): one value chooses the engine, a new engine is one
class and one registry entry (a toy engine that runs trials in this process in reversed order makes the files of
the local pool, through run-trials and a sweep), and only the registry imports the Dask engine."""

from __future__ import annotations

import contextlib
import json

import pytest
from helpers.imports import graph
from helpers.tiny_run import rows, without_timing
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.load import load_config
from avp_cli.errors import UserError
from avp_cli.run import engines
from avp_cli.run import runner as rn
from avp_cli.run import sweep as sw
from avp_cli.run.engines import ENGINES, Engine, EngineKind, TrialJob, TrialRunner

cli = CliRunner()


class ReversedEngine(Engine):
    """The trials in this process, last first."""

    def __init__(self, job: TrialJob, log: list):
        self.runner, self.log = TrialRunner(job), log

    def run(self, trials):
        for t in reversed(list(trials)):
            self.log.append(t)
            yield self.runner(t)


class Toy(EngineKind):
    """A toy engine: its check refuses --workers, its connection is counted, its engine is `ReversedEngine`."""

    name = "toy"

    def __init__(self):
        self.ran: list[int] = []
        self.opened = self.closed = self.depth = 0

    def check(self, address, workers):
        if workers is not None:
            raise UserError("--workers: the toy engine runs in this process")
        return 1

    @contextlib.contextmanager
    def open(self, address):
        """Connects once; an open inside an open reuses the connection."""
        self.opened += self.depth == 0
        self.depth += 1
        try:
            yield self
        finally:
            self.depth -= 1
            self.closed += self.depth == 0

    def engine(self, job, *, address, workers, todo, likelihood_sha256) -> Engine:
        assert self.depth > 0, "an engine is made inside its connection"
        return ReversedEngine(job, self.ran)


@pytest.fixture
def toy(monkeypatch) -> Toy:
    kind = Toy()
    monkeypatch.setitem(ENGINES, "toy", kind)
    return kind


def test_one_value_chooses_the_engine():
    assert list(ENGINES) == ["local", "dask"]
    assert engines.engine_name(None) == "local"
    assert engines.engine_name("local:2") == engines.engine_name("tcp://10.0.0.5:8786") == "dask"
    with pytest.raises(UserError) as err:
        engines.engine_kind("toy")
    assert str(err.value) == "unknown engine 'toy' (known: local, dask)"


def test_a_registered_engine_runs_run_trials_with_the_rows_of_the_local_pool(
    toy, tiny_reference, tiny_trained, tmp_path
):
    ref_out, ref_steps, _ = tiny_reference
    cfg_path, lik = tiny_trained
    out, steps = tmp_path / "toy.csv", tmp_path / "toy_steps.csv"
    plan = rn.prepare(load_config(cfg_path), lik, config_path=cfg_path, engine="toy", out=out, steps_out=steps)
    assert (plan.engine, plan.address, plan.workers) == ("toy", None, 1) and toy.opened == 0
    summary = rn.execute(plan)
    assert toy.ran == [5, 4, 3, 2, 1, 0] and toy.opened == toy.closed == 1
    assert summary.complete and summary.trials_run == 6
    assert without_timing(out) == without_timing(ref_out)
    assert without_timing(steps) == without_timing(ref_steps)
    assert json.loads(out.with_name("toy.csv.provenance.json").read_text())["workers"] == 1


def test_a_registered_engines_check_comes_before_any_write(toy, tiny_trained, tmp_path):
    cfg_path, lik = tiny_trained
    with pytest.raises(UserError) as err:
        rn.prepare(load_config(cfg_path), lik, engine="toy", workers=2, out=tmp_path / "x.csv")
    assert str(err.value) == "--workers: the toy engine runs in this process"
    assert list(tmp_path.iterdir()) == [] and toy.opened == 0


def test_a_sweep_holds_one_connection_for_its_runs_and_makes_the_local_rows(toy, tiny_trained, tmp_path):
    cfg_path, lik = tiny_trained
    cfg = load_config(cfg_path)
    sets = ["planner.revisit_penalty=0,1"]
    files = {}
    for name, how in (("toy", {"engine": "toy"}), ("local", {"workers": 2})):
        out = tmp_path / f"{name}.csv"
        plan = sw.plan_sweep(cfg, sets, config_path=cfg_path, likelihoods=lik, out=out, trials=3, **how)
        assert plan.engine == name and [p.engine for p in plan.plans] == [name, name]
        sw.run_sweep(plan)
        files[name] = out
    assert toy.opened == toy.closed == 1 and sorted(toy.ran) == [0, 0, 1, 1, 2, 2]
    assert toy.ran[:3] == [2, 1, 0]
    assert without_timing(files["toy"]) == without_timing(files["local"])
    assert len(rows(files["toy"])) == 2 * 3 * 4


def test_sweep_workers_are_checked_by_the_local_engine_before_any_write(tiny_dir):
    res = cli.invoke(
        app, ["sweep", "tiny.yaml", "--no-progress", "--set", "planner.revisit_penalty=0,1", "--workers", "0"]
    )
    assert res.exit_code == 2
    assert res.stderr == "error: --workers must be at least 1 (got 0)\n"
    assert not (tiny_dir / "results").exists()


def test_only_the_registry_imports_the_dask_engine():
    importers = sorted(m for m, deps in graph().items() if "avp_cli.run.engines.dask" in deps)
    assert importers == ["avp_cli.run.engines"]
