"""The turntable driver: one GRBL 1.1 axis configured in degrees.

The driver keeps one line outstanding at a time (send, then wait for ``ok``/``error:N``), so the
128-byte receive buffer is never overrun, and it decides that a move has finished from status
reports (``?``), never from ``ok``, which only means "queued". Moves always turn the plate in
the configured approach direction (forward modulo 360 degrees), so every target is approached
from the same side and gear backlash cancels; after a motion the other way (the homing
pull-off, an unwind) the final approach is at least ``backlash_deg`` long. Targets are snapped
to the firmware's step grid (1/``$100``), and the angle reached is what the driver returns.

The plate's zero is the machine origin, MPos 0: with homing on, the switch point (after
``$H`` the plate stands at MPos -``$27``); with homing off, where the plate stood when the
firmware powered up. GRBL has no rotary mode, so positions grow; before they get large enough
to lose float precision in the firmware the driver re-homes, or without homing turns back by
whole turns.

Faults are recovered inside :meth:`GrblTurntable.move_to`: a reply that never came is resolved
from the reported position, an alarm or a reset leads to a soft reset and re-homing (without
homing, an unlock: the firmware keeps counting steps through a soft reset), a port that
vanished is reopened; after each, the move is re-planned from the position the firmware
reports, so a move is never executed twice. Without homing, a firmware that powered up again
(unplugged, power cycled) has lost the plate's zero: that is
:class:`rig.devices.PositionLost`.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

from rig.devices import PositionLost
from rig.errors import LumirigError
from rig.grbl_protocol import (
    BANNER,
    CYCLE_START,
    FEED_HOLD,
    RESET,
    SETTING,
    STATUS_QUERY,
    GrblAlarm,
    GrblError,
    GrblReset,
    Status,
)
from rig.rig_config import Turntable
from rig.transport import LineLink, LinkSettings, LinkTimeout, PortLost, TransportError

log = logging.getLogger("lumirig.turntable")

POLL_S = 0.02
HOMING_POLL_S = 0.25
HOMING_MARGIN = 1.5
MAX_UNWRAPPED_DEG = 3600.0
MOVE_ATTEMPTS = 6
PRINT_DEG = 0.0005
SEARCH_SCALAR = 1.5
LOCATE_SCALAR = 5.0
STOCK_CYCLES = ((2,), (0, 1))
LIMIT_ALARMS = (1, 2)
RESET_TO_CONTINUE = "[MSG:Reset to continue]"
SETTLE_AFTER_RESET_S = 0.2


class TurntableError(LumirigError):
    """The turntable did not do what was asked, after retries."""


def move_time_s(distance: float, rate_per_min: float, accel: float) -> float:
    """Time of a rest-to-rest trapezoidal move of ``distance`` at ``rate_per_min`` (units/min)
    with acceleration ``accel`` (units/s^2), s."""
    v = rate_per_min / 60.0
    d = abs(distance)
    if d * accel < v * v:
        return 2.0 * (d / accel) ** 0.5
    return d / v + v / accel


@dataclass
class MotionSettings:
    """What the firmware reports for the plate's axis: steps per degree ($100), max rate in
    deg/min ($110), acceleration in deg/s^2 ($120), max travel in degrees ($130), homing
    enabled ($22); ``values`` holds every ``$$`` setting."""

    steps_per_deg: float
    max_rate_deg_min: float
    accel_deg_s2: float
    max_travel_deg: float
    homing: bool
    values: dict[int, float]

    @property
    def step_deg(self) -> float:
        """One motor step, deg."""
        return 1.0 / self.steps_per_deg

    @property
    def pulloff_deg(self) -> float:
        """Homing pull-off ($27): after homing the plate stands at MPos minus this."""
        return self.values.get(27, 1.0)

    def on_grid(self, deg: float) -> float:
        """``deg`` rounded to the nearest whole step."""
        return round(deg * self.steps_per_deg) / self.steps_per_deg

    def move_time_s(self, distance_deg: float, feed_deg_min: float) -> float:
        """Time of a rest-to-rest trapezoidal move, s (before any simulation time scale)."""
        return move_time_s(distance_deg, min(feed_deg_min, self.max_rate_deg_min),
                           self.accel_deg_s2)

    def _block_s(self, distances: dict[int, float], rate_per_min: float) -> float:
        """Duration of one homing block moving axis ``i`` by ``distances[i]``: GRBL asks
        ``rate x sqrt(n)`` along the block, capped so that no axis exceeds its ``$11x`` and
        ``$12x``."""
        v = self.values
        distances = {i: d for i, d in distances.items() if d > 0}
        if not distances:
            return 0.0
        length = math.sqrt(sum(d * d for d in distances.values()))
        speed, accel = rate_per_min * math.sqrt(len(distances)), math.inf
        for i, d in distances.items():
            speed = min(speed, v.get(110 + i, 500.0) * length / d)
            accel = min(accel, v.get(120 + i, 10.0) * length / d)
        return move_time_s(length, speed, accel)

    def homing_time_s(self, axis: int = 0) -> float:
        """Longest homing cycle the settings allow, s, for either build a turntable may have:
        the stock one (Z, then X and Y together) or one that homes the plate's ``axis``
        alone. Each cycle searches 1.5 x its largest ``$13x`` at ``$25``, pulls off ``$27``
        at ``$25``, locates within 5 x ``$27`` at ``$24``, pulls off again, with the debounce
        delay ``$26`` after every phase; a multi-axis block is as slow as its slowest axis
        allows."""
        v = self.values
        seek, feed, pulloff = v.get(25, 500.0), v.get(24, 25.0), v.get(27, 1.0)

        def cycle(axes: tuple[int, ...]) -> float:
            search = SEARCH_SCALAR * max(v.get(130 + i, 200.0) for i in axes)
            return (self._block_s({i: search for i in axes}, seek)
                    + 2 * self._block_s({i: pulloff for i in axes}, seek)
                    + self._block_s({i: LOCATE_SCALAR * pulloff for i in axes}, feed)
                    + 4 * v.get(26, 250.0) / 1000.0)

        return max(sum(cycle(c) for c in STOCK_CYCLES), cycle((axis,)))


class GrblTurntable:
    """Turntable on a GRBL board, reached through a :class:`LineLink`."""

    def __init__(self, config: Turntable, name: str = "turntable") -> None:
        self.config = config
        self.device = f"{name} ({name}.port {config.port})"
        self.link = LineLink(LinkSettings(config.port, config.baudrate, self.device,
                                          config.reconnect_attempts, config.reconnect_delay_s))
        self.axis = config.axis
        self.version: str | None = None
        self.motion: MotionSettings | None = None
        self.last_status: Status | None = None
        self.messages: list[str] = []
        self.zero: str | None = None
        self._replies: deque[str] = deque()
        self._last_dir = 0.0
        self._known: tuple[float, bool] | None = None
        self._limit_alarm = False

    # -- connection ---------------------------------------------------------------------------

    def connect(self) -> None:
        """Open the port, wait for the boot banner, read and check the settings, home if
        configured (or, without homing, take the plate's zero as where it stands)."""
        self.open()
        try:
            self.check_settings()
            self._ready()
        except LumirigError:
            self.link.close()
            raise

    def open(self) -> None:
        """Open the port and read the settings, nothing more (``devices configure``)."""
        self.link.open()
        try:
            self._boot()
        except TransportError:
            self.link.close()
            raise

    def close(self) -> None:
        """Close the port."""
        self.link.close()

    def _boot(self) -> None:
        """After opening (a DTR reset on most boards) or a reset: banner, then settings."""
        self._replies.clear()
        timeout = self.config.connect_timeout_s
        if not self._wait_banner(timeout):
            self.link.write(RESET)
            if not self._wait_banner(timeout):
                seen = "; received " + repr(self.messages[-3:]) if self.messages else ""
                raise TransportError(
                    f"{self.device}: no GRBL banner within {timeout} s after opening and "
                    "within as long again after a soft reset; is a GRBL board on this port, "
                    f"at turntable.baudrate {self.config.baudrate}?{seen}"
                )
        self.motion = self._read_settings()

    def _ready(self) -> None:
        """After boot: home, or unlock after a reset in motion, or stop on a lost position."""
        assert self.motion is not None
        status = self.status()
        if self.config.homing:
            if status.state == "Alarm":
                self.home()
                status = self.status()
        else:
            lost = self._known is not None and not self._same_place(status)
            if lost:
                raise PositionLost(
                    f"{self.device}: the firmware restarted (power cycle, unplug or reset) "
                    f"with homing off, so it no longer knows where the plate stands (it now "
                    f"reports {self.angle_of(status):.3f} deg, last known "
                    f"{self._known[0] % 360.0:.3f} deg). Nothing taken is lost: turn the "
                    "plate back to its zero mark, power-cycle the turntable controller, and "
                    "rerun the same command to resume"
                )
            if status.state == "Alarm":
                if "ALARM:3" not in self.messages[-4:]:
                    raise TurntableError(
                        f"{self.device}: the firmware is in alarm after boot and "
                        "turntable.homing is off; see its messages "
                        f"{self.messages[-3:]!r}, clear the cause and reset it"
                    )
                log.warning("%s: reset while moving with homing off: unlocking; the step count "
                            "survives a soft reset, but steps lost in the sudden stop are not "
                            "seen without a homing switch", self.device)
                self.unlock()
                status = self.status()
            if self.zero is None:
                self.zero = "power-up"
                self._last_dir = 0.0
        self._known = (status.mpos[self.axis_index], status.state == "Idle")
        self.command("G90", attempts=3)

    def _lines_until(self, timeout_s: float) -> Iterator[str]:
        """The lines that arrive within ``timeout_s``; stops early when the caller does."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                yield self.link.read_line(max(0.01, deadline - time.monotonic()))
            except LinkTimeout:
                return

    def _wait_message(self, text: str, timeout_s: float) -> bool:
        """Read until the push message ``text`` (True) or the timeout (False)."""
        for line in self._lines_until(timeout_s):
            if line:
                self.messages.append(line)
            if line == text:
                self._limit_alarm = False
                return True
        return False

    def _same_place(self, status: Status) -> bool:
        assert self._known is not None
        mpos, idle = self._known
        return idle and abs(status.mpos[self.axis_index] - mpos) < self.tolerance_deg

    def _wait_banner(self, timeout_s: float) -> bool:
        """Read until the GRBL banner; lines before it (a settings dump after error:7, an
        ``ALARM:3`` before the banner of a reset in motion) are kept in :attr:`messages`."""
        for line in self._lines_until(timeout_s):
            m = BANNER.match(line)
            if m:
                self.version = m.group(1)
                self._replies.clear()
                self._limit_alarm = False
                return True
            if line:
                self.messages.append(line)
        return False

    def _read_settings(self) -> MotionSettings:
        """``$$``, read again if a banner comes first: a reset sent while the board was
        still booting may land after the first banner, at any time."""
        for attempt in range(3):
            try:
                return self._read_settings_once()
            except GrblReset:
                log.info("%s: the firmware reset again while booting; reading the settings "
                         "anew", self.device)
                # A `$$` sent before that reset may still be answered after its banner.
                self.messages += [line for line in self.link.drain(SETTLE_AFTER_RESET_S)
                                  if line.startswith(("ALARM:", "["))]
            except LinkTimeout:
                if attempt == 2:
                    raise
                self.link.drain(self.config.timeout_s)
        return self._read_settings_once()

    def _read_settings_once(self) -> MotionSettings:
        self.link.send_line("$$")
        values: dict[int, float] = {}
        while True:
            line = self._next_line(self.config.timeout_s)
            m = SETTING.match(line)
            if m:
                values[int(m.group(1))] = float(m.group(2))
            elif line == "ok":
                break
            elif line.startswith("error:"):
                raise GrblError(self.device, int(line[6:]), "$$")
        axis = "XYZ".index(self.axis)
        try:
            return MotionSettings(
                steps_per_deg=values[100 + axis],
                max_rate_deg_min=values[110 + axis],
                accel_deg_s2=values[120 + axis],
                max_travel_deg=values[130 + axis],
                homing=bool(values.get(22, 0)),
                values=values,
            )
        except KeyError as exc:
            raise TransportError(f"{self.device}: $$ did not list setting ${exc.args[0]}") from None

    def differences(self) -> list[tuple[int, float, float | None]]:
        """Settings ``turntable.firmware`` asks for that the firmware holds otherwise:
        ``(number, wanted, found)``, found None where ``$$`` lacks it."""
        assert self.motion is not None
        found = self.motion.values
        return [(k, v, found.get(k)) for k, v in sorted(self.config.firmware_settings().items())
                if found.get(k) is None or abs(found[k] - v) > 1e-6 * max(1.0, abs(v))]

    def check_settings(self) -> None:
        """Refuse firmware settings that differ from ``turntable.firmware`` or contradict the
        rig config (homing asked with ``$22=0``, status reports without MPos)."""
        assert self.motion is not None
        problems = [f"${k}={found} (turntable.firmware wants {want:g})"
                    for k, want, found in self.differences()]
        values = self.motion.values
        if self.config.homing and not self.motion.homing:
            problems.append("$22=0 (homing disabled) while turntable.homing is true")
        if values.get(20, 0):
            problems.append("$20=1: soft limits cannot work on a turntable, whose forward-only "
                            f"moves leave their space [-$13{self.axis_index}, 0] (set $20=0)")
        if values.get(21, 0) and self.config.homing:
            problems.append("$21=1: hard limits with the plate's once-per-turn homing switch stop "
                            "every turn that passes it in ALARM:1 (set $21=0)")
        if int(values.get(10, 1)) & 1 == 0:
            problems.append(f"$10={int(values[10])}: status reports give WPos, the driver reads "
                            "MPos (set $10=1)")
        if problems:
            blank = any(m.startswith("error:7") for m in self.messages)
            why = (" The firmware said error:7 at boot: its EEPROM was blank or corrupt and "
                   "it restored its factory defaults." if blank else "")
            raise TurntableError(
                f"{self.device}: the firmware's settings do not match the rig config: "
                f"{'; '.join(problems)}.{why} Run `lumirig devices configure RIG --write` to "
                "write the rig config's settings, or change the rig config"
            )

    def write_settings(self) -> list[int]:
        """Write every setting in :meth:`differences` (``$N=V``), then read ``$$`` again;
        returns the numbers written."""
        written = []
        # $22 first: GRBL refuses $20=1 while homing is off (error:10), and $22=0 clears $20.
        for key, want, _ in sorted(self.differences(), key=lambda d: d[0] != 22):
            self.command(f"${key}={want:.6f}".rstrip("0").rstrip("."), attempts=3)
            written.append(key)
        self.motion = self._read_settings()
        return written

    # -- line protocol ------------------------------------------------------------------------

    def _next_line(self, timeout_s: float) -> str:
        """The next line that is a response; pushes are handled (alarms and resets raise)."""
        if self._replies:
            return self._replies.popleft()
        deadline = time.monotonic() + timeout_s
        while True:
            line = self.link.read_line(max(0.0, deadline - time.monotonic()))
            if not line:
                continue
            kind = self._push(line)
            if kind is None:
                return line

    def _push(self, line: str) -> str | None:
        """Handle a push message; returns its kind, or None if the line is a response."""
        if line.startswith("ALARM:"):
            try:
                code = int(line[6:])
            except ValueError:
                return "garbage"
            self.messages.append(line)
            self._limit_alarm = code in LIMIT_ALARMS
            raise GrblAlarm(self.device, code)
        if BANNER.match(line):
            self._replies.clear()  # replies before a reset answer nothing sent after it
            self._limit_alarm = False
            raise GrblReset(f"{self.device}: the firmware reset unexpectedly ({line!r})")
        if line.startswith("<"):
            status = Status.parse(line)
            if status is not None:
                self.last_status = status
                return "status"
            return "garbage"
        if line.startswith("["):
            self.messages.append(line)
            if line == RESET_TO_CONTINUE:
                self._limit_alarm = False
            log.info("%s: %s", self.device, line)
            return "message"
        if line == "ok" or line.startswith("error:") or SETTING.match(line):
            return None
        log.warning("%s: ignoring unexpected bytes %r", self.device, line)
        return "garbage"

    def command(self, line: str, timeout_s: float | None = None, attempts: int = 1) -> None:
        """Send one line and wait for its ``ok``; ``error:N`` raises :class:`GrblError`.

        If no reply comes in time, late replies are awaited for one more timeout and counted
        for this line, so they cannot be taken for the next line's reply. Lines that may be
        repeated safely (modes, settings) are resent up to ``attempts`` times.
        """
        timeout = self.config.timeout_s if timeout_s is None else timeout_s
        for attempt in range(attempts):
            self._replies.clear()  # one line outstanding: what came before answers nothing now
            self.link.send_line(line)
            try:
                reply = self._next_line(timeout)
            except LinkTimeout:
                reply = self._late_reply(timeout)
                if reply is None:
                    if attempt + 1 == attempts:
                        raise
                    continue
            if reply.startswith("error:"):
                raise GrblError(self.device, int(reply[6:]), line)
            return

    def _late_reply(self, wait_s: float) -> str | None:
        try:
            return self._next_line(wait_s)
        except LinkTimeout:
            return None

    def status(self, timeout_s: float | None = None, attempts: int = 3) -> Status:
        """Ask for a status report (``?``, answered even while lines wait in the buffer)."""
        timeout = self.config.timeout_s if timeout_s is None else timeout_s
        for _ in range(attempts):
            self.last_status = None
            self.link.write(STATUS_QUERY)
            for kind in self._scan(timeout):
                if kind == "status":
                    return self.last_status
            # A late report must not answer the next query: let it arrive and drop it.
            for _ in self._scan(timeout):
                pass
        raise LinkTimeout(f"{self.device}: no status report after {attempts} queries")

    def _scan(self, duration_s: float) -> Iterator[str | None]:
        """Read lines for ``duration_s``, handling pushes (alarms and resets raise) and keeping
        replies to lines in flight; yields each line's kind (None for a reply)."""
        deadline = time.monotonic() + duration_s
        while time.monotonic() < deadline:
            try:
                line = self.link.read_line(max(0.0, deadline - time.monotonic()))
            except LinkTimeout:
                return
            kind = self._push(line)
            if kind is None and (line == "ok" or line.startswith("error:")):
                self._replies.append(line)
            yield kind

    # -- motion -------------------------------------------------------------------------------

    @property
    def axis_index(self) -> int:
        """Index of the turntable's axis in status positions (X 0, Y 1, Z 2)."""
        return "XYZ".index(self.axis)

    @property
    def tolerance_deg(self) -> float:
        """Largest accepted difference of reported and target angle: the configured
        tolerance, but never below half a step plus the 3-decimal print rounding."""
        step = self.motion.step_deg if self.motion is not None else 0.0
        return max(self.config.position_tolerance_deg, 0.5 * step + PRINT_DEG)

    def angle_of(self, status: Status) -> float:
        """The plate angle in [0, 360) degrees of a status report (MPos 0 is the zero)."""
        return status.mpos[self.axis_index] % 360.0

    def where(self) -> tuple[float, bool]:
        """The plate angle in [0, 360) degrees now, and whether the firmware reports Idle."""
        status = self.status()
        return self.angle_of(status), status.state == "Idle"

    def position_deg(self) -> float:
        """The plate angle in [0, 360) degrees, from the firmware's machine position."""
        return self.angle_of(self.status())

    def _homed_at(self, status: Status) -> bool:
        assert self.motion is not None
        return status.state == "Idle" and abs(
            status.mpos[self.axis_index] + self.motion.pulloff_deg) < self.tolerance_deg

    def home(self) -> None:
        """Run the homing cycle ($H); the plate stands at MPos -``$27`` afterwards.

        GRBL sends no status report while homing: queued ``?`` get one ``<Home|...>`` just
        before the ``ok``. The driver waits for the ``ok`` within the longest cycle the homing
        settings allow, polling ``?`` only so that a lost ``ok`` shows (a ``<Home|...>`` or an
        Idle report at the homed position with no ``ok`` after it).
        """
        assert self.motion is not None
        before = self.status()
        if self._homed_at(before) and self.zero == "homed":
            return
        budget = self.motion.homing_time_s(self.axis_index) * HOMING_MARGIN \
            + self.config.timeout_s
        deadline = time.monotonic() + budget
        self._replies.clear()
        self.link.send_line("$H")
        ended: float | None = None
        next_poll = time.monotonic() + HOMING_POLL_S
        try:
            while True:
                if self._replies:
                    reply = self._replies.popleft()
                    if reply.startswith("error:"):
                        raise GrblError(self.device, int(reply[6:]), "$H")
                    break
                now = time.monotonic()
                if ended is not None and now > ended + self.config.timeout_s:
                    if not self._homed_at(self.status()):
                        raise TurntableError(f"{self.device}: homing ended without ok and the "
                                             "plate is not at the homed position")
                    log.warning("%s: homing finished but its ok was lost", self.device)
                    break
                if now > deadline:
                    raise TurntableError(
                        f"{self.device}: homing did not finish within {budget:.1f} s (the "
                        "longest cycle $25, $24, $26, $27 and $130-$132 allow, with margin)")
                if now >= next_poll and ended is None:
                    self.link.write(STATUS_QUERY)
                    next_poll = now + HOMING_POLL_S
                for kind in self._scan(POLL_S * 2):
                    if kind == "status" and ended is None and (
                            self.last_status.state == "Home" or self._homed_at(self.last_status)):
                        ended = time.monotonic()
        except GrblAlarm as exc:
            self._wait_banner(self.config.connect_timeout_s)
            raise TurntableError(self._homing_failure(exc, before)) from exc
        self.zero = "homed"
        self._last_dir = -1.0
        self._known = (-self.motion.pulloff_deg, True)

    def _homing_failure(self, alarm: GrblAlarm, before: Status) -> str:
        """What a failed ``$H`` says: which axes besides the plate's the cycle moved (a stock
        build homes Z, then X and Y, and stops in ALARM:9 where no switch is wired), or the
        plate's own switch settings to check."""
        plate = self.axis
        try:
            after = self.status()
        except LumirigError:
            after = None
        moved = {} if after is None else {
            a: after.mpos[i] - before.mpos[i] for i, a in enumerate("XYZ")
            if i < min(len(after.mpos), len(before.mpos)) and a != plate
            and abs(after.mpos[i] - before.mpos[i]) > 0.5}
        if alarm.code == 9 and moved:
            still = (f"; the plate's axis {plate} did not move"
                     if after is not None and abs(after.mpos[self.axis_index]
                                                  - before.mpos[self.axis_index]) < 0.5 else "")
            return (
                f"{self.device}: homing failed: {alarm}. The cycle also moved "
                + ", ".join(f"{a} by {d:+.3f}" for a, d in sorted(moved.items()))
                + f"{still}: the firmware homes axes that have no switch. A stock GRBL 1.1 "
                "build homes Z first, then X and Y together (HOMING_CYCLE_0 and "
                "HOMING_CYCLE_1 in config.h); a one-switch turntable needs GRBL built with "
                f"`#define HOMING_CYCLE_0 (1<<{plate}_AXIS)` and no other HOMING_CYCLE "
                "lines, or switches on those axes (see the README's real-rig section)")
        return (f"{self.device}: homing failed: {alarm}. Check the switch and its wiring, "
                f"$23 (homing direction), $27 (pull-off) and $13{self.axis_index} (search "
                "distance)")

    def unlock(self) -> None:
        """Clear an alarm without homing ($X): only if the position is known to be right."""
        self.command("$X")

    def feed_hold(self) -> None:
        """Decelerate and pause motion (realtime ``!``)."""
        self.link.write(FEED_HOLD)

    def resume(self) -> None:
        """Resume after a feed hold (realtime ``~``)."""
        self.link.write(CYCLE_START)

    def soft_reset(self) -> None:
        """Reset the firmware (0x18) and go through boot again: re-home if homing is on and it
        comes up locked; without homing, unlock after a reset in motion.

        After a limit alarm GRBL discards a reset that comes before its ``[MSG:Reset to
        continue]``, so the driver waits for that message first, and sends the reset once more
        if no banner follows."""
        self._replies.clear()
        if self._limit_alarm:
            self._wait_message(RESET_TO_CONTINUE, self.config.connect_timeout_s)
        for attempt in range(2):
            self.link.write(RESET)
            if self._wait_banner(self.config.connect_timeout_s):
                break
            log.warning("%s: no banner after a soft reset%s", self.device,
                        "; sending it again" if attempt == 0 else "")
        else:
            raise TransportError(f"{self.device}: no banner after two soft resets, "
                                 f"{self.config.connect_timeout_s} s apart; its last messages "
                                 f"{self.messages[-3:]!r}")
        self.motion = self._read_settings()
        status = self.status()
        self._known = (status.mpos[self.axis_index], True)
        self._ready()

    def wait_idle(self, timeout_s: float) -> Status:
        """Poll status until the firmware reports Idle; returns that status."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.status()
            if status.state == "Idle":
                self._known = (status.mpos[self.axis_index], True)
                return status
            if status.state == "Alarm":
                raise TurntableError(f"{self.device}: the firmware went into alarm while moving")
            if time.monotonic() > deadline:
                raise TurntableError(
                    f"{self.device}: still {status.state} after {timeout_s:.1f} s"
                )
            time.sleep(POLL_S)

    def _target(self, current: float, angle_deg: float) -> float:
        """Machine position of ``angle_deg`` reached by turning in the approach direction,
        on the step grid."""
        assert self.motion is not None
        sign = 1.0 if self.config.approach == "positive" else -1.0
        delta = (sign * (angle_deg % 360.0 - current)) % 360.0
        target = self.motion.on_grid(current + sign * delta)
        if abs(target - current) < 0.5 * self.motion.step_deg + PRINT_DEG:
            return current
        if 360.0 - delta < 0.5 * self.motion.step_deg:
            return current
        return target

    def move_to(self, angle_deg: float) -> float:
        """Turn the plate to ``angle_deg`` (snapped to the step grid) and wait until it has
        settled there.

        Returns the angle the firmware reports, in [0, 360). Transient faults are recovered
        (see the module docstring); after :data:`MOVE_ATTEMPTS` failures a
        :class:`TurntableError` is raised; :class:`PositionLost` at once.
        """
        last: Exception | None = None
        for _ in range(MOVE_ATTEMPTS):
            try:
                return self._move_once(angle_deg)
            except (GrblAlarm, GrblReset) as exc:
                last = exc
                log.warning("%s: %s; resetting", self.device, exc)
                self._recover_reset()
            except PortLost as exc:
                last = exc
                log.warning("%s: %s; reconnecting", self.device, exc)
                self._recover_port()
            except LinkTimeout as exc:
                last = exc
                log.warning("%s: %s; checking state", self.device, exc)
        raise TurntableError(f"{self.device}: move to {angle_deg} deg failed: {last}")

    def _recover_reset(self) -> None:
        try:
            self.soft_reset()
        except PortLost:
            self._recover_port()

    def _recover_port(self) -> None:
        self.link.reconnect()
        self._boot()
        self._ready()

    def _go(self, target: float, current: float) -> Status:
        """One move to machine position ``target`` and the wait for it."""
        timeout = self._move_timeout(target - current)
        self._known = (current, False)
        try:
            self.command(f"G1 {self.axis}{target:.4f} F{self.config.feed_deg_min:.1f}")
        except LinkTimeout:
            log.warning("%s: no reply to the move; following the reported position",
                        self.device)
        status = self.wait_idle(timeout)
        self._last_dir = 1.0 if target > current else -1.0
        reached = status.mpos[self.axis_index]
        if abs(reached - target) >= self.tolerance_deg:
            raise LinkTimeout(f"{self.device}: stopped at {reached:.4f} deg, expected "
                              f"{target:.4f}")
        return status

    def _move_once(self, angle_deg: float) -> float:
        assert self.motion is not None
        status = self.status()
        if status.state == "Alarm":
            raise GrblReset(f"{self.device}: the firmware is locked in alarm; resetting")
        if status.state != "Idle":
            status = self.wait_idle(self._move_timeout(360.0))
        current = status.mpos[self.axis_index]
        sign = 1.0 if self.config.approach == "positive" else -1.0
        if abs(current) > MAX_UNWRAPPED_DEG:
            if self.config.homing:
                self.home()
                current = self.status().mpos[self.axis_index]
            else:
                turns = round(current / 360.0)
                back = self.motion.on_grid(
                    current - turns * 360.0 - sign * self.config.backlash_deg)
                current = self._go(back, current).mpos[self.axis_index]
        target = self._target(current, angle_deg)
        if target != current and self._last_dir != sign and \
                abs(target - current) < self.config.backlash_deg:
            back = self.motion.on_grid(target - sign * self.config.backlash_deg)
            current = self._go(back, current).mpos[self.axis_index]
        if target != current:
            self._go(target, current)
        if self.config.settle_s > 0:
            time.sleep(self.config.settle_s)
        return self.position_deg()

    def _move_timeout(self, distance_deg: float) -> float:
        assert self.motion is not None
        return self.motion.move_time_s(distance_deg, self.config.feed_deg_min) * 2.0 + 2.0
