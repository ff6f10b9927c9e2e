"""The image experiment (the paper's §VI.B) as an experiment kind (`avp_cli.sensors.base.ExperimentKind`): a
YAML with a ``detection:`` section (the precomputed detection grid) is an `settings.ImageConfig`, trained
into a feature database with type likelihoods (`train`), run on the cached detection grid (`trials`).

The image modules are imported by the hooks that need them: loading the registry stays cheap.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from avp_cli.errors import UserError
from avp_cli.sensors.base import ExperimentKind, Training
from avp_cli.sensors.image import IMAGE_CRITERIA

if TYPE_CHECKING:  # at run time imported when asked (loading the registry stays cheap)
    from avp_cli.sensors.image.settings import ImageConfig

SECTION = "detection"  # the section that makes a YAML an image config
_SOURCE = "_source"  # the config file's path, carried in a job's config data (image paths are relative to it)


class ImageKind(ExperimentKind):
    """Configs of rendered tins or photographs; the trained model and the detection grid take minutes each."""

    name = "image"
    criteria = IMAGE_CRITERIA
    criteria_need = "plans over image feature types; it needs an image config (e.g. configs/jam_tin.yaml)"

    @property
    def config_type(self) -> type[ImageConfig]:
        from avp_cli.sensors.image.settings import ImageConfig

        return ImageConfig

    def claims(self, data: dict) -> bool:
        return SECTION in data

    def validated(self, data: Any, source: str | Path):
        from avp_cli.sensors.image.settings import image_validated

        return image_validated(data, Path(source))

    def source_of(self, cfg) -> Path:
        return cfg.source

    def with_particles(self, cfg, particles: int):
        raise UserError(
            f"--particles {particles}: the image experiment runs the gmm estimator only (its "
            "config has no particle filter)"
        )

    def job_config(self, cfg) -> dict:
        """The dump with the file's path (the config's relative paths resolve against it)."""
        return {**cfg.model_dump(mode="json"), _SOURCE: str(cfg.source)}

    def from_job(self, data: dict):
        from avp_cli.sensors.image.settings import image_validated

        data = dict(data)
        return image_validated(data, data.pop(_SOURCE, "<config>"))

    def check_trained(self, cfg, config_path: str | Path, likelihoods: Path) -> None:
        """The trained model and the detection grid must exist (the trials never build them)."""
        from avp_cli.sensors.image.trials import trained_files

        trained_files(cfg, likelihoods, str(config_path))

    def stale(self, cfg, path: Path) -> str | None:
        from avp_cli.sensors.image.build import up_to_date

        return None if up_to_date(cfg, path) is not None else "is stale"

    def fit(self, cfg, progress: bool = False, map_tasks=None):
        """The trained model; renders and matches on `map_tasks` (`parallel.parallel_map`; None: here)."""
        from avp_cli.sensors.image.train import train_image_model

        return train_image_model(cfg, progress=progress, map_tasks=map_tasks)

    def train(self, cfg, request: Training) -> None:
        """The feature database and type likelihoods into one file, its counts printed (``plot``: Figures 6
        and 7); an up-to-date file with ``if_needed`` is kept and summarized."""
        from avp_cli.sensors.image import train as image_train
        from avp_cli.sensors.image.build import up_to_date

        target = request.target
        model = up_to_date(cfg, target) if request.if_needed else None
        if model is not None:
            request.say_up_to_date(cfg)
        else:
            model, elapsed = request.fit_and_save(
                lambda: self.fit(cfg, progress=request.progress, map_tasks=request.map_tasks)
            )
            request.echo(
                f"wrote {target} in {elapsed:.1f} s with {cfg.workers} workers (config hash "
                f"{cfg.likelihood_hash()[:12]})"
            )
        request.echo(image_train.summary(model))
        if request.plot is not None:
            from avp_cli.sensors.image.figures import figure6, figure7

            def figures(plot: Path) -> str:
                plot.mkdir(parents=True, exist_ok=True)
                return f"{figure6(cfg, model, plot / 'figure6.png')} and {figure7(model, plot / 'figure7.png')}"

            request.draw(figures)

    def check_run(self, cfg, methods, steps_out, config_path: str) -> None:
        for m in methods:
            if m.estimator != "gmm":
                raise UserError(f"the image experiment runs the gmm estimator only (got --estimator {m.estimator})")
            if m.strategy == "oracle":
                raise UserError(
                    "the oracle strategy reads the sensor's true detection probabilities, which the image "
                    "experiment's matches do not have (synthetic and table-top configs)"
                )
            if m.strategy != "random" and m.criterion not in IMAGE_CRITERIA:
                raise UserError(
                    f"the image experiment plans with {', '.join(IMAGE_CRITERIA)} (got --planner "
                    f"{m.criterion}): the paper's estimated observation is empty with thousands of "
                    "rarely matched feature types"
                )

    def trial_setup(self, cfg, likelihoods: str | Path, backend: str = "numpy"):
        from avp_cli.sensors.image.trials import ImageTrialSetup, trained_files

        model, grid = trained_files(cfg, likelihoods, str(cfg.source))
        return ImageTrialSetup.build(cfg, model, grid, backend)

    def bench(
        self, cfg, config_path: Path, likelihoods: Path | None, steps: int, compare: bool, backend: str
    ) -> tuple[dict, str]:
        """The planned step (`avp_cli.sensors.image.bench`) on both backends: `steps` steps, after one and two
        views of steps/2 random trials; needs the trained model and the detection grid."""
        if compare:
            raise UserError(
                f"{config_path}: --compare runs the synthetic sensor's peers; an image config times "
                "its planned step only (without --compare)"
            )
        from avp_cli.sensors.image.bench import format_planning, planning_steps
        from avp_cli.sensors.image.grid import DetectionGrid
        from avp_cli.sensors.image.sensor import ImageSensor
        from avp_cli.sensors.image.trials import trained_files

        model, grid = trained_files(cfg, likelihoods, str(config_path))
        res = planning_steps(cfg, ImageSensor(cfg, model, DetectionGrid.load(grid)), max(1, steps // 2))
        return res, format_planning(res)

    def sweep_likelihoods(self, base, cfg, base_file: Path, config_path: str, index: int, given: bool) -> Path:
        """The base files, which a point must keep: an image sweep varies only what the trained model and the
        detection grid do not depend on (their training takes minutes: not per point)."""
        if (cfg.likelihood_hash(), cfg.grid_hash()) != (base.likelihood_hash(), base.grid_hash()):
            raise UserError(
                f"--set: sweep run {index} changes what the trained model or the detection grid of "
                f"{config_path} depend on; an image sweep varies only the other keys (prior, filter, "
                "planner, planning, running, estimator, trials)"
            )
        self.check_trained(cfg, config_path, base_file)
        return base_file

    def observation_text(self, cfg, detected) -> str:
        """Each match (`avp_cli.sensors.image.sensor.Observation`) as type@(u, v)/size in pixels, joined by ';'."""
        return ";".join(
            f"type {t}@({u:.0f}, {v:.0f})/{z:.1f}px"
            for t, u, v, z in zip(detected.type, detected.u, detected.v, detected.size, strict=True)
        )
