"""Visibility by rasterization: the one module that talks to pyrender and OpenGL.

Two passes exist: a face-id pass (which triangle is nearest along each pixel's ray) and a depth
pass (linear camera z in metres). Colour output is never used for shading: radiance is computed
in numpy from exact ray-triangle intersections with the faces found here.

Conventions: cameras are OpenCV (x right, y down, z forward, pixel centres at integers); pyrender
is OpenGL (looks down -z, y up, pixel centres at half-integers), converted here and nowhere else.
"""

from __future__ import annotations

import atexit
import os
import threading
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

_OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])


def _pyrender():
    if not hasattr(np, "infty"):  # pyrender 0.1.45 still uses the alias numpy 2 removed
        np.infty = np.inf
    import pyrender
    import pyrender.renderer
    from OpenGL import GL

    def single_sample_storage(target, _samples, fmt, width, height):
        GL.glRenderbufferStorageMultisample(target, 0, fmt, width, height)

    # Multisampling would blend face ids at edges; ids must be exact.
    pyrender.renderer.glRenderbufferStorageMultisample = single_sample_storage
    return pyrender


_RENDERER = None
# A Rasterizer moves its scene's camera and the context is current on one thread at a time:
# renders in one process (threads of a Dask worker, say) take turns.
_GL_LOCK = threading.RLock()


def _shared_renderer(width: int, height: int):
    """The process's one offscreen renderer, resized on demand.

    One context serves every Rasterizer: deleting one of several EGL renderers in a process
    tears down the display under the others, and creating a context costs about a second.
    """
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = _pyrender().OffscreenRenderer(width, height)
        atexit.register(_delete_renderer)
    _RENDERER.viewport_width, _RENDERER.viewport_height = width, height
    return _RENDERER


def _render(scene, width: int, height: int, flags):
    """Render ``scene`` (with ``_GL_LOCK`` held), leaving the context current on no thread:
    the next render may come from another thread (a Dask worker's), and EGL refuses a
    context that is still current elsewhere."""
    renderer = _shared_renderer(width, height)
    try:
        return renderer.render(scene, flags=flags)
    finally:
        _release(renderer._platform)


def _release(platform) -> None:
    """Make the context current on no thread (pyrender 0.1.45's EGL ``make_uncurrent`` is
    empty)."""
    display = getattr(platform, "_egl_display", None)
    if display is None:  # not EGL: the other platforms hold no per-thread claim here
        return
    from OpenGL import EGL

    EGL.eglMakeCurrent(display, EGL.EGL_NO_SURFACE, EGL.EGL_NO_SURFACE, EGL.EGL_NO_CONTEXT)


def _delete_renderer() -> None:
    global _RENDERER
    if _RENDERER is not None:
        _RENDERER.delete()
        _RENDERER = None


def encode_ids(ids: np.ndarray) -> np.ndarray:
    """Face ids (N,) as RGBA float colours in [0, 1] holding id + 1 in 24 bits (0: none)."""
    code = ids.astype(np.int64) + 1
    rgb = np.stack([(code >> 16) & 255, (code >> 8) & 255, code & 255], axis=1)
    return np.concatenate([rgb / 255.0, np.ones((len(ids), 1))], axis=1).astype(np.float32)


def decode_ids(rgb: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode_ids` on a uint8 image (H, W, 3): face ids, -1 for background."""
    rgb = rgb.astype(np.int64)
    return ((rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]) - 1


@dataclass
class Part:
    """A rigid set of triangles: vertices (V, 3) in metres and faces (F, 3) vertex indices."""

    vertices: np.ndarray
    faces: np.ndarray


class Rasterizer:
    """Renders face-id and depth images of a fixed set of rigid parts.

    Faces are numbered globally in the order of ``parts``; each part can be moved per render.
    All rasterizers share one OpenGL context, freed when the process exits.
    """

    def __init__(self, parts: list[Part]) -> None:
        pr = _pyrender()
        self._pr = pr
        self.offsets = np.cumsum([0] + [len(p.faces) for p in parts])
        self.scene = pr.Scene(bg_color=[0, 0, 0, 0], ambient_light=[1.0, 1.0, 1.0])
        self._nodes = []
        # Floats: pyrender reads an integer colour list as 0-255 and would scale ids by 1/255.
        material = pr.MetallicRoughnessMaterial(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0], doubleSided=True
        )
        for part, offset in zip(parts, self.offsets, strict=False):
            faces = np.asarray(part.faces, dtype=np.int64)
            tri = np.asarray(part.vertices, dtype=np.float32)[faces].reshape(-1, 3)
            ids = np.repeat(np.arange(len(faces)) + offset, 3)
            prim = pr.Primitive(
                positions=tri,
                indices=np.arange(len(tri), dtype=np.uint32).reshape(-1, 3),
                color_0=encode_ids(ids),
                material=material,
            )
            self._nodes.append(self.scene.add(pr.Mesh([prim])))
        self._camera_node = None

    def _setup(
        self, K: np.ndarray, cam_from_world: np.ndarray, width: int, height: int,
        poses: list[np.ndarray] | None, znear: float, zfar: float,
    ) -> None:
        pr = self._pr
        for node, pose in zip(self._nodes, poses or [np.eye(4)] * len(self._nodes), strict=True):
            self.scene.set_pose(node, pose)
        camera = pr.IntrinsicsCamera(
            fx=K[0, 0], fy=K[1, 1], cx=K[0, 2] + 0.5, cy=K[1, 2] + 0.5, znear=znear, zfar=zfar
        )
        world_from_gl = np.linalg.inv(cam_from_world) @ _OPENCV_TO_OPENGL
        if self._camera_node is not None:
            self.scene.remove_node(self._camera_node)
        self._camera_node = self.scene.add(camera, pose=world_from_gl)

    def face_ids(
        self, K: np.ndarray, cam_from_world: np.ndarray, width: int, height: int,
        poses: list[np.ndarray] | None = None, znear: float = 0.01, zfar: float = 100.0,
    ) -> np.ndarray:
        """Nearest face id per pixel (H, W) int64, -1 where no face is hit.

        ``K`` is a pinhole (undistorted) OpenCV matrix, ``cam_from_world`` 4x4, ``poses`` the
        world-from-part transform of each part (identity if None).
        """
        return decode_ids(self.id_colours(K, cam_from_world, width, height, poses, znear, zfar))

    def id_colours(
        self, K: np.ndarray, cam_from_world: np.ndarray, width: int, height: int,
        poses: list[np.ndarray] | None = None, znear: float = 0.01, zfar: float = 100.0,
    ) -> np.ndarray:
        """:meth:`face_ids` before decoding: the (H, W, 3) uint8 image of encoded ids
        (:func:`encode_ids`), for a caller that decodes it on its own pass."""
        with _GL_LOCK:
            self._setup(K, cam_from_world, width, height, poses, znear, zfar)
            flags = self._pr.RenderFlags.FLAT | self._pr.RenderFlags.SKIP_CULL_FACES
            color, _ = _render(self.scene, width, height, flags)
        return color

    def depth(
        self, K: np.ndarray, cam_from_world: np.ndarray, width: int, height: int,
        poses: list[np.ndarray] | None = None, znear: float = 0.01, zfar: float = 100.0,
    ) -> np.ndarray:
        """Linear camera z in metres per pixel (H, W) float32, 0 where nothing is hit."""
        # Not DEPTH_ONLY: pyrender 0.1.45 culls back faces in that pass whatever the flags and
        # the material say, so triangles wound away from the camera would be missing.
        flags = self._pr.RenderFlags.FLAT | self._pr.RenderFlags.SKIP_CULL_FACES
        with _GL_LOCK:
            self._setup(K, cam_from_world, width, height, poses, znear, zfar)
            return _render(self.scene, width, height, flags)[1]
