"""The dry run's estimate as a function of the plan and the rig's device settings."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.configfile import load_config
from rig.estimate import RAMP_S, estimate, move_s
from rig.plan import plan_shots
from rig.plan_config import PlanConfig
from rig.rig_config import RigConfig
from tests.conftest import CONFIGS
from tests.rigs import plan_file


def sim_rig(**turntable) -> RigConfig:
    rig = load_config(CONFIGS / "rig" / "sim.toml", RigConfig)
    return rig.model_copy(update={"turntable": rig.turntable.model_copy(update=turntable)})


def test_moves_follow_the_firmwares_rate_and_acceleration() -> None:
    rig = sim_rig()  # feed 7200 deg/min, $110 = 7200, $120 = 720 deg/s^2
    assert move_s(rig, 90.0) == pytest.approx(90 / 120 + 120 / 720)
    assert move_s(rig, 1.0) == pytest.approx(2 * (1 / 720) ** 0.5), "too short to cruise"
    capped = sim_rig(firmware=rig.turntable.firmware | {"$110": 3600.0})
    assert move_s(capped, 90.0) == pytest.approx(90 / 60 + 60 / 720), "$110 caps the feed"
    unknown = sim_rig(firmware={})
    assert move_s(unknown, 90.0) == pytest.approx(90 / 120 + RAMP_S)


def test_a_session_is_its_moves_settling_exposures_and_downloads(tmp_path: Path) -> None:
    rig = sim_rig(settle_s=0.25)
    plan = load_config(plan_file(tmp_path, angles=4, channels=(1, 2, 3),
                                 exposures=(0.01, 0.04), parts=("lights", "object")),
                       PlanConfig)
    shots = plan_shots(plan)
    got = estimate(rig, plan, len(shots))
    one_pass = 3 * (90 / 120 + 120 / 720) + 4 * 0.25  # 0 -> 0 is no move, but it settles
    assert got.moves_s == pytest.approx(2 * one_pass)
    views = 2 * 4 * 3
    assert len(shots) == 2 * views
    per_view = 0.05 + 2 * 0.3 + rig.light.settle_s
    assert got.views_s == pytest.approx(views * per_view)
    assert got.seconds == pytest.approx(got.moves_s + got.views_s)
    assert got.bytes == len(shots) * (2 * 640 * 480 + 16384)


def test_parts_that_keep_the_plate_still_add_no_moves(tmp_path: Path) -> None:
    rig = sim_rig()
    plan = load_config(plan_file(tmp_path, angles=4, parts=("intrinsics", "object")),
                       PlanConfig)
    one = load_config(plan_file(tmp_path, angles=4, parts=("object",)), PlanConfig)
    assert estimate(rig, plan, 10).moves_s == estimate(rig, one, 10).moves_s


def test_the_disk_estimate_follows_the_cameras_pixels_and_counts_the_hdr_images() -> None:
    """The full-scale demo (2048x1536, ``session/full.toml``) wrote 12.79 GB of raw DNG and
    35.91 GB of HDR EXR (RLE; 27.43 GB with ZIP), where the dry run had promised 1280 MiB (a
    simulated shot counted as 640x480, no HDR): the estimate now covers both, by at most 15%
    more than they took."""
    rig = load_config(CONFIGS / "rig" / "sim.toml", RigConfig)
    plan = load_config(CONFIGS / "session" / "full.toml", PlanConfig)
    shots = plan_shots(plan)
    got = estimate(rig, plan, len(shots), 2048 * 1536)
    assert 1.0 <= got.bytes / 12_785_377_280 <= 1.15
    assert 1.0 <= got.hdr_bytes / 35_906_620_677 <= 1.15
    small = estimate(rig, plan, len(shots), 1024 * 768)
    assert small.hdr_bytes == pytest.approx(got.hdr_bytes / 4)
