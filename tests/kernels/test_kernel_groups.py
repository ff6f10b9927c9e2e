"""The kernel groups a run compiles before its workers start are exactly those its methods call: every
method of the registry (the GMM filter with and without negative information, the particle filter, the oracle) runs
trials on the numba backend with each compiled entry point recording its calls."""

from __future__ import annotations

import copy
import sys
import warnings

import numpy as np
import pytest

from avp_cli import kernels
from avp_cli.config.schema import Config
from avp_cli.filtering.backend import BackendNote
from avp_cli.planning.methods import ESTIMATORS, ORACLE, RANDOM, Method, kernel_groups
from avp_cli.run.trials import TrialSetup, run_trial_thresholds

CASES = [
    (estimator, criterion, negative)
    for estimator, kind in ESTIMATORS.items()
    for criterion in kind.criteria
    if criterion != "sparse_expected_entropy"  # the image kind's (tests/sensors/image)
    for negative in ((False, True) if estimator == "gmm" else (False,))
] + [("gmm", ORACLE, False), ("gmm", ORACLE, True)]  # the oracle: the filter's update per outcome


def test_the_group_names_are_those_of_the_kernel_table():
    assert tuple(kernels._group_kernels()) == kernels.GROUPS
    with pytest.raises(ValueError, match=r"unknown kernel groups \['nope'\]"):
        kernels.warm_up(["nope"])


@pytest.fixture(scope="module", autouse=True)
def compiled():
    kernels.warm_up()  # every kernel compiled before the entry points are wrapped


def _record_calls(monkeypatch) -> set[str]:
    """Wrap every compiled entry point where Python callers find it (the package or its module): the groups
    called go into the returned set."""
    called: set[str] = set()
    for group, group_kernels in kernels._group_kernels().items():
        for kernel in group_kernels:
            name = kernel.py_func.__name__

            def wrapper(*args, _kernel=kernel, _group=group):
                called.add(_group)
                return _kernel(*args)

            for module in (kernels, sys.modules[kernel.py_func.__module__]):
                if getattr(module, name, None) is kernel:
                    monkeypatch.setattr(module, name, wrapper)
    return called


@pytest.mark.parametrize(("estimator", "criterion", "negative"), CASES)
def test_a_run_warms_the_kernels_its_methods_call(tiny_two_objects, monkeypatch, estimator, criterion, negative):
    d = copy.deepcopy(tiny_two_objects.data)
    d["filter"]["negative_information"] = negative
    if estimator == "particles":
        d["estimator"] = {"kind": "particles", "count": 200}
    setup = TrialSetup.build(Config.model_validate(d), tiny_two_objects.table, backend="numba")
    planned = Method(estimator, ORACLE) if criterion == ORACLE else Method(estimator, "planned", criterion)
    methods = [Method(estimator, RANDOM), planned]
    called = _record_calls(monkeypatch)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BackendNote)  # the Huber bounds have no kernel: they say so, and run on numpy
        for method in methods:
            for trial in range(3):
                run_trial_thresholds(setup, trial, method, [10.0])
    assert called == set(kernel_groups(methods, negative))
    assert not np.isin(list(called), kernels.GROUPS, invert=True).any()
