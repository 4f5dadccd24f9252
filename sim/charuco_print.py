"""A printed ChArUco board (DICT_APRILTAG_36h11 markers): layout, corner truth, albedo.

Board frame (OpenCV): origin at the board's top-left corner, x right, y down; the printed face
looks along -z. A print is placed on a surface by ``surface = (board - origin) * [1, flip]``:
the plate uses the board's centre as origin and flips y (``x = bx - W / 2``, ``y = H / 2 -
by``, so it reads upright from above with +y up); the free board for intrinsics sessions uses
the board frame itself. Marker corners follow OpenCV's order (top-left, top-right,
bottom-right, bottom-left of the marker image); chessboard corner ids are OpenCV's.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from reconstruct.threads import core_ranges, thread_map

PARALLEL_MIN = 200_000  # points below which one thread is faster
CELLS = 8  # a 36h11 marker is 6x6 data bits inside a one-cell black border


@numba.njit(cache=True, nogil=True)
def _albedo(lo: int, hi: int, uv: np.ndarray, flip_y: float, origin: np.ndarray,
            square: float, marker_m: float, marker_of_square: np.ndarray,
            anchors: np.ndarray, bits: np.ndarray, paper: float, ink: float,
            out: np.ndarray) -> None:
    """Albedo of points ``lo:hi`` into ``out``: paper outside the board and on a marker's
    white bits, ink on black squares and black bits. ``anchors`` (T, 2) each marker's
    top-left corner in the board frame."""
    ny, nx = marker_of_square.shape
    cell = marker_m / CELLS
    for i in range(lo, hi):
        bx = uv[i, 0] + origin[0]
        by = uv[i, 1] * flip_y + origin[1]
        sx, sy = int(np.floor(bx / square)), int(np.floor(by / square))
        if sx < 0 or sx >= nx or sy < 0 or sy >= ny:
            out[i] = paper
            continue
        m = marker_of_square[sy, sx]
        if m < 0:
            out[i] = ink
            continue
        lx, ly = bx - anchors[m, 0], by - anchors[m, 1]
        col = min(max(int(lx / cell), 0), CELLS - 1)
        row = min(max(int(ly / cell), 0), CELLS - 1)
        inside = lx >= 0 and ly >= 0 and lx < marker_m and ly < marker_m
        out[i] = ink if inside and not bits[m, row, col] else paper


def opencv_board(squares: tuple[int, int], square_m: float, marker_m: float,
                 first_id: int) -> cv2.aruco.CharucoBoard:
    """The OpenCV board object of a print (for detection and for the truth)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    count = len(cv2.aruco.CharucoBoard(squares, 1.0, 0.5, dictionary).getIds())
    ids = np.arange(first_id, first_id + count, dtype=np.int32)
    if ids[-1] >= dictionary.bytesList.shape[0]:
        raise ValueError(f"the board needs marker ids up to {ids[-1]}, beyond the dictionary")
    return cv2.aruco.CharucoBoard(squares, square_m, marker_m, dictionary, ids)


@dataclass(frozen=True)
class CharucoPrint:
    """The board's geometry in its surface's 2-D frame and what is black or white.

    ``squares`` (nx, ny); ``marker_ids`` (T,); ``marker_corners`` (T, 4, 2) and
    ``chessboard_corners`` (C, 2) in metres in the surface frame; ``marker_of_square``
    (ny, nx) index of the marker in each square (-1: a black square); ``bits`` (T, 8, 8)
    marker images (True = white); ``origin`` (2,) and ``flip_y`` of the placement.
    """

    squares: tuple[int, int]
    square_m: float
    marker_m: float
    first_id: int
    marker_ids: np.ndarray
    marker_corners: np.ndarray
    chessboard_corners: np.ndarray
    marker_of_square: np.ndarray
    bits: np.ndarray
    origin: np.ndarray
    flip_y: float
    paper_albedo: float
    ink_albedo: float

    @classmethod
    def layout(cls, squares: tuple[int, int], square_m: float, marker_m: float, first_id: int,
               centred_flipped: bool, paper: float, ink: float) -> CharucoPrint:
        """A print; ``centred_flipped`` places it as on the plate (see module docstring)."""
        board = opencv_board(squares, square_m, marker_m, first_id)
        nx, ny = squares
        origin = np.array([nx * square_m / 2, ny * square_m / 2]) if centred_flipped else \
            np.zeros(2)
        flip = -1.0 if centred_flipped else 1.0
        marker_obj = np.array(board.getObjPoints(), dtype=np.float64)[:, :, :2]
        chess = np.asarray(board.getChessboardCorners(), dtype=np.float64)[:, :2]
        marker_of_square = np.full((ny, nx), -1, dtype=np.int64)
        sq = np.floor(marker_obj.mean(axis=1) / square_m).astype(np.int64)
        marker_of_square[sq[:, 1], sq[:, 0]] = np.arange(len(marker_obj))
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        ids = board.getIds().ravel()
        bits = np.stack([cv2.aruco.generateImageMarker(dictionary, int(i), CELLS, borderBits=1)
                         > 127 for i in ids])
        scale = np.array([1.0, flip])
        return cls(squares, square_m, marker_m, first_id, ids, (marker_obj - origin) * scale,
                   (chess - origin) * scale, marker_of_square, bits, origin, flip, paper, ink)

    def board(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board of this print."""
        return opencv_board(self.squares, self.square_m, self.marker_m, self.first_id)

    def to_board(self, uv: np.ndarray) -> np.ndarray:
        """Board-frame coordinates (S, 2) of surface points (S, 2)."""
        return uv * np.array([1.0, self.flip_y]) + self.origin

    def albedo(self, uv: np.ndarray) -> np.ndarray:
        """Diffuse albedo (S,) of the print at surface points ``uv`` (S, 2) in metres."""
        uv = np.ascontiguousarray(uv, dtype=np.float64)
        out = np.empty(len(uv))
        anchors = np.ascontiguousarray(self.to_board(self.marker_corners[:, 0]))
        args = (uv, float(self.flip_y), self.origin.astype(np.float64), float(self.square_m),
                float(self.marker_m), self.marker_of_square, anchors, self.bits,
                float(self.paper_albedo), float(self.ink_albedo), out)
        thread_map(lambda r: _albedo(r[0], r[1], *args), core_ranges(len(uv), PARALLEL_MIN))
        return out

    def corners_on(self, radius_m: float) -> np.ndarray:
        """Whether each chessboard corner's four squares lie within ``radius_m`` of the
        surface origin (for the plate: wholly on the plate)."""
        reach = np.linalg.norm(np.abs(self.chessboard_corners) + self.square_m, axis=1)
        return reach <= radius_m


def plate_print(plate) -> CharucoPrint:
    """The board that covers the plate (an even number of squares, so a corner sits on the
    axis), clipped by the plate's edge."""
    pat = plate.pattern
    n = int(np.ceil(plate.diameter_m / pat.square_m))
    n += n % 2
    return CharucoPrint.layout((n, n), pat.square_m, pat.marker_m, pat.first_id, True,
                               plate.paper_albedo, plate.ink_albedo)
