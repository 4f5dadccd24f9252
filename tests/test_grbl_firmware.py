"""The GRBL emulator against what GRBL 1.1h was measured to do, and the turntable driver on
each behaviour that broke it: no status while homing, MPos -$27 after homing, whole steps,
resets and power cycles with homing off, banner timing, pushes, status fields, settings."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import pytest
import serial

from rig.devices import PositionLost
from rig.grbl_protocol import ALARMS, ERRORS, GrblError
from rig.rig_config import Turntable
from rig.turntable import HOMING_MARGIN, GrblTurntable, MotionSettings, TurntableError
from sim.faults import Faults
from sim.grbl_emulator import FACTORY_SETTINGS, GrblEmulator
from sim.grbl_homing import ONE_AXIS_BUILD, STOCK_BUILD, Switch, plan_homing
from sim.motion import Cut
from sim.pty_port import PtyPort
from sim.world import World

ROTARY = {22: 1.0, 24: 600.0, 25: 1800.0, 27: 6.0, 100: 40.0, 110: 7200.0, 120: 720.0,
          121: 500.0, 122: 500.0, 130: 360.0}


def settings(**changes: float) -> dict[int, float]:
    out = FACTORY_SETTINGS | ROTARY
    out |= {int(k[1:]): v for k, v in changes.items()}
    return out


STOCK_WITH_SWITCHES = dict(homing_build=STOCK_BUILD, aux_switch_mm={"Y": 3.0, "Z": 3.0})


def serve(tmp_path: Path, scale: float, **kwargs) -> tuple[PtyPort, GrblEmulator]:
    """An emulator at time ``scale`` on a pty; a board built to home X alone unless told."""
    kwargs.setdefault("settings", settings())
    kwargs.setdefault("homing_build", ONE_AXIS_BUILD)
    emulator = GrblEmulator(World(), scale, kwargs.pop("boot_delay_s", 0.02), **kwargs)
    return PtyPort(tmp_path / "tt", emulator).start(), emulator


def driver(tmp_path: Path, **config) -> GrblTurntable:
    config = {"timeout_s": 0.3, "connect_timeout_s": 1.0, "settle_s": 0.0,
              "reconnect_delay_s": 0.05, "feed_deg_min": 7200.0} | config
    return GrblTurntable(Turntable(port=str(tmp_path / "tt"), **config))


class Raw:
    """The port read and written byte by byte, as a terminal would."""

    def __init__(self, path: Path) -> None:
        self.s = serial.Serial(str(path), 115200, timeout=0.005)

    def _read(self, seconds: float, stop: str | None) -> list[tuple[float, str]]:
        out, end, t0 = [], time.monotonic() + seconds, time.monotonic()
        buf = b""
        while time.monotonic() < end:
            buf += self.s.read(256)
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if line.strip():
                    out.append((time.monotonic() - t0, line.strip().decode()))
                    if stop is not None and out[-1][1].startswith(stop):
                        return out
        if stop is not None:
            raise AssertionError(f"no {stop!r} within {seconds} s: {out}")
        return out

    def lines(self, seconds: float) -> list[tuple[float, str]]:
        """Every line for ``seconds``, with its arrival time."""
        return self._read(seconds, None)

    def until(self, text: str, seconds: float) -> list[tuple[float, str]]:
        """Lines up to one starting with ``text``, which must come within ``seconds``."""
        return self._read(seconds, text)

    def send(self, data: bytes) -> None:
        self.s.write(data)


@pytest.fixture
def port_stack(tmp_path: Path):
    started: list = []
    yield started
    for item in reversed(started):
        item.close() if hasattr(item, "close") else item.stop()


@pytest.fixture
def emulated(tmp_path: Path, port_stack):
    """Serve an emulator at time ``scale`` (its keywords in ``emulator``) and make a driver
    for it (config keywords); both are closed at the end. Returns (driver, emulator, port)."""
    def start(scale: float, emulator: dict | None = None, **config):
        port, emu = serve(tmp_path, scale, **(emulator or {}))
        port_stack.append(port)
        tt = driver(tmp_path, **config)
        port_stack.append(tt)
        return tt, emu, port
    return start


# -- homing -----------------------------------------------------------------------------------

def test_emulator_answers_no_status_while_homing_then_one_home_report_before_ok(
        tmp_path: Path, port_stack) -> None:
    port, emu = serve(tmp_path, 20.0, plate_start_deg=200.0, **STOCK_WITH_SWITCHES)
    port_stack.append(port)
    raw = Raw(tmp_path / "tt")
    port_stack.append(raw.s)
    raw.until("[MSG:'$H'", 1.0)
    expected = plan_homing(emu.settings, 200.0, emu.switches, {"Y": 0.0, "Z": 0.0},
                           STOCK_BUILD).duration
    assert 20 < expected < 30, "Z, then X capped at Y's 500/min: 160 deg take 19 s"
    raw.send(b"$H\n")
    t0 = time.monotonic()
    time.sleep(0.02)  # a `?` in the same chunk is answered before the line is parsed
    for _ in range(5):
        raw.send(b"?")
        time.sleep(0.05)
    assert raw.lines(0.3) == [], "GRBL sends nothing while it homes"
    got = raw.until("ok", 5.0)
    took = time.monotonic() - t0
    assert [line.split("|")[0] for _, line in got] == ["<Home", "ok"]
    assert "MPos:-6.000,-6.000,-6.000" in got[0][1]
    assert took == pytest.approx(expected / 20.0, abs=0.1)
    assert emu.physical % 360 == pytest.approx(354.0)


def test_driver_homes_without_status_replies(emulated) -> None:
    """A 2.8 s homing: today's driver gave up after 3 queries x 2 x timeout_s (1.8 s)."""
    tt, emu, _ = emulated(5.0, dict(plate_start_deg=200.0))
    tt.connect()
    status = tt.status()
    assert status.state == "Idle" and status.mpos[0] == -6.0
    assert tt.position_deg() == pytest.approx(354.0) and tt.zero == "homed"
    assert emu.record[-1].kind == "home" and emu.record[-1].completed
    assert tt.move_to(0.0) == 0.0
    assert emu.physical % 360 == pytest.approx(0.0, abs=1e-9), "the plate's zero is the switch"


@pytest.mark.slow
def test_driver_homes_with_the_shipped_timeouts(tmp_path: Path, port_stack) -> None:
    port, _ = serve(tmp_path, 1.0, plate_start_deg=200.0)  # X alone: 7.4 s simulated and here
    port_stack.append(port)
    tt = GrblTurntable(Turntable(port=str(tmp_path / "tt")))
    port_stack.append(tt)
    start = time.monotonic()
    tt.connect()
    assert time.monotonic() - start > 6.0, "longer than today's 6 s of status polls"
    assert tt.status().mpos[0] == -6.0


def test_homing_deadline_follows_the_homing_settings() -> None:
    """With $110=36000 today's deadline (from $110) was 7.3 s; homing at $25=1800 takes
    longer from most angles."""
    values = settings(**{"$110": 36000.0})
    motion = MotionSettings(40.0, 36000.0, 720.0, 360.0, True, values)
    switches = {"X": Switch(0.0, 1.0, 360.0), "Y": Switch(3.0, float("inf")),
                "Z": Switch(3.0, float("inf"))}
    worst = max(plan_homing(values, start, switches, {"Y": 0.0, "Z": 0.0}).duration
                for start in range(2, 360, 7))
    assert worst > 7.3
    assert worst <= motion.homing_time_s() <= 2.5 * worst


def test_lost_homing_ok_is_recognised_from_the_home_report(
        emulated, caplog: pytest.LogCaptureFixture) -> None:
    tt, *_ = emulated(20.0, dict(plate_start_deg=90.0, faults=Faults(drop_ok_of={"$H"})))
    with caplog.at_level(logging.WARNING, "lumirig.turntable"):
        tt.connect()
    assert "homing finished but its ok was lost" in caplog.text
    assert tt.status().mpos[0] == -6.0


def test_homing_without_a_switch_is_alarm_9_and_a_clear_error(emulated) -> None:
    tt, *_ = emulated(200.0, dict(switch_deg=None))
    with pytest.raises(TurntableError, match=r"homing failed.*ALARM:9.*Check the switch"):
        tt.connect()


# -- steps, resets, power cycles --------------------------------------------------------------

def test_off_grid_targets_snap_to_whole_steps(emulated) -> None:
    tt, emu, _ = emulated(50.0)
    tt.connect()
    assert tt.move_to(100.01) == pytest.approx(100.0)
    assert tt.move_to(100.02) == pytest.approx(100.025)
    assert tt.move_to(200.0 + 1 / 300) == pytest.approx(200.0)
    ends = [m.end_deg for m in emu.record if m.kind == "move"]
    assert all(abs(e * 40 - round(e * 40)) < 1e-9 for e in ends), ends


def test_a_short_move_after_homing_takes_up_backlash(emulated) -> None:
    tt, emu, _ = emulated(50.0, None, backlash_deg=2.0)
    tt.connect()  # homed: the last motion was the pull-off, backwards
    assert tt.move_to(355.0) == pytest.approx(355.0)  # 1 deg ahead of the homed -6
    moves = [m for m in emu.record if m.kind == "move"]
    assert [m.target_mpos for m in moves] == [-7.0, -5.0], "back past the backlash, then forward"
    tt.move_to(355.5)
    assert emu.record[-1].target_mpos == -4.5, "engaged forwards now: straight there"


def test_reset_in_motion_with_homing_off_unlocks_and_goes_on(emulated) -> None:
    tt, emu, _ = emulated(20.0, dict(settings=settings(**{"$22": 0.0})), homing=False)
    tt.connect()
    assert tt.zero == "power-up"
    tt.command("G1 X300 F7200")
    time.sleep(0.03)
    tt.soft_reset()  # today: $H, error:5 escapes
    assert "ALARM:3" in tt.messages and "[MSG:Caution: Unlocked]" in tt.messages
    assert tt.move_to(45.0) == pytest.approx(45.0)
    assert any(not m.completed for m in emu.record)
    assert emu.physical % 360 == pytest.approx(45.0)


def test_power_cycle_with_homing_off_is_a_lost_position(emulated) -> None:
    tt, emu, port = emulated(50.0, dict(settings=settings(**{"$22": 0.0})), homing=False)
    tt.connect()
    tt.move_to(140.0)
    port.replug()  # the board powers up at MPos 0 with the plate at 140 deg
    with pytest.raises(PositionLost, match=r"turn the plate back to its zero mark.*resume"):
        tt.move_to(200.0)
    assert emu.physical == pytest.approx(140.0), "the plate was not moved blind"


@pytest.mark.parametrize("homing", [False, True])
def test_positions_past_3600_unwind_without_homing_and_re_home_with(
        emulated, homing: bool) -> None:
    tt, emu, _ = emulated(200.0, dict(settings=settings(**{"$22": float(homing)})), homing=homing)
    tt.connect()
    angle = 0.0
    while tt.status().mpos[0] <= 3600.0:
        angle = (angle + 350.0) % 360.0
        tt.move_to(angle)
    assert tt.move_to(angle + 10.0) == pytest.approx((angle + 10.0) % 360)
    assert tt.status().mpos[0] < 360.0
    assert emu.physical % 360 == pytest.approx((angle + 10.0) % 360)
    if homing:
        assert sum(m.kind == "home" for m in emu.record) == 2
    else:
        back = [m for m in emu.record if m.kind == "move" and m.end_deg < m.start_deg]
        assert len(back) == 1 and back[0].start_deg - back[0].end_deg > 3240


# -- boot, pushes, settings, status -----------------------------------------------------------

def test_a_reset_sent_while_the_board_boots_gives_a_second_banner(
        emulated) -> None:
    """The banner comes after the connect timeout: the driver's soft reset waits in the UART
    and resets the firmware just after it started, so a second banner lands mid-`$$`."""
    tt, *_ = emulated(1.0, dict(boot_delay_s=0.5, settings=settings(**{"$22": 0.0})),
                     homing=False, connect_timeout_s=0.4)
    tt.connect()
    assert tt.motion.steps_per_deg == 40.0 and tt.status().state == "Idle"


def test_blank_eeprom_is_reported_and_devices_configure_writes_the_settings(
        tmp_path: Path, port_stack, cli) -> None:
    from sim.virtual_rig import VirtualRig
    from tests.rigs import sim_rig_file

    rig_file = sim_rig_file(tmp_path)
    text = rig_file.read_text().replace("seed = 0", 'seed = 0\nfirmware = "blank"')
    rig_file.write_text(text)
    from rig.configfile import load_config
    from rig.rig_config import RigConfig

    rig = load_config(rig_file, RigConfig)
    virtual = VirtualRig(rig, rig_file).start()
    port_stack.append(virtual)
    tt = GrblTurntable(rig.turntable)
    with pytest.raises(TurntableError, match=r"\$22=0\.0 \(turntable.firmware wants 1\).*"
                                             r"error:7 at boot.*devices configure"):
        tt.connect()
    tt.close()
    code, out, err = cli("devices", "configure", str(rig_file))
    assert code != 0 and "rerun with --write" in err and "differs" in out
    assert virtual.grbl.settings[100] == 250.0, "nothing written unless asked"
    code, out, err = cli("devices", "configure", str(rig_file), "--write")
    assert code == 0, err
    assert "written" in out and virtual.grbl.settings[100] == 40.0
    code, out, _ = cli("devices", "configure", str(rig_file))
    assert code == 0 and "differs" not in out
    tt.connect()
    assert tt.zero == "homed"
    tt.close()


def test_emulator_pushes_after_resets_and_hard_limits(tmp_path: Path, port_stack) -> None:
    """With hard limits on, a move leaving the plate's switch trips ALARM:1; GRBL prints
    [MSG:Reset to continue] 0.5 s later and discards a reset that comes before it."""
    port, emu = serve(tmp_path, 0.5, settings=settings(**{"$22": 0.0, "$21": 1.0}),
                      plate_start_deg=0.5)
    port_stack.append(port)
    raw = Raw(tmp_path / "tt")
    port_stack.append(raw.s)
    boot = raw.until("[MSG:Check Limits]", 2.0)
    assert [line for _, line in boot][-2:] == ["Grbl 1.1h ['$' for help]", "[MSG:Check Limits]"]
    raw.send(b"$X\nG1 X200 F7200\n")
    got = raw.until("ALARM:", 2.0)
    assert got[-1][1] == "ALARM:1", "leaving the once-per-turn switch is a limit-pin change"
    raw.send(b"\x18")  # before the message: discarded
    got = raw.until("[MSG:Reset to continue]", 3.0)
    assert not any(line.startswith("Grbl") for _, line in got)
    assert got[-1][0] == pytest.approx(1.0, abs=0.3), "0.5 s after the alarm at half speed"
    raw.send(b"?$$\n")
    assert raw.lines(0.3) == [], "mute: the early reset was lost"
    raw.send(b"\x18")
    assert raw.until("[MSG:'$H'", 2.0)[-1][1] == "[MSG:'$H'|'$X' to unlock]"
    assert emu.record[-1].end_deg == pytest.approx(1.0, abs=0.1), "stopped at the switch's edge"
    raw.send(b"$X\n$21=0\nG1 X200 F7200\n")
    raw.until("ok", 1.0)
    time.sleep(0.1)
    raw.lines(0.05)
    raw.send(b"\x18")
    got = raw.until("Grbl", 3.0)
    assert got[0][1] == "ALARM:3" and got[0][0] < 0.1
    assert got[-1][0] - got[0][0] == pytest.approx(1.1, abs=0.2), "banner 0.55 s later"


def test_emulator_settings_and_status_fields_are_the_firmwares(tmp_path: Path, port_stack) -> None:
    port, _ = serve(tmp_path, 5.0, settings=dict(FACTORY_SETTINGS), plate_start_deg=0.0)
    port_stack.append(port)
    raw = Raw(tmp_path / "tt")
    port_stack.append(raw.s)
    raw.until("Grbl", 1.0)
    raw.send(b"$$\n")
    dump = dict(line.split("=") for _, line in raw.until("ok", 1.0)[:-1])
    assert {k: dump[k] for k in ("$10", "$11", "$22", "$24", "$25", "$26", "$27", "$100",
                                 "$110", "$120", "$130")} == {
        "$10": "1", "$11": "0.010", "$22": "0", "$24": "25.000", "$25": "500.000",
        "$26": "250", "$27": "1.000", "$100": "250.000", "$110": "500.000",
        "$120": "10.000", "$130": "200.000"}
    raw.send(b"$100=abc\n$I\n")
    got = [line for _, line in raw.until("ok", 1.0)]
    assert got == ["error:2", "[VER:1.1h.20190830:]", "[OPT:V,15,128]", "ok"]
    reports = []
    for _ in range(22):
        raw.send(b"?")
        reports.append(raw.until("<", 1.0)[-1][1])
    wco = [i for i, r in enumerate(reports) if "|WCO:" in r]
    ov = [i for i, r in enumerate(reports) if "|Ov:" in r]
    assert wco == [0, 10, 20] and ov == [1, 11, 21]
    assert all("|Pn:X" in r for r in reports), "the plate stands on its switch"
    raw.send(b"G1 X90 F30000\n")  # 8.3 deg/s at 10 deg/s^2: 0.17 s of ramp at this scale
    rates = []
    for _ in range(6):
        raw.send(b"?")
        rates.append(raw.until("<", 1.0)[-1][1].split("FS:")[1].split(",")[0])
        time.sleep(0.02)
    assert len(set(rates)) > 2, f"FS is the live rate during the ramps: {rates}"


# -- second pass on the firmware: build options, limits, settings order, resets ---------------

def test_a_stock_build_homes_z_first_and_a_one_switch_turntable_is_told_which_build_it_needs(
        emulated) -> None:
    tt, emu, _ = emulated(200.0, dict(homing_build=STOCK_BUILD, plate_start_deg=90.0))
    with pytest.raises(TurntableError, match=r"ALARM:9.*moved Z by \+300\.000; the plate's axis "
                                             r"X did not move.*HOMING_CYCLE_0 \(1<<X_AXIS\)"):
        tt.connect()
    assert emu.physical == pytest.approx(90.0), "the plate never moved"


def test_homing_of_a_stock_build_is_as_slow_as_its_slowest_axis() -> None:
    """On GRBL 1.1h with these settings one homing took 49.2 s: the X+Y search runs at Y's
    500/min, not at $25; the driver's deadline then (56.5 s) nearly ran out."""
    values = settings()
    switches = {"X": Switch(0.0, 1.0, 360.0), "Y": Switch(3.0, float("inf")),
                "Z": Switch(3.0, float("inf"))}
    aux = {"Y": 0.0, "Z": 0.0}
    stock = [plan_homing(values, a, switches, aux, STOCK_BUILD) for a in range(2, 360, 7)]
    alone = [plan_homing(values, a, switches, aux, ONE_AXIS_BUILD) for a in range(2, 360, 7)]
    worst = max(p.duration for p in stock)
    assert 45 < worst < 52
    search = [next(p for p in plan.plate.pieces if isinstance(p, Cut)) for plan in stock[:1]
              + alone[:1]]
    assert search[0].move.vmax == pytest.approx(500 / 60) and search[1].move.vmax == 30.0
    motion = MotionSettings(40.0, 7200.0, 720.0, 360.0, True, values)
    assert worst * 1.5 < motion.homing_time_s() * HOMING_MARGIN
    assert max(p.duration for p in alone) <= motion.homing_time_s()


def test_a_limit_alarm_mid_move_is_recovered_after_reset_to_continue(emulated) -> None:
    """GRBL discards a reset sent before [MSG:Reset to continue]; the driver's immediate one
    was lost and move_to ended in `no banner after a soft reset`."""
    tt, emu, _ = emulated(5.0, dict(faults=Faults(alarm_on_moves={2})))
    tt.connect()
    assert tt.move_to(90.0) == pytest.approx(90.0)
    assert tt.move_to(270.0) == pytest.approx(270.0)
    assert "ALARM:1" in tt.messages and "[MSG:Reset to continue]" in tt.messages
    assert sum(m.kind == "home" and m.completed for m in emu.record) == 2, "homed again"
    assert emu.physical % 360 == pytest.approx(270.0)


@pytest.mark.parametrize("setting, why", [("$20", "soft limits cannot work"),
                                          ("$21", "once-per-turn homing switch")])
def test_limits_that_cannot_work_on_a_turntable_are_refused(emulated, setting: str,
                                                            why: str) -> None:
    board = settings(**{setting: 1.0})
    tt, *_ = emulated(50.0, dict(settings=board))
    with pytest.raises(TurntableError, match=rf"\{setting}=1: .*{why}"):
        tt.connect()
    with pytest.raises(ValueError, match=rf"\{setting}.*= 1"):
        Turntable(port="x", firmware={setting: 1.0})


@pytest.mark.parametrize("firmware, what", [({"$999": 1.0}, "not a GRBL 1.1 setting"),
                                            ({"$100": 1e300}, "not a value GRBL stores"),
                                            ({"$24": -5.0}, "not a value GRBL stores")])
def test_rig_config_refuses_settings_grbl_does_not_have(firmware: dict, what: str) -> None:
    with pytest.raises(ValueError, match=what):
        Turntable(port="x", firmware=firmware)


def test_settings_are_written_homing_first_and_every_error_code_is_named(
        tmp_path: Path, port_stack) -> None:
    port, emu = serve(tmp_path, 20.0, settings=dict(FACTORY_SETTINGS))
    port_stack.append(port)
    raw = Raw(tmp_path / "tt")
    port_stack.append(raw.s)
    raw.until("Grbl", 1.0)
    raw.send(b"$20=1\n")
    assert raw.until("error", 1.0)[-1][1] == "error:10"
    for line in (b"$22=1\n", b"$20=1\n"):
        raw.send(line)
        assert raw.until("ok", 1.0)[-1][1] == "ok"
    assert emu.settings[20] == 1.0
    raw.send(b"$22=0\n")
    raw.until("ok", 1.0)
    assert emu.settings[20] == 0.0, "homing off takes soft limits with it"
    raw.s.close()
    port_stack.remove(raw.s)
    wants = Turntable.model_construct(**(Turntable(port=str(tmp_path / "tt"), homing=False,
                                                    timeout_s=0.3, settle_s=0.0).model_dump()
                                         | {"firmware": {"$20": 1.0, "$22": 1.0}}))
    tt = GrblTurntable(wants)
    port_stack.append(tt)
    tt.open()
    assert tt.write_settings() == [22, 20], "in numeric order $20=1 is error:10"
    assert set(ERRORS) == set(range(1, 18)) | set(range(20, 39)) and set(ALARMS) == set(
        range(1, 11))
    assert "Soft limits cannot be enabled" in str(GrblError("tt", 10, "$20=1"))


def test_restoring_defaults_then_booting_says_no_error_7(tmp_path: Path, port_stack) -> None:
    port, emu = serve(tmp_path, 20.0)
    port_stack.append(port)
    raw = Raw(tmp_path / "tt")
    port_stack.append(raw.s)
    raw.until("[MSG:'$H'", 1.0)
    raw.send(b"$RST=*\n")
    got = [line for _, line in raw.until("Grbl", 1.0)]
    assert got == ["[MSG:Restoring defaults]", "ok", "Grbl 1.1h ['$' for help]"]
    assert emu.settings == FACTORY_SETTINGS
    raw.s.close()
    port.replug()  # a power cycle
    raw = Raw(tmp_path / "tt")
    port_stack.append(raw.s)
    boot = [line for _, line in raw.until("Grbl", 1.0)]
    assert not any(line.startswith("error") for line in boot)


def test_a_reset_that_lands_after_the_first_banner_does_not_answer_homing(emulated) -> None:
    """A slow boot: the driver's reset waits in the UART and resets the firmware again just
    after its first banner; a reply from before that reset must not be taken for $H's."""
    tt, emu, _ = emulated(1.0, dict(boot_delay_s=0.5, plate_start_deg=200.0),
                          connect_timeout_s=0.4)
    tt.connect()
    status = tt.status()
    assert status.state == "Idle" and status.mpos[0] == -6.0
    assert emu.record[-1].kind == "home" and emu.record[-1].completed
    assert tt.move_to(10.0) == pytest.approx(10.0)
