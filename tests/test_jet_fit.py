"""Jet fitting of a scanned surface: normals and vertices against an analytic ellipsoid."""

from __future__ import annotations

import numpy as np
import trimesh

from reconstruct.jet_fit import jet_smoothed

AXES = np.array([0.030, 0.020, 0.015])  # metres
NOISE = 5e-5  # 0.05 mm along the normal, as the simulated scanner's default


def _ellipsoid_normals(v: np.ndarray) -> np.ndarray:
    g = v / AXES**2
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def _noisy_ellipsoid(seed: int) -> tuple[trimesh.Trimesh, np.ndarray]:
    sphere = trimesh.creation.icosphere(subdivisions=5)
    v = np.asarray(sphere.vertices) * AXES
    normals = _ellipsoid_normals(v)
    noisy = v + normals * np.random.default_rng(seed).normal(0, NOISE, (len(v), 1))
    return trimesh.Trimesh(noisy, sphere.faces, process=False), v


def _off_surface(v: np.ndarray) -> np.ndarray:
    """Distance (m) of points from the ellipsoid, to first order."""
    level = np.sqrt(((v / AXES) ** 2).sum(axis=1))
    grad = np.linalg.norm(v / AXES**2, axis=1) / level
    return (level - 1.0) / grad


def test_jets_take_out_the_noise_that_tilts_facet_normals() -> None:
    """On a 0.05 mm noisy ellipsoid (1 mm edges, curvature radii 7.5-60 mm) the facet-based
    vertex normals are off by 2.5 deg at the median (0.05 mm over 0.8 mm edges); the jets'
    lie within a fifth of that (0.28 deg measured, 0.69 deg at the 99th percentile) and the
    vertices move towards the surface (the noise's RMS shrinks to a fifth)."""
    mesh, _ = _noisy_ellipsoid(seed=3)
    before = _angles_deg(np.asarray(mesh.vertex_normals), _ellipsoid_normals(mesh.vertices))
    fitted = jet_smoothed(mesh, 3)
    v = np.asarray(fitted.vertices)
    after = _angles_deg(np.asarray(fitted.vertex_normals), _ellipsoid_normals(v))
    assert np.median(before) > 1.0
    assert np.median(after) < 0.2 * np.median(before), (np.median(before), np.median(after))
    assert np.percentile(after, 99) < 1.5
    assert np.sqrt(np.mean(_off_surface(v) ** 2)) < 0.5 * NOISE
    assert np.allclose(np.linalg.norm(fitted.vertex_normals, axis=1), 1.0)
    assert (fitted.faces == mesh.faces).all()


def test_without_noise_the_fit_keeps_a_curved_surface_where_it_is() -> None:
    """Exact vertices stay on the surface (within 0.01 mm; 4 um measured) and their normals
    come out within 0.02 deg at the median and 0.06 deg at the 99th percentile (0.007 and
    0.024 measured; a quadric's slope takes up the change of curvature along the long axis:
    0.09 and 0.29); zero rounds return the mesh as it is."""
    sphere = trimesh.creation.icosphere(subdivisions=5)
    mesh = trimesh.Trimesh(np.asarray(sphere.vertices) * AXES, sphere.faces, process=False)
    fitted = jet_smoothed(mesh, 3)
    assert np.abs(_off_surface(np.asarray(fitted.vertices))).max() < 1e-5
    err = _angles_deg(np.asarray(fitted.vertex_normals), _ellipsoid_normals(fitted.vertices))
    assert np.median(err) < 0.02 and np.percentile(err, 99) < 0.06
    assert jet_smoothed(mesh, 0) is mesh


def test_the_far_side_of_a_thin_part_does_not_pull_the_fit() -> None:
    """A slab 1.2 mm thick (each side's vertices have the other side's within reach): its two
    large faces stay where they are, their normals straight up and down."""
    slab = trimesh.creation.box([0.04, 0.04, 0.0012])
    fine = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(slab.vertices, slab.faces, 0.001))
    fine.merge_vertices()
    fitted = jet_smoothed(fine, 3)
    v, n = np.asarray(fitted.vertices), np.asarray(fitted.vertex_normals)
    inner = (np.abs(v[:, 0]) < 0.015) & (np.abs(v[:, 1]) < 0.015)
    top, bottom = inner & (v[:, 2] > 0), inner & (v[:, 2] < 0)
    assert top.sum() > 100 and bottom.sum() > 100
    assert np.degrees(np.arccos(n[top, 2].min())) < 0.5
    assert np.abs(np.abs(v[top | bottom, 2]) - 0.0006).max() < 1e-6
    assert np.degrees(np.arccos(-n[bottom, 2].max())) < 0.5


def test_a_vertex_whose_own_normal_points_inwards_is_fitted_like_its_neighbours() -> None:
    """Noise folds a scan's fan here and there, leaving a vertex's own normal sideways or
    inwards: here the fans of 20 vertices of the noisy ellipsoid are turned inside out. Their
    fitted normals come out as good as the rest's (under 1 deg, 0.70 measured, the rest's
    99th percentile 0.73; a fit over the plane of the vertex's own normal kept them 175-179
    deg off)."""
    mesh, _ = _noisy_ellipsoid(seed=5)
    rng = np.random.default_rng(5)
    folded = rng.choice(len(mesh.vertices), 20, replace=False)
    faces = np.array(mesh.faces)
    fan = np.isin(faces, folded).any(axis=1)
    faces[fan] = faces[fan][:, ::-1]
    turned = trimesh.Trimesh(mesh.vertices, faces, process=False)
    own = _angles_deg(np.asarray(turned.vertex_normals)[folded],
                      _ellipsoid_normals(turned.vertices[folded]))
    assert own.min() > 90
    fitted = jet_smoothed(turned, 3)
    err = _angles_deg(np.asarray(fitted.vertex_normals), _ellipsoid_normals(fitted.vertices))
    assert err[folded].max() < 1.0 and np.percentile(err, 99) < 1.0, err[folded]


def test_the_fit_is_the_same_in_any_unit_and_as_wide_on_a_finer_scan() -> None:
    """A scan in millimetres is smoothed exactly as the same scan in metres (``--units auto``
    fits before the scale is known); a tessellation twice as fine gets a Gaussian as wide
    on the object (not half as wide in edge lengths) over four times the neighbours, and
    so averages more noise away (0.05 mm per vertex at both: median normal error 0.27 deg at
    0.8 mm edges, 0.13 at 0.4 mm)."""
    from reconstruct.jet_fit import jet_radius, neighbour_count

    mesh, _ = _noisy_ellipsoid(seed=7)
    in_mm = trimesh.Trimesh(np.asarray(mesh.vertices) * 1000.0, mesh.faces, process=False)
    metres, millimetres = jet_smoothed(mesh, 2), jet_smoothed(in_mm, 2)
    assert np.allclose(np.asarray(millimetres.vertices) / 1000.0, metres.vertices,
                       atol=1e-12, rtol=0)
    assert np.allclose(millimetres.vertex_normals, metres.vertex_normals, atol=1e-9)

    fine_sphere = trimesh.creation.icosphere(subdivisions=6)
    fine_v = np.asarray(fine_sphere.vertices) * AXES
    fine_v += _ellipsoid_normals(fine_v) * np.random.default_rng(7).normal(
        0, NOISE, (len(fine_v), 1))
    fine = trimesh.Trimesh(fine_v, fine_sphere.faces, process=False)
    assert jet_radius(fine) >= 0.99 * jet_radius(mesh)
    k_coarse, k_fine = (neighbour_count(m, jet_radius(m)) for m in (mesh, fine))
    assert 3.5 < k_fine / k_coarse < 4.5
    errors = []
    for m in (mesh, fine):
        fitted = jet_smoothed(m, 3)
        errors.append(np.median(_angles_deg(np.asarray(fitted.vertex_normals),
                                            _ellipsoid_normals(fitted.vertices))))
    assert errors[1] < 0.7 * errors[0], errors


def test_a_groove_narrower_than_the_fit_is_fitted_narrower() -> None:
    """A 3 mm wide, 1.5 mm deep Gaussian groove across a 0.05 mm noisy 100 mm plate (0.5 mm
    grid), like the blend between a figurine's wing and body: fitted at the object-sized
    radius (3.3 mm) its normals are 4.2 deg off at the median; where the fit leaves its
    neighbours MISFIT times the median residual off, the radius shrinks, and the groove's
    normals are at least 40% better (2.0 deg measured) while the plate's stay as they were.
    (A 3 mm torus, which a cubic follows, keeps the object-sized radius: 0.31 deg either way.)"""
    step, half, width, depth = 0.0005, 0.05, 0.003, 0.0015
    x = np.arange(-half, half + step / 2, step)
    gx, gy = np.meshgrid(x, x, indexing="ij")
    slope = depth * 2 * gx / width**2 * np.exp(-((gx / width) ** 2))
    normals = np.stack([-slope, np.zeros_like(slope), np.ones_like(slope)], axis=-1)
    normals = (normals / np.linalg.norm(normals, axis=-1, keepdims=True)).reshape(-1, 3)
    v = np.stack([gx, gy, -depth * np.exp(-((gx / width) ** 2))], axis=-1).reshape(-1, 3)
    m = len(x)
    corner = (np.arange(m - 1)[:, None] * m + np.arange(m - 1)[None, :]).ravel()
    faces = np.r_[np.c_[corner, corner + m, corner + 1],
                  np.c_[corner + 1, corner + m, corner + m + 1]]
    noisy = v + normals * np.random.default_rng(2).normal(0, NOISE, (len(v), 1))
    mesh = trimesh.Trimesh(noisy, faces, process=False)
    inner = (np.abs(v[:, 0]) < 0.03) & (np.abs(v[:, 1]) < 0.03)
    groove = inner & (np.abs(v[:, 0]) < 2 * width)
    plate = inner & ~groove
    errors = {}
    for misfit in (None, np.inf):
        angles = _angles_deg(jet_smoothed(mesh, 3, misfit).vertex_normals, normals)
        errors[misfit] = (np.median(angles[groove]), np.median(angles[plate]))
    assert errors[None][0] < 0.6 * errors[np.inf][0]
    assert errors[None][1] < 1.1 * errors[np.inf][1]
