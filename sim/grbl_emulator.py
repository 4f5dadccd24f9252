"""A GRBL 1.1 firmware emulator for a one-axis turntable (degrees), behind a pseudo-terminal.

It behaves like the firmware where a driver can tell: a boot banner after the port opens (DTR
reset) with the position reset to 0 and, with homing enabled, an alarm lock; ``ok``/``error:N``
per line, ``ok`` meaning queued; realtime ``?``, ``!``, ``~``, 0x18 and 0x85; a 128-byte
receive buffer that drops what overflows; a planner of 16 blocks; rest-to-rest trapezoidal
motion at ``$110``/``$120`` (GRBL blends junctions; a one-at-a-time driver never sees that);
homing to the switch; ``ALARM:3`` on a reset while moving; a hard limit that leaves the firmware
mute until a soft reset. Time runs ``time_scale`` times faster than the wall clock.

The physical plate angle is kept apart from the machine position (MPos): a reset zeroes MPos
where the plate stands, and only homing ties them together again, as on a real rig.
"""

from __future__ import annotations

import logging
import math
import re
from collections import deque
from dataclasses import dataclass

from sim.faults import Faults, Outbox
from sim.motion import Stop, Trapezoid
from sim.world import World

log = logging.getLogger("lumirig.sim.grbl")

VERSION = "1.1h"
BANNER = f"Grbl {VERSION} ['$' for help]"
RX_BUFFER = 128
PLANNER_BLOCKS = 16
LINE_MAX = 80
DEFAULT_SETTINGS = {
    0: 10.0, 1: 25.0, 2: 0.0, 3: 0.0, 4: 0.0, 5: 0.0, 6: 0.0, 10: 1.0, 11: 0.010,
    12: 0.002, 13: 0.0, 20: 0.0, 21: 0.0, 22: 1.0, 23: 0.0, 24: 1800.0, 25: 7200.0,
    26: 250.0, 27: 1.0, 30: 1000.0, 31: 0.0, 32: 0.0,
    100: 80.0, 101: 250.0, 102: 250.0, 110: 7200.0, 111: 500.0, 112: 500.0,
    120: 180.0, 121: 10.0, 122: 10.0, 130: 100000.0, 131: 200.0, 132: 200.0,
}
WORD = re.compile(r"([A-Z])([-+]?\d*\.?\d+)")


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
    """The firmware; :class:`sim.pty_port.PtyPort` feeds it bytes and time."""

    def __init__(self, world: World, time_scale: float = 1.0, boot_delay_s: float = 0.05,
                 faults: Faults | None = None, homing: bool = True) -> None:
        self.world = world
        self.scale = time_scale
        self.boot_delay_s = boot_delay_s
        self.faults = faults or Faults()
        self.settings = dict(DEFAULT_SETTINGS)
        self.settings[22] = 1.0 if homing else 0.0
        self.port = None
        self.physical = 0.0
        self.offset = 0.0
        self.state = "Sleep"
        self.mute = False
        self.rx = bytearray()
        self.overflows = 0
        self.lines_received = 0
        self.moves_started = 0
        self.queue: deque[tuple[str, float, str]] = deque()
        self.segment: Trapezoid | Stop | None = None
        self.segment_t0 = 0.0
        self.segment_kind = ""
        self.segment_target = 0.0
        self.segment_start = 0.0
        self.alarm_at: float | None = None
        self.pending_ok_after_motion: list[str] = []
        self.dwell_until: float | None = None
        self.outbox = Outbox(self.faults)
        self.boot_at: float | None = None
        self.record: list[MoveRecord] = []
        self.feed = 0.0
        self.absolute = True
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
    def mpos(self) -> float:
        """Machine position (deg) where the axis stands, or last stood."""
        return self.physical - self.offset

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
        """A client opened the port: DTR resets the board, which boots after a delay."""
        self._hard_stop(now)
        self.offset = self.physical
        self.state = "Sleep"
        self.mute = False
        self.rx.clear()
        self.queue.clear()
        self.outbox.clear()
        self.boot_at = now + self.boot_delay_s

    def _boot(self, now: float, after_motion_reset: bool = False) -> None:
        self.boot_at = None
        self.mute = False
        self._send("", now, reply=False)
        self._send(BANNER, now, reply=False)
        if after_motion_reset or self.settings[22]:
            self.state = "Alarm"
            self._send("[MSG:'$H'|'$X' to unlock]", now, reply=False)
        else:
            self.state = "Idle"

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
        self.pending_ok_after_motion.clear()
        self.dwell_until = None
        self.alarm_at = None
        return moving

    def _soft_reset(self, now: float) -> None:
        was_moving = self._hard_stop(now)
        self.rx.clear()
        if was_moving:
            self._send("ALARM:3", now, reply=False)
        self._boot(now, after_motion_reset=was_moving or self.state == "Alarm")

    # -- input --------------------------------------------------------------------------------

    def on_bytes(self, data: bytes, now: float) -> None:
        """Realtime bytes act at once; the rest goes to the 128-byte receive buffer."""
        for byte in data:
            b = bytes([byte])
            if b == b"\x18":
                if self.boot_at is None:
                    self._soft_reset(now)
                continue
            if self.mute or self.boot_at is not None:
                continue
            if b == b"?":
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
                value = self.settings[k]
                text = f"{int(value)}" if value == int(value) and k < 100 else f"{value:.3f}"
                self._send(f"${k}={text}", now, reply=False)
            return self._send("ok", now)
        if line == "$I":
            self._send(f"[VER:{VERSION}.20190825:]", now, reply=False)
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
        m = re.fullmatch(r"\$(\d+)=([-+]?\d*\.?\d+)", line)
        if m:
            key = int(m.group(1))
            if key not in self.settings:
                return self._send("error:3", now)
            if self.state != "Idle" and self.state != "Alarm":
                return self._send("error:8", now)
            self.settings[key] = float(m.group(2))
            return self._send("ok", now)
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
        goal = target if self.absolute else self._queued_end() + target
        self.queue.append(("move", goal, line))
        self._send("ok", now)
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

    def _home(self, now: float) -> None:
        self._hard_stop(now)
        switch = math.ceil(self.physical / 360.0 - 1e-9) * 360.0
        rate = self.settings[25] / 60.0
        self.segment = Trapezoid(self.physical, switch, rate, self.settings[120])
        self.segment_t0, self.segment_kind = now, "home"
        self.segment_target, self.segment_start = 0.0, self.physical
        self.state = "Home"
        self.pending_ok_after_motion.append("home")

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
        pos, _ = self._physical_at(now)
        state = self.state
        if state == "Hold":
            state = "Hold:1" if self.segment is not None and now < self.segment_t0 + \
                self.segment.duration / self.scale else "Hold:0"
        feed = self._rate() * 60 if self.segment is not None else 0
        return f"<{state}|MPos:{pos - self.offset:.3f},0.000,0.000|FS:{feed:.0f},0>"

    def tick(self, now: float) -> None:
        """Advance motion, homing, dwells, scheduled alarms and delayed output."""
        if self.boot_at is not None and now >= self.boot_at:
            self._boot(now)
        if self.alarm_at is not None and now >= self.alarm_at:
            self._hard_stop(now)
            self.state = "Alarm"
            self.mute = True
            self._send("ALARM:1", now, reply=False)
            self._send("[MSG:Reset to continue]", now, reply=False)
        seg = self.segment
        if seg is not None and (now - self.segment_t0) * self.scale >= seg.duration:
            self.physical = seg.target
            self.segment = None
            if self.state == "Hold":
                pass
            elif self.segment_kind == "home":
                self.record.append(MoveRecord("home", 0.0, self.segment_start, self.physical, True))
                self.physical %= 360.0
                self.offset = self.physical
                self.state = "Idle"
                self.pending_ok_after_motion.clear()
                self._send("ok", now)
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
