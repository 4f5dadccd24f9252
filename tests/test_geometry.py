"""Geometry from the images: masks against the empty plate, the visual hull, the simulated
scanner and the registration of its scans by silhouettes, judged against the truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from reconstruct.geometry import run
from reconstruct.masks import hdr_pairs, view_mask
from reconstruct.registration import clean_scan
from sim.registration_errors import registration_errors
from sim.scanner import ScannerSettings, scan_object
from sim.silhouette_truth import object_coverage
from sim.surface_distance import SurfaceDistance
from sim.virtual_rig import load_scene
from tests.geometry_scene import capture_gourd

GRID_MM = 1.5  # a coarser scanner grid than the default 0.5 mm: a ninth of the faces


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    return capture_gourd(tmp_path_factory.mktemp("gourd"))


@pytest.fixture(scope="module")
def scene(capture: Path):
    from rig.configfile import load_config
    from rig.rig_config import RigConfig

    rig = capture.parent / "rig.toml"
    return load_scene(load_config(rig, RigConfig), rig)


@pytest.fixture(scope="module")
def true_mesh(capture: Path) -> trimesh.Trimesh:
    return trimesh.load(capture / "truth" / "object.ply", process=False)


@pytest.fixture(scope="module")
def surface(scene) -> trimesh.Trimesh:
    """The object's surface as the simulated scanner measures it (decision 0025)."""
    return scene.scanned_surface()


def _normal_error_deg(mesh: trimesh.Trimesh, true_mesh: trimesh.Trimesh) -> np.ndarray:
    """Angle (deg) between ``mesh``'s interpolated vertex normals and the true mesh's at the
    nearest of 10^6 points on the true surface (0.1 deg of it is that sampling), at 20 000
    points of ``mesh``."""
    def interpolated(m: trimesh.Trimesh, count: int) -> tuple[np.ndarray, np.ndarray]:
        points, face = trimesh.sample.sample_surface(m, count, seed=1)[:2]
        bary = trimesh.triangles.points_to_barycentric(m.triangles[face], points)
        n = np.einsum("nk,nkj->nj", bary, np.asarray(m.vertex_normals)[m.faces[face]])
        return points, n / np.linalg.norm(n, axis=1, keepdims=True)
    true_points, true_normals = interpolated(true_mesh, 1_000_000)
    points, normals = interpolated(mesh, 20_000)
    _, nearest = cKDTree(true_points).query(points)
    cos = np.einsum("ij,ij->i", normals, true_normals[nearest])
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _truth(capture: Path) -> dict:
    return json.loads((capture / "truth" / "truth.json").read_text())


def test_the_empty_part_is_shot_without_the_object_and_the_object_part_with_it(
        capture: Path) -> None:
    shots = [json.loads(line) for line in
             (capture / "truth" / "shots.jsonl").read_text().splitlines()]
    assert {s["object_present"] for s in shots if s["label"].startswith("raw/empty/")} == {False}
    assert {s["object_present"] for s in shots if s["label"].startswith("raw/object/")} == {True}
    assert len(list((capture / "hdr" / "empty").glob("*.exr"))) == 18


def test_masks_match_the_true_silhouettes_despite_shadows_and_a_dark_material(
        capture: Path, scene) -> None:
    """The object part's cast shadows and its near-black material (albedo 0.05) must not
    enter or leave the mask: each view's IoU with the true silhouette (pixels covered at
    least half) >= 0.99 (the object is 200 px tall), the border off by at most 0.4 px on
    average through the lens's blur (0.13-0.36 measured; 0.42-0.72 with the object's reference
    taken about the changed region alone, which the blur widens; where every LED shadows the
    plate right behind a dark border, the two look alike). Against the dark sky above the
    plate the border is read under the lights that light it (one that leaves it dark gave
    0.5 px off there)."""
    from scipy import ndimage

    truth = _truth(capture)
    for angle, pairs in list(hdr_pairs(capture).items())[::2]:
        mask = view_mask(pairs).mask
        true = object_coverage(scene, truth["views"][angle]["angle_deg"], 3) >= 0.5
        iou = (mask & true).sum() / (mask | true).sum()
        border = (true & ~ndimage.binary_erosion(true)).sum()
        assert iou >= 0.99, f"view {angle}: IoU {iou:.4f}"
        assert (mask ^ true).sum() / border < 0.4, f"view {angle}: {(mask ^ true).sum()} px off"


def test_a_mask_border_is_as_uncertain_as_its_coverage_sigma_says(capture: Path, scene) -> None:
    """Where the masks' coverage standard deviation is large (the object's foot, whose plate
    every LED shadows) the coverage is further off the truth than where it is small: over
    every view's mixed pixels, the RMS error where sigma > 0.1 is at least 1.5 times that
    where sigma < 0.05 (0.37-0.56 against 0.19-0.22 measured), and the shadow's share of the
    sigma flags at least 60 such pixels in all (74; the noise alone flags 51). The weights
    registration takes from it fall to a third where sigma is 0.5 px."""
    from reconstruct.silhouette import MaskField

    truth = _truth(capture)
    low, high = [], []
    for angle, pairs in hdr_pairs(capture).items():
        vm = view_mask(pairs)
        true = object_coverage(scene, truth["views"][angle]["angle_deg"], 4)
        mixed = (vm.coverage_sigma > 0) & (true > 0.05) & (true < 0.95)
        err = (vm.coverage - true)[mixed]
        sigma = vm.coverage_sigma[mixed]
        low.append(err[sigma < 0.05])
        high.append(err[sigma > 0.1])
    low_rms, high_rms = (np.sqrt(np.mean(np.concatenate(e) ** 2)) for e in (low, high))
    assert sum(len(h) for h in high) >= 60 and high_rms > 1.5 * low_rms, (low_rms, high_rms)
    sigma = np.zeros((5, 5), np.float32)
    sigma[2, 2] = 0.5
    field = MaskField.of(np.ones((5, 5), bool), sigma)
    w = field.border_weight(np.array([[2.0, 2.0], [3.4, 2.6], [0.0, 0.0]]), 0.2)
    assert np.allclose(w, [0.2 / np.hypot(0.2, 0.5)] * 2 + [1.0])


def test_the_visual_hull_holds_the_object_and_is_watertight(cli, capture: Path, true_mesh,
                                                            tmp_path: Path) -> None:
    """The hull contains >= 99% of the true volume, and its volume IoU with the object is
    >= 0.72 (0.76 measured: six views from 30 deg above leave the grooves between the lobes
    filled and the top a cone; no ring of views at one elevation carves a horizontal
    section below its convex hull). `register` without a scan says what the hull lacks."""
    code, text, _ = cli("register", str(capture), "--out", str(tmp_path / "geometry"))
    assert code == 0 and "no scan" in text and "concavity" in text
    hull = trimesh.load(tmp_path / "geometry" / "hull.ply", process=False)
    assert hull.is_watertight
    assert np.allclose(np.linalg.norm(hull.vertex_normals, axis=1), 1.0, atol=1e-5)
    rng = np.random.default_rng(0)
    lo, hi = true_mesh.bounds[0] - 0.01, true_mesh.bounds[1] + 0.01
    points = rng.uniform(lo, hi, (200_000, 3))
    inside_true = SurfaceDistance(true_mesh, 2e-4)(points) < 0
    inside_hull = SurfaceDistance(hull, 2e-4)(points) < 0
    assert (inside_true & inside_hull).sum() / inside_true.sum() >= 0.99
    iou = (inside_true & inside_hull).sum() / (inside_true | inside_hull).sum()
    assert iou >= 0.72, f"volume IoU {iou:.3f}"
    meta = json.loads((tmp_path / "geometry" / "masks.json").read_text())
    assert len(meta["views"]) == 6 and meta["hull"]["watertight"]


def test_a_simulated_scan_has_its_own_triangles_noise_holes_strays_and_units(true_mesh) -> None:
    settings = ScannerSettings(GRID_MM, noise_mm=0.05, underside_deg=50.0, strays=4)
    scan = scan_object(true_mesh, settings, seed=2)
    back = np.linalg.inv(scan.scanner_from_object)
    v = np.asarray(scan.mesh.vertices) @ back[:3, :3].T + back[:3, 3]
    body, strays = v[:-12], v[-12:]
    d = SurfaceDistance(true_mesh, 1e-4)(body) * 1000.0
    assert 0.04 < np.sqrt(np.mean(d**2)) < 0.07 and abs(d.mean()) < 0.02
    near, _ = cKDTree(true_mesh.vertices).query(body)
    assert np.median(near) > 3e-4  # not the simulator's vertices
    assert np.abs(SurfaceDistance(true_mesh, 1e-4)(strays)).max() > 5e-4
    assert scan.mesh.bounding_box.extents.max() > 50  # millimetres
    bottom = np.asarray(true_mesh.vertices)[np.asarray(true_mesh.vertex_normals)[:, 2] < -0.9]
    gap, _ = cKDTree(body).query(bottom)
    assert len(bottom) > 10 and gap.min() > 1e-3  # the underside is missing


@pytest.mark.parametrize(("seed", "units", "suffix"), [
    (0, "mm", ".stl"), pytest.param(5, "auto", ".ply", marks=pytest.mark.slow)])
def test_a_scan_in_any_pose_is_registered_by_its_silhouettes(capture: Path, true_mesh, surface,
                                                             tmp_path: Path, seed: int,
                                                             units: str, suffix: str) -> None:
    """From a random scanner pose, with no hint: every view's IoU >= 0.98; with the units
    given the registered scan lies within 0.1 mm RMS of the true surface and the pose is within
    0.1 deg and 0.1 mm (at this scene's 0.5 mm per pixel, 0.1 deg moves the top by 0.2 px;
    0.035 deg and 0.085 mm measured with the scanner on the smooth surface, decision 0025;
    0.053 deg and 0.096 mm on the rendered mesh's facets); each rotation
    component and the translation within 3 of their reported standard deviations, which stay
    below 0.1 deg (0.03-0.04 deg, the scan's 0.05 mm accuracy included); with the units
    estimated within 0.15 mm and the scale within 0.3% and 3 sigma (+0.14% through the blur).
    The registered scan's jets put it within 0.05 mm of the true surface (0.040 mm measured;
    0.061 mm as scanned) and its normals within 0.5 deg at the median (0.27 deg; the scanned
    facets' 1.8 deg, 26 deg at the 99th percentile). An STL scan (every triangle with
    vertices of its own) registers as a PLY does."""
    scan = scan_object(surface, ScannerSettings(GRID_MM), seed)
    path = tmp_path / f"scan{suffix}"
    scan.mesh.export(path)
    outputs = run(capture, path, units, tmp_path / "geometry")
    registered = outputs.registration
    doc = json.loads((tmp_path / "geometry" / "registration.json").read_text())
    assert 0 < doc["stray_faces_removed"] < 0.01 * doc["scan_faces"]
    cleaned = trimesh.load(tmp_path / "geometry" / "registered.ply", process=False)
    raw = clean_scan(scan.mesh)[0]
    as_scanned = registered.pose.apply(np.asarray(raw.vertices))
    # Distances to the smooth surface the scanner measured: the rendered mesh's 3 mm facets
    # lie up to 0.06 mm inside it.
    err = registration_errors(registered.pose.matrix(), scan.truth(), as_scanned, surface)
    assert err["surface_rms_mm"] < (0.1 if units == "mm" else 0.15), err
    smooth = registration_errors(registered.pose.matrix(), scan.truth(),
                                 np.asarray(cleaned.vertices), surface)
    assert smooth["surface_rms_mm"] < (0.05 if units == "mm" else 0.15), smooth
    facets = _normal_error_deg(trimesh.Trimesh(as_scanned, raw.faces, process=False),
                               true_mesh)
    jets = _normal_error_deg(cleaned, true_mesh)
    assert np.median(jets) < min(0.5, 0.25 * np.median(facets)), (facets, jets)
    assert np.percentile(jets, 99) < 4.0
    assert min(a.iou for a in registered.views) >= 0.98
    assert max(a.inside_share for a in registered.views) <= 0.002  # no hole faces a camera
    rim = cleaned.vertices[np.unique(cleaned.edges[trimesh.grouping.group_rows(
        cleaned.edges_sorted, require_count=1)])]
    assert np.percentile(rim[:, 2], 99) < 0.1 * np.ptp(cleaned.vertices[:, 2])  # on the plate
    z = np.abs(err["rotation_err_vec_deg"]) / registered.rotation_std_deg
    assert z.max() < 3.0 and registered.rotation_std_deg.max() < 0.1, (z, err)
    assert err["translation_err_mm"] < 3 * np.linalg.norm(registered.translation_std_mm)
    if units == "mm":
        assert err["rotation_err_deg"] < 0.1 and err["translation_err_mm"] < 0.1, err
        assert registered.scale_std_rel is None
    else:
        assert abs(err["scale_err_rel"]) < min(0.003, 3 * registered.scale_std_rel), err
        assert doc["units_nearest"] == "mm"


@pytest.mark.slow
def test_registration_sigmas_cover_the_errors_of_repeated_scans(capture: Path, true_mesh,
                                                                surface) -> None:
    """Over five scans (noise, grid and pose drawn anew; units given) and two with the units
    estimated, every rotation component, the translation and the scale lie within 3 of their
    reported standard deviations, and the sigmas are not inflated beyond use: the RMS of the
    rotation components' z-scores is at least 0.2 (0.45 measured; the scan's shape error,
    mostly the same in every draw since it comes from the object's facets, is most of the
    sigma). The scale with units estimated: +0.11% at sigma 0.12%."""
    from calibration import result
    from reconstruct.geometry import _camera, object_views
    from reconstruct.jet_fit import jet_smoothed
    from reconstruct.registration import register
    from reconstruct.visual_hull import carve

    cal = result.load(capture / "calibration" / "calibration.json")
    camera = _camera(cal)
    views, masks = object_views(capture, cal)
    hull = carve(views, camera, 0.001)
    z_rot, z_other = [], []
    for seed, units in ((1, "mm"), (2, "mm"), (3, "mm"), (4, "mm"), (6, "mm"), (7, None),
                        (8, None)):
        scan = scan_object(surface, ScannerSettings(GRID_MM), seed)
        smoothed = jet_smoothed(clean_scan(scan.mesh)[0], 3)
        reg = register(smoothed, hull, views, [m.mask for m in masks], camera,
                       0.001 if units else None)
        err = registration_errors(reg.pose.matrix(), scan.truth(),
                                  reg.pose.apply(np.asarray(smoothed.vertices)), true_mesh)
        z_rot.extend(np.abs(err["rotation_err_vec_deg"]) / reg.rotation_std_deg)
        z_other.append(err["translation_err_mm"] / np.linalg.norm(reg.translation_std_mm))
        if units is None:
            z_other.append(abs(err["scale_err_rel"]) / reg.scale_std_rel)
    assert max(z_rot) < 3.0 and max(z_other) < 3.0, (z_rot, z_other)
    assert np.sqrt(np.mean(np.square(z_rot))) > 0.2, z_rot


def test_a_scan_of_another_object_is_refused(cli, capture: Path, tmp_path: Path) -> None:
    box = trimesh.creation.box([80.0, 20.0, 20.0])
    box.export(tmp_path / "box.ply")
    code, _, err = cli("register", str(capture), "--scan", str(tmp_path / "box.ply"),
                       "--out", str(tmp_path / "geometry"))
    assert code == 2
    assert "does not match the images" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("content", [b"", b"ply\nformat ascii 1.0\nend_header\n", b"\x00" * 64])
def test_a_scan_that_is_no_mesh_is_one_line_and_exit_2(cli, capture: Path, tmp_path: Path,
                                                      content: bytes) -> None:
    bad = tmp_path / "scan.ply"
    bad.write_bytes(content)
    code, _, err = cli("register", str(capture), "--scan", str(bad), "--out",
                       str(tmp_path / "g"))
    assert code == 2 and str(bad) in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "g").exists()


def test_a_capture_without_an_empty_part_says_what_to_capture(cli, capture: Path,
                                                              tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "capture"
    shutil.copytree(capture / "hdr" / "object", copy / "hdr" / "object")
    shutil.copytree(capture / "calibration", copy / "calibration")
    code, _, err = cli("register", str(copy))
    assert code == 2 and "'empty' part" in err


def test_register_never_replaces_a_file_it_did_not_write(cli, capture: Path,
                                                         tmp_path: Path) -> None:
    out = tmp_path / "geometry"
    out.mkdir()
    (out / "hull.ply").write_text("mine")
    code, _, err = cli("register", str(capture), "--out", str(out))
    assert code == 2 and "not written by lumirig register" in err
    assert (out / "hull.ply").read_text() == "mine"


def test_a_rerun_is_up_to_date_until_an_input_changes_and_one_run_holds_out(
        cli, capture: Path, surface, tmp_path: Path) -> None:
    """The same images, calibration, scan and settings: nothing redone, the same
    registration read back; another smoothing or a re-merged view redoes the stage; a second
    register while one holds OUT is refused naming it."""
    import os

    from rig.lock_file import directory_lock

    scan = tmp_path / "scan.ply"
    scan_object(surface, ScannerSettings(GRID_MM), 0).mesh.export(scan)
    out = tmp_path / "geometry"
    first = run(capture, scan, "mm", out)
    assert not first.up_to_date
    # What registration.json records for its mesh is what the mesh check would measure.
    from reconstruct.inputs import load_inputs
    from reconstruct.mesh_check import check_mesh

    inputs = load_inputs(capture)
    measured = check_mesh(trimesh.load(first.mesh, process=False), first.mesh, capture,
                          inputs.camera, inputs.views, capture / "calibration" / "calibration.json")
    assert measured["source"] == "measured"
    recorded = json.loads((out / "registration.json").read_text())["views"]
    np.testing.assert_allclose([v["iou"] for v in measured["views"]],
                               [v["iou"] for v in recorded], atol=2e-3)
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    again = run(capture, scan, "mm", out)
    assert again.up_to_date and again.mesh == first.mesh
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == written
    np.testing.assert_allclose(again.registration.pose.matrix(),
                               first.registration.pose.matrix(), atol=1e-12)
    assert [a.iou for a in again.registration.views] == [a.iou for a in first.registration.views]
    code, text, _ = cli("register", str(capture), "--scan", str(scan), "--units", "mm",
                        "--out", str(out))
    assert code == 0 and "up to date" in text
    assert not run(capture, scan, "mm", out, smooth_rounds=2).up_to_date
    view = sorted((capture / "hdr" / "empty").glob("*.exr"))[0]
    stat = view.stat()
    os.utime(view, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    try:
        assert not run(capture, scan, "mm", out, smooth_rounds=2).up_to_date
    finally:
        os.utime(view, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    with directory_lock(out, "register"):
        code, _, err = cli("register", str(capture), "--scan", str(scan), "--units", "mm",
                           "--out", str(out), "--force")
    assert code == 2 and f"is in use by pid {os.getpid()} (lumirig register)" in err


def test_reconstruction_accepts_the_true_mesh(capture: Path, true_mesh) -> None:
    from reconstruct.inputs import load_inputs
    from reconstruct.mesh_check import check_mesh

    inputs = load_inputs(capture)
    check = check_mesh(true_mesh, Path("object.ply"), capture, inputs.camera, inputs.views,
                       capture / "calibration" / "calibration.json")
    assert check["checked"] and check["iou_min"] >= 0.98 and len(check["views"]) == 6


def test_a_scan_with_a_hole_facing_the_cameras_shows_its_inside_and_is_warned_of(
        capture: Path, surface, caplog) -> None:
    """A scan placed by the truth has its hole (underneath, where the scanner could not
    look) on the plate and shows no inside; with its top cut open as well its silhouettes
    still match, but every view looks into it: the mesh check warns."""
    from reconstruct.inputs import load_inputs
    from reconstruct.mesh_check import MAX_INSIDE, check_mesh

    scan = scan_object(surface, ScannerSettings(GRID_MM, strays=0), 0)
    placed = scan.mesh.copy()
    placed.apply_transform(np.linalg.inv(scan.scanner_from_object))
    inputs = load_inputs(capture)
    cal = capture / "calibration" / "calibration.json"
    upright = check_mesh(placed, Path("upright.ply"), capture, inputs.camera, inputs.views, cal)
    assert upright["inside_share_max"] <= MAX_INSIDE
    top = (placed.face_normals[:, 2] > np.cos(np.radians(30))) & (
        placed.triangles_center[:, 2] > placed.bounds[:, 2].mean())
    assert top.sum() > 50
    placed.update_faces(~top)
    with caplog.at_level("WARNING", logger="lumirig.reconstruct"):
        opened = check_mesh(placed, Path("opened.ply"), capture, inputs.camera, inputs.views,
                            cal)
    assert opened["iou_min"] >= 0.95  # the silhouettes cannot tell
    assert opened["inside_share_max"] > 10 * MAX_INSIDE
    assert "opened.ply shows its inside through a hole" in caplog.text


@pytest.mark.parametrize("move", ["shift 5 cm", "scale 2x", "turn 30 deg"])
def test_reconstruction_refuses_a_mesh_that_does_not_match_the_images(
        cli, capture: Path, true_mesh, tmp_path: Path, move: str) -> None:
    mesh = true_mesh.copy()
    if move == "shift 5 cm":
        mesh.apply_translation([0.05, 0.0, 0.0])
    elif move == "scale 2x":
        mesh.apply_scale(2.0)
    else:
        axis = trimesh.transformations.rotation_matrix(np.radians(30), [1, 0, 0],
                                                       mesh.center_mass)
        mesh.apply_transform(axis)
    path = tmp_path / "moved.ply"
    mesh.export(path)
    code, _, err = cli("reconstruct", str(capture), "--mesh", str(path), "--out",
                       str(tmp_path / "rec"))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "does not match the images: in object/a" in err and "IoU" in err
    assert not (tmp_path / "rec" / "lumitexels.npz").exists()


def test_the_mesh_register_wrote_is_checked_by_its_record_and_any_other_measured(
        tmp_path: Path) -> None:
    """``registration.json``'s figures stand for the mesh check when the mesh is the one it
    wrote and the calibration the one its masks were stamped with; a changed mesh or
    calibration is measured again (here: nothing to measure against), and a record below the
    bar is refused as a measurement would be."""
    from reconstruct.mesh_check import MIN_IOU, check_mesh
    from rig.atomic import sha256_file
    from rig.errors import LumirigError

    mesh, cal = tmp_path / "registered.ply", tmp_path / "calibration.json"
    mesh.write_bytes(b"ply")
    cal.write_text("{}")
    stamp = {"calibration_sha256": sha256_file(cal)}
    view = {"name": "object/a000", "iou": 0.99, "contour_mean_px": 0.3, "contour_max_px": 1.0,
            "inside_share": 0.0}
    geometry = tmp_path / "geometry"
    geometry.mkdir()

    def write(iou: float) -> None:
        (geometry / "registration.json").write_text(json.dumps(
            {"written_by": "lumirig register", "stamp": stamp, "views": [{**view, "iou": iou}],
             "registered_sha256": sha256_file(mesh)}))
        (geometry / "masks.json").write_text(json.dumps({"stamp": stamp}))

    write(0.99)
    check = check_mesh(None, mesh, tmp_path, None, [], cal)
    assert check["source"] == "registration.json" and check["iou_min"] == 0.99
    cal.write_text('{"moved": true}')
    assert not check_mesh(None, mesh, tmp_path, None, [], cal)["checked"]
    cal.write_text("{}")
    mesh.write_bytes(b"ply, edited")
    assert not check_mesh(None, mesh, tmp_path, None, [], cal)["checked"]
    write(MIN_IOU - 0.01)
    with pytest.raises(LumirigError, match="does not match the images: in object/a000"):
        check_mesh(None, mesh, tmp_path, None, [], cal)
