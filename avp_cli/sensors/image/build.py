"""Make what an image experiment's trials need, each only if missing or stale, and print what it cost:

    avp build CONFIG [--figures DIR] [--retrain]

(`avp_cli.cli.commands.build`, on `config.workers` processes of the local engine's pool; ``python -m
avp_cli.sensors.image.build`` is the same command, `main`, in this process: `sensors` lies below the engines.)

1. the trained model (feature database + type likelihoods, `train.train_image_model`) at
   data/likelihoods/NAME.npz, retrained when its config hash differs (renders the training and
   calibration views);
2. the detection grid (`grid.load_or_build_grid`), cached under data/detections/NAME-HASH.npz;
3. with ``--figures DIR``: Figures 6 and 7 as DIR/figure6.png, DIR/figure7.png (replaced: they are ours).

Errors (a bad config, an unreadable photo folder) print one line naming the file and exit 2; the files
written are only the three above, each replaced atomically.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from avp_cli.errors import UserError
from avp_cli.sensors.image.parallel import MapTasks


def up_to_date(cfg, path: Path):
    """The trained model at `path` if it was trained for `cfg`, else None."""
    from avp_cli.sensors.image.train import ImageModel

    if not path.is_file():
        return None
    try:
        model = ImageModel.load(path)
    except UserError:
        return None
    return model if model.metadata.get("config_hash") == cfg.likelihood_hash() else None


def build(
    config: str | Path,
    figures: str | Path | None = None,
    retrain: bool = False,
    out=None,
    map_tasks: MapTasks | None = None,
):
    """Steps 1–3 of the module docstring for the image config at `config`, reporting to `out` (default the
    current stderr), rendering and matching on `map_tasks` (`parallel.parallel_map`); returns (model, grid)."""
    out = sys.stderr if out is None else out
    from avp_cli.sensors.image.grid import grid_path, load_or_build_grid
    from avp_cli.sensors.image.photos import grid_photo_files
    from avp_cli.sensors.image.settings import load_image_config
    from avp_cli.sensors.image.train import cpu_seconds, default_path, summary, train_image_model

    cfg = load_image_config(config)
    for i, o in enumerate(cfg.objects):  # bad test photographs are named before anything is trained or written
        if o.test_images is not None:
            grid_photo_files(cfg, i)
    path = default_path(cfg)
    workers = cfg.workers if map_tasks is not None else 1
    model = None if retrain else up_to_date(cfg, path)
    if model is None:
        t0, c0 = time.perf_counter(), cpu_seconds()
        model = train_image_model(cfg, progress=True, map_tasks=map_tasks)
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path)
        print(
            f"database + likelihoods: {time.perf_counter() - t0:.1f} s wall with {workers} workers, "
            f"{cpu_seconds() - c0:.1f} CPU s → {path}",
            file=out,
        )
    else:
        took = model.likelihoods.metadata["timings_s"]["total"]
        print(f"database + likelihoods: up to date in {path} (trained in {took:.1f} s)", file=out)
    print(summary(model), file=out)
    cached = grid_path(cfg).is_file()
    t0 = time.perf_counter()
    grid = load_or_build_grid(cfg, model, progress=True, map_tasks=map_tasks)
    m = grid.metadata
    state = (
        f"cached, loaded in {time.perf_counter() - t0:.2f} s"
        if cached
        else f"built in {time.perf_counter() - t0:.1f} s"
    )
    print(
        f"detection grid: {m['cells']} cells, {m['detections_per_cell']:.1f} detections "
        f"({m['correct_per_cell']:.1f} correct) per cell; {state} (first build took {m['build_s']:.1f} s with "
        f"{m['workers']} workers) → {grid_path(cfg)}",
        file=out,
    )
    if figures is not None:
        from avp_cli.sensors.image.figures import figure6, figure7

        d = Path(figures)
        d.mkdir(parents=True, exist_ok=True)
        print(f"wrote {figure6(cfg, model, d / 'figure6.png')} and {figure7(model, d / 'figure7.png')}", file=out)
    return model, grid


def main(argv: list[str] | None = None) -> int:
    """``python -m avp_cli.sensors.image.build``: `build` with the options of ``avp build``; exit code 2 on error."""
    ap = argparse.ArgumentParser(prog="python -m avp_cli.sensors.image.build", description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--figures", metavar="DIR", help="also write Figures 6 and 7 into DIR")
    ap.add_argument("--retrain", action="store_true", help="train even if the model is up to date")
    args = ap.parse_args(argv)
    try:
        build(args.config, args.figures, args.retrain)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
