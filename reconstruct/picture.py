"""Pictures for people: linear values to 8-bit sRGB, and PNG bytes."""

from __future__ import annotations

import io

import numpy as np


def srgb8(linear: np.ndarray, white: float = 1.0) -> np.ndarray:
    """8-bit sRGB of linear values (any shape) with ``white`` mapped to 255."""
    x = np.clip(linear / max(white, 1e-30), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(srgb * 255).astype(np.uint8)


def png_bytes(image: np.ndarray) -> bytes:
    """A PNG file of an 8-bit image (H, W) or (H, W, 3)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG")
    return buffer.getvalue()
