"""Where a trial's time goes: the trial loop (`avp_cli.run.trials`) run as in a run, phase by phase.

The trial setup, its estimator, sensor and strategy are wrapped (`TimedSetup`) so that every call the loop
makes is timed into its phase, then the outcomes are turned into CSV cells as a worker does:

* setup — the trial's truth, estimator and sensor condition;
* sensor — the observations (the synthetic sensor's visibility and Bernoulli draws);
* update — the Bayesian update with its reduction (eq. 1–8);
* estimate — what the stop rule and the outcome read: class probabilities, merged moments (eq. 9), the pose;
* plan — the choice of the next view (the criterion over every candidate, or the random draw);
* record — the outcomes as result rows (`records.result_row`, `csv_values`);
* glue — the rest: the loop itself, the stop rule's comparisons, the outcome records.

Wall times of one process with BLAS on one thread (`avp bench --profile`); the wrappers change no draw or
choice, so the outcomes are those of a plain run (`tests/studies/test_profile.py`).
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from avp_cli.planning.methods import Method
from avp_cli.run.records import csv_values, result_columns, result_row
from avp_cli.run.trials import TrialSetup, run_trial_thresholds

PHASES = ("setup", "sensor", "update", "estimate", "plan", "record", "glue")


class Clock:
    """Seconds per phase, summed over the calls timed into it."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    @contextlib.contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - t0

    def timed(self, phase: str, fn: Callable) -> Callable:
        """`fn` timed into `phase` at each call."""

        def call(*args: Any, **kwargs: Any) -> Any:
            with self(phase):
                return fn(*args, **kwargs)

        return call


class _TimedEstimator:
    """An estimator whose update and estimates are timed; everything else is the estimator's."""

    def __init__(self, inner: Any, clock: Clock):
        self._inner, self._clock = inner, clock
        self.update = clock.timed("update", inner.update)
        self.merged = clock.timed("estimate", inner.merged)
        self.pose_estimate = clock.timed("estimate", inner.pose_estimate)

    @property
    def class_probabilities(self):
        with self._clock("estimate"):
            return self._inner.class_probabilities

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _TimedStrategy:
    """A strategy whose choices are timed into `plan`, made on the unwrapped estimator."""

    def __init__(self, inner: Any, clock: Clock):
        self._inner, self._clock = inner, clock

    def choose(self, estimator: _TimedEstimator, *args: Any) -> int:
        with self._clock("plan"):
            return self._inner.choose(estimator._inner, *args)

    def for_stop(self, *args: Any) -> _TimedStrategy:
        return _TimedStrategy(self._inner.for_stop(*args), self._clock)

    def for_truth(self, *args: Any) -> _TimedStrategy:
        return _TimedStrategy(self._inner.for_truth(*args), self._clock)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class TimedSetup:
    """A `TrialSetup` whose trials time their calls into `clock` (the phases of the module docstring)."""

    def __init__(self, inner: TrialSetup, clock: Clock):
        self._inner, self.clock = inner, clock
        self.draw_truth = clock.timed("setup", inner.draw_truth)

    def estimator(self, method: Method, rng=None) -> _TimedEstimator:
        with self.clock("setup"):
            return _TimedEstimator(self._inner.estimator(method, rng), self.clock)

    def observer(self, truth, rng) -> Callable:
        with self.clock("setup"):
            return self.clock.timed("sensor", self._inner.observer(truth, rng))

    def strategy(self, method: Method) -> _TimedStrategy:
        return _TimedStrategy(self._inner.strategy(method), self.clock)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def profile_trials(setup: TrialSetup, methods: Sequence[Method], thresholds_deg: Sequence[float], trials: int) -> dict:
    """Trials 0 … trials−1 of every method (all thresholds in one pass, as a run), timed phase by phase.

    Returns {"config", "trials", "thresholds_deg", "methods": [{"method", "views", "total_ms", "plain_ms",
    "phases_ms": {phase: ms per trial}}]}: `total_ms` the timed run per trial, `plain_ms` the same trials
    unwrapped (what the wrappers cost is their difference), glue = total − the other phases."""
    cfg = setup.config
    columns = result_columns(cfg)
    out = []
    for method in methods:
        clock = Clock()
        timed = TimedSetup(setup, clock)
        views = 0
        t0 = time.perf_counter()
        for t in range(trials):
            # TimedSetup is a TrialSetup by its attributes (it forwards what it does not time)
            outcomes = run_trial_thresholds(timed, t, method, thresholds_deg)  # type: ignore[arg-type]
            with clock("record"):
                for o in outcomes:
                    csv_values(result_row(cfg, o), columns)
            views += len(outcomes[-1].sequence)
        total = time.perf_counter() - t0
        t0 = time.perf_counter()
        for t in range(trials):
            for o in run_trial_thresholds(setup, t, method, thresholds_deg):
                csv_values(result_row(cfg, o), columns)
        plain = time.perf_counter() - t0
        seconds = {p: clock.seconds.get(p, 0.0) for p in PHASES[:-1]}
        seconds["glue"] = total - sum(seconds.values())
        out.append(
            {
                "method": f"{method.estimator}/{method.strategy}/{method.criterion}",
                "views": views / trials,
                "total_ms": 1e3 * total / trials,
                "plain_ms": 1e3 * plain / trials,
                "phases_ms": {p: 1e3 * s / trials for p, s in seconds.items()},
            }
        )
    return {"config": cfg.name, "trials": trials, "thresholds_deg": list(thresholds_deg), "methods": out}


def render_profile(result: dict) -> str:
    """The profile as a text table: ms per trial and share of each phase, a column per method."""
    methods = result["methods"]
    lines = [
        f"trial profile on {result['config']}: {result['trials']} trials per method, thresholds "
        f"{', '.join(f'{t:g}' for t in result['thresholds_deg'])}° in one pass; ms per trial (share), one process",
        f"  {'':10s}" + "".join(f"{m['method']:>34s}" for m in methods),
    ]
    for phase in PHASES:
        cells = "".join(
            f"{m['phases_ms'][phase]:>25.3f} ({100 * m['phases_ms'][phase] / m['total_ms']:4.1f} %)" for m in methods
        )
        lines.append(f"  {phase:10s}{cells}")
    lines.append(f"  {'total':10s}" + "".join(f"{m['total_ms']:>34.3f}" for m in methods))
    lines.append(f"  {'unwrapped':10s}" + "".join(f"{m['plain_ms']:>34.3f}" for m in methods))
    lines.append(f"  {'views':10s}" + "".join(f"{m['views']:>34.2f}" for m in methods))
    return "\n".join(lines)
