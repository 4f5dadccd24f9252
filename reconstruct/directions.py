"""A fixed, even set of light and view direction pairs, to compare BRDFs by integration."""

from __future__ import annotations

import numpy as np


def direction_pairs(n: int = 40, max_deg: float = 75.0) -> tuple[np.ndarray, ...]:
    """Cosines (n*n,) ``cos_i``, ``cos_o``, ``cos_io`` of every pair of ``n`` light and ``n``
    view directions spread evenly (Fibonacci) over the cap within ``max_deg`` of the
    normal."""
    i = np.arange(n) + 0.5
    z = 1 - (1 - np.cos(np.radians(max_deg))) * i / n
    phi = np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    d = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    u, v = np.repeat(d, n, axis=0), np.tile(d, (n, 1))
    return u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)
