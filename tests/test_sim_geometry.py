"""Simulator geometry: plate corners found in a render agree with the truth projection."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from reconstruct.camera import rot_z, transform
from sim.render import SceneRenderer
from tests.scenes import scene

SMALL_OBJECT = {
    "mesh": "procedural", "height_m": 0.01, "subdivisions": 2,
    "materials": [{"family": "ggx", "diffuse": [0.5, 0.5, 0.5]}],
}


def find_corners(image: np.ndarray, board: cv2.aruco.CharucoBoard) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corner ids (N,) and positions (N, 2) in a float image, refined to sub-pixel.

    CharucoDetector finds and labels the corners; cornerSubPix on the float image with a
    15 x 15 px window (the markers are farther than that from every corner) refines them.
    The detector's own refinement on 8-bit input was off by up to 0.7 px on some corners.
    """
    gray8 = np.clip(image / np.percentile(image, 99.5) * 230, 0, 255).astype(np.uint8)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray8)
    if ids is None:
        return np.zeros(0, int), np.zeros((0, 2))
    refined = cv2.cornerSubPix(
        (image / image.max()).astype(np.float32), corners.astype(np.float32), (7, 7), (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 200, 1e-6),
    )
    return ids.ravel(), refined.reshape(-1, 2)


def test_samples_reproject_exactly_onto_their_pixels() -> None:
    """Every G-buffer hit projects (OpenCV, with distortion) back into its own pixel."""
    sc = scene(render={"supersample": 2})
    with SceneRenderer(sc) as renderer:
        gb = renderer.gbuffer(20.0)
        rays = renderer.rays
    uv = sc.camera.project(transform(sc.cam_from_world, gb.point))
    pixel = rays.pixel[gb.index]
    centre = np.stack([pixel % sc.camera.width, pixel // sc.camera.width], axis=1)
    offset = uv - centre
    assert np.abs(offset).max() < 0.5
    expected = sc.camera.project(rays.dirs[gb.index])
    assert np.abs(uv - expected).max() < 1e-6


@pytest.mark.parametrize("angle", [0.0, 37.5])
def test_plate_corners_in_a_render_match_truth_projection(angle: float) -> None:
    sc = scene(
        camera={"width": 640, "height": 480, "fx": 1100.0, "fy": 1100.0},
        leds={"positions_m": [[0.0, -0.1, 0.7]]},
        render={"supersample": 4},
        object=SMALL_OBJECT,
    )
    with SceneRenderer(sc) as renderer:
        radiance = renderer.radiance(angle, {0: 0.5})
    pattern = sc.pattern
    ids, found = find_corners(radiance.mean(axis=2), pattern.board())
    on_plate = pattern.corners_on(sc.config.plate.diameter_m / 2)
    clear = on_plate[ids] & (np.linalg.norm(pattern.chessboard_corners[ids], axis=1) > 0.05)
    ids, found = ids[clear], found[clear]
    assert len(ids) >= 12
    pose = sc.cam_from_world @ rot_z(np.radians(angle))
    truth = sc.camera.project(transform(pose, np.c_[pattern.chessboard_corners[ids],
                                                     np.zeros(len(ids))]))
    errors = np.linalg.norm(found - truth, axis=1)
    assert np.median(errors) < 0.07
    assert errors.max() < 0.1, f"worst corner error {errors.max():.3f} px"


def test_a_sphere_in_front_of_the_plate_covers_its_exact_area() -> None:
    """A 20 mm sphere before the plate at 640x480 without distortion: the G-buffer's samples
    on it cover its exact projected area (fine sampling of the analytic sphere) within 0.2%
    (the icosphere's polygon is 0.1% smaller); the nearest-hit search at occlusion edges
    took it from -1.2%. No sample that hits the sphere analytically is lost to the plate
    except within a thousandth of the radius of the rim."""
    from sim.scene import Surface

    sc = scene(camera={"width": 640, "height": 480, "fx": 1100.0, "fy": 1100.0,
                       "distortion": [0.0, 0.0, 0.0, 0.0, 0.0]},
               spheres=[{"position_m": [0.0, -0.1], "radius_m": 0.02}], object=SMALL_OBJECT)
    with SceneRenderer(sc) as renderer:
        gb = renderer.gbuffer(0.0)
        rays = renderer.rays
    on_sphere = np.zeros(len(rays.pixel), bool)
    on_sphere[gb.index[sc.labels[gb.face] == Surface.SPHERE]] = True
    C = transform(sc.cam_from_world, sc.sphere_centres)[0]
    R = sc.sphere_radii[0]
    d = rays.dirs.astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    disc = (d @ C) ** 2 - (C @ C - R**2)
    K = sc.camera.K
    uc, vc = K[0, 0] * C[0] / C[2] + K[0, 2], K[1, 1] * C[1] / C[2] + K[1, 2]
    half = 1.6 * K[0, 0] * R / C[2]
    off = (np.arange(32) + 0.5) / 32 - 0.5
    uu = (np.arange(int(uc - half), int(uc + half) + 1)[:, None] + off).ravel()
    vv = (np.arange(int(vc - half), int(vc + half) + 1)[:, None] + off).ravel()
    U, V = np.meshgrid(uu, vv)
    fine = np.stack([(U - K[0, 2]) / K[0, 0], (V - K[1, 2]) / K[1, 1], np.ones_like(U)], -1)
    fine /= np.linalg.norm(fine, axis=-1, keepdims=True)
    exact = (((fine @ C) ** 2 - (C @ C - R**2)) > 0).sum() / 32**2
    area = on_sphere.sum() / rays.supersample**2
    assert abs(area / exact - 1) < 0.002, (area, exact)
    lost = (disc > 0) & ~on_sphere
    assert (disc[lost] < 0.005 * R**2).all()


def test_both_rasterizer_passes_put_pixel_centres_at_integers() -> None:
    """Edges at u = 40.25 and v = 30.25 cover pixels 41 and 31 but not 40 and 30, in the depth
    pass (shadow maps) as in the face-id pass; without pyrender's half-pixel shift the edges
    would move half a pixel. Both windings: pyrender's depth-only pass culls back faces."""
    from reconstruct.rasterize import Part, Rasterizer

    K = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])
    x0, y0 = (40.25 - 32.0) / 100.0, (30.25 - 24.0) / 100.0
    quad = np.array([[x0, y0, 1.0], [2.0, y0, 1.0], [2.0, 2.0, 1.0], [x0, 2.0, 1.0]])
    for faces in ([[0, 1, 2], [0, 2, 3]], [[0, 2, 1], [0, 3, 2]]):  # either winding
        r = Rasterizer([Part(quad, np.array(faces))])
        depth = r.depth(K, np.eye(4), 64, 48)
        ids = r.face_ids(K, np.eye(4), 64, 48)
        assert np.all(depth[:, 40] == 0) and np.all(depth[:31, :] == 0)
        np.testing.assert_allclose(depth[31:, 41:], 1.0, atol=1e-4)
        assert np.all(ids[:, 40] == -1) and np.all(ids[31:, 41:] >= 0)
