"""`compare_methods`: the rows of `avp bench --compare`, on a small trained octagon."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from helpers import ROOT

from avp_cli.config.load import load_config
from avp_cli.run.records import rows
from avp_cli.run.trials import TrialSetup, run_trial
from avp_cli.sensors.synthetic.training import train_likelihoods
from avp_cli.studies.compare import METRICS, MethodSpec, compare_methods, setup_for, worse_p

KEYS = ["estimator", "planner", "particles", "step_ms", "ratio_to_gmm", "mean_ratio_to_gmm", "ratio_low", "ratio_high"]
KEYS += [f"{k}{s}" for k in ("views", "translational_error_m", "angular_error_deg") for s in ("", "_low", "_high")]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = copy.deepcopy(yaml.safe_load((ROOT / "configs" / "octagon.yaml").read_text()))
    d["likelihood"].update(samples=3000, max_components=2)
    d["trials"]["max_views"] = 4
    path = tmp_path_factory.mktemp("cfg") / "small.yaml"
    path.write_text(yaml.safe_dump(d))
    cfg = load_config(path)
    return cfg, train_likelihoods(cfg)


def _rows(setup, *args, **kw):
    """(results row, steps rows) of `run_trial`."""
    return rows(setup.config, run_trial(setup, *args, **kw))


def test_compare_rows_have_the_documented_columns_and_reference(small):
    cfg, table = small
    res = compare_methods(cfg, table, n_steps=6, particle_counts=[300], n_trials=3)
    rows = res["rows"]
    assert [(r["estimator"], r["planner"], r["particles"]) for r in rows] == [
        ("gmm", "merged_upper_bound", None),
        ("gmm", "mutual_information", None),
        ("particles", "parzen", 300),
        ("particles", "mutual_information", 300),
    ]
    assert list(rows[0]) == KEYS
    assert all(list(r) == KEYS + [f"worse_p_{k}" for k in METRICS] + ["matched"] for r in rows[1:])
    assert rows[0]["ratio_to_gmm"] == 1.0
    assert (rows[0]["mean_ratio_to_gmm"], rows[0]["ratio_low"], rows[0]["ratio_high"]) == (1.0, 1.0, 1.0)
    assert all(r["ratio_low"] < r["mean_ratio_to_gmm"] < r["ratio_high"] for r in rows[1:])
    assert all(r["step_ms"] > 0 and math.isfinite(r["ratio_to_gmm"]) for r in rows)
    assert len({r["step_ms"] for r in rows}) == len(rows)
    assert all(1 <= r["views_low"] <= r["views"] <= r["views_high"] <= 4 for r in rows)
    assert set(res["matched"]) == {"parzen", "mutual_information"} and res["trials"] == 3


def test_accuracy_is_the_same_for_any_worker_count_and_a_copy_of_the_reference_matches(small):
    cfg, table = small
    specs = [
        MethodSpec("gmm", "merged_upper_bound"),
        MethodSpec("gmm", "merged_upper_bound"),
        MethodSpec("particles", "mutual_information", 200),
    ]
    one = compare_methods(cfg, table, n_steps=3, n_trials=12, methods=specs, workers=1)["rows"]
    two = compare_methods(cfg, table, n_steps=3, n_trials=12, methods=specs, workers=2)["rows"]
    for a, b in zip(one, two, strict=True):
        assert [a[k] for k in METRICS] == [b[k] for k in METRICS]
    assert [one[1][f"worse_p_{k}"] for k in METRICS] == [1.0, 1.0, 1.0] and one[1]["matched"]


def test_counts_above_the_matched_one_are_skipped_unless_all_counts(small):
    """With 3 paired trials no method can be significantly worse (the one-sided Wilcoxon p of n = 3 is at
    least 1/8 > ALPHA), so the smallest count matches and the larger one is skipped."""
    cfg, table = small
    specs = [
        MethodSpec("gmm", "merged_upper_bound"),
        MethodSpec("particles", "mutual_information", 150),
        MethodSpec("particles", "mutual_information", 100),
    ]
    res = compare_methods(cfg, table, n_steps=3, n_trials=3, methods=specs)
    assert [r["particles"] for r in res["rows"]] == [None, 100]
    assert res["skipped"] == [{"planner": "mutual_information", "particles": 150}]
    ratios = ("ratio_to_gmm", "mean_ratio_to_gmm", "ratio_low", "ratio_high")
    assert res["matched"] == {"mutual_information": {"particles": 100, **{k: res["rows"][1][k] for k in ratios}}}
    every = compare_methods(cfg, table, n_steps=3, n_trials=3, methods=specs, all_counts=True)
    assert [r["particles"] for r in every["rows"]] == [None, 150, 100] and every["skipped"] == []
    assert every["matched"]["mutual_information"]["particles"] == 100
    # without trials nothing matches (the GMM row of the same planner is not a particle count)
    specs.insert(1, MethodSpec("gmm", "mutual_information"))
    timed = compare_methods(cfg, table, n_steps=3, n_trials=0, methods=specs)
    assert timed["matched"] == {"mutual_information": None} and len(timed["rows"]) == 4


def test_worse_p_is_one_sided():
    rng = np.random.default_rng(0)
    d = rng.normal(0.5, 1.0, 200)
    assert worse_p(d) < 1e-4 < 0.5 < worse_p(-d)
    assert worse_p(np.zeros(5)) == 1.0
    # against the exact null distribution by enumeration: n = 4 differences 1, 2, 3, 4 all positive
    assert worse_p(np.array([1.0, 2.0, 3.0, 4.0])) == pytest.approx(1 / 16)


def test_method_trials_are_deterministic_and_share_the_truth(small):
    cfg, table = small
    base = TrialSetup.build(cfg, table)
    spec = MethodSpec("particles", "mutual_information", 300)

    def run(spec):
        return _rows(setup_for(base, spec), 5, spec.method, 17.5, record_steps=True)

    (a, sa), (b, sb) = run(spec), run(spec)
    assert a["views"] == b["views"] and a["angular_error_deg"] == b["angular_error_deg"]
    assert a["viewpoint_sequence"] == b["viewpoint_sequence"]
    assert [s["detected"] for s in sa] == [s["detected"] for s in sb]
    # the first observation (same truth, same start, same stream) is the same for every method
    g, sg = run(MethodSpec("gmm", "merged_upper_bound"))
    assert (sg[0]["viewpoint"], sg[0]["detected"]) == (sa[0]["viewpoint"], sa[0]["detected"])
    assert g["true_x"] == a["true_x"]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_every_compared_method_runs_on_the_chosen_backend(small, backend):
    """The particle estimator of the replayed steps is on the compare's backend (else the ratio would compare
    implementations), and the accuracy columns do not depend on it (the same trials on both backends)."""
    cfg, table = small
    base = TrialSetup.build(cfg, table, backend)
    spec = MethodSpec("particles", "mutual_information", 200)
    assert setup_for(base, spec).estimator(spec.method, np.random.default_rng(0)).backend == backend
    res = compare_methods(cfg, table, n_steps=3, n_trials=4, methods=[MethodSpec("gmm", "merged_upper_bound"), spec])
    assert res["backend"] == "numba"
    other = compare_methods(
        cfg, table, n_steps=3, n_trials=4, methods=[MethodSpec("gmm", "merged_upper_bound"), spec], backend=backend
    )
    for a, b in zip(res["rows"], other["rows"], strict=True):
        assert [a[k] for k in METRICS] == pytest.approx([b[k] for k in METRICS], abs=1e-9)
