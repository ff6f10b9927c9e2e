"""References on the circle: the wrapped normal by its Fourier series and a periodic integration grid."""

from __future__ import annotations

import numpy as np

TWO_PI = 2 * np.pi


def fourier_wrapped_normal(t, mu, sigma):
    """Independent reference (the theta-function series): (1/2π)(1 + 2 Σ_p e^{−p²σ²/2} cos p(t − μ))."""
    p = np.arange(1, int(12.0 / sigma) + 40)
    terms = np.exp(-0.5 * (p * sigma) ** 2) * np.cos(np.outer(np.asarray(t) - mu, p))
    return (1.0 + 2.0 * terms.sum(-1)) / TWO_PI


def periodic_grid(n):
    return np.arange(n) * (TWO_PI / n)  # the trapezoid rule on it is spectrally accurate for smooth periodic f
