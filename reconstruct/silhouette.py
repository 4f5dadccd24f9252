"""A mesh's silhouettes in calibrated views, and how far they lie from an image's mask.

The silhouette of a mesh is drawn as the camera forms it (lens distortion included: each
pixel's ray is OpenCV's undistortion of its centre, looked up in an undistorted id image).
Its outline, for registration, is the polyhedron's own (:mod:`reconstruct.outline`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy import ndimage

from reconstruct.camera import Camera, transform
from reconstruct.gbuffer import SampleRays
from reconstruct.outline import MeshOutline
from reconstruct.rasterize import Part, Rasterizer

UNKNOWN_REACH_PX = 2  # about unknown pixels, where a border may still be theirs
UNKNOWN_SIGMA_PX = 1000.0  # a border nothing places: its outline points weigh nothing


@dataclass(frozen=True)
class MaskField:
    """A mask's signed distance (H, W) float32 in pixels: negative inside, positive outside,
    zero on the border between a pixel of each (pixel centres at integers); how far its
    border may be off at each pixel, ``border_sigma`` (H, W) float32 px (0 where nothing
    says it is worse than the pixel grid); and ``unknown`` (H, W) bool, the pixels whose
    side the images cannot tell (:mod:`reconstruct.masks`), or None."""

    sdf: np.ndarray
    border_sigma: np.ndarray
    unknown: np.ndarray | None = None

    @classmethod
    def of(cls, mask: np.ndarray, coverage_sigma: np.ndarray | None = None,
           unknown: np.ndarray | None = None) -> MaskField:
        """The field of a boolean mask (H, W); ``coverage_sigma`` (H, W) the standard
        deviation of its border pixels' coverage, which moves the border by as many pixels,
        taken over each pixel's neighbours since a border point lies between pixels;
        ``unknown`` (H, W) bool pixels of the mask that may as well be background: a border
        there, and UNKNOWN_REACH_PX about them, is not placed at all (``UNKNOWN_SIGMA_PX``)."""
        outside = ndimage.distance_transform_edt(~mask)
        inside = ndimage.distance_transform_edt(mask)
        sdf = np.where(mask, 0.5 - inside, outside - 0.5).astype(np.float32)
        sigma = (np.zeros(mask.shape, np.float32) if coverage_sigma is None else
                 ndimage.maximum_filter(coverage_sigma.astype(np.float32), 3))
        if unknown is not None and unknown.any():
            near = ndimage.binary_dilation(unknown, iterations=UNKNOWN_REACH_PX)
            sigma = np.where(near, np.float32(UNKNOWN_SIGMA_PX), sigma)
        else:
            unknown = None
        return cls(sdf, sigma, unknown)

    def known(self, uv: np.ndarray) -> np.ndarray:
        """Which pixel positions (N, 2) lie where the mask's border is known (N,) bool: off
        the unknown pixels and their reach."""
        if self.unknown is None:
            return np.ones(len(uv), dtype=bool)
        return self.border_sigma[_pixel(uv, self.sdf.shape)] < UNKNOWN_SIGMA_PX

    def border_weight(self, uv: np.ndarray, floor_px: float) -> np.ndarray:
        """Weights (N,) for residuals at pixel positions (N, 2): ``floor_px`` over the border's
        standard deviation there, that of the pixel grid (``floor_px``) and ``border_sigma``
        together; 1 where the border is as good as the grid, and off the image."""
        return floor_px / np.hypot(floor_px, self.border_sigma[_pixel(uv, self.sdf.shape)])

    def sample(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bilinear value (N,) and gradient (N, 2) at pixel positions (N, 2), and which of
        them lie inside the image (N,) bool (the others get 0)."""
        h, w = self.sdf.shape
        ok = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 2) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 2)
        u = np.where(ok, uv[:, 0], 0.0)
        v = np.where(ok, uv[:, 1], 0.0)
        x0, y0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        fx, fy = u - x0, v - y0
        f00, f10 = self.sdf[y0, x0], self.sdf[y0, x0 + 1]
        f01, f11 = self.sdf[y0 + 1, x0], self.sdf[y0 + 1, x0 + 1]
        value = (f00 * (1 - fx) + f10 * fx) * (1 - fy) + (f01 * (1 - fx) + f11 * fx) * fy
        gu = (f10 - f00) * (1 - fy) + (f11 - f01) * fy
        gv = (f01 - f00) * (1 - fx) + (f11 - f10) * fx
        return (np.where(ok, value, 0.0), np.where(ok[:, None], np.c_[gu, gv], 0.0), ok)


def _pixel(uv: np.ndarray, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the pixels nearest positions (N, 2), clipped to an image of ``shape``."""
    h, w = shape[:2]
    col = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, w - 1)
    row = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, h - 1)
    return row, col


class MeshSilhouettes:
    """Silhouettes of one mesh (in its own frame) seen by a calibrated camera."""

    def __init__(self, camera: Camera, mesh: trimesh.Trimesh) -> None:
        self.camera = camera
        self.rays = SampleRays.build(camera, 1)
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        self.rasterizer = Rasterizer([Part(self.vertices, self.faces)])
        self.outline = MeshOutline(mesh)
        self.face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self.face_centres = np.asarray(mesh.triangles_center, dtype=np.float64)

    def first_faces(self, cam_from_object: np.ndarray,
                    object_from_mesh: np.ndarray) -> np.ndarray:
        """The face (H, W) int each pixel's centre ray meets first (-1: none), the mesh placed
        by ``object_from_mesh`` (4, 4, a similarity) in a view ``cam_from_object`` (4, 4)."""
        w, h = self.rays.id_size
        ids = self.rasterizer.face_ids(self.rays.id_K, cam_from_object, w, h, [object_from_mesh])
        return ids.ravel()[self.rays.texel].reshape(self.camera.height, self.camera.width)

    def mask(self, cam_from_object: np.ndarray, object_from_mesh: np.ndarray) -> np.ndarray:
        """The mesh's silhouette (H, W) bool placed as in :meth:`first_faces`: pixels whose
        centre ray meets the mesh."""
        return self.first_faces(cam_from_object, object_from_mesh) >= 0

    def inside_seen(self, cam_from_object: np.ndarray, object_from_mesh: np.ndarray,
                    faces: np.ndarray) -> int:
        """How many pixels of the view show the mesh's inside, of its ``faces`` (H, W) from
        :meth:`first_faces` with the same placement: the first face turns its back to the
        camera, as where a hole of the scan faces the view (faces wound outwards)."""
        face = faces[faces >= 0]
        eye = np.linalg.inv(cam_from_object @ object_from_mesh)[:3, 3]
        facing = np.einsum("fj,fj->f", self.face_normals[face], eye - self.face_centres[face])
        return int(np.count_nonzero(facing < 0))

    def contour_points(self, cam_from_object: np.ndarray,
                       object_from_mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (N, 3) of the mesh frame on its outline in the view (placed as in
        :meth:`mask`; :mod:`reconstruct.outline`) whose image lies inside the frame and the
        lens's field of view, and the mesh's unit normals there (N, 3, mesh frame)."""
        cam_from_mesh = cam_from_object @ object_from_mesh
        points, normals = self.outline.points(cam_from_mesh)
        pc = transform(cam_from_mesh, points)
        uv = self.camera.project(pc)
        w, h = self.camera.width, self.camera.height
        keep = self.camera.in_domain(pc) & (uv[:, 0] >= 0) & (uv[:, 0] < w - 1) & (
            uv[:, 1] >= 0) & (uv[:, 1] < h - 1)
        return points[keep], normals[keep]
