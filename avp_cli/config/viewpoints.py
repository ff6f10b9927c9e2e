"""Viewpoint sets: the candidate camera poses of a config, and camera poses drawn from the set's support.

Three kinds (``viewpoints:`` in the YAML, exactly one of them):

* ``ring`` — the paper's: ``count`` poses evenly spaced on a circle, pose i at ring angle 2πi/count, each
  looking at the centre;
* ``circle`` — ``count`` candidate poses on a circle or an arc (``arc_deg`` [start, end], counter-clockwise
  from +x; a full turn spaces them 360°/count apart, an arc puts the first and last at its ends), each looking
  at ``look_at`` (default the centre); the camera may stand anywhere on the arc, the candidates are where the
  planner and the random strategy choose among;
* ``poses`` — an explicit list of (x, y, heading_deg), each camera looking where its entry says.

A pose is [x (m), y (m), heading (rad, in [0, 2π))]. `ViewpointSet.sample` draws camera poses from the set's
support — uniform along the ring's circle or the arc, uniform over the listed poses — for camera-frame
training (`avp_cli.sensors.synthetic.training`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def ring_poses(count: int, radius: float, center=(0.0, 0.0)) -> np.ndarray:
    """(count, 3) poses of the paper's ring: pose i at angle 2πi/count, heading towards the centre."""
    a = 2.0 * np.pi * np.arange(count) / count
    cx, cy = center
    return np.stack([cx + radius * np.cos(a), cy + radius * np.sin(a), np.mod(a + np.pi, 2.0 * np.pi)], axis=1)


def arc_angles(count: int, arc_rad: tuple[float, float]) -> np.ndarray:
    """(count,) angles (rad) of the candidates on an arc [start, end]: a full turn 2π/count apart, a shorter
    arc with its first and last candidates at the ends."""
    start, end = arc_rad
    full = end - start >= TWO_PI - 1e-12
    return start + (end - start) * np.arange(count) / (count if full else count - 1)


def on_circle(angles: np.ndarray, radius: float, center, look_at) -> np.ndarray:
    """(N, 3) poses at ``angles`` (N,) rad on the circle, each heading towards the point ``look_at``."""
    x = center[0] + radius * np.cos(angles)
    y = center[1] + radius * np.sin(angles)
    heading = np.mod(np.arctan2(look_at[1] - y, look_at[0] - x), TWO_PI)
    return np.stack([x, y, heading], axis=1)


@dataclass(frozen=True)
class ViewpointSet:
    """The candidate poses (V, 3) and the support camera-frame training draws from.

    ``arc`` (start, end rad), ``radius``, ``center`` and ``look_at`` describe the circle of a ring or circle;
    they are None for listed poses.
    """

    kind: str  # "ring" | "circle" | "poses"
    poses: np.ndarray  # (V, 3) [x m, y m, heading rad]
    radius: float | None = None
    center: tuple[float, float] | None = None
    arc: tuple[float, float] | None = None
    look_at: tuple[float, float] | None = None

    def __len__(self) -> int:
        return len(self.poses)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """(n, 3) camera poses from the set's support: uniform along the circle or arc, else uniform over
        the listed poses."""
        if self.arc is None:
            return self.poses[rng.integers(len(self.poses), size=n)]
        assert self.radius is not None  # set with `arc`, for a ring or circle
        angles = self.arc[0] + (self.arc[1] - self.arc[0]) * rng.random(n)
        return on_circle(angles, self.radius, self.center, self.look_at)


def viewpoint_set(viewpoints) -> ViewpointSet:
    """The `ViewpointSet` of a validated ``viewpoints`` config section (`avp_cli.config.schema.Viewpoints`)."""
    if viewpoints.ring is not None:
        r = viewpoints.ring
        poses = ring_poses(r.count, r.radius, r.center)
        return ViewpointSet("ring", poses, float(r.radius), tuple(r.center), (0.0, TWO_PI), tuple(r.center))
    if viewpoints.circle is not None:
        c = viewpoints.circle
        arc = (float(np.deg2rad(c.arc_deg[0])), float(np.deg2rad(c.arc_deg[1])))
        look = tuple(c.center if c.look_at is None else c.look_at)
        poses = on_circle(arc_angles(c.count, arc), c.radius, c.center, look)
        return ViewpointSet("circle", poses, float(c.radius), tuple(c.center), arc, look)
    poses = np.array([[p.x, p.y, np.mod(np.deg2rad(p.heading_deg), TWO_PI)] for p in viewpoints.poses])
    return ViewpointSet("poses", poses)
