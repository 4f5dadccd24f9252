"""A G-buffer rendered over part of the frame is the whole frame's G-buffer there."""

from __future__ import annotations

import numpy as np
import trimesh

from reconstruct.camera import Camera, look_at
from reconstruct.gbuffer import SampleRays, render_gbuffer
from reconstruct.resample import ObjectScene, view_hits


def _scene() -> tuple[ObjectScene, Camera, np.ndarray]:
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    # A sphere beside the object, partly hiding it: occlusion edges inside the box.
    scene = ObjectScene(mesh, [(np.array([0.025, -0.02, 0.03]), 0.012)])
    camera = Camera(np.array([[420.0, 0, 161.3], [0, 420.0, 118.9], [0, 0, 1]]),
                    np.array([-0.08, 0.02, 0.001, -0.0005, 0.0]), 320, 240)
    pose = look_at(np.array([0.02, -0.25, 0.12]), np.zeros(3), np.array([0.0, 0.0, 1.0]))
    return scene, camera, pose


def test_a_crop_of_the_rays_gives_the_same_hits_as_the_whole_frame() -> None:
    scene, camera, pose = _scene()
    rays = SampleRays.build(camera, 2)
    poses = [np.eye(4)] * len(scene.parts)
    whole = render_gbuffer(rays, scene.rasterizer, scene.world, pose, poses)
    x0, y0, x1, y1 = 101, 77, 203, 161
    part = rays.crop(x0, y0, x1, y1)
    assert part.id_size[0] * part.id_size[1] < rays.id_size[0] * rays.id_size[1] / 3
    got = render_gbuffer(part, scene.rasterizer, scene.world, pose, poses)
    pixel = rays.pixel[whole.index]
    col, row = pixel % camera.width, pixel // camera.width
    inside = (col >= x0) & (col <= x1) & (row >= y0) & (row <= y1)
    assert 0 < inside.sum() < len(pixel)
    np.testing.assert_array_equal(part.pixel[got.index], pixel[inside])
    np.testing.assert_array_equal(got.face, whole.face[inside])
    np.testing.assert_array_equal(got.bary, whole.bary[inside])
    np.testing.assert_array_equal(got.depth, whole.depth[inside])


def test_view_hits_cover_the_object_as_the_whole_frame_does() -> None:
    scene, camera, pose = _scene()
    rays = SampleRays.build(camera, 1)
    hits = view_hits(scene, rays, pose)
    whole = render_gbuffer(rays, scene.rasterizer, scene.world, pose,
                           [np.eye(4)] * len(scene.parts))
    on_object = whole.face < scene.n_faces
    np.testing.assert_array_equal(hits.pixel, rays.pixel[whole.index][on_object])
    np.testing.assert_array_equal(hits.face, whole.face[on_object])
    assert hits.depth.shape == (240, 320)
    depth = np.zeros(320 * 240, dtype=np.float32)
    depth[rays.pixel[whole.index]] = whole.depth
    # Where the object's box reaches, the depth image is the whole frame's.
    seen = hits.depth.ravel() > 0
    np.testing.assert_array_equal(hits.depth.ravel()[seen], depth[seen])
    assert np.all(depth[hits.pixel] == hits.depth.ravel()[hits.pixel])
    away = look_at(np.array([0.02, 0.25, 0.12]) * 40, np.array([5.0, 5.0, 0.0]),
                   np.array([0.0, 0.0, 1.0]))
    assert len(view_hits(scene, rays, away).pixel) == 0  # the object out of frame
