"""A fresh calibration against a stored one: PASS, DRIFT or NOT MEASURABLE per quantity.

The camera's position is compared in the turntable's cylinder coordinates: its distance from
the axis and its height are absolute, its azimuth only as good as the turntable's zero (a
camera moved along the circle about the axis and a turntable zero that moved look alike).
A quantity drifts when it differs from the stored value by more than ``k_sigma`` combined
standard deviations (both calibrations' uncertainties, added in quadrature) and by more than
its floor (what no lab cares about: a hundredth of a pixel, a tenth of a millimetre); the
fresh calibration's reprojection RMS must stay below the configured limit. A quantity whose
tolerance is wider than a change that matters (``max_*`` in the acceptance config: an LED
whose position the capture pins down only to 74 mm would PASS a 20 mm move) is NOT
MEASURABLE by this capture: neither a pass nor a drift, with what the capture would need.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from calibration.config import Acceptance


@dataclass(frozen=True)
class CheckItem:
    """One compared quantity: its name, the difference, the tolerance, the unit, whether it
    passed, and the largest tolerance that can still show a change that matters (``limit``:
    beyond it the capture cannot measure the quantity, and ``need`` says what it lacks)."""

    name: str
    difference: float
    tolerance: float
    unit: str
    passed: bool
    limit: float = float("inf")
    need: str = ""

    @property
    def measurable(self) -> bool:
        """Whether the tolerance is small enough for PASS to mean anything."""
        return not self.tolerance > self.limit

    @property
    def status(self) -> str:
        """"PASS", "DRIFT", or "NOT MEASURABLE" (a pass within a tolerance too wide)."""
        if not self.passed:
            return "DRIFT"
        return "PASS" if self.measurable else "NOT MEASURABLE"


def _item(name: str, diff: np.ndarray, std_a: np.ndarray, std_b: np.ndarray, k: float,
          floor: float, unit: str, scale: float = 1.0, limit: float = float("inf"),
          need: str = "") -> CheckItem:
    """Worst component of ``diff`` against ``k`` combined sigmas (or the floor); ``limit`` is
    the widest useful tolerance, in the same units as ``floor``."""
    diff = np.abs(np.atleast_1d(diff))
    tol = np.maximum(k * np.hypot(np.atleast_1d(std_a), np.atleast_1d(std_b)), floor)
    worst = int(np.argmax(diff / tol))
    return CheckItem(name, float(np.linalg.norm(diff) * scale), float(tol[worst] * scale), unit,
                     bool((diff <= tol).all()), float(limit * scale), need)


NEED_BOARD = "more board poses (the plan's intrinsics.poses), filling the image"
NEED_PLATE = "more turntable angles (the plan's turntable.count)"
NEED_LIGHTS = ("more turntable angles in the lights part (turntable.count) so that each LED's "
               "highlight is seen on the spheres from more directions, or more spheres")


def _cylinder(centre, std) -> tuple[np.ndarray, np.ndarray]:
    """(radius m, height m, azimuth rad) of a camera centre in the turntable frame, and the
    standard deviations (m) of its radius, height and position along its circle from the
    centre's per-axis ones."""
    x, y, z = centre
    sx, sy, sz = std
    r = float(np.hypot(x, y))
    radial = np.hypot(x / r * sx, y / r * sy)
    tangential = np.hypot(y / r * sx, x / r * sy)
    return np.array([r, z, np.arctan2(y, x)]), np.array([radial, sz, tangential])


def _cylinder_change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """From cylinder coordinates ``a`` to ``b`` (3,): the change of radius and height, and
    the arc (m) along the mean circle of the change of azimuth, the shorter way round."""
    turn = (b[2] - a[2] + np.pi) % (2 * np.pi) - np.pi
    return np.array([b[0] - a[0], b[1] - a[1], 0.5 * (a[0] + b[0]) * turn])


def compare(stored: dict[str, Any], fresh: dict[str, Any],
            acceptance: Acceptance) -> list[CheckItem]:
    """Every compared quantity, in a fixed order."""
    k = acceptance.k_sigma
    items = []
    a, b = stored["camera"], fresh["camera"]
    Ka, Kb = np.array(a["K"]), np.array(b["K"])
    sa, sb = a.get("std", {}), b.get("std", {})
    # Against the stored camera itself (no intrinsics part), the intrinsics are not measured
    # again, and the camera's error is common to both poses: compare them conditionally.
    same_camera = b.get("source") == "stored calibration"
    for name, (i, j) in {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}.items():
        if same_camera:
            continue
        items.append(_item(f"camera {name}", Kb[i, j] - Ka[i, j], sa.get(name, 0.0),
                           sb.get(name, 0.0), k, acceptance.min_pixel_px, "px",
                           limit=acceptance.max_intrinsics_rel * Ka[0, 0], need=NEED_BOARD))
    ta, tb = stored["turntable"], fresh["turntable"]
    key = "camera_centre_std_fixed_camera_m" if same_camera else "camera_centre_std_m"
    ca, cb = _cylinder(ta["camera_centre_world_m"], ta[key]), _cylinder(
        tb["camera_centre_world_m"], tb[key])
    change = _cylinder_change(ca[0], cb[0])
    for n, name in enumerate(("camera distance from the axis", "camera height",
                              "camera azimuth about the axis (or the turntable's zero)")):
        items.append(_item(name, change[n], ca[1][n], cb[1][n], k,
                           acceptance.min_position_m, "mm", 1000.0,
                           limit=acceptance.max_position_m, need=NEED_PLATE))
    angle = np.degrees(np.arccos(np.clip(np.dot(ta["axis_direction_cam"],
                                                tb["axis_direction_cam"]), -1.0, 1.0)))
    items.append(_item("turntable axis direction (camera frame)", angle,
                       ta["axis_direction_std_deg"], tb["axis_direction_std_deg"], k,
                       acceptance.min_angle_deg, "deg", limit=acceptance.max_angle_deg,
                       need=NEED_PLATE))
    fresh_lights = {tuple(light["scpi_channels"]): light for light in fresh.get("lights", [])}
    for light in stored.get("lights", []):
        key = tuple(light["scpi_channels"])
        name = f"LED on channel {', '.join(key)}"
        if key not in fresh_lights:
            items.append(CheckItem(name + " (not calibrated now)", float("nan"), 0.0, "mm",
                                   False))
            continue
        new = fresh_lights[key]
        items.append(_item(name, np.subtract(new["position_world_m"],
                                             light["position_world_m"]),
                           light["std_m"], new["std_m"], k, acceptance.min_position_m, "mm",
                           1000.0, limit=acceptance.max_position_m, need=NEED_LIGHTS))
    rms = float(tb["reprojection_rms_px"])
    items.append(CheckItem("turntable reprojection RMS", rms, acceptance.max_rms_px, "px",
                           rms <= acceptance.max_rms_px))
    return items
