"""Rendering the reconstructed SVBRDF: any calibrated view, any calibrated LED.

The rasterizer finds the surface behind every pixel centre (exact ray-triangle hits, as
in resampling); each hit takes the BRDF of its nearest lumitexel (its cluster's basis with
its weights); shading is ``k f_r cos(theta_i) / d^2`` with the LED's calibrated position and
radiometric scale ``k``, times the shadow-map visibility, so a rendering is in the HDR
images' units (DN/s) and compares with a captured image pixel by pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.gbuffer import SampleRays, render_gbuffer
from reconstruct.lafortune import reflectance
from reconstruct.resample import ObjectScene
from reconstruct.shadow import ShadowMap
from reconstruct.textures import nearest_lumitexel


@dataclass(frozen=True)
class Reconstruction:
    """What rendering needs of a reconstruction: lumitexel ``positions`` (L, 3), their
    ``labels`` (L,) and ``weights`` (L, B), the cluster ``bases`` (C, B, P)."""

    positions: np.ndarray
    labels: np.ndarray
    weights: np.ndarray
    bases: np.ndarray

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For surface points (N, 3): the nearest lumitexel (N,; -1 where none is near) and
        its cluster (N,; -1 there)."""
        nearest = nearest_lumitexel(self.positions, points)
        return nearest, np.where(nearest >= 0, self.labels[np.maximum(nearest, 0)], -1)


@dataclass(frozen=True)
class Rendering:
    """``rgb`` (H, W, 3) in DN/s (0 off the object), ``known`` (H, W) pixels with a BRDF,
    ``on_object`` (H, W) pixels that see the object."""

    rgb: np.ndarray
    known: np.ndarray
    on_object: np.ndarray


def surface_hits(scene: ObjectScene, rays: SampleRays, cam_from_object: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where the object's mesh lies behind the pixel-centre ``rays`` of a camera at
    ``cam_from_object`` (4, 4), occluders in front of it: the flat pixel index (N,) of every
    hit, its surface point (N, 3) and shading normal (N, 3), object frame."""
    gb = render_gbuffer(rays, scene.rasterizer, scene.world, cam_from_object,
                        [np.eye(4)] * len(scene.parts))
    on = gb.face < scene.n_faces
    point, normal = scene.surface(gb.face[on], gb.bary[on])
    return rays.pixel[gb.index[on]], point, normal


def render(scene: ObjectScene, rays: SampleRays, rec: Reconstruction,
           cam_from_object: np.ndarray, light_object_m: np.ndarray, scale: np.ndarray,
           shadow_px: int = 2048, shadow_bias_m: float = 0.0005) -> Rendering:
    """Render the object of ``scene`` (mesh and occluders) through the pixel-centre ``rays``
    of a camera at ``cam_from_object`` (4, 4), lit by an LED at ``light_object_m`` (3,) with
    radiometric scale ``scale`` (3,)."""
    camera = rays.camera
    pixel, point, normal = surface_hits(scene, rays, cam_from_object)
    eye = -cam_from_object[:3, :3].T @ cam_from_object[:3, 3]
    to_eye = eye - point
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
    to_light = light_object_m - point
    d2 = (to_light**2).sum(axis=1)
    to_light /= np.sqrt(d2)[:, None]
    cos_i = np.einsum("ij,ij->i", normal, to_light)
    cos_o = np.einsum("ij,ij->i", normal, to_eye)
    cos_io = np.einsum("ij,ij->i", to_light, to_eye)
    lit = (cos_i > 0) & (cos_o > 0)
    shadow = ShadowMap.render(scene.rasterizer, light_object_m, scene.centre, scene.radius,
                              shadow_px, shadow_bias_m)
    visible = np.where(lit, shadow.visibility(point, normal), 0.0)
    nearest, label = rec.nearest(point)
    value = np.zeros((len(point), 3))
    for j in np.unique(label[label >= 0]):
        rows = np.nonzero((label == j) & (visible > 0))[0]
        w = rec.weights[nearest[rows]]
        for k, a in enumerate(rec.bases[j]):
            value[rows] += w[:, k, None] * reflectance(
                a, np.maximum(cos_i[rows], 0), cos_o[rows], cos_io[rows])
    value *= (visible / d2)[:, None] * scale
    h, w_ = camera.height, camera.width
    rgb = np.zeros((h * w_, 3), dtype=np.float32)
    rgb[pixel] = value
    known = np.zeros(h * w_, dtype=bool)
    known[pixel] = label >= 0
    on_object = np.zeros(h * w_, dtype=bool)
    on_object[pixel] = True
    return Rendering(rgb.reshape(h, w_, 3), known.reshape(h, w_), on_object.reshape(h, w_))
