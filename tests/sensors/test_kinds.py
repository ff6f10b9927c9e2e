"""The registry of experiment kinds (`avp_cli.sensors.kinds`): a config is of the first kind that claims it,
the synthetic kind taking the rest, and a third kind added by one folder (`tests/helpers/toy_kind`) and one registry
line runs through `avp train-likelihoods`, `run-trials`, `sweep`, `bench` and `report`."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import yaml
from helpers.tiny_run import tiny_config_dict
from helpers.toy_kind import ToyConfig, ToyKind
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.config.schema import Config
from avp_cli.errors import UserError
from avp_cli.models.likelihood import LikelihoodTable
from avp_cli.planning.methods import Method
from avp_cli.run.records import result_columns, step_columns
from avp_cli.run.trials import draw_truth
from avp_cli.sensors import kinds
from avp_cli.sensors.image.kind import ImageKind
from avp_cli.sensors.synthetic.kind import SyntheticKind
from avp_cli.sensors.synthetic.sensor import SyntheticSensor

MISS = 0.6  # the toy detector's extra miss probability: d·(1 − 0.6) still exceeds fp = 0.05


@pytest.fixture
def toy(monkeypatch):
    """The toy kind, registered by one line (after the built-in kinds, as a plugin would be)."""
    monkeypatch.setitem(kinds.KINDS, "toy", ToyKind())
    return kinds.KINDS["toy"]


def toy_dict(miss: float = MISS) -> dict:
    d = tiny_config_dict()
    d["name"] = "toy"
    d["toy"] = {"miss": miss}
    return d


def write(path, data: dict):
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_mapping_is_of_the_first_kind_that_claims_it_and_the_synthetic_kind_takes_the_rest(toy):
    assert kinds.kind_of(toy_dict()) is toy  # registered after the synthetic kind, asked before it
    assert isinstance(kinds.kind_of(tiny_config_dict()), SyntheticKind)
    assert isinstance(kinds.kind_of({"detection": {}}), ImageKind)
    cfg = toy.validated(toy_dict(), "toy.yaml")
    assert type(cfg) is ToyConfig and kinds.kind_of(cfg) is toy
    assert kinds.kind_of(Config.model_validate(tiny_config_dict())) is kinds.KINDS["synthetic"]
    with pytest.raises(TypeError, match="no experiment kind has configs of type dict_values"):
        kinds.kind_of({}.values())


def test_without_its_registry_line_the_toy_section_is_an_unknown_key(tmp_path):
    path = write(tmp_path / "toy.yaml", toy_dict())
    with pytest.raises(UserError) as exc:
        kinds.load(path)
    assert str(exc.value) == (
        f"{path}: toy: unknown key 'toy' (allowed: config_version, name, seed, state, "
        "sensors, camera, viewpoints, objects, likelihood, prior, filter, planner, trials, "
        "estimator)"
    )


def test_a_kinds_config_goes_to_a_worker_and_back_and_trains_on_its_own_section(toy, tmp_path):
    cfg = kinds.load(write(tmp_path / "toy.yaml", toy_dict()))
    back = kinds.from_job(kinds.job_config(cfg))
    assert type(back) is ToyConfig and back == cfg
    assert toy.validated(toy_dict(0.3), "x").likelihood_hash() != cfg.likelihood_hash()


def test_an_edited_kind_config_is_validated_by_its_kind(toy, tmp_path):
    cfg = kinds.load(write(tmp_path / "toy.yaml", toy_dict()))
    d = cfg.model_dump(mode="json")
    d["toy"]["miss"] = 0.95
    with pytest.raises(UserError) as exc:
        kinds.revalidated(cfg, d, "--set toy.miss=0.95")
    assert str(exc.value).splitlines() == [
        f"--set toy.miss=0.95: toy.miss: 0.95 leaves sensors[{i}] detecting a visible feature no more often than "
        "an invisible one"
        for i in (0, 1)
    ]


def test_a_criterion_of_another_kind_is_refused_with_what_it_needs(toy, tmp_path):
    cfg = kinds.load(write(tmp_path / "toy.yaml", toy_dict()))
    with pytest.raises(UserError) as exc:
        kinds.check_run(cfg, [Method("gmm", "planned", "sparse_expected_entropy")], None, "toy.yaml")
    assert str(exc.value) == (
        "--planner sparse_expected_entropy plans over image feature types; it needs an image "
        "config (e.g. configs/jam_tin.yaml)"
    )


def test_the_toy_sensor_is_what_training_fits(toy, tmp_path):
    """Same samples and seeds: the toy table is the synthetic one with every likelihood scaled by
    (d(1 − miss) − fp) / (d − fp); the floors stay fp."""
    toy_cfg = toy.validated(toy_dict(), "toy.yaml")
    syn_cfg = Config.model_validate(tiny_config_dict() | {"name": "toy"})
    a, b = toy.fit(toy_cfg), kinds.KINDS["synthetic"].fit(syn_cfg)
    d, fp = syn_cfg.detection_probability, syn_cfg.false_positive_probability
    ratio = np.log((d * (1 - MISS) - fp) / (d - fp))  # (F,)
    fitted = np.isfinite(b.log_weights)
    assert fitted.any() and np.array_equal(np.isfinite(a.log_weights), fitted)
    shift = (a.log_weights - np.where(fitted, b.log_weights, 0.0))[fitted]
    want = np.broadcast_to(ratio[None, None, :, None], a.log_weights.shape)[fitted]
    np.testing.assert_allclose(shift, want, rtol=0, atol=1e-12)
    assert np.array_equal(a.floor, fp) and a.metadata["config_hash"] == toy_cfg.likelihood_hash()


def _rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _invoke(args: list[str]):
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    return res


def test_the_toy_kind_runs_through_every_command(toy, tmp_path):
    path = write(tmp_path / "toy.yaml", toy_dict())
    lik, out, steps = tmp_path / "toy.npz", tmp_path / "toy.csv", tmp_path / "toy.steps.csv"
    res = _invoke(["train-likelihoods", str(path), "--out", str(lik)])
    cfg = kinds.load(path)
    assert f"wrote {lik}" in res.output
    assert LikelihoodTable.load(lik).metadata["config_hash"] == cfg.likelihood_hash()

    _invoke(
        [
            "run-trials",
            str(path),
            "--likelihoods",
            str(lik),
            "--trials",
            "3",
            "--workers",
            "1",
            "--out",
            str(out),
            "--steps",
            str(steps),
            "--no-progress",
        ]
    )
    rows, step_rows = _rows(out), _rows(steps)
    assert list(rows[0]) == result_columns(cfg) and list(step_rows[0]) == step_columns(cfg)
    combos = {(r["strategy"], r["stop_angular_std_deg"]) for r in rows}
    assert len(rows) == 3 * len(combos) == 3 * 2 * 2 and {r["trial"] for r in rows} == {"0", "1", "2"}
    # the first view of each trial is what the toy sensor reports, drawn first after the truth
    sensor = toy.sensor(cfg)
    assert sensor.detection_probability.max() < SyntheticSensor.from_config(cfg).detection_probability.min()
    for r in (s for s in step_rows if s["step"] == "1"):
        rng = np.random.default_rng([cfg.seed, int(r["trial"])])
        truth = draw_truth(cfg, rng)
        detected = sensor.observe(truth.object_index, truth.pose, truth.start_viewpoint, rng)
        assert int(r["viewpoint"]) == truth.start_viewpoint
        assert r["detected"] == ";".join(f for f, d in zip(cfg.feature_names, detected, strict=True) if d)

    sweep = tmp_path / "sweep.csv"
    res = _invoke(
        [
            "sweep",
            str(path),
            "--set",
            f"toy.miss={MISS},0.5",
            "--likelihoods",
            str(lik),
            "--trials",
            "2",
            "--strategy",
            "planned",
            "--workers",
            "1",
            "--out",
            str(sweep),
            "--no-progress",
        ]
    )
    swept = _rows(sweep)
    assert list(swept[0]) == ["toy.miss", *result_columns(cfg)]
    assert sorted((r["toy.miss"], r["trial"]) for r in swept if r["stop_angular_std_deg"] == "17.5") == [
        ("0.5", "0"),
        ("0.5", "1"),
        (str(MISS), "0"),
        (str(MISS), "1"),
    ]
    assert len(swept) == 2 * 2 * 2  # points × trials × thresholds
    other = toy.validated(toy_dict(0.5), path)
    trained = tmp_path / f"toy-{other.likelihood_hash()[:12]}.npz"  # the point's own table, beside --likelihoods
    assert LikelihoodTable.load(trained).metadata["config_hash"] == other.likelihood_hash()
    same = [r for r in swept if r["toy.miss"] == str(MISS)]
    planned = [r for r in rows if r["strategy"] == "planned" and r["trial"] in ("0", "1")]
    key = ("trial", "stop_angular_std_deg", "viewpoint_sequence", "est_x", "est_y", "est_theta_deg")
    assert sorted(tuple(r[k] for k in key) for r in same) == sorted(tuple(r[k] for k in key) for r in planned)

    res = _invoke(["bench", str(path), "--likelihoods", str(lik), "--steps", "4", "--backend", "numpy", "--json"])
    bench = json.loads(res.stdout)
    assert bench["config"] == "toy" and bench["steps"] >= 4 and bench["step_ms"] > 0
    res = CliRunner().invoke(app, ["bench", str(path), "--likelihoods", str(lik), "--compare"])
    assert (
        res.exit_code == 2
        and ("--compare runs the synthetic sensor's peers; a toy config times its steps only (without --compare)")
        in res.output
    )

    res = _invoke(["report", str(out)])
    table = [line for line in res.stdout.splitlines() if line.startswith("| toy | gmm ")]
    assert len(table) == 4 + 4 + 2  # Table I and the accuracy per method × threshold, the paired comparison
    assert sum(line.startswith("| toy | gmm planned/merged_upper_bound | 17.5 | 3 |") for line in table) == 2
    assert "- constant guess (toy): always answering the prior mean" in res.stdout  # read from the resolved config


def test_run_trials_trains_a_missing_default_file_with_the_kinds_sensor(toy, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = write(tmp_path / "toy.yaml", toy_dict())
    res = _invoke(["run-trials", str(path), "--trials", "1", "--workers", "1", "--out", "toy.csv", "--no-progress"])
    lik = tmp_path / "data" / "likelihoods" / "toy.npz"
    assert (
        f"note: data/likelihoods/toy.npz does not exist: training it first, as `avp train-likelihoods {path}` does"
    ) in res.output
    cfg = kinds.load(path)
    table = LikelihoodTable.load(lik)
    assert table.metadata["config_hash"] == cfg.likelihood_hash()
    np.testing.assert_array_equal(table.log_weights, toy.fit(cfg).log_weights)  # the toy sensor's fit
    assert len(_rows(tmp_path / "toy.csv")) == 1 * 2 * 2
