"""The visual hull with a fitted distortion that folds far-off points back into the frame."""

from __future__ import annotations

import numpy as np

from reconstruct.camera import Camera, look_at, transform
from reconstruct.silhouette import MaskField
from reconstruct.visual_hull import SilhouetteView, carve

# The quick demo's calibration: right within the frame, folding beyond it (r ~ 0.5).
DIST = np.array([-0.0675, 0.766, 0.0005, -0.0001, -8.725])
CENTRE = np.array([0.0, 0.0, 0.05])
RADIUS = 0.04


def _camera() -> Camera:
    return Camera(np.array([[550.0, 0, 159.5], [0, 550.0, 119.5], [0, 0, 1]]), DIST, 320, 240)


def _views(camera: Camera) -> list[SilhouetteView]:
    """Four views 90 deg apart from 0.6 m, 30 deg above the plate, of a sphere on it."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    rays = camera.rays(np.c_[u.ravel(), v.ravel()].astype(np.float64))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    views = []
    for k in range(4):
        a = np.radians(90.0 * k)
        eye = 0.6 * np.array([np.cos(a) * np.cos(np.radians(30)),
                              np.sin(a) * np.cos(np.radians(30)), np.sin(np.radians(30))])
        pose = look_at(eye, CENTRE, np.array([0.0, 0.0, 1.0]))
        c = transform(pose, CENTRE[None])[0]
        along = rays @ c
        hit = along**2 - (c @ c - RADIUS**2) >= 0
        mask = hit.reshape(camera.height, camera.width)
        views.append(SilhouetteView(f"object/a{k:03d}", pose, MaskField.of(mask)))
    return views


def test_points_beyond_the_field_of_view_are_out_of_the_cameras_domain() -> None:
    camera = _camera()
    far = np.array([[0.114, -0.70, 1.0]])  # 35 deg off the axis
    uv = camera.project(far)[0]
    assert 0 <= uv[0] < camera.width and 0 <= uv[1] < camera.height  # folded into the frame
    assert not camera.in_domain(far)[0]
    corners = camera.rays(np.array([[0.0, 0.0], [319.0, 239.0], [160.0, 0.0]]))
    assert camera.in_domain(corners).all()
    assert not camera.in_domain(np.array([[0.0, 0.0, -1.0]]))[0]  # behind the camera


def test_the_hull_of_a_sphere_is_the_sphere_and_nothing_out_of_view() -> None:
    """Carved from four views, the hull lies within a few millimetres of the sphere's box:
    nothing where the distortion folds points that no view sees into every mask."""
    camera = _camera()
    hull = carve(_views(camera), camera, 0.002)
    lo, hi = CENTRE - RADIUS, CENTRE + RADIUS
    lo[2] = 0.0
    assert np.all(hull.bounds[0] > lo - 0.01) and np.all(hull.bounds[1] < hi + 0.01), hull.bounds
    assert hull.is_watertight and len(hull.split(only_watertight=False)) == 1
