"""Mirror highlights of the LEDs on chrome spheres, found in HDR images.

A highlight is a blob far brighter than anything diffuse: photosites above ``contrast`` times
the image's 99.5th percentile. Its centre is the centroid of the blob's signal above the local
background in a small window around the peak. The LED's image on a sphere is smaller than a
pixel, so the centroid is taken on the raw mosaic (each photosite's own channel, recovered from
the demosaiced image with the CFA layout the HDR file records), white-balanced with the
channel ratios of the image's bright diffuse pixels: the demosaiced channels each see the point
through their own sub-lattice and their centroids are biased by up to half a pixel. A blob that
touches a photosite saturated in every frame only bounds the radiance there and is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

WINDOW = 3  # half size of the centroid window, px


@dataclass(frozen=True)
class Highlights:
    """Blobs of one image: centres ``uv`` (B, 2) px (OpenCV convention) and peak values
    ``peak`` (B,) in the image's units."""

    uv: np.ndarray
    peak: np.ndarray


def white_mosaic(rgb: np.ndarray, cfa_2x2: list[list[int]] | None) -> np.ndarray:
    """The white-balanced raw mosaic (H, W) of a demosaiced linear image (H, W, 3); without
    a CFA layout, the mean of the channels."""
    if cfa_2x2 is None:
        return rgb.mean(axis=2)
    h, w = rgb.shape[:2]
    cfa = np.tile(np.asarray(cfa_2x2), (h // 2 + 1, w // 2 + 1))[:h, :w]
    mosaic = np.take_along_axis(rgb, cfa[..., None], axis=2)[..., 0]
    lum = rgb.mean(axis=2)
    bright = lum > np.percentile(lum, 95)
    medians = np.median(rgb[bright], axis=0)
    gains = medians[1] / np.maximum(medians, 1e-30)
    return mosaic * gains[cfa]


def find_highlights(rgb: np.ndarray, saturated: np.ndarray, contrast: float = 30.0,
                    cfa_2x2: list[list[int]] | None = None, max_blobs: int = 16) -> Highlights:
    """Highlights in a linear image (H, W, 3) with its all-frames-saturated mask (H, W) and
    the CFA layout (2x2 channel indices, 0 R 1 G 2 B) of the raw it was merged from."""
    g = white_mosaic(rgb, cfa_2x2)
    positive = g[g > 0]
    if positive.size == 0:
        return Highlights(np.zeros((0, 2)), np.zeros(0))
    level = contrast * float(np.percentile(positive, 99.5))
    labels, count = ndimage.label(g > level)
    if count == 0:
        return Highlights(np.zeros((0, 2)), np.zeros(0))
    index = np.arange(1, count + 1)
    peaks = ndimage.maximum_position(g, labels, index)
    values = np.asarray(ndimage.maximum(g, labels, index))
    clipped = np.asarray(ndimage.maximum(saturated > 0, labels, index), dtype=bool)
    order = np.argsort(-values)[:max_blobs]
    h, w = g.shape
    uv, peak = [], []
    for k in order:
        if clipped[k]:
            continue
        y, x = peaks[k]
        y0, y1 = max(0, y - WINDOW), min(h, y + WINDOW + 1)
        x0, x1 = max(0, x - WINDOW), min(w, x + WINDOW + 1)
        patch = g[y0:y1, x0:x1]
        weight = np.maximum(patch - np.median(np.r_[patch[0], patch[-1], patch[:, 0],
                                                     patch[:, -1]]), 0.0)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        total = weight.sum()
        uv.append([(weight * xx).sum() / total, (weight * yy).sum() / total])
        peak.append(values[k])
    return Highlights(np.array(uv).reshape(-1, 2), np.array(peak))
