"""What reconstruction reads: the object part's HDR images and ``calibration.json``.

Everything geometric and radiometric comes from the calibration (camera, per-view poses,
LED positions, the per-LED radiometric scale, the chrome spheres as occluders); the images
from the capture's ``hdr/object/``. Nothing here reads the simulator's truth.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calibration import result
from reconstruct.camera import Camera, rot_z
from rig.errors import LumirigError

log = logging.getLogger("lumirig.reconstruct")
PART = "object"


@dataclass(frozen=True)
class ImageInput:
    """One HDR image: its file, the index of its view in :attr:`Inputs.views`, the plan's
    light index, the light's position (3,) in the object frame of that view (metres) and
    the radiometric scale ``k`` (3,) in HDR units per (1/sr)/m^2."""

    path: Path
    view: int
    light: int
    light_object_m: np.ndarray
    scale: np.ndarray


@dataclass(frozen=True)
class Orbit:
    """The calibrated turntable, for poses and lights at any plate angle: ``cam_from_axis``
    (4, 4: camera from the turntable frame, +z the axis), ``axis_from_object`` (4, 4: the
    plate print on the axis at angle 0), LED positions (3,) in the turntable frame and
    radiometric scales (3,) by the plan's light index."""

    cam_from_axis: np.ndarray
    axis_from_object: np.ndarray
    lights_m: dict[int, np.ndarray]
    scales: dict[int, np.ndarray]

    def pose(self, angle_deg: float) -> np.ndarray:
        """``cam_from_object`` (4, 4) with the plate at ``angle_deg``."""
        return self.cam_from_axis @ rot_z(np.radians(angle_deg)) @ self.axis_from_object

    def light_object_m(self, light: int, angle_deg: float) -> np.ndarray:
        """LED ``light``'s position (3,) in the object frame with the plate at ``angle_deg``."""
        obj_from_axis = np.linalg.inv(rot_z(np.radians(angle_deg)) @ self.axis_from_object)
        return obj_from_axis[:3, :3] @ self.lights_m[light] + obj_from_axis[:3, 3]


@dataclass(frozen=True)
class Inputs:
    """``camera``; ``views`` as (name, cam_from_object (4, 4)); ``images``; ``occluders``
    (centre (3,) object frame, radius) of the chrome spheres; ``skipped`` image names with
    why; ``digest`` what the lumitexels depend on; ``orbit`` the turntable for any angle."""

    camera: Camera
    views: list[tuple[str, np.ndarray]]
    images: list[ImageInput]
    occluders: list[tuple[np.ndarray, float]]
    skipped: dict[str, str] = field(default_factory=dict)
    digest: dict[str, Any] = field(default_factory=dict)
    orbit: Orbit | None = None


def _within(path: Path, root: Path) -> str:
    """``path`` relative to ``root`` when inside it (a capture moved or copied elsewhere, to
    a cluster's shared filesystem say, keeps its stamps), else absolute."""
    try:
        return str(path.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(path.resolve())


def load_inputs(capture_dir: Path, calibration_path: Path | None = None) -> Inputs:
    """The object part's HDR images of ``capture_dir`` with the geometry and radiometry of
    ``calibration_path`` (default ``DIR/calibration/calibration.json``)."""
    capture_dir = Path(capture_dir)
    cal_path = Path(calibration_path or capture_dir / "calibration" / "calibration.json")
    cal = result.load(cal_path)
    K, dist = result.camera_matrices(cal)
    camera = Camera(K, dist, int(cal["camera"]["width"]), int(cal["camera"]["height"]))
    radiometry = cal.get("radiometry")
    if not radiometry:
        raise LumirigError(f"{cal_path}: radiometry: missing; reconstruction needs the "
                           "per-LED scale (calibrate with [targets.plate] paper_albedo set)")
    scale = {e["index"]: np.asarray(e["k_dn_per_s"], dtype=np.float64)
             for e in radiometry["lights"]}
    position = {e["index"]: np.asarray(e["position_world_m"], dtype=np.float64)
                for e in cal.get("lights", [])}
    cam_from_axis = np.asarray(cal["turntable"]["cam_from_axis"], dtype=np.float64)
    poses = result.view_poses(cal)
    files = sorted((capture_dir / "hdr" / PART).glob("a*_l*.exr"))
    if not files:
        raise LumirigError(f"{capture_dir / 'hdr' / PART}: no HDR images of the object part "
                           "(run lumirig hdr first)")
    views: list[tuple[str, np.ndarray]] = []
    index_of: dict[str, int] = {}
    images, skipped = [], {}
    for path in files:
        name = f"{PART}/{path.stem.split('_')[0]}"
        light = int(path.stem.split("_l")[1])
        why = ("its view has no pose in the calibration" if name not in poses else
               "its LED has no calibrated position" if light not in position else
               "its LED has no radiometric scale" if light not in scale else None)
        if why:
            skipped[path.name] = why
            continue
        if name not in index_of:
            index_of[name] = len(views)
            views.append((name, poses[name]))
        obj_from_world = np.linalg.inv(poses[name]) @ cam_from_axis
        light_obj = obj_from_world[:3, :3] @ position[light] + obj_from_world[:3, 3]
        images.append(ImageInput(path, index_of[name], light, light_obj, scale[light]))
    for name, why in skipped.items():
        log.warning("reconstruct: %s left out: %s", name, why)
    if not images:
        raise LumirigError(f"{capture_dir / 'hdr' / PART}: no usable HDR image "
                           f"({len(skipped)} left out: {next(iter(skipped.values()))})")
    spheres = cal.get("spheres") or {}
    occluders = [(np.asarray(c, dtype=np.float64), float(spheres["radius_m"]))
                 for c in spheres.get("centres_object_m", [])]
    stats = sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in files)
    cal_hash = hashlib.sha256(cal_path.read_bytes()).hexdigest()
    digest = hashlib.sha256(json.dumps([stats, cal_hash]).encode()).hexdigest()
    first = next(v for v in cal["views"] if v["name"] in index_of)
    axis_from_object = np.linalg.inv(rot_z(np.radians(first["angle_deg"]))) @ np.linalg.inv(
        cam_from_axis) @ poses[first["name"]]
    orbit = Orbit(cam_from_axis, axis_from_object, position, scale)
    return Inputs(camera, views, images, occluders, skipped,
                  {"sha256": digest, "hdr_images": len(files),
                   "calibration": _within(cal_path, capture_dir)},
                  orbit)
