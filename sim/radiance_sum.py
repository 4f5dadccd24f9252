"""A frame's radiance as the weighted sum of images the renderer keeps (its LEDs' unit images,
the ambient term), read by the sensor one band of photosites at a time.

The sensor reads one colour per photosite, so summing each photosite's own channel from the
terms, band by band, gives the numbers of the whole (H, W, 3) float64 sum without writing it:
every term is added in the same order, each product in its image's own precision, as
``image += scale * term`` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RadianceSum:
    """``sum_k scale_k * image_k`` of images (H, W, 3) in W/(sr m^2) per unit of scale."""

    terms: tuple[tuple[float, np.ndarray], ...]
    shape: tuple[int, int]

    @classmethod
    def of(cls, radiance: np.ndarray | RadianceSum) -> RadianceSum:
        """A radiance image (H, W, 3) as a sum of one term; a sum as it is."""
        if isinstance(radiance, RadianceSum):
            return radiance
        return cls(((1.0, radiance),), radiance.shape[:2])

    def rows(self, rows: slice) -> RadianceSum:
        """The sum over rows ``rows`` of every term."""
        return RadianceSum(tuple((s, image[rows]) for s, image in self.terms),
                           (len(range(*rows.indices(self.shape[0]))), self.shape[1]))

    def sites(self, dy: int, dx: int, channel: int) -> np.ndarray:
        """Channel ``channel`` (float64) at the pixels ``[dy::2, dx::2]``: one CFA site."""
        h, w = self.shape
        out = np.zeros(((h - dy + 1) // 2, (w - dx + 1) // 2))
        for scale, image in self.terms:
            out += scale * image[dy::2, dx::2, channel]
        return out

    def image(self) -> np.ndarray:
        """The whole sum (H, W, 3) float64."""
        out = np.zeros((*self.shape, 3))
        for scale, image in self.terms:
            out += scale * image
        return out
