"""Which lumitexels a view sees: the whole pixel footprint and the ring around it must show
the lumitexel's own surface (closed-form depth images)."""

from __future__ import annotations

import numpy as np

from reconstruct.camera import Camera
from reconstruct.config import Lumitexels as LumitexelConfig
from reconstruct.resample import fully_lit, view_sight
from reconstruct.shadow import ShadowMap

F, W, H, Z = 500.0, 200, 120, 0.5
CAMERA = Camera(np.array([[F, 0, 100.0], [0, F, 60.0], [0, 0, 1]]), np.zeros(5), W, H)


def _on_plane(u: np.ndarray, v: float = 60.3) -> tuple[np.ndarray, np.ndarray]:
    """Points of the plane z = Z (camera frame = object frame) at pixel columns ``u``, row
    ``v``, facing the camera."""
    x = (np.asarray(u, dtype=np.float64) - 100.0) / F * Z
    points = np.c_[x, np.full(len(x), (v - 60.0) / F * Z), np.full(len(x), Z)]
    return points, np.tile([0.0, 0.0, -1.0], (len(x), 1))


def test_a_lumitexel_is_seen_only_where_its_footprint_and_ring_clear_an_occluder() -> None:
    depth = np.full((H, W), Z, dtype=np.float32)
    depth[:, 100:] = 0.4  # something nearer covers the columns from 100 on
    depth[:, :20] = 0.0  # nothing beyond the silhouette at the left
    u = np.array([96.2, 97.3, 97.9, 98.0, 98.3, 99.1, 101.5, 19.5, 20.5, 21.0, 22.4])
    position, normal = _on_plane(u)
    sight = view_sight(CAMERA, np.eye(4), depth, position, normal, LumitexelConfig())
    # Footprint columns floor(u) and floor(u) + 1, ring one more on each side: the ring
    # must stay inside columns 20..99.
    expected = np.nonzero((np.floor(u) - 1 >= 20) & (np.floor(u) + 2 <= 99))[0]
    np.testing.assert_array_equal(sight.index, expected)
    np.testing.assert_array_equal(sight.x0, np.floor(u[expected]))
    np.testing.assert_allclose(sight.w.sum(axis=1), 1.0)


def test_a_lumitexel_seen_head_on_is_seen_whatever_its_cosine_rounds_to() -> None:
    """Unit normals straight at the camera whose cosine with the view ray rounds to a few
    ulps above 1 (as computed normals do) are seen like those a few ulps below, without a
    NaN depth slope or a warning."""
    import warnings

    depth = np.full((H, W), Z, dtype=np.float32)
    position, normal = _on_plane(np.array([100.0, 100.0, 100.0]), v=60.0)
    normal = normal * np.array([1.0 + 4e-16, 1.0, 1.0 - 4e-16])[:, None]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sight = view_sight(CAMERA, np.eye(4), depth, position, normal, LumitexelConfig())
    np.testing.assert_array_equal(sight.index, [0, 1, 2])


def test_a_depth_step_within_the_surfaces_own_slope_is_not_an_occlusion() -> None:
    # A plane tilted 60 deg about the image's x axis: its depth changes by about
    # sqrt(3) Z / F per pixel row, which the test allows for (plus the ring's reach).
    tilt = np.radians(60.0)
    rows = np.arange(H, dtype=np.float64)
    y = (rows - 60.0) / F
    depth_rows = Z / (1.0 - y * np.tan(tilt))  # ray (x, y, 1) t meets the plane
    depth = np.repeat(depth_rows[:, None], W, axis=1).astype(np.float32)
    v = 60.4
    t = Z / (1.0 - (v - 60.0) / F * np.tan(tilt))
    u = np.array([50.3, 80.6])
    position = np.c_[(u - 100.0) / F * t, np.full(2, (v - 60.0) / F * t), np.full(2, t)]
    normal = np.tile([0.0, np.sin(tilt), -np.cos(tilt)], (2, 1))
    sight = view_sight(CAMERA, np.eye(4), depth, position, normal, LumitexelConfig())
    np.testing.assert_array_equal(sight.index, [0, 1])
    tight = LumitexelConfig(grazing_limit_deg=55.0)  # 60 deg from the view: beyond it
    assert len(view_sight(CAMERA, np.eye(4), depth, position, normal, tight).index) == 0


def test_a_point_in_a_shadows_penumbra_texel_gives_no_sample() -> None:
    """A light at the origin looking down +z at the plane z = 1; an occluder at z = 0.5
    covers the map from u = 49.2 on (texel centres from column 50 are behind it). Points of
    the plane from u = 46 to 51: none inside the geometric shadow is kept (those up to half a
    texel in see the light over half their filtered footprint), and every one more than a
    texel clear of the shadowed texels is kept."""
    size, f, edge = 100, 100.0, 49.2
    depth = np.ones((size, size), dtype=np.float32)
    depth[:, int(np.ceil(edge)):] = 0.5
    K = np.array([[f, 0.0, 50.0], [0.0, f, 50.0], [0.0, 0.0, 1.0]])
    shadow = ShadowMap(depth, K, np.eye(4), 1.0 / f, 1e-4)
    u = np.linspace(46.0, 51.0, 501)
    position = np.c_[(u - 50.0) / f, np.full(len(u), 0.003), np.ones(len(u))]
    normal = np.tile([0.0, 0.0, -1.0], (len(u), 1))
    kept = fully_lit(shadow, position, normal)
    assert not kept[u > edge].any(), u[kept].max()
    assert kept[u <= np.ceil(edge) - 1.0].all()
