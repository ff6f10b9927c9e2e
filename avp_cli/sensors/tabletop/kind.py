"""The table-top experiment as an experiment kind (`avp_cli.sensors.base.ExperimentKind`): a YAML with a
``tabletop:`` section is a `config.TabletopConfig`, trained ring by ring in the camera frame (`training`), run
with the synthetic trial loop on the table-top sensor (`trials.TabletopSetup`). Its results rows carry the
class and the stable pose apart (`result_columns`)."""

from __future__ import annotations

import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from avp_cli.errors import UserError
from avp_cli.sensors.base import NotTrained, Training
from avp_cli.sensors.synthetic.kind import SyntheticKind
from avp_cli.sensors.tabletop.config import SECTION, SEPARATOR, TabletopConfig, validated

#: The extra results columns of a table-top run: the class and the stable pose of the truth and of the
#: estimate (the hypothesis label split at `SEPARATOR`) and whether the class alone is right (`class_correct`
#: is the hypothesis: class and stable pose).
EXTRA_COLUMNS = ("true_class", "true_rest", "est_class", "est_rest", "object_correct")


def load_table(cfg: TabletopConfig, config_path: str | Path, path: Path):
    """The trained file of `cfg` at `path`; `UserError` when missing, unreadable or trained for another config."""
    from avp_cli.models.likelihood import LikelihoodTable

    cmd = f"avp train-likelihoods {shlex.quote(str(config_path))} --out {shlex.quote(str(path))}"
    if not path.exists():
        raise UserError(f"likelihood file {path} does not exist; run: {cmd}")
    table = LikelihoodTable.load(path)
    got = str(table.metadata.get("config_hash", ""))
    if got != cfg.likelihood_hash():
        raise UserError(
            f"likelihood file {path} is stale: it was trained for another config (its config hash "
            f"{got[:12] or 'missing'}, this config's {cfg.likelihood_hash()[:12]}); retrain it with: {cmd}"
        )
    want = (len(cfg.object_names), cfg.n_viewpoints, len(cfg.feature_names))
    if table.log_weights.shape[:3] != want or table.objects != tuple(cfg.object_names) or table.periodic.size != 4:
        raise UserError(
            f"likelihood file {path} does not fit the config its hash names (edited or damaged?); retrain it "
            f"with: {cmd}"
        )
    return table


class TabletopKind(SyntheticKind):
    """Solids on a table seen from a hemisphere: one likelihood file per config."""

    name = "tabletop"
    config_type = TabletopConfig
    peers = False  # `avp bench --compare` builds the synthetic prism sensor

    def claims(self, data: dict) -> bool:
        return SECTION in data

    def validated(self, data: Any, source: str | Path) -> TabletopConfig:
        return validated(data, source)

    def sensor(self, cfg):
        from avp_cli.sensors.tabletop.geometry import TabletopSensor

        return TabletopSensor.from_config(cfg)

    def check_trained(self, cfg, config_path: str | Path, likelihoods: Path) -> None:
        if not os.path.lexists(likelihoods):
            raise NotTrained(f"likelihood file {likelihoods} does not exist")
        load_table(cfg, config_path, Path(likelihoods))

    def stale(self, cfg, path: Path) -> str | None:
        try:
            load_table(cfg, "the config", Path(path))
        except UserError as exc:
            return "is stale" if "stale" in str(exc) else f"cannot serve the config ({exc})"
        return None

    def fit(self, cfg, progress: bool = False):
        from avp_cli.sensors.tabletop.training import train_tabletop

        return train_tabletop(cfg, progress=progress)

    def train(self, cfg, request: Training) -> None:
        """The table, its summary (per ring × hypothesis × feature), the number of fits and the time."""
        from avp_cli.sensors.tabletop.training import summary

        target = request.target
        if request.if_needed and target.is_file() and self.stale(cfg, target) is None:
            print(f"{target} is up to date (config hash {cfg.likelihood_hash()[:12]})", file=sys.stderr)
            return
        with request.lock:
            start = time.perf_counter()
            try:
                table = self.fit(cfg, progress=request.progress)
            except UserError as exc:
                raise UserError(f"{request.config_path}: {exc}") from None
            elapsed = time.perf_counter() - start
            request.save(table, target, elapsed)
        request.echo(summary(table))
        request.echo(
            f"wrote {target} in {elapsed:.1f} s: {table.metadata['fits']} fits (config hash "
            f"{table.metadata['config_hash'][:12]})"
        )
        for line in table.metadata.get("warnings", []):
            print(line, file=sys.stderr)
        if request.plot is not None:
            print("note: --plot draws no figures for a tabletop config yet", file=sys.stderr)

    def setup(self, cfg, table, backend: str = "numpy"):
        from avp_cli.sensors.tabletop.trials import TabletopSetup

        return TabletopSetup(cfg, table, self.sensor(cfg), backend=backend)

    def bench_setup(self, cfg, config_path: Path, likelihoods: Path | None, backend: str):
        path = self.default_likelihoods(cfg) if likelihoods is None else Path(likelihoods)
        return self.setup(cfg, load_table(cfg, config_path, path), backend)

    def load_trained(self, cfg, config_path: str | Path, path: Path):
        return load_table(cfg, config_path, path)

    def result_columns(self, cfg) -> list[str]:
        return list(EXTRA_COLUMNS)

    def result_values(self, cfg, outcome) -> dict:
        true_class, true_rest = cfg.object_names[outcome.true_object].split(SEPARATOR)
        est_class, est_rest = cfg.object_names[outcome.est_object].split(SEPARATOR)
        return {
            "true_class": true_class,
            "true_rest": true_rest,
            "est_class": est_class,
            "est_rest": est_rest,
            "object_correct": est_class == true_class,
        }
