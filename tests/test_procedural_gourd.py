"""The default object is a smooth surface: its mesh's normals are the surface's, every
tessellation lies on the same surface, and a scanner is shown a finer one."""

from __future__ import annotations

import numpy as np
import trimesh

from sim.procedural_mesh import gourd_points, procedural_object
from tests.scenes import scene, sphere_file

HEIGHT = 0.1


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def test_normals_are_those_of_the_surface_itself() -> None:
    """The closed-form normals agree with the cross product of the surface's own tangents,
    taken by central differences along two directions on the sphere, to 1e-4 deg; they
    point outwards (away from the axis at the waist)."""
    u = np.asarray(trimesh.creation.icosphere(subdivisions=3).vertices)
    _, normal = gourd_points(u, HEIGHT)
    ref = np.where(np.abs(u[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(u, ref)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(u, t1)
    eps = 1e-6

    def at(step: np.ndarray) -> np.ndarray:
        w = u + step
        return gourd_points(w / np.linalg.norm(w, axis=1, keepdims=True), HEIGHT)[0]

    numeric = np.cross(at(eps * t1) - at(-eps * t1), at(eps * t2) - at(-eps * t2))
    numeric /= np.linalg.norm(numeric, axis=1, keepdims=True)
    numeric *= np.sign(np.einsum("ij,ij->i", numeric, normal))[:, None]
    assert _angles_deg(normal, numeric).max() < 1e-4
    waist = np.abs(u[:, 2]) < 0.2
    assert (np.einsum("ij,ij->i", normal[waist, :2], u[waist, :2]) > 0).all()


def test_every_tessellation_lies_on_one_surface_of_the_given_height() -> None:
    """A coarse mesh's vertices are among a finer one's (the same points); each is exactly
    ``height_m`` tall on z = 0 and carries the closed-form normals; inside its faces the
    interpolated normals of the 1.5 mm mesh stay within 0.1 deg of the surface's (median;
    0.034 measured, where facet normals are 0.55 deg off)."""
    coarse, fine = procedural_object(HEIGHT, 3), procedural_object(HEIGHT, 5)
    assert np.allclose(fine.vertices[:len(coarse.vertices)], coarse.vertices, atol=1e-12)
    for mesh in (coarse, fine):
        assert np.isclose(mesh.bounds[0, 2], 0.0, atol=1e-12)
        assert np.isclose(np.ptp(mesh.vertices[:, 2]), HEIGHT, rtol=1e-12)
    directions = np.asarray(trimesh.creation.icosphere(subdivisions=5).vertices)
    assert np.allclose(fine.vertex_normals, gourd_points(directions, HEIGHT)[1], atol=1e-7)
    # Face centres' directions on the sphere: the surface point there is within 0.03 mm of
    # the face's centre, where the normal turns by less than 0.01 deg.
    centre_dir = directions[fine.faces].mean(axis=1)
    centre_dir /= np.linalg.norm(centre_dir, axis=1, keepdims=True)
    exact = gourd_points(centre_dir, HEIGHT)[1]
    shading = np.asarray(fine.vertex_normals)[fine.faces].mean(axis=1)
    shading /= np.linalg.norm(shading, axis=1, keepdims=True)
    assert np.median(_angles_deg(shading, exact)) < 0.1
    assert np.median(_angles_deg(np.asarray(fine.face_normals), exact)) > 0.5


def test_the_scanner_is_shown_a_finer_tessellation_of_the_same_surface(tmp_path) -> None:
    """The procedural object's scanned surface has 16 times the faces, its vertices on the
    rendered mesh's surface (the rendered mesh's vertices among them); a loaded mesh is
    scanned as it is."""
    sc = scene(object={"mesh": "procedural", "height_m": HEIGHT, "subdivisions": 3,
                       "materials": [{"family": "ggx", "diffuse": [0.5, 0.5, 0.5]}]})
    surface = sc.scanned_surface()
    assert len(surface.faces) == 16 * len(sc.object_mesh.faces)
    assert np.allclose(surface.vertices[:len(sc.object_mesh.vertices)],
                       sc.object_mesh.vertices, atol=1e-12)
    loaded = scene(object={"mesh": str(sphere_file(tmp_path)), "height_m": HEIGHT,
                           "materials": [{"family": "ggx", "diffuse": [0.5, 0.5, 0.5]}]})
    assert loaded.scanned_surface() is loaded.object_mesh
