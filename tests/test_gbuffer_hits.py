"""Every G-buffer hit is the nearest face along its ray: the compiled search against all faces."""

from __future__ import annotations

import numpy as np
import trimesh

from reconstruct.gbuffer import SampleRays, render_gbuffer
from reconstruct.gbuffer_kernel import hit_faces
from reconstruct.raycast import intersect, vertex_neighbours
from tests.test_gbuffer_crop import _scene


def _nearest(origin: np.ndarray, dirs: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray,
                                                                                   np.ndarray]:
    """Brute force: the nearest face (n,) of each ray over every face (-1: none) and its t."""
    face, best = np.full(len(dirs), -1), np.full(len(dirs), np.inf)
    for f in range(len(triangles)):
        t, _, ok = intersect(origin, dirs, triangles, np.full(len(dirs), f))
        closer = ok & (t < best)
        face[closer], best[closer] = f, t[closer]
    return face, best


def test_each_hit_is_the_nearest_face_along_its_ray_and_no_hit_is_missed() -> None:
    """On a sphere partly hidden by another (occlusion edges, grazing rays at both rims),
    rays drawn at random and rays at the id image's edges: the G-buffer's face is the
    nearest face along the ray (its float32 depth to 1.2e-7, one float32 step; 5.9e-8
    measured), its point lies on the ray at that depth (1e-14 m; 3e-16 measured),
    its normal is unit; a ray the brute force sees hitting is in the G-buffer."""
    scene, camera, pose = _scene()
    rays = SampleRays.build(camera, 2)
    gb = render_gbuffer(rays, scene.rasterizer, scene.world, pose,
                        [np.eye(4)] * len(scene.parts))
    world_from_cam = np.linalg.inv(pose)
    origin = world_from_cam[:3, 3]
    rng = np.random.default_rng(0)
    hit_of = np.full(len(rays.texel), -1)
    hit_of[gb.index] = np.arange(len(gb.index))
    # Rays whose pixel has hits and misses among its four samples sit on a silhouette.
    pixel_hits = np.bincount(rays.pixel[gb.index], minlength=camera.width * camera.height)
    rim = np.flatnonzero((pixel_hits[rays.pixel] > 0) & (pixel_hits[rays.pixel] < 4))
    chosen = np.unique(np.r_[rng.choice(len(rays.texel), 600, replace=False),
                             rng.choice(rim, 600, replace=False)])
    dirs = rays.dirs[chosen].astype(np.float64) @ world_from_cam[:3, :3].T
    face, t = _nearest(origin, dirs, scene.world.triangles)
    seen = hit_of[chosen] >= 0
    assert (face >= 0).sum() > 300 and (seen & (face < 0)).sum() == 0
    np.testing.assert_array_equal(seen, face >= 0)
    at = hit_of[chosen][seen]
    np.testing.assert_array_equal(gb.face[at], face[seen])
    np.testing.assert_allclose(gb.depth[at], t[seen], rtol=1.2e-7)
    np.testing.assert_allclose(gb.point[at], origin + t[seen, None] * dirs[seen], atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(gb.normal[at], axis=1), 1.0, atol=1e-6)


def test_the_compiled_ray_test_is_the_vectorized_one_to_the_bit() -> None:
    rng = np.random.default_rng(11)
    triangles = rng.normal(size=(500, 3, 3))
    triangles[7, 2] = triangles[7, 0] + 2.0 * (triangles[7, 1] - triangles[7, 0])  # degenerate
    origin = np.array([0.1, -0.2, 3.0])
    faces = rng.integers(0, len(triangles), 300_000).astype(np.int32)
    faces[:100] = 7
    weights = rng.uniform(-0.3, 1.0, (len(faces), 3))  # aimed inside, beside and at edges
    weights /= weights.sum(axis=1, keepdims=True)
    dirs = np.einsum("sk,skj->sj", weights, triangles[faces]) - origin
    dirs[::7] *= -1.0  # behind the origin
    dirs[:5] = [0.0, 0.0, 0.0]
    want = intersect(origin, dirs, triangles, faces)
    got = hit_faces(origin, dirs, triangles, faces)
    assert 0.05 < want[2].mean() < 0.95
    for a, b in zip(got, want, strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
        assert np.array_equal(a, b, equal_nan=True)


def test_a_ray_at_a_faces_edge_hits_it_and_one_just_beside_it_misses() -> None:
    """The edge tolerance lets a ray through an edge or a corner hit (rounding puts its
    weight a hair below 0), a ray 1e-5 outside miss; a face seen from behind, a degenerate
    face and a ray of no direction never hit."""
    tri = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
                    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])  # one degenerate
    origin = np.array([0.2, 0.3, 2.0])
    on_edge = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 0.0]])
    beside = on_edge + np.array([[0.0, -1e-5, 0.0], [-1e-5, 0.0, 0.0], [1e-5, 1e-5, 0.0],
                                 [-1e-5, -1e-5, 0.0]])
    dirs = np.concatenate([on_edge, beside]) - origin
    first = np.zeros(len(dirs), dtype=np.int64)
    for test in (intersect, hit_faces):
        t, _, ok = test(origin, dirs, tri, first)
        assert ok.tolist() == [True] * 4 + [False] * 4
        np.testing.assert_allclose(origin + t[:4, None] * dirs[:4], on_edge, atol=1e-12)
        assert not test(origin, -dirs[:4], tri, first[:4])[2].any()
        assert not test(origin, dirs[:4], tri, first[:4] + 1)[2].any()
        assert not test(origin, np.zeros((2, 3)), tri, first[:2])[2].any()


def test_each_faces_neighbours_are_the_faces_sharing_a_vertex_with_it() -> None:
    """Against brute force on a closed mesh whose vertices have 5 or 6 faces: each row lists
    every other face that shares a vertex, once, then -1 to the table's width."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    faces = np.asarray(mesh.faces)
    table = vertex_neighbours(faces, width=24)
    assert table.shape == (len(faces), 24)
    for f, row in enumerate(table):
        want = {g for g in range(len(faces)) if g != f and set(faces[g]) & set(faces[f])}
        listed = row[row >= 0]
        assert len(listed) == len(set(listed.tolist())) == len(want)
        assert set(listed.tolist()) == want
        assert np.all(row[len(listed):] == -1)
