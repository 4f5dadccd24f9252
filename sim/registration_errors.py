"""A registered scan against the truth (tests and the evaluation only).

A silhouette cannot tell an object from itself turned by one of its symmetries (the default
gourd has three lobes and looks the same upside down), nor does reconstruction care: pose
errors are measured to the nearest pose that puts the object onto itself, and the surface
error (registered scan vertices to the true surface) needs no such choice.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from sim.surface_distance import SurfaceDistance

SELF_RMS_M = 2e-4  # moving the surface less than this maps it onto itself (facets: 0.05 mm)


def symmetries(mesh: trimesh.Trimesh, distance: SurfaceDistance) -> list[np.ndarray]:
    """Rotations (4, 4, about the mesh's centre of mass) that map the mesh onto itself:
    turns about z by 360/n deg (n up to 12) and half-turns about horizontal axes (every
    7.5 deg), the identity first."""
    centre = np.asarray(mesh.center_mass)
    v = np.asarray(mesh.vertices)
    found = [np.eye(4)]
    turns = [Rotation.from_rotvec([0, 0, 2 * np.pi * k / n]) for n in range(2, 13)
             for k in range(1, n)]
    flips = [Rotation.from_rotvec(np.pi * np.array([np.cos(a), np.sin(a), 0.0]))
             for a in np.radians(np.arange(0, 180, 7.5))]
    for r in [*turns, *flips]:
        R = r.as_matrix()
        if any(np.allclose(R, m[:3, :3], atol=1e-9) for m in found):
            continue  # the same turn reached again (1/3 and 2/6 of a circle)
        moved = (v - centre) @ R.T + centre
        if np.sqrt(np.mean(distance(moved) ** 2)) < SELF_RMS_M:
            m = np.eye(4)
            m[:3, :3] = R
            m[:3, 3] = centre - R @ centre
            found.append(m)
    return found


def registration_errors(object_from_scan: np.ndarray, scan_truth: dict[str, Any],
                        registered: np.ndarray, true_mesh: trimesh.Trimesh) -> dict[str, Any]:
    """Rotation (deg; also as a rotation vector (3,) about the object frame's axes, the axes
    of the registration's standard deviations), translation at the centre of mass (mm) and
    relative scale error of an estimated ``object_from_scan`` (4, 4) against the scanner's
    truth, to the nearest symmetry of the object; and the RMS and largest distance (mm) of
    the registered scan's vertices (N, 3, object frame, metres) from the true surface."""
    distance = SurfaceDistance(true_mesh, 1e-4)
    error = np.asarray(object_from_scan) @ np.asarray(scan_truth["scanner_from_object"])
    scale = float(np.cbrt(np.linalg.det(error[:3, :3])))
    centre = np.asarray(true_mesh.center_mass)
    found = symmetries(true_mesh, distance)
    best = None
    for sym in found:
        R = error[:3, :3] / scale @ sym[:3, :3].T
        w = np.degrees(Rotation.from_matrix(R).as_rotvec())
        shift = float(np.linalg.norm(error[:3, :3] @ centre + error[:3, 3]
                                     - (sym[:3, :3] @ centre + sym[:3, 3]))) * 1000.0
        if best is None or np.linalg.norm(w) < np.linalg.norm(best[0]):
            best = (w, shift)
    d = distance.unsigned(np.asarray(registered))
    return {"rotation_err_deg": float(np.linalg.norm(best[0])),
            "rotation_err_vec_deg": best[0].tolist(), "translation_err_mm": best[1],
            "scale_err_rel": scale - 1.0,
            "surface_rms_mm": float(np.sqrt(np.mean(d**2)) * 1000.0),
            "surface_max_mm": float(d.max() * 1000.0),
            "symmetries": len(found)}
