"""The ChArUco board printed on the turntable plate: layout, corner truth and albedo lookup.

Board frame (OpenCV): origin at the board's top-left corner, x right, y down, z into the
board. Plate frame = object frame with z = 0 on the print: ``x = bx - W / 2``,
``y = H / 2 - by`` for a board of W x H metres, so the board reads upright from above with +y
up. Marker corners follow OpenCV's order (top-left, top-right, bottom-right, bottom-left of the
marker image); chessboard corner ids are OpenCV's ChArUco corner ids.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sim.scene_config import Plate

CELLS = 8  # a 36h11 marker is 6x6 data bits inside a one-cell black border


@dataclass(frozen=True)
class PlatePattern:
    """The printed board: geometry in the plate frame and what is black or white.

    ``squares`` board size (nx, ny); ``marker_ids`` (T,); ``marker_corners`` (T, 4, 2) and
    ``chessboard_corners`` (C, 2) in metres in the plate frame; ``on_plate`` (C,) whether a
    chessboard corner's four squares lie wholly on the plate; ``marker_of_square`` (ny, nx)
    index of the marker in each square (-1: none); ``bits`` (T, 8, 8) marker images (True =
    white).
    """

    squares: tuple[int, int]
    square_m: float
    marker_m: float
    marker_ids: np.ndarray
    marker_corners: np.ndarray
    chessboard_corners: np.ndarray
    on_plate: np.ndarray
    marker_of_square: np.ndarray
    bits: np.ndarray
    paper_albedo: float
    ink_albedo: float

    @classmethod
    def layout(cls, plate: Plate) -> PlatePattern:
        """The board that covers the plate, clipped to it."""
        pat = plate.pattern
        n = int(np.ceil(plate.diameter_m / pat.square_m))
        n += n % 2  # an even size puts a chessboard corner on the axis
        board = cls.opencv_board(plate, n)
        marker_ids = board.getIds().ravel()
        marker_obj = np.array(board.getObjPoints(), dtype=np.float64)[:, :, :2]
        half = n * pat.square_m / 2
        to_plate = np.array([1.0, -1.0])
        offset = np.array([-half, half])
        marker_corners = marker_obj * to_plate + offset
        chess = np.asarray(board.getChessboardCorners(), dtype=np.float64)[:, :2]
        chessboard_corners = chess * to_plate + offset
        reach = np.linalg.norm(np.abs(chessboard_corners) + pat.square_m, axis=1)
        on_plate = reach <= plate.diameter_m / 2
        marker_of_square = np.full((n, n), -1, dtype=np.int64)
        centres = marker_obj.mean(axis=1)
        sq = np.floor(centres / pat.square_m).astype(np.int64)
        marker_of_square[sq[:, 1], sq[:, 0]] = np.arange(len(marker_ids))
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        bits = np.stack([
            cv2.aruco.generateImageMarker(dictionary, int(i), CELLS, borderBits=1) > 127
            for i in marker_ids
        ])
        return cls((n, n), pat.square_m, pat.marker_m, marker_ids, marker_corners,
                   chessboard_corners, on_plate, marker_of_square, bits,
                   plate.paper_albedo, plate.ink_albedo)

    @staticmethod
    def opencv_board(plate: Plate, n: int | None = None) -> cv2.aruco.CharucoBoard:
        """The OpenCV board object of this print (for detection and for the truth)."""
        pat = plate.pattern
        if n is None:
            n = int(np.ceil(plate.diameter_m / pat.square_m))
            n += n % 2
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
        count = len(cv2.aruco.CharucoBoard((n, n), 1.0, 0.5, dictionary).getIds())
        ids = np.arange(pat.first_id, pat.first_id + count, dtype=np.int32)
        if ids[-1] >= dictionary.bytesList.shape[0]:
            raise ValueError(f"the plate needs marker ids up to {ids[-1]}, beyond the dictionary")
        return cv2.aruco.CharucoBoard((n, n), pat.square_m, pat.marker_m, dictionary, ids)

    def albedo(self, xy: np.ndarray) -> np.ndarray:
        """Diffuse albedo (S,) of the print at plate points ``xy`` (S, 2) in metres."""
        nx, ny = self.squares
        b = np.stack([xy[:, 0] + nx * self.square_m / 2, ny * self.square_m / 2 - xy[:, 1]], 1)
        sq = np.floor(b / self.square_m).astype(np.int64)
        inside = (sq[:, 0] >= 0) & (sq[:, 0] < nx) & (sq[:, 1] >= 0) & (sq[:, 1] < ny)
        out = np.full(len(xy), self.paper_albedo)
        idx = np.nonzero(inside)[0]
        marker = self.marker_of_square[sq[idx, 1], sq[idx, 0]]
        out[idx[marker < 0]] = self.ink_albedo
        with_marker = idx[marker >= 0]
        m = marker[marker >= 0]
        top_left = self.marker_corners[m, 0] * [1.0, -1.0] + [nx * self.square_m / 2,
                                                             ny * self.square_m / 2]
        local = b[with_marker] - top_left
        cell = self.marker_m / CELLS
        in_marker = (local >= 0).all(axis=1) & (local < self.marker_m).all(axis=1)
        col = np.clip((local[:, 0] / cell).astype(np.int64), 0, CELLS - 1)
        row = np.clip((local[:, 1] / cell).astype(np.int64), 0, CELLS - 1)
        white = self.bits[m, row, col]
        out[with_marker] = np.where(in_marker & ~white, self.ink_albedo, self.paper_albedo)
        return out
