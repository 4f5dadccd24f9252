"""``calibrate check``'s verdicts on calibrations that differ in one known quantity."""

from __future__ import annotations

import copy
import json
import math

import pytest

from calibration.check import compare
from calibration.config import Acceptance

STORED = {
    "camera": {"K": [[2200.0, 0, 640.0], [0, 2200.0, 480.0], [0, 0, 1]],
               "std": {"fx": 0.5, "fy": 0.5, "cx": 0.3, "cy": 0.3}},
    "turntable": {"camera_centre_world_m": [0.0, -0.52, 0.3],
                  "camera_centre_std_m": [1e-4, 1e-4, 1e-4],
                  "axis_direction_cam": [0.0, -math.sqrt(0.75), -0.5],
                  "axis_direction_std_deg": 0.01,
                  "reprojection_rms_px": 0.2},
    "lights": [{"scpi_channels": ["1", "2", "3"], "position_world_m": [0.3, 0.1, 0.4],
                "std_m": [5e-4, 5e-4, 5e-4]}],
}


def _verdicts(fresh: dict, stored: dict = STORED) -> dict[str, str]:
    return {item.name: item.status for item in compare(stored, fresh, Acceptance())}


def test_an_unchanged_calibration_passes_everything() -> None:
    assert set(_verdicts(copy.deepcopy(STORED)).values()) == {"PASS"}


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_an_led_moved_along_one_axis_drifts_though_the_other_two_agree(axis: int) -> None:
    fresh = copy.deepcopy(STORED)
    fresh["lights"][0]["position_world_m"][axis] += 0.01  # 10 mm against 2.8 mm of tolerance
    verdicts = _verdicts(fresh)
    assert verdicts["LED on channel 1, 2, 3"] == "DRIFT"
    assert [name for name, v in verdicts.items() if v == "DRIFT"] == ["LED on channel 1, 2, 3"]


def test_a_move_within_the_combined_uncertainty_passes() -> None:
    fresh = copy.deepcopy(STORED)
    fresh["lights"][0]["position_world_m"][0] += 0.002  # 4 x hypot(0.5, 0.5) mm = 2.83 mm
    assert _verdicts(fresh)["LED on channel 1, 2, 3"] == "PASS"


def test_a_light_missing_from_the_fresh_calibration_drifts() -> None:
    fresh = copy.deepcopy(STORED)
    fresh["lights"] = []
    assert _verdicts(fresh)["LED on channel 1, 2, 3 (not calibrated now)"] == "DRIFT"


def test_a_tolerance_too_wide_to_see_a_move_that_matters_is_not_measurable() -> None:
    """A 4-angle check capture pinned one LED down to 74 mm: a 20 mm move then passed."""
    stored = copy.deepcopy(STORED)
    stored["lights"][0]["std_m"] = [0.013, 0.013, 0.013]
    fresh = copy.deepcopy(stored)
    fresh["lights"][0]["position_world_m"][0] += 0.02
    items = {item.name: item for item in compare(stored, fresh, Acceptance())}
    led = items["LED on channel 1, 2, 3"]
    assert led.status == "NOT MEASURABLE" and led.passed and not led.measurable
    assert led.tolerance == pytest.approx(4 * math.hypot(13, 13)) and led.limit == 5.0
    assert "turntable.count" in led.need
    assert {i.status for n, i in items.items() if n != led.name} == {"PASS"}
    fresh["lights"][0]["position_world_m"][0] += 0.1
    assert compare(stored, fresh, Acceptance())[-2].status == "DRIFT", "a drift still shows"


def test_each_item_reports_its_difference_and_tolerance_in_its_own_units() -> None:
    """Known changes, read back as the check reports them: a focal length 2 px longer, the
    camera 1 mm further from the axis, 2 mm higher and 3 mm along its circle, an LED moved by
    (3, 4, 0) mm; the tolerances are k combined sigmas of the right component (the camera's
    per-axis sigmas turned into the axis' radial, height and tangential ones, at an azimuth
    where x and y both count), and each limit is the acceptance's in the item's units."""
    stored = copy.deepcopy(STORED)
    x, y, z = 0.3, -0.4, 0.3
    stored["turntable"]["camera_centre_world_m"] = [x, y, z]
    stored["turntable"]["camera_centre_std_m"] = [1e-4, 3e-4, 2e-4]
    stored["lights"][0]["std_m"] = [2e-3, 5e-4, 5e-4]
    stored["camera"]["std"] = {"fx": 0.5, "fy": 0.6, "cx": 0.3, "cy": 0.4}
    fresh = copy.deepcopy(stored)
    fresh["camera"]["std"] = {"fx": 0.5, "fy": 0.8, "cx": 0.4, "cy": 0.3}
    for (i, j), move in {(0, 0): 2.0, (1, 1): -3.0, (0, 2): -1.0, (1, 2): 0.5}.items():
        fresh["camera"]["K"][i][j] += move
    r, azimuth = math.hypot(x, y), math.atan2(y, x)
    r2, azimuth2 = r - 0.001, azimuth + 0.003 / (r - 0.0005)
    fresh["turntable"]["camera_centre_world_m"] = [r2 * math.cos(azimuth2),
                                                   r2 * math.sin(azimuth2), z - 0.002]
    fresh["lights"][0]["position_world_m"] = [0.303, 0.104, 0.4]
    items = {item.name: item for item in compare(stored, fresh, Acceptance())}
    k = Acceptance().k_sigma
    for name, move, sa, sb in (("fx", 2.0, 0.5, 0.5), ("fy", 3.0, 0.6, 0.8),
                               ("cx", 1.0, 0.3, 0.4), ("cy", 0.5, 0.4, 0.3)):
        item = items[f"camera {name}"]
        assert item.difference == pytest.approx(move) and item.unit == "px", name
        assert item.tolerance == pytest.approx(k * math.hypot(sa, sb)), name
        assert item.limit == pytest.approx(Acceptance().max_intrinsics_rel * 2200.0)
    sx, sy, sz = 1e-4, 3e-4, 2e-4

    def sigmas(turn: float) -> tuple[float, float, float]:  # radial, height, tangential
        c, s = math.cos(turn), math.sin(turn)
        return math.hypot(c * sx, s * sy), sz, math.hypot(s * sx, c * sy)

    for n, (name, move) in enumerate((("camera distance from the axis", 1.0),
                                      ("camera height", 2.0),
                                      ("camera azimuth about the axis (or the turntable's "
                                       "zero)", 3.0))):
        item = items[name]
        sigma = math.hypot(sigmas(azimuth)[n], sigmas(azimuth2)[n])
        assert item.difference == pytest.approx(move, rel=2e-3), name
        assert item.tolerance == pytest.approx(
            max(k * sigma * 1000, Acceptance().min_position_m * 1000)), name
        assert item.unit == "mm" and item.limit == pytest.approx(
            Acceptance().max_position_m * 1000), name
        assert item.status == ("DRIFT" if move > item.tolerance else "PASS"), name
    led = items["LED on channel 1, 2, 3"]
    assert led.difference == pytest.approx(5.0)
    assert led.tolerance == pytest.approx(k * math.hypot(0.5, 0.5))  # y: 4 mm of 2.8
    assert led.status == "DRIFT"
    fresh["lights"][0]["position_world_m"][0] = 0.33  # x: 30 mm of 11.3, the worst by ratio
    led = {item.name: item for item in compare(stored, fresh, Acceptance())}[led.name]
    assert led.tolerance == pytest.approx(k * math.hypot(2.0, 2.0))
    fresh["lights"][0]["position_world_m"][:2] = [0.315, 0.1045]  # x 15 of 11.3, y 4.5 of 2.8
    led = {item.name: item for item in compare(stored, fresh, Acceptance())}[led.name]
    assert led.tolerance == pytest.approx(k * math.hypot(0.5, 0.5))  # y: the worse ratio


def test_a_reprojection_rms_above_the_limit_drifts() -> None:
    fresh = copy.deepcopy(STORED)
    fresh["turntable"]["reprojection_rms_px"] = 2 * Acceptance().max_rms_px
    assert _verdicts(fresh)["turntable reprojection RMS"] == "DRIFT"


def test_against_the_stored_camera_the_intrinsics_are_not_compared() -> None:
    """A check capture without board poses reuses the stored camera (``source``): no
    intrinsics items, and the camera centre is judged by its sigma with the camera fixed."""
    stored = copy.deepcopy(STORED)
    stored["turntable"]["camera_centre_std_fixed_camera_m"] = [1e-5, 1e-5, 1e-5]
    fresh = json.loads(json.dumps(stored))  # strings as a file gives them, not interned
    fresh["camera"]["source"] = "stored calibration"
    fresh["turntable"]["camera_centre_world_m"][2] += 0.0002
    items = {item.name: item for item in compare(stored, fresh, Acceptance())}
    assert not any(name.startswith("camera f") or name.startswith("camera c")
                   for name in items)
    height = items["camera height"]
    assert height.tolerance == pytest.approx(
        max(Acceptance().k_sigma * math.hypot(1e-5, 1e-5), Acceptance().min_position_m) * 1000)


def test_a_camera_behind_the_axis_compares_its_azimuth_the_short_way_round() -> None:
    """At an azimuth of 180 deg a move of 0.2 mm along the circle crosses where the angle
    jumps from +pi to -pi: it is 0.2 mm, not the circle's length, and passes."""
    stored = copy.deepcopy(STORED)
    stored["turntable"]["camera_centre_world_m"] = [-0.52, 1e-4, 0.3]
    fresh = copy.deepcopy(stored)
    fresh["turntable"]["camera_centre_world_m"] = [-0.52, -1e-4, 0.3]
    item = {i.name: i for i in compare(stored, fresh, Acceptance())}[
        "camera azimuth about the axis (or the turntable's zero)"]
    assert item.difference == pytest.approx(0.2, rel=1e-3) and item.status == "PASS"
    back = {i.name: i for i in compare(fresh, stored, Acceptance())}[item.name]
    assert back.difference == pytest.approx(0.2, rel=1e-3) and back.status == "PASS"


def test_each_stored_led_is_compared_though_one_is_missing_now() -> None:
    stored = copy.deepcopy(STORED)
    stored["lights"].insert(0, {"scpi_channels": ["4"], "position_world_m": [0.1, 0.2, 0.3],
                                "std_m": [5e-4, 5e-4, 5e-4]})
    fresh = copy.deepcopy(STORED)
    verdicts = _verdicts(fresh, stored)
    assert verdicts["LED on channel 4 (not calibrated now)"] == "DRIFT"
    assert verdicts["LED on channel 1, 2, 3"] == "PASS"


def test_an_unchanged_axis_whose_dot_product_rounds_above_one_passes() -> None:
    """Unit axes equal to the last bit can have a dot product of 1 + 2e-16: the angle between
    them is 0, not NaN (a DRIFT)."""
    stored = copy.deepcopy(STORED)
    stored["turntable"]["axis_direction_cam"] = [0.7696741376445092, 0.0800898974604638,
                                                 -0.6333935034131261]
    assert set(_verdicts(copy.deepcopy(stored), stored).values()) == {"PASS"}
