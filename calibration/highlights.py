"""Mirror highlights of the LEDs on chrome spheres, found in HDR images.

A highlight is a blob far brighter than anything diffuse: photosites above ``contrast`` times
the image's 99.5th percentile. The LED's image on a sphere is a point's: the lens's PSF over
the photosites, so its centre is fitted with that model (:mod:`calibration.spot_fit`) on the
raw mosaic (each photosite's own channel, recovered from the demosaiced image with the CFA
layout the HDR file records), white-balanced with the channel ratios of the image's bright
diffuse pixels: the demosaiced channels each see the point through their own sub-lattice and
their centroids are biased by up to half a pixel. Each photosite is weighted by its HDR
variance; one saturated in every frame only bounds the radiance there and gets no weight, so
a clipped highlight is placed by its wings and flagged, with the wider sigma its fit gives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from calibration.spot_fit import fit_spots


@dataclass(frozen=True)
class Highlights:
    """Blobs of one image: centres ``uv`` (B, 2) px (OpenCV convention), their covariances
    ``cov`` (B, 2, 2) px^2 from the spot's fit, peak values ``peak`` (B,) in the image's units,
    the fitted spot widths ``width`` (B,) px and the flags ``clipped`` and ``unresolved``
    (B,) bool (:class:`calibration.spot_fit.SpotFit`)."""

    uv: np.ndarray
    cov: np.ndarray
    peak: np.ndarray
    width: np.ndarray
    clipped: np.ndarray
    unresolved: np.ndarray

    @classmethod
    def none(cls) -> Highlights:
        """No blob."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0),
                   np.zeros(0, bool), np.zeros(0, bool))


def _cfa_map(cfa_2x2: list[list[int]], shape: tuple[int, ...]) -> np.ndarray:
    """Each photosite's colour (H, W) int of a mosaic of ``shape`` (H, W)."""
    h, w = shape
    return np.tile(np.asarray(cfa_2x2), (h // 2 + 1, w // 2 + 1))[:h, :w]


def white_mosaic(rgb: np.ndarray, cfa_2x2: list[list[int]] | None,
                 sigma: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The white-balanced raw mosaic (H, W) of a demosaiced linear image (H, W, 3) and its
    variance (H, W) from the photosites' HDR standard deviations ``sigma`` (H, W; negative:
    unknown; None: ones); without a CFA layout, the mean of the channels."""
    sd = np.ones(rgb.shape[:2]) if sigma is None else np.where(sigma < 0, np.inf, sigma)
    if cfa_2x2 is None:
        return rgb.mean(axis=2), sd**2
    cfa = _cfa_map(cfa_2x2, rgb.shape[:2])
    mosaic = np.take_along_axis(rgb, cfa[..., None], axis=2)[..., 0]
    lum = rgb.mean(axis=2)
    bright = lum > np.percentile(lum, 95)
    medians = np.median(rgb[bright], axis=0)
    gains = (medians[1] / np.maximum(medians, 1e-30))[cfa]
    return mosaic * gains, (sd * gains) ** 2


def blob_peaks(image: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per blob of ``mask`` (H, W) (4-connected), its largest value in ``image`` (H, W) and
    where (row, column): (B,) and (B, 2) int, in the order of the blobs' first pixels; of
    equal values the first in row order. Reads only the blobs' pixels (scipy's labelled
    maximum scans the whole image per call, 0.15 s at 2048x1536 for a few pixels)."""
    labels, _ = ndimage.label(mask)
    flat = np.flatnonzero(mask)
    blob, value = labels.ravel()[flat], image.ravel()[flat]
    order = np.lexsort((-value, blob))
    first = order[np.r_[True, blob[order][1:] != blob[order][:-1]]] if len(flat) else order
    return value[first], np.stack(np.divmod(flat[first], image.shape[1]), axis=1)


def find_highlights(rgb: np.ndarray, saturated: np.ndarray, contrast: float = 30.0,
                    cfa_2x2: list[list[int]] | None = None, max_blobs: int = 16,
                    sigma: np.ndarray | None = None) -> Highlights:
    """Highlights in a linear image (H, W, 3) with its all-frames-saturated mask (H, W), the
    CFA layout (2x2 channel indices, 0 R 1 G 2 B) of the raw it was merged from and its
    photosites' HDR standard deviations ``sigma`` (H, W; None: equal weights, the fit's misfit
    sets the scale)."""
    g, variance = white_mosaic(rgb, cfa_2x2, sigma)
    positive = g[g > 0]
    if positive.size == 0:
        return Highlights.none()
    level = contrast * float(np.percentile(positive, 99.5))
    values, peaks = blob_peaks(g, g > level)
    if len(values) == 0:
        return Highlights.none()
    order = np.argsort(-values)[:max_blobs]
    values, peaks = values[order], peaks[order]
    channel = None if cfa_2x2 is None else _cfa_map(cfa_2x2, g.shape)
    fit = fit_spots(g, variance, saturated <= 0, peaks, channel)
    return Highlights(fit.uv, fit.cov, values, fit.width, fit.clipped, fit.unresolved)
