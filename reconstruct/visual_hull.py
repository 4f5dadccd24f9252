"""The visual hull: the largest shape whose silhouettes fit inside every view's mask.

A point is in the hull when it projects inside the mask of every view that sees it, and
above the plate (the object stands on it). Its distance outside, per view the mask's signed
distance scaled from pixels to metres at the point's depth, and the largest over the views,
gives a field whose zero level the marching cubes cut into a watertight mesh with sub-voxel
accuracy. What no silhouette can show stays filled: a concavity seen from no view's outline
(a groove between lobes, the inside of a bowl) is part of the hull.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from reconstruct.camera import Camera, transform
from reconstruct.silhouette import MaskField

COARSE_M = 0.005
SEARCH_M = 0.25  # the coarse search's half-width around the axis and its height, metres


@dataclass(frozen=True)
class SilhouetteView:
    """One calibrated object view: ``name``, ``cam_from_object`` (4, 4) and its mask field."""

    name: str
    cam_from_object: np.ndarray
    field: MaskField


def outside_distance(points: np.ndarray, views: list[SilhouetteView], camera: Camera,
                     chunk: int = 1 << 20) -> np.ndarray:
    """How far (N,) metres each object-frame point (N, 3) lies outside the hull: the largest
    over the views of its mask distance at its depth; below the plate its depth below it; out
    of any view's frame or its field of view, infinitely far (the object is seen whole in
    every view)."""
    out = np.empty(len(points))
    f = float(camera.K[0, 0])
    for start in range(0, len(points), chunk):
        p = points[start : start + chunk]
        best = -p[:, 2]
        for view in views:
            pc = transform(view.cam_from_object, p)
            uv = camera.project(pc)
            value, _, ok = view.field.sample(uv)
            seen = ok & camera.in_domain(pc)
            best = np.maximum(best, np.where(seen, value * np.abs(pc[:, 2]) / f, np.inf))
        out[start : start + chunk] = best
    return out


def _grid(lo: np.ndarray, hi: np.ndarray, step: float) -> tuple[np.ndarray, tuple[int, ...]]:
    axes = [np.arange(lo[k], hi[k] + step / 2, step) for k in range(3)]
    shape = tuple(len(a) for a in axes)
    mesh = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return mesh, shape


def hull_bounds(views: list[SilhouetteView], camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """The box (lo (3,), hi (3,), metres, object frame) the hull lies in, from a coarse
    search of ``SEARCH_M`` around the axis above the plate."""
    lo = np.array([-SEARCH_M, -SEARCH_M, 0.0])
    hi = np.array([SEARCH_M, SEARCH_M, 2 * SEARCH_M])
    points, _ = _grid(lo, hi, COARSE_M)
    inside = outside_distance(points, views, camera) <= COARSE_M
    if not inside.any():
        raise ValueError("no point above the plate lies inside every mask")
    return points[inside].min(axis=0) - 2 * COARSE_M, points[inside].max(axis=0) + 2 * COARSE_M


def carve(views: list[SilhouetteView], camera: Camera, voxel_m: float) -> trimesh.Trimesh:
    """The visual hull of the views' masks as a watertight mesh (object frame, metres),
    sampled every ``voxel_m``, with vertex normals."""
    from skimage.measure import marching_cubes

    lo, hi = hull_bounds(views, camera)
    lo[2] = -2 * voxel_m
    points, shape = _grid(lo, hi, voxel_m)
    field = outside_distance(points, views, camera).reshape(shape)
    padded = np.pad(field, 1, constant_values=voxel_m)
    verts, faces, _, _ = marching_cubes(-padded, level=0.0, spacing=(voxel_m,) * 3)
    verts += lo - voxel_m
    mesh = trimesh.Trimesh(verts, faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh
