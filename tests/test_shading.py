"""The compiled shading geometry against the directions written out in numpy."""

import numpy as np

from reconstruct.shading import LightGeometry


def test_cosines_and_distance_match_the_unit_directions() -> None:
    rng = np.random.default_rng(5)
    point = rng.normal(size=(5000, 3)) * 0.1
    normal = rng.normal(size=(5000, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    eye, light = np.array([0.0, -0.8, 0.5]), np.array([0.3, 0.2, 0.9])
    geom = LightGeometry.of(point, normal.astype(np.float32), eye, light)
    u = light - point
    d = np.linalg.norm(u, axis=1)
    u /= d[:, None]
    v = (eye - point) / np.linalg.norm(eye - point, axis=1, keepdims=True)
    n = normal.astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(geom.dist, d, rtol=1e-15)
    np.testing.assert_allclose(geom.cos_i, np.sum(n * u, axis=1), atol=1e-15)
    np.testing.assert_allclose(geom.cos_o, np.sum(n * v, axis=1), atol=1e-15)
    np.testing.assert_allclose(geom.cos_io, np.sum(u * v, axis=1), atol=1e-15)
    factor = geom.irradiance_factor()
    facing = (geom.cos_i > 0) & (geom.cos_o > 0)
    assert 0 < facing.sum() < len(point)
    np.testing.assert_allclose(factor[facing], geom.cos_i[facing] / d[facing] ** 2, rtol=1e-15)
    assert np.all(factor[~facing] == 0)
