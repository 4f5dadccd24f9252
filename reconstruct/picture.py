"""Pictures for people: linear values to 8-bit sRGB, and PNG bytes."""

from __future__ import annotations

import io

import numpy as np


def srgb8(linear: np.ndarray, white: float = 1.0) -> np.ndarray:
    """8-bit sRGB of linear values (any shape) with ``white`` mapped to 255."""
    # float32 holds 8-bit levels many times over, at half the work of float64
    x = np.clip(np.asarray(linear, dtype=np.float32) / np.float32(max(white, 1e-30)), 0, 1)
    srgb = np.where(x <= 0.0031308, 12.92 * x,
                    1.055 * np.power(x, np.float32(1 / 2.4)) - 0.055)
    return np.round(srgb * 255).astype(np.uint8)


def png_bytes(image: np.ndarray) -> bytes:
    """A PNG file of an 8-bit image (H, W) or (H, W, 3), quickly compressed (zlib level 1:
    half the default's time for a report's renders, files a quarter larger)."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", compress_level=1)
    return buffer.getvalue()
