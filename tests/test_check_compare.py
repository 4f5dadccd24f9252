"""``calibrate check``'s verdicts on calibrations that differ in one known quantity."""

from __future__ import annotations

import copy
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


def _verdicts(fresh: dict) -> dict[str, str]:
    return {item.name: item.status for item in compare(STORED, fresh, Acceptance())}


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
