"""The running image sensor: real detections looked up in the grid, and the likelihoods of what it reports.

A trial draws its condition variant once (`draw_variant`): the light, blur, noise and the occluding card fixed
to the object then hold for all its views. Observing object c at world pose q from camera pose a: the
relative pose q' = (r cos β, r sin β, θ') (`avp_cli.frames.world_to_camera`) gives the azimuth
α = β + π − θ'; the cell with the nearest grid azimuth and the nearest grid distance r_j (in log) is looked
up, and its real detections — rendered with the object on the optical axis at r_j — are moved to the exact
pose: a keypoint of bearing b_g (lateral offset ℓ = r_j tan b_g) is seen at bearing β + atan(ℓ / r) in its own
image row, with size s_g · r_j / r; keypoints leaving the image are dropped. An object behind the camera
yields nothing. The grid's cells are off the training azimuths and rendered under other conditions than the
training views.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avp_cli.frames import world_to_camera
from avp_cli.sensors.image import scenes
from avp_cli.sensors.image.grid import DetectionGrid
from avp_cli.sensors.image.train import ImageModel


@dataclass(frozen=True)
class Observation:
    """One view's detections: type (n,), pixel u, v (n,), size (n,) px; correct (n,) is ground truth for
    diagnostics only (the filter never reads it)."""

    type: np.ndarray
    u: np.ndarray
    v: np.ndarray
    size: np.ndarray
    correct: np.ndarray

    def __len__(self) -> int:
        return len(self.type)


class ImageSensor:
    """Viewpoints (V, 3) of the config, the test camera, the trained likelihoods and the detection grid."""

    def __init__(self, cfg, model: ImageModel, grid: DetectionGrid):
        self.config = cfg
        self.viewpoints = cfg.viewpoint_poses()
        self.camera = scenes.test_camera(cfg)
        self.model = model
        self.grid = grid
        self._step = float(np.deg2rad(cfg.detection.azimuth_step_deg))
        self._offset = float(np.deg2rad(cfg.detection.azimuth_offset_deg))
        self._log_r = np.log(grid.distances)

    @property
    def n_variants(self) -> int:
        return self.grid.n_variants

    def draw_variant(self, rng: np.random.Generator) -> int:
        """The trial's condition variant (one draw from the trial's stream)."""
        return int(rng.integers(self.n_variants))

    def observe(self, obj: int, state: np.ndarray, camera_pose: np.ndarray, variant: int) -> Observation:
        """The detections of object `obj` at world `state` (3,) seen from `camera_pose` (3,) under `variant`."""
        x, y, th = world_to_camera(np.asarray(state, dtype=float), np.asarray(camera_pose, dtype=float))
        r, beta = float(np.hypot(x, y)), float(np.arctan2(y, x))
        if x <= 0 or r == 0:
            return _empty()
        alpha = (beta + np.pi - th) % (2 * np.pi)
        i = int(np.rint((alpha - self._offset) / self._step)) % len(self.grid.azimuths)
        j = int(np.argmin(np.abs(self._log_r - np.log(r))))
        cell = self.grid.cell_index(obj, variant, i, j)
        s = slice(self.grid.offsets[cell], self.grid.offsets[cell + 1])
        u_g, v = self.grid.u[s].astype(float), self.grid.v[s].astype(float)
        cam = self.camera
        lateral = self.grid.distances[j] * np.tan(cam.bearing(u_g, v))
        b = beta + np.arctan(lateral / r)
        cu, cv = cam.centre
        dx = np.cos(cam.pitch) - (v - cv) / cam.focal_px * np.sin(cam.pitch)
        u = cu - cam.focal_px * np.tan(b) * dx
        keep = (np.abs(b) < np.pi / 2) & (u >= 0) & (u <= cam.width - 1)
        return Observation(self.grid.type[s][keep], u[keep], v[keep],
                           (self.grid.size[s] * self.grid.distances[j] / r)[keep], self.grid.correct[s][keep])

    def likelihoods(self, observation: Observation, camera_pose: np.ndarray):
        """Per detection, per class, `belief.FeatureLikelihood` over the world state (see `likelihoods`)."""
        o = observation
        return self.model.likelihoods.likelihoods(self.camera, camera_pose, o.type, o.u, o.v, o.size)


def _empty() -> Observation:
    z = np.zeros(0)
    return Observation(np.zeros(0, np.int32), z, z, z, np.zeros(0, bool))
