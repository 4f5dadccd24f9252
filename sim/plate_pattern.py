"""The AprilTag grid printed on the turntable plate: layout, corner truth and albedo lookup.

Plate frame = object frame, z = 0 on the print. A tag's marker image has its columns along +x
and its rows along -y, so it reads upright from above with +y up. Corners follow OpenCV's aruco
order: top-left, top-right, bottom-right, bottom-left of the marker image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim.scene_config import Plate, Sphere

CELLS = 8  # a 36h11 tag is 6x6 data bits inside a one-cell black border


@dataclass(frozen=True)
class PlatePattern:
    """Tag ids (T,), centres (T, 2) and corners (T, 4, 2) in metres, bit images (T, 8, 8).

    ``lut`` (2n+1, 2n+1) maps grid cell (round(x / pitch) + n, round(y / pitch) + n) to the
    tag index there, -1 for none.
    """

    ids: np.ndarray
    centres: np.ndarray
    corners: np.ndarray
    bits: np.ndarray
    tag_size_m: float
    pitch_m: float
    paper_albedo: float
    ink_albedo: float
    lut: np.ndarray

    @classmethod
    def layout(cls, plate: Plate, spheres: list[Sphere]) -> PlatePattern:
        """Tags on a square grid, kept where they fit on the plate, off the object's footprint
        and not under a sphere."""
        pat = plate.pattern
        size, pitch = pat.tag_size_m, pat.pitch_m
        half_diag = size * 10 / 8 / np.sqrt(2)
        n = int(plate.diameter_m / pitch) + 1
        grid = (np.arange(-n, n + 1) * pitch)
        xx, yy = np.meshgrid(grid, grid[::-1])
        centres = np.stack([xx.ravel(), yy.ravel()], axis=1)
        r = np.linalg.norm(centres, axis=1)
        keep = r + half_diag <= plate.diameter_m / 2 - 0.004
        keep &= r - half_diag >= pat.keep_out_radius_m
        for s in spheres:
            d = np.linalg.norm(centres - s.position_m, axis=1)
            keep &= d > s.radius_m + half_diag
        centres = centres[keep]
        ids = pat.first_id + np.arange(len(centres))
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        if ids.max(initial=0) >= dictionary.bytesList.shape[0]:
            raise ValueError(f"the plate needs {len(ids)} tags, more than the dictionary holds")
        bits = np.stack([
            cv2.aruco.generateImageMarker(dictionary, int(i), CELLS, borderBits=1) > 127
            for i in ids
        ]) if len(ids) else np.zeros((0, CELLS, CELLS), bool)
        h = size / 2
        offsets = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
        corners = centres[:, None, :] + offsets[None]
        lut = np.full((2 * n + 1, 2 * n + 1), -1, dtype=np.int64)
        gi = np.rint(centres / pitch).astype(np.int64) + n
        lut[gi[:, 0], gi[:, 1]] = np.arange(len(centres))
        return cls(
            ids, centres, corners, bits, size, pitch, plate.paper_albedo, plate.ink_albedo, lut
        )

    def albedo(self, xy: np.ndarray) -> np.ndarray:
        """Diffuse albedo (S,) of the print at plate points ``xy`` (S, 2) in metres."""
        out = np.full(len(xy), self.paper_albedo)
        if len(self.ids) == 0:
            return out
        cell = self.tag_size_m / CELLS
        n = (len(self.lut) - 1) // 2
        gi = np.clip(np.rint(xy / self.pitch_m).astype(np.int64) + n, 0, 2 * n)
        nearest = self.lut[gi[:, 0], gi[:, 1]]
        idx = np.nonzero(nearest >= 0)[0]
        tag = nearest[idx]
        inside = np.abs(xy[idx] - self.centres[tag]).max(axis=1) < self.tag_size_m / 2
        idx, tag = idx[inside], tag[inside]
        local = xy[idx] - self.corners[tag, 0]
        col = np.clip((local[:, 0] / cell).astype(np.int64), 0, CELLS - 1)
        row = np.clip((-local[:, 1] / cell).astype(np.int64), 0, CELLS - 1)
        white = self.bits[tag, row, col]
        out[idx] = np.where(white, self.paper_albedo, self.ink_albedo)
        return out
