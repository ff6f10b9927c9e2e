"""The table-top trial setup: the synthetic `TrialSetup` with the table-top sensor, its own truth (class, stable
pose, position, table height, yaw) and the path length on the sphere."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from avp_cli.sensors.synthetic.trials import TrialSetup, Truth
from avp_cli.sensors.tabletop.config import TabletopConfig
from avp_cli.sensors.tabletop.geometry import TabletopSensor


@dataclass
class TabletopSetup(TrialSetup):
    """`TrialSetup` whose truth and path length are the table-top's (`run.trials` asks the setup for them)."""

    def draw_truth(self, rng: np.random.Generator) -> Truth:
        """Class uniform over the objects, its stable pose uniform over its ``rests_on``, x, y and the table
        height z uniform in ``trials.true_pose_region``, yaw uniform, the first viewpoint uniform; the
        truth's class index is the hypothesis (class × stable pose) index."""
        cfg = cast(TabletopConfig, self.config)  # the kind builds this setup from its own config and sensor
        c = int(rng.integers(len(cfg.objects)))
        r = int(rng.integers(len(cfg.objects[c].rests_on)))
        region = cfg.trials.true_pose_region
        pose = np.array(
            [
                rng.uniform(*region["x"]),
                rng.uniform(*region["y"]),
                rng.uniform(*region["z"]),
                rng.uniform(0.0, 2 * np.pi),
            ]
        )
        h = sum(len(o.rests_on) for o in cfg.objects[:c]) + r
        return Truth(h, pose, int(rng.integers(cfg.n_viewpoints)))

    def path_length(self, sequence: Sequence[int]) -> float:
        """Metres along great circles of the hemisphere between consecutive viewpoints."""
        h = cast(TabletopConfig, self.config).viewpoints.hemisphere
        d = cast(TabletopSensor, self.sensor).positions[np.asarray(sequence, dtype=int)] - np.asarray(h.center)
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        cos = np.clip((u[1:] * u[:-1]).sum(axis=1), -1.0, 1.0)
        return float(h.radius_m * np.arccos(cos).sum())
