"""Detection: the plate is found in every object view, tags in hard photographs, every format."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from calibration.config import Detection
from calibration.detect import detect, detect_tags
from calibration.images import from_display, from_linear
from calibration.targets import Target
from reconstruct.camera import rot_z, transform
from rig.configfile import load_config
from rig.plan_config import PlanConfig
from rig.rig_config import RigConfig
from sim.render import SceneRenderer
from sim.scene import build_scene
from sim.scene_config import SceneConfig
from tests.conftest import CONFIGS
from tests.hard_tags import hard_image
from tests.reference_tags import reference_detect

MIN_PLATE_CORNERS = 24


def _default_scene():
    return build_scene(load_config(CONFIGS / "scene" / "default.toml", SceneConfig))


def _plate() -> Target:
    rig = load_config(CONFIGS / "rig" / "sim.toml", RigConfig)
    return Target.of("plate", rig.targets.plate)


def test_plate_target_geometry_matches_the_simulated_print() -> None:
    scene = _default_scene()
    plate = _plate()
    assert np.abs(plate.corners[:, :2] - scene.pattern.chessboard_corners).max() < 1e-12
    assert np.abs(plate.marker_corners[..., :2] - scene.pattern.marker_corners).max() < 1e-12
    assert plate.marker_ids.tolist() == scene.pattern.marker_ids.tolist()


def _object_views(angles_deg, channels):
    """(angle, channel, detection, truth pixels of the found corners) for single-LED views
    of the default scene, noise-free."""
    scene = _default_scene()
    plate = _plate()
    with SceneRenderer(scene) as renderer:
        for angle in angles_deg:
            pose = scene.cam_from_world @ rot_z(np.radians(angle))
            for ch in channels:
                radiance = renderer.radiance(angle, {ch - 1: 0.5})
                found = detect(from_linear(radiance), [plate], Detection()).boards["plate"]
                truth = scene.camera.project(transform(pose, plate.corners[found.ids]))
                yield angle, ch, found, truth


def _check_views(angles_deg, channels) -> None:
    errors = []
    for angle, ch, found, truth in _object_views(angles_deg, channels):
        assert len(found.ids) >= MIN_PLATE_CORNERS, (
            f"angle {angle} deg, LED {ch}: {len(found.ids)} plate corners")
        errors.append(np.linalg.norm(found.uv - truth, axis=1))
    e = np.concatenate(errors)
    # Noise-free renders at 2x2 supersampling: edges are resolved to 1/4 px, corners measured
    # at 0.11 px median, 0.38 px worst; no corner may be a false match (> 1 px).
    assert np.median(e) < 0.2
    assert e.max() < 0.6, f"worst plate corner {e.max():.2f} px off"


def test_every_quick_plan_view_shows_24_plate_corners_found_by_the_detector() -> None:
    plan = load_config(CONFIGS / "session" / "quick.toml", PlanConfig)
    _check_views(plan.turntable.resolved_deg(), plan.lights.channels)


@pytest.mark.slow
def test_every_view_of_a_full_turn_with_every_led_shows_24_plate_corners() -> None:
    _check_views(np.arange(0.0, 360.0, 15.0), range(1, 9))


def test_a_tag_decoded_with_its_corners_astray_does_not_lose_the_view() -> None:
    """OpenCV's ChArUco interpolation drops every corner of a view when one marker fails its
    check (a tag the object cuts, decoded with its corners out of order); the detector tries
    again without the tags the board's homography does not place (the view keeps all but the
    corners that tag locates)."""
    from calibration.detect import Tags, detect_board

    scene = _default_scene()
    plate = _plate()
    with SceneRenderer(scene) as renderer:
        image = from_linear(renderer.radiance(0.0, {0: 0.5}))
    tags = detect_tags(image, Detection())
    corners = tags.corners.copy()
    k = int(np.nonzero(tags.ids == 63)[0][0])
    corners[k] = corners[k][[1, 0, 2, 3]]
    every = detect_board(image, tags, plate, Detection())
    found = detect_board(image, Tags(tags.ids, corners), plate, Detection())
    assert len(found.ids) >= len(every.ids) - 4  # but the corners that tag locates
    truth = scene.camera.project(transform(scene.cam_from_world, plate.corners[found.ids]))
    assert np.linalg.norm(found.uv - truth, axis=1).max() < 0.6


def test_tag_corners_come_in_the_apriltag_reference_order(tmp_path: Path) -> None:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    pages = []
    for k, angle in enumerate((0, 37, 90, 161, 250)):
        page = np.full((300, 300), 255, np.uint8)
        page[110:190, 110:190] = cv2.aruco.generateImageMarker(dictionary, 7 + k, 80, 1)
        rot = cv2.getRotationMatrix2D((150, 150), angle, 1.0)
        page = cv2.warpAffine(page, rot, (300, 300), flags=cv2.INTER_LINEAR, borderValue=255)
        pages.append(cv2.GaussianBlur(page, (0, 0), 0.8))
    for k, (page, theirs) in enumerate(zip(pages, reference_detect(pages, tmp_path),
                                           strict=True)):
        ours = detect_tags(from_display(page), Detection())
        assert ours.ids.tolist() == [7 + k] == list(theirs)
        # A wrong order is off by the tag's side (80 px); OpenCV's contour corners sit up to
        # 0.7 px inside the reference's edges.
        diff = ours.apriltag_corners()[0] - theirs[7 + k]
        assert np.abs(diff).max() < 1.0, f"tag {7 + k}: corners differ by {diff}"


@pytest.mark.parametrize(("method", "tolerance_px"), [("apriltag", 0.2), ("subpix", 0.4)])
def test_tag_corners_are_given_in_pixel_centre_coordinates(method: str,
                                                          tolerance_px: float) -> None:
    """A tag turned and shifted by a fraction of a pixel: its outer corners (where the first
    black pixel's outer edge lies, x.5 in the pixel-centre convention before the move) are
    found within 0.2 px by the AprilTag refinement (0.08 measured; it reports pixel-corner
    coordinates, half a pixel off) and 0.4 px by OpenCV's subpixel one (0.26)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    page = np.full((300, 300), 255, np.uint8)
    page[110:190, 110:190] = cv2.aruco.generateImageMarker(dictionary, 7, 80, 1)
    outer = np.array([[109.5, 109.5], [189.5, 109.5], [189.5, 189.5], [109.5, 189.5]])
    for angle in (23, 161):
        move = cv2.getRotationMatrix2D((150, 150), angle, 1.0)
        move[:, 2] += (0.3, -0.4)
        image = cv2.GaussianBlur(cv2.warpAffine(page, move, (300, 300), flags=cv2.INTER_LINEAR,
                                                borderValue=255), (0, 0), 0.8)
        found = detect_tags(from_display(image), Detection(corner_refinement=method))
        assert found.ids.tolist() == [7]
        err = np.abs(found.corners[0] - (outer @ move[:, :2].T + move[:, 2])).max()
        assert err < tolerance_px, f"{angle} deg: corners {err:.3f} px off"


def test_hard_photographs_recall_and_corners_against_the_reference_detector(
        tmp_path: Path) -> None:
    """30 seeded hard images (tags 25-45 px, perspective, a dark corner, blur, noise,
    JPEG quality 40-70). Measured: ours recall 0.86 with no false tag, reference 0.76,
    OpenCV's defaults 0.53; corners 0.77 px RMS from the truth (reference 0.63 px)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    plain = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
    counts = {"ours": 0, "reference": 0, "default": 0, "total": 0, "false": 0}
    errors, agreement = [], []
    hards = [hard_image(seed) for seed in range(30)]
    references = reference_detect([h.image for h in hards], tmp_path)
    for hard, ref in zip(hards, references, strict=True):
        truth = dict(zip(hard.ids.tolist(), hard.corners, strict=True))
        counts["total"] += len(truth)
        ours = detect_tags(from_display(hard.image), Detection())
        _, default_ids, _ = plain.detectMarkers(hard.image)
        counts["default"] += 0 if default_ids is None else len(set(default_ids.ravel()))
        counts["reference"] += len(set(ref) & set(truth))
        for tag, corners in zip(ours.ids.tolist(), ours.apriltag_corners(), strict=True):
            if tag not in truth:
                counts["false"] += 1
                continue
            counts["ours"] += 1
            errors.append(np.linalg.norm(corners - truth[tag][[1, 0, 3, 2]], axis=1))
            if tag in ref:
                agreement.append(np.linalg.norm(corners - ref[tag], axis=1))
    recall = {k: counts[k] / counts["total"] for k in ("ours", "reference", "default")}
    assert counts["false"] == 0
    assert recall["default"] < 0.8  # these images are hard: OpenCV's defaults miss a fifth
    assert recall["ours"] >= 0.8 and recall["ours"] >= recall["reference"], recall
    e, a = np.concatenate(errors), np.concatenate(agreement)
    assert np.sqrt(np.mean(e**2)) < 1.0
    assert np.median(a) < 0.8


def test_detect_cli_reads_every_format_and_prints_the_json_interface(
        cli, tmp_path: Path) -> None:
    hard = hard_image(3)
    png, jpg, tif = tmp_path / "t.png", tmp_path / "t.jpg", tmp_path / "t.tif"
    cv2.imwrite(str(png), hard.image)
    cv2.imwrite(str(jpg), hard.image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    tifffile.imwrite(tif, (hard.image.astype(np.float32) / 255) ** 2.2)
    dng, exr = tmp_path / "s.dng", tmp_path / "s.exr"
    code, _, err = cli("sim", "render", str(CONFIGS / "scene" / "default.toml"), "--out",
                       str(dng), "--angle", "30", "--led", "3", "--exposure", "0.02",
                       "--radiance", str(exr))
    assert code == 0, err
    code, out, err = cli("calibrate", "detect", str(png), str(jpg), str(tif), str(dng), str(exr),
                         "--rig", str(CONFIGS / "rig" / "sim.toml"), "--json")
    assert code == 0, err
    doc = json.loads(out)
    images = doc["images"]
    assert [Path(i["path"]).name for i in images] == ["t.png", "t.jpg", "t.tif", "s.dng", "s.exr"]
    truth = dict(zip(hard.ids.tolist(), hard.corners[:, [1, 0, 3, 2]], strict=True))
    for entry in images[:3]:
        assert (entry["width"], entry["height"]) == (640, 480)
        assert len(entry["tags"]) >= 15
        for tag in entry["tags"]:
            assert tag["family"] == "tag36h11"
            assert np.abs(np.array(tag["corners"]) - truth[tag["id"]]).max() < 3.0
    for entry in images[3:]:
        assert (entry["width"], entry["height"]) == (1280, 960)
        plate = [c for c in entry["board_corners"] if c["target"] == "plate"]
        assert len(plate) >= MIN_PLATE_CORNERS
        assert all(len(c["uv"]) == 2 for c in plate)


@pytest.mark.parametrize("content", [b"not an image", b""])
def test_detect_cli_refuses_a_file_that_is_not_an_image(cli, tmp_path: Path,
                                                         content: bytes) -> None:
    bad = tmp_path / "bad.png"
    bad.write_bytes(content)
    code, _, err = cli("calibrate", "detect", str(bad))
    assert code == 2
    assert str(bad) in err and "Traceback" not in err


def test_every_tag_is_reported_and_repeated_ids_are_flagged(cli, tmp_path: Path) -> None:
    """Public AprilTag test photos show many prints of id 0: detect reported one of each id
    and dropped the rest without a word (3 of 47)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    page = np.full((300, 520), 255, np.uint8)
    for k, (x, tag, side) in enumerate(((20, 0, 80), (130, 0, 100), (260, 0, 70), (380, 5, 90))):
        y = 40 + 30 * k
        page[y:y + side, x:x + side] = cv2.aruco.generateImageMarker(dictionary, tag, side, 1)
    path = tmp_path / "repeats.png"
    cv2.imwrite(str(path), cv2.GaussianBlur(page, (0, 0), 0.8))
    code, out, _ = cli("calibrate", "detect", str(path), "--json")
    assert code == 0
    tags = json.loads(out)["images"][0]["tags"]
    assert sorted(t["id"] for t in tags) == [0, 0, 0, 5]
    zeros = [t for t in tags if t["id"] == 0]
    assert all(t["duplicate_id"] for t in zeros) and sum(t["used"] for t in zeros) == 1
    used = next(t for t in zeros if t["used"])
    assert np.ptp(np.array(used["corners"])[:, 0]) == pytest.approx(100, abs=2), "the largest"
    (five,) = [t for t in tags if t["id"] == 5]
    assert not five["duplicate_id"] and five["used"]
    code, out, _ = cli("calibrate", "detect", str(path))
    assert code == 0 and "4 (3 share 1 ids)" in out and "one per id" in out


@pytest.mark.parametrize("kind, says", [("cut jpeg", "JPEG is cut short"),
                                        ("cut png", "PNG is cut short"),
                                        ("one row", "no photo of a target"),
                                        ("too wide", "exceeds what OpenCV reads")])
def test_detect_cli_refuses_truncated_and_degenerate_images(cli, tmp_path: Path, kind: str,
                                                            says: str) -> None:
    image = np.full((120, 160), 128, np.uint8)
    if kind == "cut jpeg":
        path = tmp_path / "cut.jpg"
        cv2.imwrite(str(path), image)
        path.write_bytes(path.read_bytes()[:-300])
    elif kind == "cut png":
        path = tmp_path / "cut.png"
        cv2.imwrite(str(path), np.random.default_rng(0).integers(0, 255, (120, 160), np.uint8))
        path.write_bytes(path.read_bytes()[:-40])
    elif kind == "one row":
        path = tmp_path / "row.png"
        cv2.imwrite(str(path), np.zeros((1, 500), np.uint8))
    else:
        path = tmp_path / "wide.tif"
        tifffile.imwrite(path, np.zeros((1, 3_000_000), np.uint8))
    code, _, err = cli("calibrate", "detect", str(path))
    assert code == 2 and says in err and str(path) in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_detect_puts_tag_corners_on_the_tags_edges() -> None:
    """OpenCV's contour refinement (calibration's default) leaves the corners 0.6 px inside
    the tag; what detect reports sits on the edges (within 0.2 px, 0.03 inward measured)."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    page = np.full((300, 300), 255, np.uint8)
    page[110:190, 110:190] = cv2.aruco.generateImageMarker(dictionary, 7, 80, 1)
    outer = np.array([[109.5, 109.5], [189.5, 109.5], [189.5, 189.5], [109.5, 189.5]])
    move = cv2.getRotationMatrix2D((150, 150), 23, 1.0)
    move[:, 2] += (0.3, -0.4)
    image = from_display(cv2.GaussianBlur(cv2.warpAffine(
        page, move, (300, 300), flags=cv2.INTER_LINEAR, borderValue=255), (0, 0), 1.5))
    truth = outer @ move[:, :2].T + move[:, 2]
    contour = detect_tags(image, Detection()).corners[0]
    reported = detect(image, [], Detection()).every_tag.corners[0]
    assert np.abs(contour - truth).max() > 0.5
    assert np.abs(reported - truth).max() < 0.2


def test_a_refined_corner_that_runs_off_beyond_its_window_is_dropped() -> None:
    """cornerSubPix started 5 px from a saddle with a 4 px half-window walks onto it: a corner
    predicted that far off is another feature's, and is dropped (NaN); one started 2 px off
    converges and is kept."""
    from types import SimpleNamespace

    from calibration.detect import _refine

    yy, xx = np.mgrid[0:100, 0:100]
    saddle = cv2.GaussianBlur(((xx > 60) ^ (yy > 50)).astype(np.float32), (0, 0), 1.0)
    image = from_linear(np.dstack([saddle] * 3))
    target = SimpleNamespace(corner_margin_m=lambda: 10.0)  # identity homography: 4 px half-window
    start = np.array([[59.0, 49.0], [57.0, 47.0]])
    refined = _refine(image, start, start.copy(), np.eye(3), target)
    np.testing.assert_allclose(refined[0], [60.5, 50.5], atol=0.05)
    assert np.isnan(refined[1]).all()


def test_the_saddle_checks_bilinear_sampling_is_scipys() -> None:
    """The board's saddle check samples the image bilinearly with the border extended, as
    scipy's ``map_coordinates(order=1, mode="nearest")`` does, inside and outside the image."""
    from scipy.ndimage import map_coordinates

    from calibration.detect import bilinear

    rng = np.random.default_rng(0)
    gray = rng.random((37, 53)).astype(np.float32)
    x, y = rng.uniform(-3, 56, 5000), rng.uniform(-3, 40, 5000)
    x[:4], y[:4] = [0.0, 52.0, 52.0, 17.0], [0.0, 36.0, 3.0, 36.0]  # on the last row/column
    expected = map_coordinates(gray, [y, x], order=1, mode="nearest")
    np.testing.assert_allclose(bilinear(gray, x, y), expected, atol=1e-6)
