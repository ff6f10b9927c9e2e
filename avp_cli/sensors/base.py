"""The interfaces of the sensors layer: a sensor model's (`FeatureSensor`, for training and trials) and an
experiment kind's (`ExperimentKind`, the hooks the commands call; registered in `avp_cli.sensors.kinds`)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel

from avp_cli.errors import UserError


@runtime_checkable
class FeatureSensor(Protocol):
    """A set of binary feature detectors observed from a finite set of viewpoints.

    Attributes: ``viewpoints`` (V, 3) camera poses [x m, y m, heading rad]; ``feature_names`` (F,);
    ``detection_probability`` (F,) and ``false_positive_probability`` (F,).
    """

    viewpoints: np.ndarray
    feature_names: list[str]
    detection_probability: np.ndarray
    false_positive_probability: np.ndarray

    def visible(self, obj_index: int, states: np.ndarray) -> np.ndarray:
        """(N, V, F) bool: feature f of object ``obj_index`` at pose ``states[n]`` is visible from
        viewpoint v.
        """
        ...

    def detection_probability_of(self, obj_index: int, states: np.ndarray) -> np.ndarray:
        """(N, V, F) true P(f detected | q, viewpoint) = d_f where visible else fp_f."""
        ...

    def observe(self, obj_index: int, state: np.ndarray, viewpoint: int, rng: np.random.Generator) -> np.ndarray:
        """(F,) bool: one simulated detection per feature from ``viewpoint``."""
        ...


class NotTrained(UserError):
    """The likelihood file of a config does not exist (nothing at its path, not even a link) and its kind
    trains one on demand: `avp train-likelihoods` would make it."""


@dataclass(frozen=True)
class Training:
    """An `avp train-likelihoods` request whose outputs the command has checked: what a kind's `train` writes
    and how it reports."""

    config_path: Path  # the config file, for messages
    target: Path  # the likelihood file to write
    plot: Path | None  # the figures' directory, if asked
    if_needed: bool  # keep a target that is up to date
    lock: AbstractContextManager  # held while training and saving
    save: Callable[[Any, Path, float], None]  # (trained, target, elapsed s): writes it, words a failed write
    echo: Callable[[str], None] = print  # the summary lines (the command's stdout)
    progress: bool = True  # a progress bar on stderr
    map_tasks: Callable | None = None  # a pool's ordered map (`avp_cli.run.engines.map_tasks`; None: in process)

    def say_up_to_date(self, cfg) -> None:
        """The note (stderr) that ``target`` is kept: trained for `cfg` already."""
        print(f"{self.target} is up to date (config hash {cfg.likelihood_hash()[:12]})", file=sys.stderr)

    def fit_and_save(self, fit: Callable[[], Any]) -> tuple[Any, float]:
        """Holding the lock: ``fit()``, then `save` of it into ``target``; (what it trained, its wall seconds)."""
        with self.lock:
            start = time.perf_counter()
            trained = fit()
            elapsed = time.perf_counter() - start
            self.save(trained, self.target, elapsed)
        return trained, elapsed

    def draw(self, figures: Callable[[Path], str]) -> None:
        """``figures(plot)`` (it makes the directory and returns what it wrote, said on stderr); a failed write
        says that the likelihoods are saved all the same."""
        assert self.plot is not None
        try:
            wrote = figures(self.plot)
        except OSError as exc:
            raise UserError(
                f"cannot write the figures into --plot {self.plot}: {exc.strerror or exc}; the "
                f"likelihoods are saved in {self.target}"
            ) from None
        print(f"wrote {wrote}", file=sys.stderr)


class ExperimentKind:
    """One kind of experiment config and everything the commands do differently for it, as hooks.

    A kind lives in its folder (`sensors/<kind>/kind.py`) and is registered by one line in
    `avp_cli.sensors.kinds.KINDS`; nothing outside it tells the kinds apart. Configs are pydantic models of
    `config_type` (``model_dump(mode="json")``, ``name``, ``trials``, ``planner``, ``estimator`` and the
    state accessors of `avp_cli.config.schema.Config`)."""

    name: str = ""
    criteria: tuple[str, ...] = ()  # planner criteria only this kind plans with
    criteria_need: str = ""  # why another kind's config cannot use them ("--planner P <criteria_need>")
    peers: bool = False  # `avp bench --compare` applies (`avp_cli.studies.compare` builds the synthetic sensor)

    @property
    def config_type(self) -> type[BaseModel]:
        """The class of its validated configs (`kinds.kind_of` picks a kind by it); a kind sets it (a class
        attribute, or a property that imports the class when asked)."""
        return BaseModel

    def claims(self, data: dict) -> bool:
        """True when the YAML mapping (or a job's config data) `data` is a config of this kind."""
        raise NotImplementedError

    def validated(self, data: Any, source: str | Path):
        """The config of the parsed YAML `data` read from `source` (messages name it; relative paths in it
        resolve against it); `UserError` with one line per problem."""
        raise NotImplementedError

    def source_of(self, cfg) -> Path | None:
        """The file an edited copy of `cfg` must be validated against (its relative paths), None if none."""
        return None

    def revalidated(self, cfg, data: dict, source: str):
        """`data` (an edited ``cfg.model_dump(mode="json")``) validated as a config of this kind; the
        messages name `source`."""
        file = self.source_of(cfg)
        if file is None:
            return self.validated(data, source)
        try:
            return self.validated(data, file)
        except UserError as exc:
            raise UserError(f"{source}: {exc}") from None

    def with_particles(self, cfg, particles: int):
        """`cfg` with ``estimator.count`` = `particles`, validated like the file's value (`--particles`)."""
        d = cfg.model_dump(mode="json")
        d["estimator"]["count"] = particles
        return self.revalidated(cfg, d, f"--particles {particles}")

    def job_config(self, cfg) -> dict:
        """The config as data for a worker (`from_job`)."""
        return cfg.model_dump(mode="json")

    def from_job(self, data: dict):
        """The config of `job_config` data."""
        return self.config_type.model_validate(data)

    def default_likelihoods(self, cfg) -> Path:
        """Where `avp train-likelihoods` writes the trained file of `cfg` by default."""
        return Path("data") / "likelihoods" / f"{cfg.name}.npz"

    def check_trained(self, cfg, config_path: str | Path, likelihoods: Path) -> None:
        """Refuse (`UserError`) a missing or stale trained file; `NotTrained` when the kind trains a missing
        one on demand (`train` with ``if_needed``)."""
        raise NotImplementedError

    def stale(self, cfg, path: Path) -> str | None:
        """Why the existing trained file at `path` cannot serve `cfg` ("is stale", …), None if it can."""
        raise NotImplementedError

    def fit(self, cfg, progress: bool = False):
        """Train the file of `cfg`: an object with ``save(path)``."""
        raise NotImplementedError

    def train(self, cfg, request: Training) -> None:
        """`avp train-likelihoods` of `cfg`: train (or keep, with ``if_needed``) and save ``request.target``,
        printing its summary through ``request.echo``; the figures into ``request.plot``."""
        raise NotImplementedError

    def check_run(self, cfg, methods: Sequence, steps_out: Path | None, config_path: str) -> None:
        """Refuse (`UserError`) the methods (`avp_cli.planning.methods.Method`) or outputs this kind does not
        run; the criteria owned by other kinds are refused before (`kinds.check_run`)."""

    def trial_setup(self, cfg, likelihoods: str | Path, backend: str = "numpy"):
        """What `avp_cli.run.trials.run_trial_thresholds` runs: ``config``, ``sensor.viewpoints`` (V, 3),
        ``estimator(method, rng)``, ``strategy(method)`` and ``observer(truth, rng)`` → viewpoint → detection."""
        raise NotImplementedError

    def bench(
        self, cfg, config_path: Path, likelihoods: Path | None, steps: int, compare: bool, backend: str
    ) -> tuple[dict, str] | None:
        """The kind's own `avp bench`: (result as JSON data, its text); None when its trials are timed by the
        step benchmark (`avp_cli.studies.benchmark`) on `bench_setup`."""
        return None

    def bench_setup(self, cfg, config_path: Path, likelihoods: Path | None, backend: str):
        """The trial setup with a likelihood table (``table``) that the step benchmark replays."""
        raise UserError(f"{config_path}: avp bench does not time {self.name} configs")

    def sweep_likelihoods(self, base, cfg, base_file: Path, config_path: str, index: int, given: bool) -> Path:
        """The trained file of sweep run `index` of config `cfg` in a sweep of `base`, whose file is
        `base_file` (`given`: named by --likelihoods); `UserError` for a point this kind cannot sweep."""
        raise NotImplementedError

    def result_columns(self, cfg) -> list[str]:
        """The kind's own columns of the results CSV, after the common ones (none by default)."""
        return []

    def result_values(self, cfg, outcome) -> dict:
        """The cells of `result_columns` for one outcome (`avp_cli.run.records.Outcome`)."""
        return {}

    def observation_text(self, cfg, detected) -> str:
        """A step's observation as the steps CSV's ``detected`` cell."""
        raise NotImplementedError
