"""The OpenCV pinhole camera with k1 k2 p1 p2 k3 distortion; pixel centres at integers."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np


@dataclass(frozen=True)
class Camera:
    """Intrinsics and distortion of one camera in OpenCV's convention.

    ``K`` is the 3x3 matrix in pixels, ``dist`` the 5 coefficients (k1, k2, p1, p2, k3),
    ``width`` and ``height`` the image size in pixels.
    """

    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points (N, 3) in metres to distorted pixels (N, 2).

        OpenCV's model (``cv2.projectPoints`` with k1 k2 p1 p2 k3) in numpy: the same numbers
        at a twentieth of the cost on a million points."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        coeffs = np.zeros(5)
        given = np.asarray(self.dist, dtype=np.float64).ravel()[:5]
        coeffs[: len(given)] = given
        k1, k2, p1, p2, k3 = coeffs
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        K = self.K
        return np.stack([K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]], axis=1)

    def in_domain(self, points_cam: np.ndarray) -> np.ndarray:
        """Whether camera-frame points (N, 3) lie in front of the camera and within the field
        of view the image spans (undistorted radius at most 1.05 times the image corners'):
        beyond it a fitted distortion polynomial may fold a point back into the frame (the
        quick demo's calibration, k2 0.77 and k3 -8.7, sends points 38 deg off the axis to
        the image centre), so :meth:`project` of such a point means nothing."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            r2 = (p[:, 0] ** 2 + p[:, 1] ** 2) / p[:, 2] ** 2
        return (p[:, 2] > 0) & (r2 <= self._domain_r2)

    @cached_property
    def _domain_r2(self) -> float:
        w, h = self.width - 0.5, self.height - 0.5
        edge = np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h], [w / 2, -0.5],
                         [w / 2, h], [-0.5, h / 2], [w, h / 2]])
        xy = self.rays(edge)[:, :2]
        return float((1.05**2) * (xy**2).sum(axis=1).max())

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Undistorted ray directions (N, 3), z = 1, of distorted pixel positions (N, 2).

        The iteration runs to 1e-12 of a normalized coordinate, so ``project`` of a point on
        the ray returns ``uv`` to well below a thousandth of a pixel.
        """
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        xy = cv2.undistortPoints(
            np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 1, 2),
            self.K, self.dist, R=None, P=None, criteria=criteria,
        ).reshape(-1, 2)
        return np.concatenate([xy, np.ones((len(xy), 1))], axis=1)


def transform(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to points (N, 3) (or one point (3,))."""
    out = points @ pose[:3, :3].T  # of the dtype the sum would have: matmul promotes alike
    for k in range(3):  # a (3,) row broadcast over N rows costs 3x these column sums
        out[..., k] += pose[k, 3]
    return out


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``cam_from_world`` (4x4) of an OpenCV camera at ``eye`` looking at ``target``."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, down, forward])
    pose[:3, 3] = -pose[:3, :3] @ eye
    return pose


def rot_z(angle_rad: float) -> np.ndarray:
    """4x4 rotation about +z by ``angle_rad`` (counter-clockwise seen from above)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    return pose
