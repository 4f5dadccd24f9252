"""Target geometry: the OpenCV ChArUco board of a configured target and its 3-D points.

The free board's points are in the board frame (OpenCV: origin at the top-left corner, x
right, y down, z into the board). The plate's are in the object frame: the board centred on the
axis with y flipped, ``(x, y) = (bx - W / 2, H / 2 - by)``, z = 0 on the plate top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.target_config import CharucoTarget, PlateTarget

FAMILY = "tag36h11"


@dataclass(frozen=True)
class Target:
    """A ChArUco target: its ``name``, the config, the ChArUco corners ``corners`` (C, 3) and
    the marker ``marker_ids`` (T,) and ``marker_corners`` (T, 4, 3) in the target's frame, in
    metres, corners in OpenCV's order."""

    name: str
    config: CharucoTarget
    corners: np.ndarray
    marker_ids: np.ndarray
    marker_corners: np.ndarray

    @classmethod
    def of(cls, name: str, config: CharucoTarget) -> Target:
        """The geometry of a configured target; a :class:`PlateTarget` is placed as on the
        plate."""
        board = cls._opencv_board(config)
        chess = np.asarray(board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)
        markers = np.asarray(board.getObjPoints(), dtype=np.float64).reshape(-1, 4, 3)
        if isinstance(config, PlateTarget):
            origin = np.array([config.squares_x, config.squares_y, 0.0]) * config.square_m / 2
            flip = np.array([1.0, -1.0, 1.0])
            chess, markers = (chess - origin) * flip, (markers - origin) * flip
        chess[:, 2] = 0.0
        markers[..., 2] = 0.0
        return cls(name, config, chess, board.getIds().ravel().astype(np.int64), markers)

    def board(self):
        """The ``cv2.aruco.CharucoBoard`` (board frame) of this target."""
        return self._opencv_board(self.config)

    @staticmethod
    def _opencv_board(config: CharucoTarget):
        import cv2

        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.dictionary))
        squares = (config.squares_x, config.squares_y)
        count = len(cv2.aruco.CharucoBoard(squares, 1.0, 0.5, dictionary).getIds())
        ids = np.arange(config.first_id, config.first_id + count, dtype=np.int32)
        return cv2.aruco.CharucoBoard(squares, config.square_m, config.marker_m, dictionary, ids)

    def corner_margin_m(self) -> float:
        """Distance from a chessboard corner to the nearest marker corner, m: how far a
        sub-pixel refinement window may reach."""
        return float(np.sqrt(2.0) * (self.config.square_m - self.config.marker_m) / 2)
