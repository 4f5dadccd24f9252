"""G-buffers: per-sample surface hits of a camera's supersampled pixels, exact in position.

The rasterizer finds which face each sample sees (on an undistorted id image at the
supersampled resolution); the hit point, barycentrics and interpolated normal are then computed
exactly by ray-triangle intersection, so positions carry no rasterization error, and lens
distortion follows OpenCV's model exactly (each sample's ray is OpenCV's undistortion of its
distorted pixel position).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.camera import Camera, transform
from reconstruct.gbuffer_kernel import id_maps, trace_rays
from reconstruct.rasterize import Part, Rasterizer
from reconstruct.raycast import vertex_neighbours


@dataclass(frozen=True)
class SampleRays:
    """The supersampled rays of a camera, shared by every view of that camera.

    ``pixel`` (S,) int32 flat pixel index (row * width + col) of each sample, ``dirs``
    (S, 3) float32 undistorted ray directions in the camera frame (z = 1), ``id_K`` the
    pinhole matrix of the id image, ``id_size`` its (width, height) and ``texel`` (S,) the
    flat id-image index of each sample.
    """

    camera: Camera
    supersample: int
    pixel: np.ndarray
    dirs: np.ndarray
    id_K: np.ndarray
    id_size: tuple[int, int]
    texel: np.ndarray

    @classmethod
    def build(cls, camera: Camera, supersample: int) -> SampleRays:
        """Rays through ``supersample``**2 points inside every pixel, one per stratum.

        The points form a sheared lattice whose x and y coordinates each take supersample**2
        distinct values, so an edge parallel to the pixel grid is resolved to 1/ss**2 of a
        pixel rather than 1/ss as with a regular grid.
        """
        ss = supersample
        n_pix = camera.width * camera.height
        i, j = np.divmod(np.arange(ss * ss), ss)
        off_u = (i * ss + j + 0.5) / ss**2 - 0.5
        off_v = (j * ss + i + 0.5) / ss**2 - 0.5
        pixel = np.repeat(np.arange(n_pix, dtype=np.int32), ss * ss)
        dirs = np.empty((n_pix * ss * ss, 3), dtype=np.float32)
        rows_per_chunk = max(1, (1 << 20) // (camera.width * ss * ss))
        for v0 in range(0, camera.height, rows_per_chunk):
            vv, uu = np.divmod(np.arange(v0 * camera.width,
                                         min(camera.height, v0 + rows_per_chunk) * camera.width),
                               camera.width)
            uv = np.stack([(uu[:, None] + off_u).ravel(), (vv[:, None] + off_v).ravel()], axis=1)
            start = v0 * camera.width * ss * ss
            dirs[start:start + len(uv)] = camera.rays(uv)
        scale_x, scale_y = camera.K[0, 0] * ss, camera.K[1, 1] * ss
        lo, hi = dirs[:, :2].min(axis=0), dirs[:, :2].max(axis=0)
        margin = 2.0
        cx, cy = -lo[0] * scale_x + margin, -lo[1] * scale_y + margin
        width = int(np.ceil((hi[0] - lo[0]) * scale_x + 2 * margin)) + 1
        height = int(np.ceil((hi[1] - lo[1]) * scale_y + 2 * margin)) + 1
        id_K = np.array([[scale_x, 0, cx], [0, scale_y, cy], [0, 0, 1.0]])
        col = np.rint(dirs[:, 0] * scale_x + cx).astype(np.int32)
        row = np.rint(dirs[:, 1] * scale_y + cy).astype(np.int32)
        texel = row * np.int32(width) + col
        return cls(camera, ss, pixel, dirs, id_K, (width, height), texel)

    def crop(self, x0: int, y0: int, x1: int, y1: int) -> SampleRays:
        """The rays of the pixels in columns ``x0`` to ``x1`` and rows ``y0`` to ``y1``
        (inclusive; at least one), with an id image cut to what they need: rendering,
        reading back and decoding scale with its area, and an object often fills a tenth of
        the frame. ``pixel`` stays the flat index into the whole image."""
        width = self.camera.width
        row, col = np.divmod(self.pixel, width)
        keep = np.nonzero((col >= x0) & (col <= x1) & (row >= y0) & (row <= y1))[0]
        if len(keep) == 0:
            raise ValueError(f"no pixel in columns {x0} to {x1}, rows {y0} to {y1}")
        id_width, id_height = self.id_size
        id_row, id_col = np.divmod(self.texel[keep], id_width)
        # The G-buffer looks one texel around each sample's (3x3 neighbourhoods).
        margin = 2
        c0 = max(int(id_col.min()) - margin, 0)
        r0 = max(int(id_row.min()) - margin, 0)
        c1 = min(int(id_col.max()) + margin, id_width - 1)
        r1 = min(int(id_row.max()) + margin, id_height - 1)
        id_K = self.id_K.copy()
        id_K[0, 2] -= c0
        id_K[1, 2] -= r0
        size = (c1 - c0 + 1, r1 - r0 + 1)
        texel = ((id_row - r0) * size[0] + (id_col - c0)).astype(np.int32)
        return SampleRays(self.camera, self.supersample, self.pixel[keep], self.dirs[keep],
                          id_K, size, texel)


@dataclass(frozen=True)
class GBuffer:
    """Surface hits of the samples that see a face, for one view.

    ``index`` (H,) int32 indices into the camera's :class:`SampleRays` of the samples that
    hit, ``face`` (H,) int32 global face ids, ``bary`` (H, 3) float32 barycentrics, ``point``
    (H, 3) float64 world position in metres, ``normal`` (H, 3) float32 unit interpolated
    normal in world frame, ``depth`` (H,) float32 camera z in metres.
    """

    index: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    depth: np.ndarray


@dataclass
class WorldMesh:
    """Every part's triangles in world coordinates for one view.

    ``triangles`` (F, 3, 3) corner positions and ``corner_normals`` (F, 3, 3) corner normals,
    faces numbered as in the :class:`Rasterizer`; ``neighbours`` (F, N) the faces sharing a
    vertex with each face (-1 padded); ``component`` (F,) the connected surface of each face
    (faces joined through shared vertices), whose borders in an image are occlusion edges.
    """

    triangles: np.ndarray
    corner_normals: np.ndarray
    neighbours: np.ndarray
    component: np.ndarray

    @classmethod
    def build(cls, parts: list[Part], normals: list[np.ndarray], poses: list[np.ndarray]):
        """Move ``parts`` (with per-vertex ``normals``) by their world-from-part ``poses``."""
        tris, cns, faces = [], [], []
        offset = 0
        for part, vn, pose in zip(parts, normals, poses, strict=True):
            v = transform(pose, part.vertices)
            n = vn @ pose[:3, :3].T
            tris.append(v[part.faces])
            cns.append(n[part.faces])
            faces.append(part.faces + offset)
            offset += len(part.vertices)
        neighbours = vertex_neighbours(np.concatenate(faces))
        return cls(np.concatenate(tris), np.concatenate(cns), neighbours,
                   _components(neighbours))


def _components(neighbours: np.ndarray) -> np.ndarray:
    """Connected component (F,) of each face in the face-neighbour graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    rows, cols = np.nonzero(neighbours >= 0)
    n = len(neighbours)
    graph = coo_matrix((np.ones(len(rows)), (rows, neighbours[rows, cols])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def render_gbuffer(
    rays: SampleRays,
    rasterizer: Rasterizer,
    mesh: WorldMesh,
    cam_from_world: np.ndarray,
    poses: list[np.ndarray],
) -> GBuffer:
    """The G-buffer of one view: which face each sample sees and where exactly it hits it.

    ``mesh`` must hold the parts moved by the same world-from-part ``poses``.
    """
    width, height = rays.id_size
    colours = rasterizer.id_colours(rays.id_K, cam_from_world, width, height, poses)
    ids, near_face, edge = id_maps(colours, mesh.component)
    world_from_cam = np.linalg.inv(cam_from_world)
    # Where the id image changes within a texel's 3x3 neighbourhood, or the own face missed,
    # every neighbouring face is tried and the nearest hit wins: the texel's id was
    # rasterized at its centre, not at the sample, and at an occlusion edge the first face
    # that the ray happens to pass through may lie behind the one it sees
    # (reconstruct.gbuffer_kernel).
    return GBuffer(*trace_rays(rays.texel, rays.dirs, world_from_cam, ids, width, height,
                               near_face, edge, mesh.triangles, mesh.component,
                               mesh.neighbours, mesh.corner_normals))
