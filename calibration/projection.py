"""Pixels and rays of a calibrated OpenCV camera (K, k1 k2 p1 p2 k3 [k4 k5 k6])."""

from __future__ import annotations

import numpy as np


def project(points_cam: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Distorted pixels (N, 2) of camera-frame points (N, 3), metres."""
    import cv2

    uv, _ = cv2.projectPoints(np.asarray(points_cam, dtype=np.float64).reshape(-1, 1, 3),
                              np.zeros(3), np.zeros(3), K, dist)
    return uv.reshape(-1, 2)


def rays(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Undistorted ray directions (N, 3), z = 1, in the camera frame of pixels (N, 2)."""
    import cv2

    xy = cv2.undistortPoints(np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2), K,
                             dist).reshape(-1, 2)
    return np.c_[xy, np.ones(len(xy))]


def bearings(uv: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Unit ray directions (N, 3) in the camera frame of pixels (N, 2)."""
    d = rays(uv, K, dist)
    return d / np.linalg.norm(d, axis=1, keepdims=True)
