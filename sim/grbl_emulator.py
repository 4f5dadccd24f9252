"""A GRBL 1.1h firmware emulator for a one-axis turntable (degrees), behind a pseudo-terminal.

It follows the firmware (default build, measured on 1.1h) where a driver can tell: a boot
banner after the port opens (DTR reset) with the position reset to 0 and, with homing enabled,
an alarm lock; on a blank EEPROM ``error:7`` and the restored settings before the banner;
``ok``/``error:N`` per line, ``ok`` meaning queued; realtime ``?``, ``!``, ``~``, 0x18 and 0x85;
a 128-byte receive buffer that drops what overflows; a planner of 16 blocks; rest-to-rest
trapezoidal motion at ``$110``/``$120`` on whole steps (1/``$100``), printed with 3 decimals;
status reports with the live rate, ``Pn:`` while a switch is closed, ``WCO:`` and ``Ov:`` every
few reports; the homing cycle of :mod:`sim.grbl_homing` for the build's cycles (stock: Z, then
X and Y), during which ``?`` gets no answer until one ``<Home|...>`` just before the ``ok`` (or
the alarm); ``ALARM:3`` at once on a reset while moving and the banner 0.55 s later; with hard
limits on (``$21=1``), ``ALARM:1`` the moment a move reaches or leaves the plate's switch (a
once-per-turn flag trips it every turn), ``[MSG:Reset to continue]`` 0.5 s later, a reset
before that message discarded and the firmware mute until a reset after it;
``[MSG:Check Limits]`` after a reset with a switch closed and hard limits on; ``error:10`` for
soft limits without homing (``$22=0`` clears ``$20``); ``$RST=*`` restoring the defaults.
Time runs ``time_scale`` times faster than the wall clock.

The physical plate angle is kept apart from the machine position (MPos): a power-up (DTR
reset) zeroes MPos where the plate stands, and only homing ties them together again, as on a
real rig. The plate's switch closes at a configurable physical angle.
"""

from __future__ import annotations

import logging
import re
from collections import deque
from dataclasses import dataclass

from sim.faults import Faults, Outbox
from sim.grbl_homing import STOCK_BUILD, Switch, plan_homing
from sim.motion import Chain, Stop, Trapezoid
from sim.world import World

log = logging.getLogger("lumirig.sim.grbl")

VERSION = "1.1h"
BUILD = "20190830"
BANNER = f"Grbl {VERSION} ['$' for help]"
RX_BUFFER = 128
PLANNER_BLOCKS = 16
LINE_MAX = 80
RESET_BANNER_DELAY_S = 0.55
LIMIT_MESSAGE_DELAY_S = 0.5
LATE_RESET_S = 0.03
FACTORY_SETTINGS = {
    0: 10.0, 1: 25.0, 2: 0.0, 3: 0.0, 4: 0.0, 5: 0.0, 6: 0.0, 10: 1.0, 11: 0.010,
    12: 0.002, 13: 0.0, 20: 0.0, 21: 0.0, 22: 0.0, 23: 0.0, 24: 25.0, 25: 500.0,
    26: 250.0, 27: 1.0, 30: 1000.0, 31: 0.0, 32: 0.0,
    100: 250.0, 101: 250.0, 102: 250.0, 110: 500.0, 111: 500.0, 112: 500.0,
    120: 10.0, 121: 10.0, 122: 10.0, 130: 200.0, 131: 200.0, 132: 200.0,
}
FLOAT_SETTINGS = {11, 12, 24, 25, 27}
WORD = re.compile(r"([A-Z])([-+]?\d*\.?\d+)")
NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)")
BUSY = ("Run", "Home", "Hold", "Jog")


def setting_text(key: int, value: float) -> str:
    """One ``$$`` line: floats with 3 decimals, flags, masks and counts as integers."""
    if key in FLOAT_SETTINGS or key >= 100:
        return f"${key}={value:.3f}"
    return f"${key}={int(value)}"


@dataclass
class MoveRecord:
    """One motion the axis made: kind ("move" or "home"), machine target, physical start and
    end (deg), whether it completed (False: cut short by an alarm or reset)."""

    kind: str
    target_mpos: float
    start_deg: float
    end_deg: float
    completed: bool


class GrblEmulator:
    """The firmware; :class:`sim.pty_port.PtyPort` feeds it bytes and time.

    ``settings`` is what the EEPROM holds (None: blank, so the first boot restores the factory
    defaults and says ``error:7``); ``plate_start_deg`` where the plate stands at power-up;
    ``switch_deg`` the physical plate angle where its homing switch closes (``switch_width_deg``
    wide; None: no switch); ``homing_build`` the cycles the firmware was built to home (stock
    1.1h: Z, then X and Y); ``aux_switch_mm`` where switches on Y and Z close, from their
    power-up positions (None or left out: not wired).
    """

    def __init__(self, world: World, time_scale: float = 1.0, boot_delay_s: float = 0.05,
                 faults: Faults | None = None, settings: dict[int, float] | None = None,
                 plate_start_deg: float = 0.0, switch_deg: float | None = 0.0,
                 switch_width_deg: float = 1.0,
                 aux_switch_mm: dict[str, float | None] | None = None,
                 homing_build: tuple[tuple[str, ...], ...] = STOCK_BUILD) -> None:
        self.world = world
        self.scale = time_scale
        self.boot_delay_s = boot_delay_s
        self.faults = faults or Faults()
        self.blank_eeprom = settings is None
        self.homing_build = homing_build
        self.settings = dict(FACTORY_SETTINGS if settings is None else settings)
        aux = aux_switch_mm or {}
        self.switches: dict[str, Switch | None] = {
            "X": None if switch_deg is None else Switch(switch_deg, switch_width_deg, 360.0),
            **{k: None if aux.get(k) is None else Switch(aux[k], float("inf")) for k in "YZ"},
        }
        self.port = None
        self.physical = plate_start_deg
        self.offset = plate_start_deg
        self.aux = {"Y": 0.0, "Z": 0.0}
        self.aux_offset = {"Y": 0.0, "Z": 0.0}
        self.state = "Sleep"
        self.mute = False
        self.rx = bytearray()
        self.overflows = 0
        self.lines_received = 0
        self.moves_started = 0
        self.queue: deque[tuple[str, float, str]] = deque()
        self.segment: Trapezoid | Stop | Chain | None = None
        self.segment_t0 = 0.0
        self.segment_kind = ""
        self.segment_target = 0.0
        self.segment_start = 0.0
        self.homing_alarm: int | None = None
        self.homing_aux: dict[str, float] = {}
        self.home_queries = 0
        self.alarm_at: float | None = None
        self.limit_message_at: float | None = None
        self.dwell_until: float | None = None
        self.outbox = Outbox(self.faults)
        self.boot_at: float | None = None
        self.boot_locked = False
        self.reset_at: float | None = None
        self.record: list[MoveRecord] = []
        self.feed = 0.0
        self.absolute = True
        self.wco_counter = 0
        self.ovr_counter = 0
        world.plate_angle_at = self._angle_at
        world.plate_moving_at = self._moving_at

    # -- world view ---------------------------------------------------------------------------

    def _physical_at(self, now: float) -> tuple[float, float]:
        if self.segment is None:
            return self.physical, 0.0
        return self.segment.state((now - self.segment_t0) * self.scale)

    def _angle_at(self, now: float) -> float:
        return self._physical_at(now)[0]

    def _moving_at(self, now: float) -> bool:
        return self._physical_at(now)[1] > 0

    @property
    def steps_per_deg(self) -> float:
        """``$100``: the plate axis moves in whole steps of 1/``$100`` deg."""
        return self.settings[100]

    def _on_step(self, deg: float) -> float:
        return round(deg * self.steps_per_deg) / self.steps_per_deg

    @property
    def mpos(self) -> float:
        """Machine position (deg) where the axis stands, or last stood."""
        return self._on_step(self.physical - self.offset)

    def pressed(self, now: float) -> str:
        """The axes whose switch is closed now (``Pn:`` letters)."""
        plate, _ = self._physical_at(now)
        where = {"X": plate, **self.aux}
        return "".join(a for a in "XYZ"
                       if self.switches.get(a) is not None and self.switches[a].pressed(where[a]))

    # -- output -------------------------------------------------------------------------------

    def _send(self, text: str, now: float, reply: bool = True) -> None:
        """Queue a line; replies are subject to the fault plan."""
        data = text.encode() + b"\r\n"
        if reply:
            self.outbox.reply(data, now)
        else:
            self.outbox.send(data, now)

    # -- boot and reset -----------------------------------------------------------------------

    def on_open(self, now: float) -> None:
        """A client opened the port: DTR resets the board, which boots after a delay at MPos 0
        wherever the plate stands."""
        self._hard_stop(now)
        self.offset = self.physical
        self.aux_offset = dict(self.aux)
        self.state = "Sleep"
        self.mute = False
        self.rx.clear()
        self.queue.clear()
        self.outbox.clear()
        self.boot_at = now + self.boot_delay_s
        self.boot_locked = False
        self.reset_at = None
        self.limit_message_at = None

    def _boot(self, now: float) -> None:
        self.boot_at = None
        self.mute = False
        self.wco_counter = self.ovr_counter = 0
        if self.blank_eeprom:
            self.blank_eeprom = False
            self._send("error:7", now, reply=False)
            for k in sorted(self.settings):
                self._send(setting_text(k, self.settings[k]), now, reply=False)
        self._send("", now, reply=False)
        self._send(BANNER, now, reply=False)
        if self.boot_locked or self.settings[22]:
            self.state = "Alarm"
            self._send("[MSG:'$H'|'$X' to unlock]", now, reply=False)
        else:
            self.state = "Idle"
        if self.settings[21] and self.pressed(now):
            self.state = "Alarm"
            self._send("[MSG:Check Limits]", now, reply=False)
        self.boot_locked = False

    def _hard_stop(self, now: float) -> bool:
        """Stop motion at once (position kept where the axis is); True if it was moving."""
        moving = self.segment is not None
        if moving:
            pos, _ = self._physical_at(now)
            self.record.append(MoveRecord(self.segment_kind, self.segment_target,
                                          self.segment_start, pos, False))
            self.physical = pos
            self.segment = None
        self.queue.clear()
        self.dwell_until = None
        self.alarm_at = None
        self.home_queries = 0
        return moving

    def _soft_reset(self, now: float) -> None:
        homing = self.state == "Home"
        was_moving = self._hard_stop(now)
        self.rx.clear()
        locked = was_moving or homing or self.state == "Alarm"
        if homing or was_moving:
            self._send("ALARM:6" if homing else "ALARM:3", now, reply=False)
            self.state = "Alarm"
            self.boot_locked = True
            self.boot_at = now + RESET_BANNER_DELAY_S / self.scale
            return
        self.boot_locked = locked
        self._boot(now)

    # -- input --------------------------------------------------------------------------------

    def on_bytes(self, data: bytes, now: float) -> None:
        """Realtime bytes act at once; the rest goes to the 128-byte receive buffer."""
        if self.reset_at is not None and self.boot_at is None:
            self.reset_at = None  # the waiting reset byte came first
            self._soft_reset(now)
        for byte in data:
            b = bytes([byte])
            if b == b"\x18":
                if self.limit_message_at is not None:
                    continue  # GRBL clears a reset that comes before its critical message
                if self.boot_at is None:
                    self._soft_reset(now)
                elif self.reset_at is None:
                    # Still booting: the byte waits in the UART and resets the firmware just
                    # after it has started, so a second banner follows the first.
                    self.reset_at = self.boot_at + LATE_RESET_S / self.scale
                continue
            if self.mute or self.boot_at is not None:
                continue
            if b == b"?":
                if self.state == "Home":
                    self.home_queries += 1
                else:
                    self._send(self._status(now), now)
            elif b == b"!":
                self._hold(now)
            elif b == b"~":
                self._resume(now)
            elif b == b"\x85":
                continue
            elif len(self.rx) >= RX_BUFFER:
                self.overflows += 1
            else:
                self.rx.append(byte)
        self._process_lines(now)

    def _process_lines(self, now: float) -> None:
        while self.state not in ("Hold", "Home") and b"\n" in self.rx:
            if len(self.queue) >= PLANNER_BLOCKS or self.dwell_until is not None:
                return
            idx = self.rx.index(b"\n")
            raw = bytes(self.rx[:idx])
            del self.rx[: idx + 1]
            line = raw.decode("ascii", "replace").strip().upper().replace(" ", "")
            self.lines_received += 1
            self._line(line, now)
            every = self.faults.disconnect_every
            if every and self.lines_received % every == 0 and self.port is not None:
                log.info("fault: unplugging after %d lines", self.lines_received)
                self.port.replug()
                return

    def _ok(self, line: str, now: float) -> None:
        if line not in self.faults.drop_ok_of:
            self._send("ok", now)

    def _line(self, line: str, now: float) -> None:
        if len(line) > LINE_MAX:
            return self._send("error:11", now)
        if line == "":
            return self._send("ok", now)
        if line.startswith("$"):
            return self._system(line, now)
        if self.state == "Alarm":
            return self._send("error:9", now)
        self._gcode(line, now)

    def _system(self, line: str, now: float) -> None:
        if line == "$$":
            for k in sorted(self.settings):
                self._send(setting_text(k, self.settings[k]), now, reply=False)
            return self._send("ok", now)
        if line == "$I":
            self._send(f"[VER:{VERSION}.{BUILD}:]", now, reply=False)
            self._send("[OPT:V,15,128]", now, reply=False)
            return self._send("ok", now)
        if line == "$X":
            if self.state == "Alarm":
                self._send("[MSG:Caution: Unlocked]", now, reply=False)
                self.state = "Idle"
            return self._send("ok", now)
        if line == "$H":
            if not self.settings[22]:
                return self._send("error:5", now)
            if self.state not in ("Idle", "Alarm"):
                return self._send("error:8", now)
            return self._home(now)
        m = re.fullmatch(r"\$(\d+)=(.*)", line)
        if m:
            if not NUMBER.fullmatch(m.group(2)):
                return self._send("error:2", now)
            key, value = int(m.group(1)), float(m.group(2))
            if value < 0:
                return self._send("error:4", now)
            if key not in self.settings:
                return self._send("error:3", now)
            if self.state != "Idle" and self.state != "Alarm":
                return self._send("error:8", now)
            if key == 20 and value and not self.settings[22]:
                return self._send("error:10", now)
            self.settings[key] = value
            if key == 22 and not value:
                self.settings[20] = 0.0
            return self._send("ok", now)
        if line in ("$RST=*", "$RST=$", "$RST=#"):
            if self.state not in ("Idle", "Alarm"):
                return self._send("error:8", now)
            if line != "$RST=#":
                self.settings = dict(FACTORY_SETTINGS)
            self._send("[MSG:Restoring defaults]", now, reply=False)
            self._send("ok", now)
            return self._soft_reset(now)
        self._send("error:3", now)

    def _gcode(self, line: str, now: float) -> None:
        words = WORD.findall(line)
        if "".join(a + b for a, b in words) != line:
            return self._send("error:1", now)
        motion, target, dwell = None, None, None
        for letter, value in words:
            v = float(value)
            if letter == "G":
                if v in (0, 1):
                    motion = int(v)
                elif v == 4:
                    motion = 4
                elif v == 90:
                    self.absolute = True
                elif v == 91:
                    self.absolute = False
                elif v in (20, 21, 94, 17, 54):
                    pass
                else:
                    return self._send("error:20", now)
            elif letter == "M" and v not in (0, 2, 30):
                return self._send("error:20", now)
            elif letter == "F":
                self.feed = v
            elif letter == "X":
                target = v
            elif letter == "P":
                dwell = v
            elif letter in ("Y", "Z"):
                pass
            elif letter != "M":
                return self._send("error:20", now)
        if motion == 4:
            if dwell is None:
                return self._send("error:2", now)
            self.queue.append(("dwell", dwell, line))
            return self._start_next(now)
        if target is None:
            return self._send("ok", now)
        if motion == 1 and self.feed <= 0:
            return self._send("error:22", now)
        goal = self._on_step(target if self.absolute else self._queued_end() + target)
        self.queue.append(("move", goal, line))
        self._ok(line, now)
        self._start_next(now)

    def _queued_end(self) -> float:
        for kind, value, _ in reversed(self.queue):
            if kind == "move":
                return value
        return self.segment_target if self.segment is not None else self.mpos

    # -- motion -------------------------------------------------------------------------------

    def _rate(self) -> float:
        return min(self.feed if self.feed > 0 else self.settings[110], self.settings[110]) / 60

    def _start_next(self, now: float) -> None:
        if self.segment is not None or self.dwell_until is not None or not self.queue:
            return
        kind, value, _ = self.queue.popleft()
        if kind == "dwell":
            self.dwell_until = now + value / self.scale
            return
        start = self.physical
        goal_physical = value + self.offset
        self.segment = Trapezoid(start, goal_physical, self._rate(), self.settings[120])
        self.segment_t0, self.segment_kind = now, "move"
        self.segment_target, self.segment_start = value, start
        self.state = "Run"
        self.moves_started += 1
        if self.moves_started in self.faults.alarm_on_moves:
            self.alarm_at = now + self.segment.duration / self.scale / 2
        switch = self.switches["X"]
        if self.settings[21] and switch is not None:
            edge = switch.edge(start, 1.0 if goal_physical >= start else -1.0)
            if edge <= abs(goal_physical - start):
                trip = now + self.segment.time_to(edge) / self.scale
                self.alarm_at = trip if self.alarm_at is None else min(self.alarm_at, trip)

    def _home(self, now: float) -> None:
        self._hard_stop(now)
        plan = plan_homing(self.settings, self.physical, self.switches, self.aux,
                           self.homing_build)
        self.segment = plan.plate
        self.segment_t0, self.segment_kind = now, "home"
        self.segment_target, self.segment_start = -self.settings[27], self.physical
        self.homing_alarm = plan.alarm
        self.homing_aux = plan.aux
        self.state = "Home"

    def _end_homing(self, now: float) -> None:
        self.aux = dict(self.homing_aux)
        homed = self.homing_alarm is None
        self.record.append(MoveRecord("home", self.segment_target, self.segment_start,
                                      self.physical, homed))
        if homed:
            pulloff = self.settings[27]
            self.offset = self.physical + pulloff
            self.aux_offset = {k: v + pulloff for k, v in self.aux.items()}
        if self.home_queries:
            self._send(self._status(now), now)
            self.home_queries = 0
        if not homed:
            self._send(f"ALARM:{self.homing_alarm}", now, reply=False)
            self.state = "Alarm"
            self.boot_locked = True
            self.boot_at = now + RESET_BANNER_DELAY_S / self.scale
            return
        self.state = "Idle"
        self._ok("$H", now)

    def _hold(self, now: float) -> None:
        if self.segment is None or self.state != "Run":
            return
        pos, speed = self._physical_at(now)
        sign = 1.0 if self.segment.target >= pos else -1.0
        self.queue.appendleft(("move", self.segment_target, "resume"))
        self.segment = Stop(pos, speed, sign, self.settings[120])
        self.segment_t0 = now
        self.state = "Hold"

    def _resume(self, now: float) -> None:
        if self.state != "Hold":
            return
        if self.segment is not None:
            self.physical, _ = self._physical_at(now)
            self.segment = None
        self.state = "Idle"
        self._start_next(now)
        self._process_lines(now)

    def _status(self, now: float) -> str:
        pos, speed = self._physical_at(now)
        state = self.state
        if state == "Hold":
            state = "Hold:1" if self.segment is not None and now < self.segment_t0 + \
                self.segment.duration / self.scale else "Hold:0"
        mpos = self._on_step(pos - self.offset)
        aux = [self.aux[a] - self.aux_offset[a] for a in "YZ"]
        fields = [state, f"MPos:{mpos:.3f},{aux[0]:.3f},{aux[1]:.3f}", f"FS:{speed * 60:.0f},0"]
        pins = self.pressed(now)
        if pins:
            fields.append(f"Pn:{pins}")
        busy = self.state in BUSY
        if self.wco_counter > 0:
            self.wco_counter -= 1
        else:
            self.wco_counter = 29 if busy else 9
            self.ovr_counter = self.ovr_counter or 1
            fields.append("WCO:0.000,0.000,0.000")
        if self.ovr_counter > 0:
            self.ovr_counter -= 1
        else:
            self.ovr_counter = 19 if busy else 9
            fields.append("Ov:100,100,100")
        return "<" + "|".join(fields) + ">"

    def tick(self, now: float) -> None:
        """Advance motion, homing, dwells, scheduled alarms and delayed output."""
        if self.boot_at is not None and now >= self.boot_at:
            self._boot(now)
        if self.reset_at is not None and self.boot_at is None and now >= self.reset_at:
            self.reset_at = None
            self._soft_reset(now)
        if self.alarm_at is not None and now >= self.alarm_at:
            self._hard_stop(now)
            self.state = "Alarm"
            self.mute = True
            self._send("ALARM:1", now, reply=False)
            self.limit_message_at = now + LIMIT_MESSAGE_DELAY_S / self.scale
        if self.limit_message_at is not None and now >= self.limit_message_at:
            self.limit_message_at = None
            self._send("[MSG:Reset to continue]", now, reply=False)
        seg = self.segment
        if seg is not None and (now - self.segment_t0) * self.scale >= seg.duration:
            self.physical = seg.target
            self.segment = None
            if self.state == "Hold":
                pass
            elif self.segment_kind == "home":
                self._end_homing(now)
            else:
                self.record.append(MoveRecord("move", self.segment_target, self.segment_start,
                                              self.physical, True))
                self.state = "Idle"
                self._start_next(now)
        if self.dwell_until is not None and now >= self.dwell_until:
            self.dwell_until = None
            self._send("ok", now)
            self._start_next(now)
        if self.segment is None and self.dwell_until is None and self.state == "Run":
            self.state = "Idle"
        if self.rx and self.state not in ("Hold", "Home"):
            self._process_lines(now)
        self.outbox.flush(now, self.port)
