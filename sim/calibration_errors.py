"""A calibration (``calibration.json``, read as plain JSON) against the simulator's truth.

Used by the evaluation and the tests only. Rotation errors are the angle of ``R_est R_true^T``;
a z-score divides each component of the error (rotation vector in the camera frame, camera
centre in the object frame) by the standard deviation the calibration reported.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim.scene_config import Sensor
from sim.sensor import SensorModel


def _rotvec(R: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(R, dtype=np.float64))[0].ravel()


def _centre(T: np.ndarray) -> np.ndarray:
    return -T[:3, :3].T @ T[:3, 3]


def true_scale(truth: dict[str, Any], channel: int, current_a: float, iso: int) -> np.ndarray:
    """The simulator's k (3,) in DN/s per unit of rho/pi cos/d^2: LED intensity times the
    sensor's response per channel (docs/formats.md, simulated pixel values)."""
    sensor = SensorModel(Sensor.model_validate(truth["scene"]["sensor"]))
    led = truth["leds"][channel - 1]
    return (led["intensity_per_ampere_w_sr"] * current_a
            * np.asarray(sensor.config.quantum_colour) * sensor.config.electrons_per_radiance_s
            * sensor.gain(iso))


def _radiometry_errors(calib: dict[str, Any], truth: dict[str, Any]):
    lights = (calib.get("radiometry") or {}).get("lights", [])
    if not lights:
        return None, None
    errs, zs = [], []
    for r in lights:
        channel = int(r["scpi_channels"][0])
        k_true = true_scale(truth, channel, r["current_a"][str(channel)], r["iso"])
        errs.append(np.abs(np.asarray(r["k_dn_per_s"]) / k_true - 1).max())
        zs.append(np.abs((np.asarray(r["k_dn_per_s"]) - k_true) / r["k_std"]).max())
    return float(max(errs)), float(max(zs))


def calibration_errors(calib: dict[str, Any], truth: dict[str, Any]) -> dict[str, Any]:
    """Errors of intrinsics, per-view poses, axis and LED positions (relative to the LED's
    distance from the plate centre), and how well the reported standard deviations cover
    them."""
    cam, tcam = calib["camera"], truth["camera"]
    K, Kt = np.array(cam["K"]), np.array(tcam["K"])
    truth_by_index = [np.array(v["cam_from_object"]) for v in truth["views"]]
    rot_err, centre_err, z_rot, z_centre = [], [], [], []
    for v in calib["views"]:
        T = np.array(v["cam_from_object"])
        Tt = truth_by_index[v["angle_index"]]
        dr = _rotvec(T[:3, :3] @ Tt[:3, :3].T)
        dc = _centre(T) - _centre(Tt)
        rot_err.append(np.degrees(np.linalg.norm(dr)))
        centre_err.append(1000 * np.linalg.norm(dc))
        z_rot.append(dr / np.radians(np.maximum(v["rotation_std_deg"], 1e-12)))
        z_centre.append(dc / np.maximum(v["centre_std_m"], 1e-15))
    axis_true = np.array(tcam["cam_from_world"])[:3, :3] @ np.array(
        truth["turntable_axis"]["direction_world"])
    axis = np.array(calib["turntable"]["axis_direction_cam"])
    axis_err = np.degrees(np.arccos(np.clip(axis @ axis_true, -1.0, 1.0)))
    z = np.abs(np.concatenate([np.ravel(z_rot), np.ravel(z_centre)]))
    light_rel, light_mm, light_z = [], [], []
    for light in calib.get("lights", []):
        true = np.array(truth["leds"][int(light["scpi_channels"][0]) - 1]["position_world_m"])
        d = np.array(light["position_world_m"]) - true
        light_rel.append(np.linalg.norm(d) / np.linalg.norm(true))
        light_mm.append(1000 * np.linalg.norm(d))
        light_z.append(d / np.maximum(light["std_m"], 1e-15))
    lz = np.abs(np.ravel(light_z)) if light_z else np.zeros(0)
    spheres = calib.get("spheres") or {}
    scale_err, scale_z = _radiometry_errors(calib, truth)
    return {
        "intrinsics_rms_px": cam.get("reprojection_rms_px"),
        "reprojection_rms_px": calib["turntable"]["reprojection_rms_px"],
        "focal_rel_err": float(max(abs(K[0, 0] / Kt[0, 0] - 1), abs(K[1, 1] / Kt[1, 1] - 1))),
        "principal_point_err_px": float(np.linalg.norm(K[:2, 2] - Kt[:2, 2])),
        "rotation_err_deg_max": float(max(rot_err)),
        "center_err_mm_max": float(max(centre_err)),
        "axis_err_deg": float(axis_err),
        "axis_z": float(axis_err / max(calib["turntable"]["axis_direction_std_deg"], 1e-12)),
        "within_3_sigma": float((z < 3).mean()),
        "views": len(calib["views"]),
        "light_err_rel_max": float(max(light_rel)) if light_rel else None,
        "light_err_mm_max": float(max(light_mm)) if light_mm else None,
        "lights_within_3_sigma": float((lz < 3).mean()) if lz.size else None,
        "highlight_heldout_err_px_max": float(max(spheres.get("heldout_err_px") or [np.nan])),
        "radiometry_err_rel_max": scale_err,
        "radiometry_z_max": scale_z,
    }


def calibration_z_scores(calib: dict[str, Any], truth: dict[str, Any]) -> dict[str, np.ndarray]:
    """Each calibrated quantity's error over its reported standard deviation, by kind:
    ``focal`` (2: fx, fy), ``principal_point`` (2), ``rotation`` and ``centre`` (3 per
    view), ``axis`` (1: the angle over its sigma, so never negative), ``lights`` (3 per LED)
    and ``radiometry`` (3 per LED)."""
    cam, tcam = calib["camera"], truth["camera"]
    K, Kt, std = np.array(cam["K"]), np.array(tcam["K"]), cam["std"]
    truth_by_index = [np.array(v["cam_from_object"]) for v in truth["views"]]
    rot, centre = [], []
    for v in calib["views"]:
        T = np.array(v["cam_from_object"])
        Tt = truth_by_index[v["angle_index"]]
        rot.append(_rotvec(T[:3, :3] @ Tt[:3, :3].T)
                   / np.radians(np.maximum(v["rotation_std_deg"], 1e-12)))
        centre.append((_centre(T) - _centre(Tt)) / np.maximum(v["centre_std_m"], 1e-15))
    lights, radiometry = [], []
    for light in calib.get("lights", []):
        true = np.array(truth["leds"][int(light["scpi_channels"][0]) - 1]["position_world_m"])
        lights.append((np.array(light["position_world_m"]) - true)
                      / np.maximum(light["std_m"], 1e-15))
    for r in (calib.get("radiometry") or {}).get("lights", []):
        channel = int(r["scpi_channels"][0])
        k_true = true_scale(truth, channel, r["current_a"][str(channel)], r["iso"])
        radiometry.append((np.asarray(r["k_dn_per_s"]) - k_true) / np.asarray(r["k_std"]))
    return {
        "focal": np.array([(K[0, 0] - Kt[0, 0]) / std["fx"], (K[1, 1] - Kt[1, 1]) / std["fy"]]),
        "principal_point": np.array([(K[0, 2] - Kt[0, 2]) / std["cx"],
                                     (K[1, 2] - Kt[1, 2]) / std["cy"]]),
        "rotation": np.ravel(rot), "centre": np.ravel(centre),
        "axis": np.array([calibration_errors(calib, truth)["axis_z"]]),
        "lights": np.ravel(lights), "radiometry": np.ravel(radiometry),
    }
