"""The calibration stage: a capture directory in, ``calibration.json`` and plots out.

Intrinsics come from the capture's intrinsics part (the free board in several poses), or from
a stored calibration; the turntable model from the plate in every view of the lights and object
parts. A calibration whose inputs, config and software version are unchanged is not redone.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibration import result
from calibration.capture_views import (
    AngleImage,
    angle_images,
    inputs_digest,
    rig_config,
    targets,
)
from calibration.config import CalibrationConfig
from calibration.detect import detect_board, detect_tags
from calibration.highlights import Highlights, find_highlights
from calibration.intrinsics import ViewPoints, calibrate_intrinsics
from calibration.plots import residual_plot, view_plot, written_by_lumirig
from calibration.targets import Target
from calibration.turntable import PlateView, RigSolution, adjust, camera_of
from rig import __version__
from rig.capture_dir import CaptureDir
from rig.errors import LumirigError

log = logging.getLogger("lumirig.calibration")
TURNTABLE_PARTS = ("lights", "object")
PLOTS = ("turntable_views.png", "intrinsics_residuals.png")  # written beside the calibration
SPARSE_POINTS = "sparse_points.npz"


@dataclass(frozen=True)
class Outputs:
    """What the stage wrote (or found up to date)."""

    calibration: Path
    plots: list[Path]
    skipped_views: list[str]
    up_to_date: bool


def default_output(capture_dir: Path) -> Path:
    """``DIR/calibration/calibration.json``."""
    return Path(capture_dir) / "calibration" / "calibration.json"


def run(config: CalibrationConfig, capture_dir: Path, out: Path | None = None,
        intrinsics_from: Path | None = None, progress=None, force: bool = False) -> Outputs:
    """Calibrate the capture in ``capture_dir``; ``intrinsics_from`` reuses a stored
    calibration's camera instead of the capture's intrinsics part. ``progress`` (optional) is
    called with (stage, done, total); ``force`` recalibrates an up-to-date capture."""
    capture = CaptureDir.open(capture_dir)
    out = Path(out) if out is not None else default_output(capture_dir)
    _guard(out)
    tg = targets(capture)
    parts = TURNTABLE_PARTS if intrinsics_from is not None else ("intrinsics", *TURNTABLE_PARTS)
    digest = inputs_digest(capture, parts)
    stamp = {"inputs": digest, "config": config.model_dump(mode="json"),
             "software": {"lumirig": __version__},
             "intrinsics_from": None if intrinsics_from is None else str(intrinsics_from)}
    if out.is_file() and not force:
        try:
            old = result.load(out)
        except LumirigError:
            old = {}
        if all(old.get(k) == v for k, v in stamp.items()):
            return Outputs(out, [out.parent / p for p in old.get("plots", [])],
                           old.get("skipped_views", []), True)
    tick = progress or (lambda *a: None)
    skipped: list[str] = []
    if intrinsics_from is not None:
        stored = result.load(intrinsics_from)
        camera = _stored_camera(stored)
    else:
        camera = _intrinsics(capture, tg, config, skipped, tick)
    plate = Target.of("plate", tg.plate)
    spots: dict[Path, tuple[Highlights, dict[str, Any]]] = {}

    def find_spots(path: Path, channels: dict[str, Any], meta: dict[str, Any]) -> None:
        spots[path] = (find_highlights(channels["RGB"], channels["saturated"],
                                       config.lights.highlight_contrast, meta.get("cfa_2x2"),
                                       sigma=channels.get("sigma")), meta)

    images = [img for part in TURNTABLE_PARTS for img in angle_images(
        capture, part, find_spots if part == "lights" and tg.spheres is not None else None)]
    if not images:
        raise LumirigError(f"{capture.root}: no HDR views of the lights or object parts under "
                           "hdr/ (run `lumirig hdr` first)")
    views = [PlateView(image.name, image.angle_deg, plate.corners[found.ids], found.uv)
             for image, found in _detect(images, plate, config, skipped, tick)]
    if len(views) < 2:
        raise LumirigError(f"{capture.root}: {len(views)} of {len(images)} turntable views show "
                           f"at least {config.detection.min_board_corners} plate corners; at "
                           f"least 2 needed (skipped: {', '.join(skipped)})")
    intr = camera.get("intrinsics")
    boards = [] if intr is None else intr.board_views
    rig = adjust(views, camera["K"], camera["dist"], config.solver.angle_prior_deg, boards,
                 refine_intrinsics=intr is not None and config.solver.refine_intrinsics,
                 max_iterations=config.solver.max_iterations,
                 outlier_sigma=config.solver.outlier_sigma)
    if rig.intrinsics_std.any():
        camera["json"] = _camera_json(camera["json"], rig)
    lights = _lights(capture, tg, rig, config, spots) if tg.spheres is not None else None
    radiometry = None
    if lights is not None and tg.plate.paper_albedo is not None:
        radiometry = _radiometry(capture, tg, rig, lights["lights"], camera["json"])
    colmap = _colmap(capture, config, images, rig, out.parent) if config.colmap.enabled else None
    plots = [view_plot(out.parent / PLOTS[0], rig.views, rig.view_rms_px,
                       "turntable bundle adjustment: RMS per view")]
    if intr is not None:
        plots.append(residual_plot(out.parent / PLOTS[1], intr.residual_uv,
                                   intr.residuals, intr.width, intr.height, "intrinsics"))
    data = {
        "format_version": result.FORMAT_VERSION,
        **stamp,
        "capture": str(capture.root),
        "camera": camera["json"],
        "turntable": _turntable_json(rig),
        "views": _views_json(rig, images),
        "lights": [] if lights is None else lights["lights"],
        "spheres": None if lights is None else lights["spheres"],
        "radiometry": radiometry,
        "colmap_check": colmap,
        "skipped_views": skipped,
        "plots": [p.name for p in plots],
    }
    result.write(out, data)
    return Outputs(out, plots, skipped, False)


def _detect(images: list[AngleImage], target: Target, config: CalibrationConfig,
            skipped: list[str], tick):
    """(image, corners) of the images that show at least ``min_board_corners`` corners of
    ``target``; the others are named in ``skipped`` and the log."""
    out = []
    for k, image in enumerate(images):
        found = detect_board(image.image, detect_tags(image.image, config.detection), target,
                             config.detection)
        tick(target.name, k + 1, len(images))
        if len(found.ids) < config.detection.min_board_corners:
            skipped.append(image.name)
            log.warning("%s: %d %s corners, skipped", image.name, len(found.ids), target.name)
            continue
        out.append((image, found))
    return out


def _intrinsics(capture: CaptureDir, tg, config: CalibrationConfig, skipped: list[str],
                tick) -> dict[str, Any]:
    if tg.board is None:
        raise LumirigError(f"{capture.root / 'capture.json'}: configs.rig.targets.board: "
                           "missing; the intrinsics part needs the board's description")
    board = Target.of("board", tg.board)
    images: list[AngleImage] = angle_images(capture, "intrinsics")
    if not images:
        raise LumirigError(f"{capture.root}: no HDR views of the intrinsics part under "
                           "hdr/intrinsics (capture one, run `lumirig hdr`, or pass "
                           "--intrinsics CALIBRATION.json)")
    views = [ViewPoints(image.name, board.corners[found.ids], found.uv)
             for image, found in _detect(images, board, config, skipped, tick)]
    first = images[0].image
    intr = calibrate_intrinsics(views, first.width, first.height,
                                config.solver.view_outlier_factor)
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"]
    return {
        "K": intr.K, "dist": intr.dist, "intrinsics": intr,
        "json": {
            "width": intr.width, "height": intr.height, "K": intr.K.tolist(),
            "distortion": {"model": intr.model, "coefficients": intr.dist.tolist()},
            "std": dict(zip(names, intr.std.tolist(), strict=False)),
            "reprojection_rms_px": intr.rms_px, "view_rms_px": intr.view_rms_px,
            "views_rejected": intr.rejected, "source": "intrinsics part",
        },
    }


def _lights(capture: CaptureDir, tg, rig: RigSolution, config: CalibrationConfig,
            spots_of: dict[Path, tuple[Highlights, dict[str, Any]]]) -> dict[str, Any]:
    """LED positions from the lights part's highlights (``spots_of``: each view's, found as
    it was read, with its metadata); its last angle is held out."""
    from calibration.capture_views import exr_files
    from calibration.lights import HighlightObservation, calibrate_lights

    files = exr_files(capture, "lights")
    if not files:
        raise LumirigError(f"{capture.root}: no HDR views of the lights part under hdr/lights "
                           "(the rig has [targets.spheres]: capture the lights part)")
    obs, channels = [], {}
    spots = {"found": 0, "clipped": 0, "unresolved": 0}
    sigmas = []
    for index, paths in files.items():
        for path in paths:
            found, meta = spots_of[path]
            light = int(path.stem.split("_l")[1])
            channels[light] = sorted(meta.get("led_current_a", {}))
            spots["found"] += len(found.uv)
            spots["clipped"] += int(found.clipped.sum())
            spots["unresolved"] += int(found.unresolved.sum())
            sigmas.append(np.sqrt(np.diagonal(found.cov, axis1=1, axis2=2)))
            obs += [HighlightObservation(f"lights/a{index:03d}", light, uv,
                                         np.diagonal(cov).copy())
                    for uv, cov in zip(found.uv, found.cov, strict=True)]
    poses = dict(zip(rig.views, rig.cam_from_object, strict=True))
    held = {f"lights/a{max(files):03d}"} if len(files) >= 3 else set()
    pose_std, world_std = pose_priors(rig)
    sol = calibrate_lights(obs, poses, rig.cam_from_axis, *camera_of(rig.intrinsics),
                           tg.spheres.radius_m, tg.spheres.count, held,
                           config.solver.outlier_sigma, pose_std, world_std)
    return {
        "lights": [{"index": light, "scpi_channels": channels.get(light, []),
                    "position_world_m": p.tolist(), "std_m": sol.std_m[light].tolist(),
                    "cov_m2": sol.cov_m2[light].tolist(),
                    "observations": sol.observations[light]}
                   for light, p in sorted(sol.positions_world.items())],
        "spheres": {"centres_object_m": sol.sphere_centres.tolist(),
                    "radius_m": tg.spheres.radius_m, "rms_px": sol.rms_px,
                    "pixel_sigma_px": sol.sigma_px, "outliers": sol.outliers,
                    "heldout_views": sorted(held),
                    "heldout_err_px": sol.heldout_err_px,
                    "highlights": {**spots, "median_sigma_px": float(
                        np.median(np.concatenate(sigmas))) if spots["found"] else None}},
    }


def _guard(out: Path) -> None:
    """Refuse to replace a file lumirig calibrate did not write: OUT itself (a calibration is
    a JSON document whose ``software`` names lumirig), or beside it a plot or the sparse
    points of those names that are neither listed by OUT nor marked as lumirig's (a plot's
    PNG Software text, the sparse points' arrays: a run stopped before OUT was written left
    them)."""
    if out.is_dir():
        raise LumirigError(f"{out}: --out is a folder; expected the calibration file's path")
    ours: set[str] = set()
    if out.exists():
        try:
            old = json.loads(out.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            old = None
        if not isinstance(old, dict) or not isinstance(old.get("software"), dict) or \
                "lumirig" not in old["software"]:
            raise LumirigError(f"{out}: exists and was not written by lumirig calibrate (kept); "
                               "give another --out")
        ours = set(old.get("plots") or [])
        colmap = old.get("colmap_check")
        if isinstance(colmap, dict) and "skipped" not in colmap:
            ours.add(SPARSE_POINTS)
    for name in (*PLOTS, SPARSE_POINTS):
        path = out.parent / name
        mine = name in ours or (name in PLOTS and written_by_lumirig(path)) or \
            (name == SPARSE_POINTS and _our_sparse_points(path))
        if path.exists() and not mine:
            raise LumirigError(f"{out.parent / name}: exists and was not written by this "
                               "calibration (kept); give --out a path in another folder")


def _our_sparse_points(path: Path) -> bool:
    """Whether ``path`` is a sparse-points file of the kind :func:`_colmap` writes."""
    try:
        with np.load(path) as data:
            return set(data.files) == {"points_object_m", "track_length"}
    except (OSError, ValueError):
        return False


def _colmap(capture: CaptureDir, config: CalibrationConfig, images: list[AngleImage],
            rig: RigSolution, folder: Path) -> dict[str, Any]:
    """The feature-based cross-check of the object part's poses (calibration.colmap_check);
    its sparse points go to ``sparse_points.npz`` beside the calibration."""
    from calibration.colmap_check import cross_check

    poses = dict(zip(rig.views, rig.cam_from_object, strict=True))
    views = [img for img in images if img.part == "object" and img.name in poses]
    K, dist = camera_of(rig.intrinsics)
    check = cross_check([v.name for v in views], [v.angle_deg for v in views],
                        [v.image for v in views], [poses[v.name] for v in views], K, dist,
                        rig_config(capture).geometry.plate_diameter_m / 2,
                        config.colmap.object_height_m, config.colmap.max_step_deg)
    if check is None:
        return {"skipped": f"no two object views within {config.colmap.max_step_deg} deg of "
                           "each other: features do not match across wider turns"}
    points = folder / SPARSE_POINTS
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / ".tmp-sparse_points.npz"
    np.savez(tmp, points_object_m=check.points_object_m, track_length=check.track_length)
    tmp.replace(points)
    return {
        "views": [{"name": n, "rotation_diff_deg": None if np.isnan(r) else float(r),
                   "centre_diff_m": None if np.isnan(c) else float(c)}
                  for n, r, c in zip(check.views, check.rotation_diff_deg, check.centre_diff_m,
                                     strict=True)],
        "reprojection_rms_px": check.reprojection_rms_px, "matches": check.matches,
        "tracks": check.tracks, "points_file": points.name,
        "poses_downstream": "tag-based (turntable adjustment); see docs/decisions/0009",
    }


def pose_priors(rig: RigSolution) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The light solve's priors from the turntable calibration: per view the standard
    deviations (6,) of its rotation vector (camera frame, rad) and camera centre (object
    frame, m), and those (6,) of the camera's place in the world frame (the views' median
    rotation sigma and the camera centre's on the axis)."""
    pose_std = {name: _significant(np.r_[rot, centre]) for name, rot, centre in
                zip(rig.views, rig.rotation_std_rad, rig.centre_std_m, strict=True)}
    world_std = _significant(np.r_[np.median(np.asarray(rig.rotation_std_rad), axis=0),
                                   rig.camera_centre_axis_std_m])
    return pose_std, world_std


def _significant(values: np.ndarray, digits: int = 6) -> np.ndarray:
    """``values`` rounded to ``digits`` significant digits. The turntable's sigmas differ in
    their last digits with the BLAS's thread count (a Dask worker against a shell), and as the
    light solve's priors they moved its LEDs by its tolerance, 1e-10 m; six digits are more
    than a standard deviation carries."""
    return np.array([float(f"{v:.{digits}g}") for v in np.ravel(values)]).reshape(
        np.shape(values))


def _radiometry(capture: CaptureDir, tg, rig: RigSolution, lights: list[dict[str, Any]],
                camera_json: dict[str, Any]) -> dict[str, Any]:
    """Per LED of the object part, the scale from HDR units to rho/pi cos/d^2 (see
    calibration.radiometry), at the current it was shot with."""
    from calibration.capture_views import exr_files
    from calibration.radiometry import (
        plate_samples,
        position_gradient,
        robust_scale,
        scale_from_view,
    )
    from rig.exr import read_exr

    plate = Target.of("plate", tg.plate)
    K, dist = camera_of(rig.intrinsics)
    radius = rig_config(capture).geometry.plate_diameter_m / 2
    poses = dict(zip(rig.views, rig.cam_from_object, strict=True))
    by_light = {light["index"]: light for light in lights}
    ratios: dict[int, list[np.ndarray]] = {}
    seen: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    meta_of: dict[int, dict[str, Any]] = {}
    for index, paths in exr_files(capture, "object").items():
        pose = poses.get(f"object/a{index:03d}")
        if pose is None:
            continue
        obj_from_world = np.linalg.inv(pose) @ rig.cam_from_axis
        pixels = points = None
        for path in paths:
            light = int(path.stem.split("_l")[1])
            if light not in by_light:
                continue
            channels, meta = read_exr(path)
            if pixels is None:
                h, w = channels["saturated"].shape
                pixels, points = plate_samples(pose, K, dist, w, h, plate, radius)
            position = np.r_[by_light[light]["position_world_m"], 1.0]
            ratios.setdefault(light, []).append(scale_from_view(
                channels["RGB"], channels["saturated"], pixels, points,
                (obj_from_world @ position)[:3], tg.plate.paper_albedo))
            seen.setdefault(light, []).append((points, obj_from_world))
            meta_of[light] = meta
    out = []
    for light, parts in sorted(ratios.items()):
        scale = robust_scale(np.concatenate(parts))
        grad = position_gradient(seen[light], np.array(by_light[light]["position_world_m"]))
        from_position = float(np.sqrt(grad @ np.asarray(by_light[light]["cov_m2"]) @ grad))
        std = np.hypot(scale.std, scale.k * from_position)
        meta = meta_of[light]
        out.append({"index": light, "scpi_channels": sorted(meta.get("led_current_a", {})),
                    "current_a": meta.get("led_current_a", {}),
                    "iso": meta.get("camera", {}).get("iso"),
                    "k_dn_per_s": scale.k.tolist(), "k_std": std.tolist(),
                    "pixels": scale.pixels, "candidates": scale.candidates})
    return {"units": "DN/s at the capture's ISO per unit of (rho/pi) cos(theta_i) / d^2 "
                     "(d in m), camera RGB; divide an HDR value by it and multiply by d^2 for "
                     "f_r cos(theta_i)",
            "reference": f"plate white print, albedo {tg.plate.paper_albedo}",
            "lights": out}


def _camera_json(first: dict[str, Any], rig: RigSolution) -> dict[str, Any]:
    """The camera after the joint adjustment, keeping the board-only figures beside it."""
    n = len(rig.intrinsics) - 4
    names = ["fx", "fy", "cx", "cy", *["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"][:n]]
    fx, fy, cx, cy = rig.intrinsics[:4]
    return {**first, "K": [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]],
            "distortion": {"model": first["distortion"]["model"],
                           "coefficients": rig.intrinsics[4:].tolist()},
            "std": dict(zip(names, rig.intrinsics_std.tolist(), strict=True)),
            "board_only": {"K": first["K"], "distortion": first["distortion"],
                           "std": first["std"]},
            "reprojection_rms_px": rig.board_rms_px,
            "source": "intrinsics part, refined jointly with the turntable views"}


def _stored_camera(stored: dict[str, Any]) -> dict[str, Any]:
    K, dist = result.camera_matrices(stored)
    cam = dict(stored["camera"])
    cam["source"] = "stored calibration"
    return {"K": K, "dist": dist, "intrinsics": None, "json": cam}


def _turntable_json(rig: RigSolution) -> dict[str, Any]:
    return {
        "cam_from_axis": rig.cam_from_axis.tolist(),
        "camera_centre_world_m": rig.camera_centre_axis_m.tolist(),
        "camera_centre_std_m": rig.camera_centre_axis_std_m.tolist(),
        "camera_centre_std_fixed_camera_m": rig.camera_centre_axis_std_fixed_camera_m.tolist(),
        "axis_point_cam_m": rig.axis_point_cam.tolist(),
        "axis_direction_cam": rig.axis_direction_cam.tolist(),
        "axis_direction_std_deg": float(np.degrees(rig.axis_direction_std_rad)),
        "plate_tilt_deg": np.degrees(rig.plate_tilt_rad).tolist(),
        "plate_offset_m": rig.plate_offset_m.tolist(),
        "reprojection_rms_px": rig.rms_px,
        "pixel_sigma_px": rig.sigma_px,
        "points_used": rig.points_used,
        "outliers": rig.outliers,
    }


def _views_json(rig: RigSolution, images: list[AngleImage]) -> list[dict[str, Any]]:
    by_name = {img.name: img for img in images}
    out = []
    for k, name in enumerate(rig.views):
        img = by_name[name]
        out.append({
            "name": name, "part": img.part, "angle_index": img.angle_index,
            "angle_deg_journal": img.angle_deg, "angle_deg": float(rig.angles_deg[k]),
            "angle_std_deg": float(rig.angles_std_deg[k]),
            "cam_from_object": rig.cam_from_object[k].tolist(),
            "rotation_std_deg": np.degrees(rig.rotation_std_rad[k]).tolist(),
            "centre_std_m": rig.centre_std_m[k].tolist(),
            "reprojection_rms_px": rig.view_rms_px[k],
        })
    return out
