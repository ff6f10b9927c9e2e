"""The interface every sensor model offers to training and trials (synthetic now, a SIFT camera later)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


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

    def observe(
        self, obj_index: int, state: np.ndarray, viewpoint: int, rng: np.random.Generator
    ) -> np.ndarray:
        """(F,) bool: one simulated detection per feature from ``viewpoint``."""
        ...
