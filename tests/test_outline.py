"""The exact outline of a mesh in a pinhole view, against closed forms."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from reconstruct.outline import MeshOutline

CAMERA = np.eye(4)


def _placed(mesh: trimesh.Trimesh, distance: float) -> trimesh.Trimesh:
    """``mesh`` turned off its axes and set ``distance`` metres in front of the camera."""
    moved = mesh.copy()
    moved.apply_transform(trimesh.transformations.euler_matrix(0.3, -0.7, 1.1))
    moved.apply_translation([0.01, -0.02, distance])
    return moved


def _image(points: np.ndarray) -> np.ndarray:
    return points[:, :2] / points[:, 2:3]


def test_a_convex_polyhedrons_outline_is_its_images_convex_hull() -> None:
    """A convex polyhedron with 3 mm facets (noisy points' hull): every outline point lies on
    the boundary of the convex hull of the projected vertices, and every edge of that
    boundary gets points. A contour taken from smoothed normals lies inside it by the
    facets' sag (about 1e-4 of the image here)."""
    rng = np.random.default_rng(3)
    points = rng.normal(size=(400, 3))
    points = 0.03 * points / np.linalg.norm(points, axis=1, keepdims=True)
    points *= 1 + rng.normal(0, 0.01, (len(points), 1))
    mesh = _placed(trimesh.convex.convex_hull(points), 0.5)
    outline, _ = MeshOutline(mesh).points(CAMERA)
    xy = _image(np.asarray(mesh.vertices))
    hull = ConvexHull(xy)
    q = _image(outline)
    # distance to the hull's boundary: the largest signed line equation, 0 on it
    d = (q @ hull.equations[:, :2].T + hull.equations[:, 2]).max(axis=1)
    assert np.abs(d).max() < 1e-12, np.abs(d).max()
    corners = xy[hull.vertices]
    edge_hit = np.zeros(len(corners), bool)
    for k in range(len(corners)):
        a, b = corners[k], corners[(k + 1) % len(corners)]
        e, r = b - a, q - a
        along = (e[0] * r[:, 1] - e[1] * r[:, 0]) / np.linalg.norm(e)
        t = (q - a) @ (b - a) / ((b - a) @ (b - a))
        edge_hit[k] = np.any((np.abs(along) < 1e-12) & (t > 0) & (t < 1))
    assert edge_hit.all()


def test_a_noisy_surfaces_outline_is_the_far_boundary_of_its_image() -> None:
    """A sphere of 3 mm facets with 1% noise along its radius folds near its contour; its
    image is star-shaped about the centre, so its boundary is, along every ray from there,
    the farthest crossing of a projected edge. Every outline point lies there (inner corners
    of the folds, inside the image, are left out), and the outline goes all round."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    rng = np.random.default_rng(5)
    v = np.asarray(sphere.vertices)
    noisy = trimesh.Trimesh(v * (1 + rng.normal(0, 0.01, (len(v), 1))), sphere.faces)
    mesh = _placed(noisy, 0.5)
    points, _ = MeshOutline(mesh).points(CAMERA)
    centre = _image(np.asarray(mesh.centroid)[None])[0]
    q = _image(points) - centre
    xy = _image(np.asarray(mesh.vertices)) - centre
    a, b = xy[mesh.edges_unique[:, 0]], xy[mesh.edges_unique[:, 1]]
    ray = q / np.linalg.norm(q, axis=1, keepdims=True)
    e = b - a
    den = ray[:, None, 0] * e[None, :, 1] - ray[:, None, 1] * e[None, :, 0]
    den = np.where(np.abs(den) < 1e-300, 1e-300, den)
    r = (a[None, :, 0] * e[None, :, 1] - a[None, :, 1] * e[None, :, 0]) / den
    u = (a[None, :, 0] * ray[:, None, 1] - a[None, :, 1] * ray[:, None, 0]) / den
    far = np.where((u >= 0) & (u <= 1) & (r > 0), r, 0.0).max(axis=1)
    gap = far - np.linalg.norm(q, axis=1)
    assert np.abs(gap).max() < 1e-9 * far.max(), np.abs(gap).max() / far.max()
    turns = np.sort(np.arctan2(q[:, 1], q[:, 0]))
    assert np.diff(np.r_[turns, turns[0] + 2 * np.pi]).max() < 0.1


def test_the_outline_leaves_out_what_lies_behind_and_inside() -> None:
    """A small sphere hidden behind a large one adds no outline point; one that sticks out
    adds only points outside the large sphere's disc, and none of the large sphere's outline
    points lies inside the small one's."""
    big = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    hidden = trimesh.creation.icosphere(subdivisions=3, radius=0.01)
    hidden.apply_translation([0.0, 0.0, 0.05])
    scene = trimesh.util.concatenate([big, hidden])
    scene.apply_translation([0.0, 0.0, 0.5])
    alone, _ = MeshOutline(trimesh.creation.icosphere(subdivisions=3, radius=0.03)
                           .apply_translation([0.0, 0.0, 0.5])).points(CAMERA)
    both, _ = MeshOutline(scene).points(CAMERA)
    assert len(both) == len(alone)

    out = trimesh.creation.icosphere(subdivisions=3, radius=0.01)
    out.apply_translation([0.03, 0.0, 0.02])
    scene = trimesh.util.concatenate([big, out])
    scene.apply_translation([0.0, 0.0, 0.5])
    points, normals = MeshOutline(scene).points(CAMERA)
    r_big = np.linalg.norm(_image(points), axis=1)
    small = np.linalg.norm(points - [0.03, 0.0, 0.52], axis=1) < 0.0101
    disc = 0.03 / np.sqrt(0.5**2 - 0.03**2)  # the large sphere's image radius
    assert small.any() and (~small).any()
    assert r_big[small].min() > disc * 0.999
    centre = _image(np.array([[0.03, 0.0, 0.52]]))[0]
    assert (np.linalg.norm(_image(points[~small]) - centre, axis=1) > 0.0101 / 0.52 * 0.99).all()
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    centres = np.where(small[:, None], [0.03, 0.0, 0.52], [0.0, 0.0, 0.5])
    radial = points - centres
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", normals, radial)
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 3.0  # the vertex normals'


def test_an_open_rim_is_outline_where_nothing_covers_it() -> None:
    """A hemisphere's open rim, seen from the side, bounds its image: the outline holds rim
    points (its open edges) as well as the curved side's."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    keep = sphere.triangles_center[:, 0] > 0
    cup = trimesh.Trimesh(sphere.vertices, sphere.faces[keep], process=True)
    cup.apply_transform(trimesh.transformations.rotation_matrix(0.4, [0, 1, 0]))
    cup.apply_translation([0.0, 0.0, 0.5])
    points, _ = MeshOutline(cup).points(CAMERA)
    on_rim = np.abs((points - [0, 0, 0.5]) @ [np.cos(0.4), 0, -np.sin(0.4)]) < 1e-9
    assert on_rim.sum() > 10 and (~on_rim).sum() > 10


def test_the_compiled_coverage_is_the_test_of_every_face() -> None:
    """Probes among 3000 random triangles of both orientations (some degenerate), each with
    two faces of its own left out: the grid's answer, at any cell count, is that of testing
    every face with the edge functions."""
    from reconstruct.outline_kernel import covered, signed_areas

    rng = np.random.default_rng(3)
    centre = rng.uniform(-1, 1, (3000, 1, 2))
    corners = (centre + rng.normal(0, 0.03, (3000, 3, 2))).reshape(-1, 2)
    faces = rng.permutation(len(corners)).reshape(-1, 3)  # each face its own three vertices
    xy = np.empty_like(corners)
    xy[faces.ravel()] = corners
    xy[faces[::7, 1]] = xy[faces[::7, 0]]  # area 0: covers nothing
    area = signed_areas(xy, faces)
    tri = xy[faces]
    want_area = ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
                 - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0]))
    np.testing.assert_array_equal(area, want_area)
    assert (area > 0).any() and (area < 0).any() and (area == 0).any()
    probe = rng.uniform(-0.8, 0.8, (4000, 2))
    own = rng.integers(-1, len(faces), (4000, 2))
    inside = np.ones((len(probe), len(faces)), dtype=bool)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        u, v = tri[None, :, i], tri[None, :, j]
        q = probe[:, None]
        inside &= np.sign(area) * ((v[..., 0] - u[..., 0]) * (q[..., 1] - u[..., 1])
                                   - (v[..., 1] - u[..., 1]) * (q[..., 0] - u[..., 0])) >= 0
    inside &= area != 0
    rows, cols = np.repeat(np.arange(len(probe)), 2), own.ravel()
    inside[rows[cols >= 0], cols[cols >= 0]] = False  # -1: no face of its own on that side
    want = inside.any(axis=1)
    assert 0.1 < want.mean() < 0.9
    for cells in (1, 7, 64, 300):
        np.testing.assert_array_equal(covered(probe, xy, faces, area, own[:, 0], own[:, 1],
                                              cells), want)
