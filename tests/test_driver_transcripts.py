"""Driver byte transcripts, written from the GRBL 1.1 and SCPI documents as exact pairs."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.grbl_protocol import GrblAlarm, GrblError
from rig.light import LightError, ScpiLight
from rig.rig_config import LedChannel, Light, Turntable
from rig.turntable import GrblTurntable
from tests.transcript import session

BANNER = b"\r\nGrbl 1.1h ['$' for help]\r\n"
SETTINGS = (b"$22=1\r\n$100=80.000\r\n$110=7200.000\r\n$120=180.000\r\n$130=100000.000\r\n"
            b"ok\r\n")


def status(state: str, pos: float) -> bytes:
    return f"<{state}|MPos:{pos:.3f},0.000,0.000|FS:0,0>\r\n".encode()


BOOT = [
    (b"", BANNER + b"[MSG:'$H'|'$X' to unlock]\r\n"),
    (b"$$\n", SETTINGS),
    (b"?", status("Alarm", 0.0)),
    (b"?", status("Alarm", 0.0)),
    (b"$H\n", status("Home", -1.0) + b"ok\r\n"),
    (b"?", status("Idle", -1.0)),
    (b"G90\n", b"ok\r\n"),
]


def turntable(path: Path) -> GrblTurntable:
    return GrblTurntable(Turntable(port=str(path), timeout_s=0.3, connect_timeout_s=1.0,
                                   settle_s=0.0, feed_deg_min=3600.0))


def test_grbl_boot_home_and_move(tmp_path: Path) -> None:
    pairs = [
        *BOOT,
        (b"?", status("Idle", 0.0)),
        (b"G1 X90.0000 F3600.0\n", b"ok\r\n"),
        (b"?", status("Run", 12.5)),
        (b"?", b"[MSG:Pgm End]\r\n" + status("Run", 80.0)),
        (b"?", status("Idle", 90.0)),
        (b"?", status("Idle", 90.0)),
    ]
    tt = turntable(tmp_path / "tt")
    with session(tmp_path / "tt", pairs, tt) as peer:
        tt.connect()
        assert tt.version == "1.1h"
        assert tt.motion.max_rate_deg_min == 7200.0 and tt.motion.homing
        assert tt.move_to(90.0) == pytest.approx(90.0)
        assert "[MSG:Pgm End]" in tt.messages
        peer.verify()


def test_grbl_wraps_forward_and_reports_errors_and_alarms(tmp_path: Path) -> None:
    pairs = [
        *BOOT,
        (b"?", status("Idle", 350.0)),
        (b"G1 X370.0000 F3600.0\n", b"ok\r\n"),  # 350 -> 10 deg turns forward, never back
        (b"?", status("Idle", 370.0)),
        (b"?", status("Idle", 370.0)),
        (b"M3\n", b"error:20\r\n"),
        (b"G1 X400\n", b"ALARM:1\r\n[MSG:Reset to continue]\r\n"),
    ]
    tt = turntable(tmp_path / "tt")
    with session(tmp_path / "tt", pairs, tt) as peer:
        tt.connect()
        assert tt._move_once(10.0) == pytest.approx(10.0)
        with pytest.raises(GrblError, match=r"error:20 \(Unsupported or invalid g-code"):
            tt.command("M3")
        with pytest.raises(GrblAlarm, match=r"ALARM:1 \(Hard limit") as alarm:
            tt.command("G1 X400")
        assert alarm.value.position_lost
        peer.verify()


def test_grbl_limit_alarm_mid_move_then_reset_to_continue_rehome_and_move_again(
        tmp_path: Path) -> None:
    """GRBL 1.1h after a hard limit: ALARM:1, then [MSG:Reset to continue]; only a reset after
    that message is taken. The driver resets, re-homes and makes the move once more."""
    pairs = [
        *BOOT,
        (b"?", status("Idle", -1.0)),
        (b"G1 X90.0000 F3600.0\n", b"ok\r\n"),
        (b"?", status("Run", 30.0)),
        (b"?", b"ALARM:1\r\n"),
        (b"", b"[MSG:Reset to continue]\r\n"),
        (b"\x18", BANNER + b"[MSG:'$H'|'$X' to unlock]\r\n"),
        (b"$$\n", SETTINGS),
        (b"?", status("Alarm", 41.0)),
        (b"?", status("Alarm", 41.0)),
        (b"?", status("Alarm", 41.0)),
        (b"$H\n", status("Home", -1.0) + b"ok\r\n"),
        (b"?", status("Idle", -1.0)),
        (b"G90\n", b"ok\r\n"),
        (b"?", status("Idle", -1.0)),
        (b"G1 X90.0000 F3600.0\n", b"ok\r\n"),
        (b"?", status("Idle", 90.0)),
        (b"?", status("Idle", 90.0)),
    ]
    tt = turntable(tmp_path / "tt")
    with session(tmp_path / "tt", pairs, tt) as peer:
        tt.connect()
        assert tt.move_to(90.0) == pytest.approx(90.0)
        at = tt.messages.index("ALARM:1")
        assert tt.messages[at + 1] == "[MSG:Reset to continue]"
        peer.verify()


def test_grbl_transcript_catches_an_unexpected_byte(tmp_path: Path) -> None:
    """The peer itself must fail a driver that sends something the transcript lacks."""
    tt = turntable(tmp_path / "tt")
    with session(tmp_path / "tt", [*BOOT], tt) as peer:
        tt.connect()
        tt.link.send_line("G0 X5")
        with pytest.raises(AssertionError, match="unexpected bytes"):
            peer.verify()


class LateFirstReport:
    """Answers the first ``?`` 1.5 timeouts late, the later ones after 0.2 s."""

    def __init__(self) -> None:
        self.port = None
        self.queries = 0
        self.due: list[tuple[float, bytes]] = []

    def on_open(self, now: float) -> None:
        pass

    def on_bytes(self, data: bytes, now: float) -> None:
        for byte in data:
            if byte == ord("?"):
                self.queries += 1
                late = 1.5 if self.queries == 1 else 0.3
                self.due.append((now + late, status("Idle", float(self.queries))))

    def tick(self, now: float) -> None:
        for item in [d for d in self.due if d[0] <= now]:
            self.port.send(item[1])
            self.due.remove(item)


def test_grbl_a_late_status_report_does_not_answer_the_next_query(tmp_path: Path) -> None:
    """The first report arrives after the timeout: it must be drained, not taken for the
    answer to the second query (which comes later still)."""
    from sim.pty_port import PtyPort

    port = PtyPort(tmp_path / "tt", LateFirstReport()).start()
    # A 1 s reply timeout: the first report comes in the middle of the drain (1 to 2 s), the
    # second well inside its query's wait, with half a second of margin for a loaded machine.
    tt = GrblTurntable(Turntable(port=str(tmp_path / "tt"), timeout_s=1.0, settle_s=0.0))
    try:
        tt.link.open()
        assert tt.status().mpos[0] == 2.0
    finally:
        tt.close()
        port.stop()


def light(path: Path) -> ScpiLight:
    return ScpiLight(Light(port=str(path), identity="LED8", timeout_s=0.3, settle_s=0.0,
                           connect_timeout_s=1.0,
                           channels=[LedChannel(index=1, name="a", max_current_a=0.7),
                                     LedChannel(index=2, name="b", max_current_a=0.7)]))


NO_ERROR = b'0,"No error"\n'
SCPI_CONNECT = [
    (b"*IDN?\n", b"ACME,LED8,SN42,2.1\n"),
    (b"*CLS\n", b""),
    (b"SOUR1:CURR:LIM 0.7000\n", b""),
    (b"SYST:ERR?\n", NO_ERROR),
    (b"SOUR2:CURR:LIM 0.7000\n", b""),
    (b"SYST:ERR?\n", NO_ERROR),
    (b"OUTP1 OFF\n", b""),
    (b"SYST:ERR?\n", NO_ERROR),
    (b"OUTP2 OFF\n", b""),
    (b"SYST:ERR?\n", NO_ERROR),
    (b"*OPC?\n", b"1\n"),
]


def light_channel_2(read_back: bytes) -> list[tuple[bytes, bytes]]:
    """Connect, then light channel 2 alone at 0.5 A, the device reading back ``read_back``."""
    return [
        *SCPI_CONNECT,
        (b"OUTP1 OFF\n", b""),
        (b"SYST:ERR?\n", NO_ERROR),
        (b"SOUR2:CURR 0.5000\n", b""),
        (b"SYST:ERR?\n", NO_ERROR),
        (b"OUTP2 ON\n", b""),
        (b"SYST:ERR?\n", NO_ERROR),
        (b"*OPC?\n", b"1\n"),
        (b"OUTP2?\n", b"1\n"),
        (b"SOUR2:CURR?\n", read_back),
    ]


def test_scpi_connect_light_one_channel_and_read_back(tmp_path: Path) -> None:
    pairs = light_channel_2(b"0.5000\n")
    led = light(tmp_path / "led")
    with session(tmp_path / "led", pairs, led) as peer:
        led.connect()
        assert led.identity == "ACME,LED8,SN42,2.1"
        assert led.light_only(2, 0.5) == {"2": 0.5}
        peer.verify()


def test_scpi_a_current_read_back_wrong_is_an_error(tmp_path: Path) -> None:
    pairs = light_channel_2(b"0.4000\n")
    led = light(tmp_path / "led")
    with session(tmp_path / "led", pairs, led) as peer:
        led.connect()
        with pytest.raises(LightError, match=r"channel 2 reads back 0.4 A, set 0.5 A"):
            led.light_only(2, 0.5)
        peer.verify()


def test_scpi_limits_and_device_errors(tmp_path: Path) -> None:
    pairs = [
        *SCPI_CONNECT,
        (b"SOUR1:CURR 0.6000\n", b""),
        (b"SYST:ERR?\n", b'-222,"Data out of range"\n'),
        (b"SYST:ERR?\n", NO_ERROR),
    ]
    led = light(tmp_path / "led")
    with session(tmp_path / "led", pairs, led) as peer:
        led.connect()
        with pytest.raises(LightError, match=r"outside light\.channels max_current_a 0\.7 A"):
            led.set_current(1, 0.9)  # refused before anything is sent
        with pytest.raises(LightError, match=r"'SOUR1:CURR 0.6000' was refused: -222"):
            led.set_current(1, 0.6)
        peer.verify()
