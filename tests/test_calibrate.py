"""Calibration of simulated captures against the simulator's truth, and its bad inputs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from calibration.targets import Target
from calibration.turntable import PlateView, ViewCost, adjust, exp_so3
from reconstruct.camera import rot_z, transform
from rig.cli.main import main
from rig.target_config import PlateTarget
from sim.calibration_errors import calibration_errors
from tests.ceres_costs import numeric_jacobian
from tests.rigs import (
    CALIBRATION_SPHERES,
    CALIBRATION_TARGETS,
    calibration_scene_file,
    calibration_session,
    plan_file,
    sim_rig_file,
)
from tests.scenes import scene


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    """A capture of the 640x480 calibration scene: 8 board poses, 4 angles x 3 LEDs x 2
    exposures of the spheres (at a low current) and of the object, merged to HDR."""
    tmp = tmp_path_factory.mktemp("calibration")
    rig, plan = calibration_session(tmp)
    out = tmp / "capture"
    assert main(["capture", str(rig), str(plan), "--out", str(out)]) == 0
    assert main(["hdr", str(out)]) == 0
    return out


def _config(capture: Path) -> str:
    return str(capture.parent / "calibration.toml")


def test_plate_view_jacobian_matches_finite_differences() -> None:
    plate = Target.of("plate", PlateTarget(squares_x=8, squares_y=8, square_m=0.04,
                                           marker_m=0.03))
    sc = scene(camera={"width": 640, "height": 480, "fx": 1000.0, "fy": 1000.0,
                       "distortion": [-0.1, 0.05, 0.001, -0.0005, 0.01]})
    K, dist = sc.camera.K, sc.camera.dist
    view = PlateView("v", 30.0, plate.corners[:20], np.zeros((20, 2)))
    R0 = sc.cam_from_world[:3, :3]
    cost = ViewCost(view, R0, 9, 0.3)
    rng = np.random.default_rng(4)
    params = [np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], dist], rng.normal(0, 0.02, 3),
              sc.cam_from_world[:3, 3] + rng.normal(0, 0.01, 3), rng.normal(0, 0.01, 2),
              rng.normal(0, 0.005, 2), np.array([0.5])]
    _, jac = cost.evaluate(*params)
    for block, J in enumerate(jac):
        numeric = numeric_jacobian(lambda p: cost.evaluate(*p)[0], params, block)
        scale = np.maximum(1.0, np.abs(numeric).max(axis=0))
        assert (np.abs(J - numeric).max(axis=0) < 1e-5 * scale).all(), block


def test_turntable_adjustment_recovers_synthetic_rig_within_its_uncertainty() -> None:
    """Noise of 0.15 px on the plate corners of 36 views; intrinsics known."""
    plate = Target.of("plate", PlateTarget(squares_x=12, squares_y=12, square_m=0.025,
                                           marker_m=0.019))
    sc = scene(camera={"width": 1280, "height": 960, "fx": 2200.0, "fy": 2200.0})
    tilt = exp_so3(np.array([0.002, -0.001, 0.0]))
    offset = np.array([0.0008, -0.0005, 0.0])
    rng = np.random.default_rng(0)
    views, truths = [], []
    for k, angle in enumerate(np.arange(0.0, 360.0, 10.0)):
        T = sc.cam_from_world @ rot_z(np.radians(angle))
        T[:3, :3], T[:3, 3] = T[:3, :3] @ tilt, T[:3, :3] @ offset + T[:3, 3]
        uv = sc.camera.project(transform(T, plate.corners))
        inside = np.nonzero((uv > 5).all(axis=1) & (uv[:, 0] < 1275) & (uv[:, 1] < 955))[0]
        pick = rng.choice(inside, 40, replace=False)
        views.append(PlateView(f"a{k}", angle + rng.normal(0, 0.01), plate.corners[pick],
                               uv[pick] + rng.normal(0, 0.15, (40, 2))))
        truths.append(T)
    sol = adjust(views, sc.camera.K, sc.camera.dist, angle_sigma_deg=0.05)
    assert abs(sol.sigma_px / 0.15 - 1) < 0.1
    assert np.allclose(np.degrees(sol.plate_tilt_rad), np.degrees([0.002, -0.001]), atol=0.01)
    z = []
    for T, est, rot_std, c_std in zip(truths, sol.cam_from_object, sol.rotation_std_rad,
                                      sol.centre_std_m, strict=True):
        A = est[:3, :3] @ T[:3, :3].T
        z.append(np.array([A[2, 1], A[0, 2], A[1, 0]]) / rot_std)
        z.append(((-est[:3, :3].T @ est[:3, 3]) - (-T[:3, :3].T @ T[:3, 3])) / c_std)
    z = np.abs(np.concatenate(z))
    # Two-sided (measured: RMS 1.17, 58% within one sigma): a covariance doubled gives 0.82
    # and 77%, one left unscaled or halved as far off the other way.
    assert (z < 3).mean() >= 0.95 and 0.9 < np.sqrt(np.mean(z**2)) < 1.5
    assert 0.45 < (z < 1).mean() < 0.72, "near 68% within one sigma"


def _plate_views(noise_px: float, astray: dict[tuple[int, int], float] | None = None,
                 journaled_off_deg: dict[int, float] | None = None
                 ) -> tuple[list[PlateView], object]:
    """12 views (every 30 deg) of 40 plate corners each with ``noise_px`` scatter; ``astray``
    moves corner (view, index) that many pixels along u, ``journaled_off_deg`` journals
    view k's angle that far off."""
    plate = Target.of("plate", PlateTarget(squares_x=12, squares_y=12, square_m=0.025,
                                           marker_m=0.019))
    sc = scene(camera={"width": 1280, "height": 960, "fx": 2200.0, "fy": 2200.0})
    rng = np.random.default_rng(0)
    views = []
    for k, angle in enumerate(np.arange(0.0, 360.0, 30.0)):
        T = sc.cam_from_world @ rot_z(np.radians(angle))
        uv = sc.camera.project(transform(T, plate.corners))
        inside = np.nonzero((uv > 5).all(axis=1) & (uv[:, 0] < 1275) & (uv[:, 1] < 955))[0]
        pick = rng.choice(inside, 40, replace=False)
        seen = uv[pick] + rng.normal(0, noise_px, (40, 2))
        for (view, index), shift in (astray or {}).items():
            if view == k:
                seen[index, 0] += shift
        journaled = angle + (journaled_off_deg or {}).get(k, 0.0)
        views.append(PlateView(f"a{k}", journaled, plate.corners[pick], seen))
    return views, sc


def test_the_journaled_angle_weighs_as_much_as_its_configured_sigma() -> None:
    """One view journaled 0.2 deg off its true angle: a turntable trusted to 0.0005 deg holds
    the view there (its angle's sigma no larger than the prior's), one trusted to 0.5 deg
    lets the plate's corners put it where it is."""
    views, sc = _plate_views(0.15, journaled_off_deg={3: 0.2})
    true = (sc.cam_from_world @ rot_z(np.radians(90.0)))[:3, :3]

    def off_deg(angle_sigma_deg: float) -> tuple[float, float]:
        sol = adjust(views, sc.camera.K, sc.camera.dist, angle_sigma_deg=angle_sigma_deg)
        A = sol.cam_from_object[3][:3, :3] @ true.T
        return (float(np.degrees(np.arccos(np.clip((np.trace(A) - 1) / 2, -1, 1)))),
                float(sol.angles_std_deg[3]))

    held, held_std = off_deg(0.0005)
    free, _ = off_deg(0.5)
    assert held > 0.18 and held_std <= 0.0005
    assert free < 0.05


def test_the_outlier_cut_follows_the_noise_it_measures() -> None:
    """Corners scattered 2 px (a blurred or distant plate) with none astray lose none, and the
    2 px are read back; among corners scattered 0.05 px, two that are 1 px off (20 sigma,
    inside any fixed pixel cut) are dropped and only they."""
    views, sc = _plate_views(2.0)
    sol = adjust(views, sc.camera.K, sc.camera.dist, angle_sigma_deg=0.05)
    assert sol.outliers == 0 and abs(sol.sigma_px / 2.0 - 1) < 0.1
    views, sc = _plate_views(0.05, {(2, 5): 1.0, (7, 30): -1.0})
    sol = adjust(views, sc.camera.K, sc.camera.dist, angle_sigma_deg=0.05)
    assert sol.outliers == 2 and abs(sol.sigma_px / 0.05 - 1) < 0.1


def test_calibrating_a_simulated_capture_meets_the_truth(capture: Path) -> None:
    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    path = capture / "calibration" / "calibration.json"
    calib = json.loads(path.read_text())
    truth = json.loads((capture / "truth" / "truth.json").read_text())
    err = calibration_errors(calib, truth)
    assert calib["format_version"] == 1 and err["views"] == 8
    assert err["intrinsics_rms_px"] < 0.25 and err["reprojection_rms_px"] < 0.25
    # Measured: focal 1e-4 relative, principal point 0.95 px, rotations 0.046 deg, centres
    # 0.26 mm, axis 0.044 deg (8 board poses and 4 angles at 640x480); each error must also lie
    # within 3 of the standard deviations the calibration reports.
    K, Kt, std = np.array(calib["camera"]["K"]), np.array(truth["camera"]["K"]), \
        calib["camera"]["std"]
    for name, (i, j) in {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}.items():
        assert abs(K[i, j] - Kt[i, j]) < 3 * std[name], name
    assert err["focal_rel_err"] < 0.004
    assert err["principal_point_err_px"] < 3.0
    assert err["rotation_err_deg_max"] < 0.1 and err["center_err_mm_max"] < 1.0
    assert err["axis_err_deg"] < 0.1
    assert err["within_3_sigma"] >= 0.95, err
    # LEDs from 3 fitted angles of 2 spheres at 640x480: measured 0.32% of their distance at
    # worst (1.2% before the light solve corrected the poses), inside 3 reported standard
    # deviations; held-out highlights 1.09 px off (0.81 on the gourd before decision 0025),
    # the held-out view's own pose error (its pose is the turntable's, uncorrected: its
    # 0.05 deg and 0.58 mm move a sphere's image by about that).
    assert len(calib["lights"]) == 3 and err["light_err_rel_max"] < 0.03
    assert err["lights_within_3_sigma"] >= 0.85
    assert err["highlight_heldout_err_px_max"] < 1.5
    assert calib["spheres"]["heldout_views"] == ["lights/a003"]
    # The scale inherits twice the LED distance error through 1/d^2: measured 0.40%, z 1.0.
    assert err["radiometry_err_rel_max"] < 0.06 and err["radiometry_z_max"] < 3.0
    for plot in calib["plots"]:
        assert (path.parent / plot).stat().st_size > 10_000


def test_a_second_calibration_of_an_unchanged_capture_is_not_redone(capture: Path,
                                                                     capsys) -> None:
    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    path = capture / "calibration" / "calibration.json"
    before = path.stat().st_mtime_ns
    capsys.readouterr()
    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    assert "up to date" in capsys.readouterr().out
    assert path.stat().st_mtime_ns == before


def test_a_changed_setting_or_input_view_recalibrates(capture: Path, tmp_path: Path) -> None:
    """The up-to-date test covers the whole config and every input view: a changed solver
    setting, or an HDR view merged again (its modification time), starts the work again
    (seen at its first progress report, where the test stops it); nothing changed starts
    nothing."""
    import os

    from calibration.calibrate import run
    from calibration.config import CalibrationConfig
    from rig.configfile import load_config

    class Started(Exception):
        pass

    def started(*args) -> None:
        raise Started

    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    config = load_config(Path(_config(capture)), CalibrationConfig)
    assert run(config, capture, progress=started).up_to_date
    changed = config.model_copy(update={"solver": config.solver.model_copy(
        update={"outlier_sigma": config.solver.outlier_sigma + 1})})
    with pytest.raises(Started):
        run(changed, capture, progress=started)
    view = sorted((capture / "hdr" / "object").glob("*.exr"))[0]
    stat = view.stat()
    os.utime(view, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    try:
        with pytest.raises(Started):
            run(config, capture, progress=started)
    finally:
        os.utime(view, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert run(config, capture, progress=started).up_to_date


def test_stored_intrinsics_are_reused(capture: Path, tmp_path: Path) -> None:
    stored = capture / "calibration" / "calibration.json"
    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    out = tmp_path / "again.json"
    assert main(["calibrate", str(capture), "--config", _config(capture), "--out", str(out),
                 "--intrinsics", str(stored)]) == 0
    again = json.loads(out.read_text())
    assert again["camera"]["K"] == json.loads(stored.read_text())["camera"]["K"]
    assert again["camera"]["source"] == "stored calibration"


def test_bad_inputs_are_one_line_and_exit_2(cli, capture: Path, tmp_path: Path) -> None:
    code, _, err = cli("calibrate", str(tmp_path))
    assert code == 2 and "not a capture directory" in err
    wrong = tmp_path / "old.json"
    wrong.write_text(json.dumps({"format_version": 99}))
    code, _, err = cli("calibrate", str(capture), "--intrinsics", str(wrong),
                       "--out", str(tmp_path / "x.json"))
    assert code == 2 and "format_version" in err and str(wrong) in err
    assert "Traceback" not in err
    unmerged = tmp_path / "unmerged"
    shutil.copytree(capture, unmerged, ignore=shutil.ignore_patterns("hdr", "calibration"))
    code, _, err = cli("calibrate", str(unmerged), "--config", _config(capture))
    assert code == 2 and "lumirig hdr" in err and "Traceback" not in err


def test_calibrate_never_replaces_a_file_it_did_not_write(cli, capture: Path,
                                                          tmp_path: Path) -> None:
    """Not OUT, not a picture beside it of a plot's name; lumirig's own plots, left by a run
    stopped before OUT was written, are its to replace."""
    from calibration.calibrate import _guard
    from rig.errors import LumirigError

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.json").write_text('{"mine": true}\n')
    code, _, err = cli("calibrate", str(capture), "--config", _config(capture), "--out",
                       str(mine / "notes.json"))
    assert code == 2 and "was not written by lumirig calibrate" in err
    assert len(err.strip().splitlines()) == 1
    assert (mine / "notes.json").read_text() == '{"mine": true}\n'
    (mine / "turntable_views.png").write_bytes(b"my picture")
    code, _, err = cli("calibrate", str(capture), "--config", _config(capture), "--out",
                       str(mine / "cal.json"))
    assert code == 2 and "turntable_views.png: exists and was not written" in err
    assert (mine / "turntable_views.png").read_bytes() == b"my picture"
    assert not (mine / "cal.json").exists()
    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    left = tmp_path / "left"
    left.mkdir()
    shutil.copy2(capture / "calibration" / "turntable_views.png", left)
    np.savez(left / "sparse_points.npz", points_object_m=np.zeros((2, 3)),
             track_length=np.array([2, 3]))
    _guard(left / "calibration.json")
    np.savez(left / "sparse_points.npz", mine=np.zeros(3))
    with pytest.raises(LumirigError, match=r"sparse_points\.npz: exists and was not written"):
        _guard(left / "calibration.json")


def _check_capture(tmp: Path, scene_text: str, seed: int) -> Path:
    """A lights-part capture (the plate and spheres at 4 angles) of a variant of the
    calibration scene, merged."""
    tmp.mkdir()
    scene_file = tmp / "scene.toml"
    scene_file.write_text(scene_text)
    rig = sim_rig_file(tmp, time_scale=100.0, scene=scene_file, targets=CALIBRATION_TARGETS,
                       seed=seed)
    plan = plan_file(tmp, angles=4, channels=(1, 5, 7), exposures=(0.016,), parts=("lights",),
                     extra=CALIBRATION_SPHERES)
    out = tmp / "check"
    assert main(["capture", str(rig), str(plan), "--out", str(out)]) == 0
    assert main(["hdr", str(out)]) == 0
    return out


def test_check_passes_a_second_capture_and_flags_a_camera_moved_by_1_mm(
        capture: Path, tmp_path: Path, capsys) -> None:
    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    stored = capture / "calibration" / "calibration.json"
    base = calibration_scene_file(tmp_path).read_text()
    same = _check_capture(tmp_path / "same", base, seed=1)
    capsys.readouterr()
    code = main(["calibrate", "check", str(same), "--against", str(stored),
                 "--config", _config(capture)])
    out = capsys.readouterr().out
    assert code == 3, out
    assert "DRIFT" not in out and "intrinsics: not checked" in out
    assert out.count("PASS") >= 4, "the camera pose and the reprojection RMS"
    # Four angles pin the LEDs down to 3.5-6.4 mm (14-30 mm before the light solve corrected
    # the poses under their priors): those within the 5 mm a useful check needs pass, the
    # others are not measurable with what the capture lacks said; the axis (0.34 deg) too.
    leds = [line for line in out.splitlines() if "│ LED on channel" in line]
    assert len(leds) == 3 and all("PASS" in line or "NOT MEASURABLE" in line for line in leds)
    assert out.count("NOT MEASURABLE: LED on channel") >= 1 and "turntable.count" in out, out
    moved = base.replace("elevation_deg = 45.0\n", "elevation_deg = 45.0\n"
                         "offset_m = [0.0, 0.0, 0.001]\n")
    assert moved != base
    drifted = _check_capture(tmp_path / "moved", moved, seed=1)
    code = main(["calibrate", "check", str(drifted), "--against", str(stored),
                 "--config", _config(capture)])
    out = capsys.readouterr().out
    assert code == 1
    assert "DRIFT: camera height" in out


def test_feature_cross_check_flags_the_one_pose_that_is_off(tmp_path: Path) -> None:
    """Six views 20 deg apart of the calibration scene with the truth poses, one of them
    turned by 0.2 deg: its feature-based pose disagrees most, and the others agree."""
    import cv2

    from calibration.colmap_check import cross_check
    from calibration.images import from_linear
    from rig.configfile import load_config
    from sim.render import SceneRenderer
    from sim.scene import build_scene
    from sim.scene_config import SceneConfig

    sc = build_scene(load_config(calibration_scene_file(tmp_path), SceneConfig))
    angles = [0.0, 20.0, 40.0, 60.0, 80.0, 100.0]
    with SceneRenderer(sc) as renderer:
        images = [from_linear(renderer.unit_image(a, 0) + renderer.unit_image(a, 4))
                  for a in angles]
    poses = [sc.cam_from_world @ rot_z(np.radians(a)) for a in angles]
    poses[2] = poses[2].copy()
    poses[2][:3, :3] = cv2.Rodrigues(np.array([0.0, np.radians(0.2), 0.0]))[0] @ poses[2][:3, :3]
    check = cross_check([f"a{k}" for k in range(6)], angles, images, poses, sc.camera.K,
                        sc.camera.dist, 0.15, 0.2)
    assert check is not None and check.tracks > 200
    assert np.nanargmax(check.rotation_diff_deg) == 2
    assert check.rotation_diff_deg[2] > 0.1
    assert np.nanmin(check.rotation_diff_deg) < 0.05
    # Points lie on the plate (z = 0) or on the object above it, inside the plate's radius.
    p = check.points_object_m
    assert (p[:, 2] > -0.003).mean() > 0.95 and (np.hypot(p[:, 0], p[:, 1]) < 0.155).mean() > 0.95
    wide = cross_check(["a", "b"], [0.0, 90.0], images[:2], poses[:2], sc.camera.K,
                       sc.camera.dist, 0.15, 0.2)
    assert wide is None


def _perturbed(doc: dict, sigmas: dict, rng: np.random.Generator) -> dict:
    """The calibration ``doc`` with every LED position, LED scale and view pose moved by a
    draw of the standard deviations that the calibration ``sigmas`` reports for it."""
    from scipy.spatial.transform import Rotation

    out = json.loads(json.dumps(doc))
    std_light = {e["index"]: np.asarray(e["std_m"]) for e in sigmas["lights"]}
    for e in out["lights"]:
        e["position_world_m"] = (np.asarray(e["position_world_m"])
                                 + rng.normal(0, std_light[e["index"]])).tolist()
    std_k = {e["index"]: np.asarray(e["k_std"]) for e in sigmas["radiometry"]["lights"]}
    for e in out["radiometry"]["lights"]:
        e["k_dn_per_s"] = (np.asarray(e["k_dn_per_s"])
                           + rng.normal(0, std_k[e["index"]])).tolist()
    std_view = {v["name"]: v for v in sigmas["views"]}
    for v in out["views"]:
        s = std_view[v["name"]]
        m = np.asarray(v["cam_from_object"])
        centre = -m[:3, :3].T @ m[:3, 3] + rng.normal(0, s["centre_std_m"])
        turn = Rotation.from_rotvec(np.radians(rng.normal(0, s["rotation_std_deg"])))
        m[:3, :3] = turn.as_matrix() @ m[:3, :3]
        m[:3, 3] = -m[:3, :3] @ centre
        v["cam_from_object"] = m.tolist()
    return out


@pytest.mark.slow
def test_reconstruction_on_the_estimated_calibration_is_as_good_as_its_sigmas_say(
        capture: Path, tmp_path: Path) -> None:
    """Reconstruction (on the true mesh) with the calibration lumirig estimated from this
    capture, against the same reconstruction with the truth's calibration moved by draws of
    the standard deviations the estimated one reports (LED positions and scales, view poses,
    each drawn alone: the file keeps no correlations): the material's BRDF error and the
    C-RMS are no worse than the draws' mean (what the reported sigmas say the calibration's
    errors may do), and the draws do worse than the truth's calibration. Measured: BRDF
    error truth 1.6%, draws 4.6-11%, estimated 1.6%; C-RMS 0.0027, 0.0071-0.0107, 0.0027
    (the estimated errors are correlated, an LED's scale with its distance, and cancel)."""
    from calibration.result import write
    from reconstruct.config import ReconstructConfig
    from reconstruct.reconstruction import run
    from sim.reconstruction_errors import cluster_errors
    from sim.truth import material_field
    from sim.truth_calibration import truth_calibration

    assert main(["calibrate", str(capture), "--config", _config(capture)]) == 0
    estimated = json.loads((capture / "calibration" / "calibration.json").read_text())
    truth = json.loads((capture / "truth" / "truth.json").read_text())
    exact = truth_calibration(truth, capture)
    config = ReconstructConfig(name="test", clustering={"materials": 1},
                               projection={"basis_size": 2})
    field = material_field(truth)

    def figures(name: str, doc: dict) -> tuple[float, float]:
        path = tmp_path / f"{name}.json"
        write(path, doc)
        rec = run(config, capture, capture / "truth" / "object.ply", out=tmp_path / name,
                  calibration_path=path)
        params = np.array([c["params"] for c in
                           json.loads(rec.clusters.read_text())["clusters"]])
        positions = np.load(rec.lumitexels)["position"]
        labels = np.load(rec.assignment)["labels"]
        err = cluster_errors(params, labels, positions, field)["brdf_err_rel"][0]
        return err, rec.summary["c_rms"]

    rng = np.random.default_rng(7)
    draws = [figures(f"draw{k}", _perturbed(exact, estimated, rng)) for k in range(3)]
    own = figures("estimated", estimated)
    best = figures("exact", exact)
    for k in range(2):
        spread = [d[k] for d in draws]
        assert own[k] <= np.mean(spread), (k, own, draws)
        assert best[k] < min(spread), (k, best, draws)
