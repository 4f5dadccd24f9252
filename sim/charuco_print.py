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
import numpy as np

CELLS = 8  # a 36h11 marker is 6x6 data bits inside a one-cell black border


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
        nx, ny = self.squares
        b = self.to_board(uv)
        sq = np.floor(b / self.square_m).astype(np.int64)
        inside = (sq[:, 0] >= 0) & (sq[:, 0] < nx) & (sq[:, 1] >= 0) & (sq[:, 1] < ny)
        out = np.full(len(uv), self.paper_albedo)
        idx = np.nonzero(inside)[0]
        marker = self.marker_of_square[sq[idx, 1], sq[idx, 0]]
        out[idx[marker < 0]] = self.ink_albedo
        with_marker = idx[marker >= 0]
        m = marker[marker >= 0]
        local = b[with_marker] - self.to_board(self.marker_corners[m, 0])
        cell = self.marker_m / CELLS
        in_marker = (local >= 0).all(axis=1) & (local < self.marker_m).all(axis=1)
        col = np.clip((local[:, 0] / cell).astype(np.int64), 0, CELLS - 1)
        row = np.clip((local[:, 1] / cell).astype(np.int64), 0, CELLS - 1)
        white = self.bits[m, row, col]
        out[with_marker] = np.where(in_marker & ~white, self.ink_albedo, self.paper_albedo)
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
