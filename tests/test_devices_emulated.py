"""Drivers against the firmware emulators over real pseudo-terminals."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from rig.grbl_protocol import GrblError
from rig.light import LightError
from rig.turntable import GrblTurntable
from sim.faults import Faults
from sim.virtual_rig import FaultPlan, VirtualRig
from tests.rigs import sim_rig

STEPS_PER_DEG = 40.0  # tests.rigs: $100


@pytest.fixture
def rig(tmp_path: Path):
    config = sim_rig(tmp_path)
    with VirtualRig(config) as virtual:
        tt = GrblTurntable(config.turntable)
        tt.connect()
        yield config, virtual, tt
        tt.close()


def test_moves_reach_their_targets_in_the_world(rig) -> None:
    _, virtual, tt = rig
    for target in (90.0, 45.0, 359.5, 0.25, 180.0):
        reported = tt.move_to(target)
        assert reported == pytest.approx(target, abs=1e-3)
        assert virtual.world.plate_angle(time.monotonic()) == pytest.approx(target, abs=1e-3)
    moves = [m for m in virtual.grbl.record if m.kind == "move"]
    assert len(moves) == 5 and all(m.completed for m in moves)
    assert all(m.end_deg >= m.start_deg for m in moves), "every target approached forwards"


def _until(tt, done, timeout_s: float = 10.0):
    """Poll the turntable's status until ``done(status)``; that status."""
    deadline = time.monotonic() + timeout_s
    while not done(status := tt.status()):
        assert time.monotonic() < deadline, f"still {status}"
        time.sleep(0.005)
    return status


def test_feed_hold_resume_and_soft_reset(rig) -> None:
    _, virtual, tt = rig
    tt.command("G1 X300 F600")  # 10 deg/s, 500 deg/s at the test's time scale: 0.6 s long
    _until(tt, lambda s: s.state == "Run" and s.mpos[0] > 1.0)  # from the homed -6 deg
    tt.feed_hold()
    held = _until(tt, lambda s: s.state == "Hold" and s.substate == 0)
    assert 0 < held.mpos[0] < 300
    time.sleep(0.05)
    assert tt.status().mpos == held.mpos, "a held axis stands still"
    tt.resume()
    assert tt.wait_idle(5.0).mpos[0] == pytest.approx(300.0)
    tt.command("G1 X20 F600")  # 28 s simulated, 0.56 s here: a reset lands mid-move
    _until(tt, lambda s: s.state == "Run")
    tt.soft_reset()  # reset while moving: ALARM:3, re-homed by the driver
    assert tt.status().state == "Idle"
    record = virtual.grbl.record
    assert any(not m.completed for m in record) and record[-1].kind == "home"


def test_firmware_errors_are_typed(rig) -> None:
    _, _, tt = rig
    with pytest.raises(GrblError, match="error:20"):
        tt.command("G38.2 X1")
    with pytest.raises(GrblError, match="error:3"):
        tt.command("$Q")


def test_light_sets_reads_back_and_enforces_limits(rig, tmp_path: Path) -> None:
    config, virtual, _ = rig
    from rig.light import ScpiLight

    led = ScpiLight(config.light)
    led.connect()
    try:
        assert "LED8-SIM" in led.identity
        assert led.light_only(3, 0.4) == {"3": 0.4}
        assert virtual.world.lit() == {3: 0.4}
        led.light_only(5, 0.7)
        assert virtual.world.lit() == {5: 0.7}
        with pytest.raises(LightError, match=r"max_current_a 1\.0"):
            led.set_current(5, 1.5)
        with pytest.raises(LightError, match=r"channel 9 is not in light\.channels"):
            led.output(9, True)
    finally:
        led.close()


def test_a_shot_during_a_move_sees_the_angle_of_that_moment(rig) -> None:
    _, virtual, tt = rig
    cam = virtual.camera
    cam.connect()
    tt.command("G1 X180 F600")  # 10 deg/s, 500 deg/s at the test's time scale
    _until(tt, lambda s: s.state == "Run" and s.mpos[0] > 1.0)
    cam.capture(0.001, Path(virtual.ports[0].path).parent / "moving.dng", label="moving")
    truth = cam.truth["moving"]
    assert truth["plate_moving"] and 0 < truth["plate_angle_deg"] < 180
    tt.wait_idle(5.0)
    still = cam.capture(0.001, Path(virtual.ports[0].path).parent / "still.dng", label="still")
    assert cam.truth["still"]["plate_angle_deg"] == pytest.approx(180.0)
    assert not cam.truth["still"]["plate_moving"]
    assert not any(key.startswith("sim_") for key in still.metadata)


def run_moves(tmp_path: Path, n: int, faults: Faults, seed: int) -> None:
    config = sim_rig(tmp_path, time_scale=100.0)
    with VirtualRig(config, faults=FaultPlan(turntable=faults)) as virtual:
        tt = GrblTurntable(config.turntable)
        tt.connect()
        rng = np.random.default_rng(seed)
        current = 0.0
        for _ in range(n):
            asked = float(np.round((current + rng.uniform(5, 355)) % 360, 2))
            target = round(asked * STEPS_PER_DEG) / STEPS_PER_DEG % 360
            before = len(virtual.grbl.record)
            reported = tt.move_to(asked)
            assert reported == pytest.approx(target, abs=1e-3), f"reported {reported} for {asked}"
            assert virtual.world.plate_angle(time.monotonic()) == pytest.approx(target, abs=1e-3)
            new = virtual.grbl.record[before:]
            done = [m for m in new if m.kind == "move" and m.completed]
            assert len(done) == 1, f"move to {target} executed {len(done)} times: {new}"
            assert done[0].end_deg % 360 == pytest.approx(target, abs=1e-3)
            current = target
        tt.close()
        return virtual


def test_moves_under_faults_complete_once_each(tmp_path: Path) -> None:
    faults = Faults(drop_p=0.02, delay_p=0.02, delay_s=0.45, garbage_p=0.02,
                    disconnect_every=25, alarm_on_moves={7, 23}, seed=3)
    virtual = run_moves(tmp_path, 40, faults, seed=1)
    assert virtual.ports[0].replugs >= 1
    assert any(not m.completed for m in virtual.grbl.record)


def test_200_moves_under_faults(tmp_path: Path) -> None:
    """The issue's acceptance run: 2% of replies dropped or delayed past the timeout, an
    unplug every ~50 commands, one alarm mid-move."""
    faults = Faults(drop_p=0.01, delay_p=0.01, delay_s=0.45, disconnect_every=50,
                    alarm_on_moves={111}, seed=11)
    virtual = run_moves(tmp_path, 200, faults, seed=2)
    assert virtual.ports[0].replugs >= 3
