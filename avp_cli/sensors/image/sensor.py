"""The running image sensor: real detections looked up in the grid, and the likelihoods of what it reports.

A trial draws its condition variant once (`draw_variant`): the light, blur, noise and the occluding card fixed
to the object then hold for all its views. Observing object c at world pose q from camera pose a: the
relative pose q' = (r cos β, r sin β, θ') (as `avp_cli.core.frames.world_to_camera`, in scalars) gives the azimuth
α = β + π − θ'; the cell with the nearest grid azimuth and the nearest grid distance r_j (in log) is looked
up, and its real detections — rendered with the object on the optical axis at r_j — are moved to the exact
pose: a keypoint of bearing b_g (lateral offset ℓ = r_j tan b_g) is seen at bearing β + atan(ℓ / r) in its own
image row, with size s_g · r_j / r; keypoints leaving the image are dropped. An object behind the camera
yields nothing. The grid's cells are off the training azimuths and rendered under other conditions than the
training views.
"""

from __future__ import annotations

import math

import numpy as np

from avp_cli.sensors.image import scenes
from avp_cli.sensors.image.detect import Detections
from avp_cli.sensors.image.grid import DetectionGrid
from avp_cli.sensors.image.train import ImageModel

#: one view's detections, as the grid's cells hold them (`detect.Detections`)
Observation = Detections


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
        self._log_r = [math.log(r) for r in grid.distances]
        self._slot = {int(c): k for k, c in enumerate(grid.objects)}
        self._shape = (grid.n_variants, len(grid.azimuths), len(grid.distances))
        # per grid detection, once: its lateral offset ℓ = r_j tan b_g and its row's ray factor
        cam = self.camera
        n_cells = len(grid.offsets) - 1
        r_j = np.repeat(grid.distances[np.arange(n_cells) % len(grid.distances)], np.diff(grid.offsets))
        v = grid.v.astype(float)
        self._lateral = r_j * np.tan(cam.bearing(grid.u.astype(float), v))
        self._row = cam.focal_px * (np.cos(cam.pitch) - (v - cam.centre[1]) / cam.focal_px * np.sin(cam.pitch))
        self._size_m = grid.size * r_j  # size × distance: divided by the trial's distance
        self._cu, self._u_max = cam.centre[0], cam.width - 1.0

    @property
    def n_variants(self) -> int:
        return self.grid.n_variants

    def draw_variant(self, rng: np.random.Generator) -> int:
        """The trial's condition variant (one draw from the trial's stream)."""
        return int(rng.integers(self.n_variants))

    def observe(self, obj: int, state: np.ndarray, camera_pose: np.ndarray, variant: int) -> Observation:
        """The detections of object `obj` at world `state` (3,) seen from `camera_pose` (3,) under `variant`."""
        cx, cy, h = (float(a) for a in camera_pose)
        dx, dy = float(state[0]) - cx, float(state[1]) - cy
        x, y = math.cos(h) * dx + math.sin(h) * dy, -math.sin(h) * dx + math.cos(h) * dy
        if x <= 0:
            return _empty()
        r, beta = math.hypot(x, y), math.atan2(y, x)
        alpha = (beta + math.pi - (float(state[2]) - h)) % (2 * math.pi)  # = β + π − θ'
        n_var, n_az, n_r = self._shape
        i = round((alpha - self._offset) / self._step) % n_az
        log_r = math.log(r)
        j = min(range(n_r), key=lambda k: abs(self._log_r[k] - log_r))
        cell = ((self._slot[obj] * n_var + variant) * n_az + i) * n_r + j
        s = slice(self.grid.offsets[cell], self.grid.offsets[cell + 1])
        b = beta + np.arctan(self._lateral[s] / r)
        u = self._cu - np.tan(b) * self._row[s]
        keep = (np.abs(b) < np.pi / 2) & (u >= 0) & (u <= self._u_max)
        g = self.grid
        return Observation(
            g.type[s][keep], u[keep], g.v[s][keep].astype(float), (self._size_m[s] / r)[keep], g.correct[s][keep]
        )

    def thinned(self, observation: Observation, rng: np.random.Generator, keep: float) -> Observation:
        """`observation` with each match kept with probability `keep` (one uniform draw per match)."""
        if keep >= 1.0:
            return observation
        k = rng.random(len(observation)) < keep
        o = observation
        return Observation(o.type[k], o.u[k], o.v[k], o.size[k], o.correct[k])

    def likelihoods(self, observation: Observation, camera_pose: np.ndarray):
        """Per detection, per class, `belief.FeatureLikelihood` over the world state (see `likelihoods`)."""
        o = observation
        return self.model.likelihoods.likelihoods(self.camera, camera_pose, o.type, o.u, o.v, o.size)


def _empty() -> Observation:
    z = np.zeros(0)
    return Observation(np.zeros(0, np.int32), z, z, z, np.zeros(0, bool))
