"""The trial profile: the timed trial loop makes the same draws and choices as a plain one, every phase is
a share of the total, and `avp bench --profile` prints the split
(refusing what it cannot split)."""

from __future__ import annotations

import json

import numpy as np
from helpers import ROOT
from typer.testing import CliRunner

from avp_cli.cli.main import app
from avp_cli.planning.methods import Method
from avp_cli.run.trials import run_trial_thresholds
from avp_cli.studies.profile import PHASES, Clock, TimedSetup, profile_trials

METHODS = [Method("gmm", "random", "random"), Method("gmm", "planned", "merged_upper_bound")]


def _same(a, b) -> bool:
    return (
        a.sequence == b.sequence
        and a.stopped_by == b.stopped_by
        and a.est_object == b.est_object
        and np.array_equal(a.est_pose, b.est_pose)
        and np.array_equal(a.est_std, b.est_std)
        and a.est_class_probability == b.est_class_probability
    )


def test_timed_trials_are_the_plain_trials_and_every_phase_is_timed(tiny_two_objects):
    setup = tiny_two_objects.setup()
    thresholds = setup.config.trials.stop.angular_std_deg
    clock = Clock()
    timed = TimedSetup(setup, clock)
    for method in METHODS:
        for t in range(4):
            plain = run_trial_thresholds(setup, t, method, thresholds)
            got = run_trial_thresholds(timed, t, method, thresholds)
            assert all(_same(a, b) for a, b in zip(plain, got, strict=True))
    assert set(clock.seconds) == {"setup", "sensor", "update", "estimate", "plan"}
    assert all(s > 0 for s in clock.seconds.values())


def test_the_phases_add_up_to_the_total(tiny_two_objects):
    setup = tiny_two_objects.setup()
    result = profile_trials(setup, METHODS, setup.config.trials.stop.angular_std_deg, trials=3)
    assert [m["method"] for m in result["methods"]] == ["gmm/random/random", "gmm/planned/merged_upper_bound"]
    for m in result["methods"]:
        phases = m["phases_ms"]
        assert list(phases) == list(PHASES)
        assert np.isclose(sum(phases.values()), m["total_ms"], rtol=1e-12)
        assert all(v >= 0 for k, v in phases.items() if k != "glue") and phases["glue"] > -1e-6
        assert m["views"] >= 1
    random, planned = result["methods"]
    assert planned["phases_ms"]["plan"] > random["phases_ms"]["plan"]  # a criterion over every candidate


def test_bench_profile_prints_the_split_and_refuses_zero_trials_and_image_configs(tiny_two_objects, tmp_path):
    t = tiny_two_objects
    result = CliRunner().invoke(
        app,
        ["bench", str(t.config_path), "--likelihoods", str(t.likelihoods), "--profile", "--trials", "2", "--json"],
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["trials"] == 2 and data["backend"] == "numba"
    assert {m["method"] for m in data["methods"]} == {"gmm/random/random", "gmm/planned/merged_upper_bound"}

    bad = CliRunner().invoke(app, ["bench", str(t.config_path), "--profile", "--trials", "0"])
    assert bad.exit_code == 2
    assert bad.stderr == "error: --trials must be ≥ 1 with --profile (got 0)\n"

    image = ROOT / "configs" / "jam_tin.yaml"
    bad = CliRunner().invoke(app, ["bench", str(image), "--profile"])
    assert bad.exit_code == 2
    assert bad.stderr == f"error: {image}: --profile times synthetic and table-top configs, not image configs\n"
