"""The turntable driver: one GRBL 1.1 axis configured in degrees.

The driver keeps one line outstanding at a time (send, then wait for ``ok``/``error:N``), so the
128-byte receive buffer is never overrun, and it decides that a move has finished from status
reports (``?``), never from ``ok``, which only means "queued". Moves always turn the plate in
the configured approach direction (forward modulo 360 degrees), so every target is approached
from the same side and gear backlash cancels; GRBL has no rotary mode, so positions grow and
the driver re-homes before they get large enough to lose float precision in the firmware.

Faults are recovered inside :meth:`GrblTurntable.move_to`: a reply that never came is resolved
from the reported position, an alarm or a reset leads to a soft reset and re-homing, a port
that vanished is reopened; after each, the move is re-planned from the position the firmware
reports, so a move is never executed twice.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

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
MAX_UNWRAPPED_DEG = 3600.0
MOVE_ATTEMPTS = 6


class TurntableError(LumirigError):
    """The turntable did not do what was asked, after retries."""


@dataclass
class MotionSettings:
    """What the firmware reports: steps per degree ($100), max rate in deg/min ($110),
    acceleration in deg/s^2 ($120), max travel in degrees ($130), homing enabled ($22)."""

    steps_per_deg: float
    max_rate_deg_min: float
    accel_deg_s2: float
    max_travel_deg: float
    homing: bool

    def move_time_s(self, distance_deg: float, feed_deg_min: float) -> float:
        """Time of a rest-to-rest trapezoidal move, s (before any simulation time scale)."""
        v = min(feed_deg_min, self.max_rate_deg_min) / 60.0
        a = self.accel_deg_s2
        d = abs(distance_deg)
        if d * a < v * v:
            return 2.0 * (d / a) ** 0.5
        return d / v + v / a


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
        self._replies: deque[str] = deque()

    # -- connection ---------------------------------------------------------------------------

    def connect(self) -> None:
        """Open the port, wait for the boot banner, read settings, home if configured."""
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
        """After opening (a DTR reset on most boards) or a reset: banner, settings, state."""
        self._replies.clear()
        half = self.config.connect_timeout_s / 2
        if not self._wait_banner(half):
            self.link.write(RESET)
            if not self._wait_banner(half):
                seen = "; received " + repr(self.messages[-3:]) if self.messages else ""
                raise TransportError(
                    f"{self.device}: no GRBL banner within {self.config.connect_timeout_s} s "
                    "after opening and after a soft reset; is a GRBL board on this port, at "
                    f"turntable.baudrate {self.config.baudrate}?{seen}"
                )
        self.link.drain(0.05)
        self.motion = self._read_settings()
        status = self.status()
        if status.state == "Alarm":
            if self.config.homing and self.motion.homing:
                self.home()
            else:
                raise TurntableError(
                    f"{self.device}: the firmware is in alarm after boot and turntable.homing "
                    "is off; home or unlock the machine first"
                )
        self.command("G90", attempts=3)

    def _wait_banner(self, timeout_s: float) -> bool:
        """Read until the GRBL banner; lines before it (a settings dump after error:7, noise
        while the board boots) are kept in :attr:`messages`."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.link.read_line(max(0.01, deadline - time.monotonic()))
            except LinkTimeout:
                return False
            m = BANNER.match(line)
            if m:
                self.version = m.group(1)
                return True
            if line:
                self.messages.append(line)
        return False

    def _read_settings(self) -> MotionSettings:
        for attempt in range(3):
            try:
                return self._read_settings_once()
            except LinkTimeout:
                if attempt == 2:
                    raise
                self.link.drain(self.config.timeout_s)
        raise AssertionError("unreachable")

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
            )
        except KeyError as exc:
            raise TransportError(f"{self.device}: $$ did not list setting ${exc.args[0]}") from None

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
            raise GrblAlarm(self.device, code)
        if BANNER.match(line):
            raise GrblReset(f"{self.device}: the firmware reset unexpectedly ({line!r})")
        if line.startswith("<"):
            status = Status.parse(line)
            if status is not None:
                self.last_status = status
                return "status"
            return "garbage"
        if line.startswith("["):
            self.messages.append(line)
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
        repeated safely (modes, settings, homing) are resent up to ``attempts`` times.
        """
        timeout = self.config.timeout_s if timeout_s is None else timeout_s
        for attempt in range(attempts):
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

    def position_deg(self) -> float:
        """The plate angle in [0, 360) degrees, from the firmware's machine position."""
        return self.status().mpos[self.axis_index] % 360.0

    def home(self) -> None:
        """Run the homing cycle ($H); the plate is at 0 degrees afterwards.

        GRBL answers ``ok`` only when homing has finished; the driver polls status meanwhile,
        so a lost ``ok`` is recognised from the firmware standing Idle at 0.
        """
        assert self.motion is not None
        timeout = self.motion.move_time_s(360.0, self.motion.max_rate_deg_min) * 3 + 5.0
        self.link.send_line("$H")
        deadline = time.monotonic() + timeout
        idle_polls = 0
        while time.monotonic() < deadline:
            status = self.status()
            if self._replies:
                reply = self._replies.popleft()
                if reply.startswith("error:"):
                    raise GrblError(self.device, int(reply[6:]), "$H")
                return
            idle = status.state == "Idle" and abs(status.mpos[self.axis_index]) < 1e-6
            idle_polls = idle_polls + 1 if idle else 0
            if idle_polls * POLL_S > self.config.timeout_s:
                log.warning("%s: homing finished but its ok was lost", self.device)
                return
            time.sleep(POLL_S)
        raise TurntableError(f"{self.device}: homing did not finish within {timeout:.1f} s")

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
        """Reset the firmware (0x18) and go through boot again (home if it comes up locked)."""
        self.link.write(RESET)
        self._replies.clear()
        if not self._wait_banner(self.config.connect_timeout_s):
            raise TransportError(f"{self.device}: no banner after a soft reset")
        self.link.drain(0.05)
        if self.status().state == "Alarm":
            self.home()
        self.command("G90", attempts=3)

    def wait_idle(self, timeout_s: float) -> Status:
        """Poll status until the firmware reports Idle; returns that status."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.status()
            if status.state == "Idle":
                return status
            if status.state == "Alarm":
                raise TurntableError(f"{self.device}: the firmware went into alarm while moving")
            if time.monotonic() > deadline:
                raise TurntableError(
                    f"{self.device}: still {status.state} after {timeout_s:.1f} s"
                )
            time.sleep(POLL_S)

    def _target(self, current: float, angle_deg: float) -> float:
        """Machine position of ``angle_deg`` reached by turning in the approach direction."""
        angle = angle_deg % 360.0
        tol = self.config.position_tolerance_deg
        if self.config.approach == "positive":
            delta = (angle - current) % 360.0
            return current if delta < tol or 360.0 - delta < tol else current + delta
        delta = (current - angle) % 360.0
        return current if delta < tol or 360.0 - delta < tol else current - delta

    def move_to(self, angle_deg: float) -> float:
        """Turn the plate to ``angle_deg`` and wait until it has settled there.

        Returns the angle the firmware reports, in [0, 360). Transient faults are recovered
        (see the module docstring); after :data:`MOVE_ATTEMPTS` failures a
        :class:`TurntableError` is raised.
        """
        last: Exception | None = None
        for _ in range(MOVE_ATTEMPTS):
            try:
                return self._move_once(angle_deg)
            except (GrblAlarm, GrblReset) as exc:
                last = exc
                log.warning("%s: %s; resetting and re-homing", self.device, exc)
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

    def _move_once(self, angle_deg: float) -> float:
        assert self.motion is not None
        status = self.status()
        if status.state == "Alarm":
            raise GrblReset(f"{self.device}: the firmware is locked in alarm; re-homing")
        if status.state != "Idle":
            status = self.wait_idle(self._move_timeout(360.0))
        current = status.mpos[self.axis_index]
        if abs(current) > MAX_UNWRAPPED_DEG:
            self.home()
            current = self.status().mpos[self.axis_index]
        target = self._target(current, angle_deg)
        tol = self.config.position_tolerance_deg
        if abs(target - current) >= tol:
            timeout = self._move_timeout(target - current)
            try:
                self.command(f"G1 {self.axis}{target:.4f} F{self.config.feed_deg_min:.1f}")
            except LinkTimeout:
                log.warning("%s: no reply to the move; following the reported position",
                            self.device)
            status = self.wait_idle(timeout)
            reached = status.mpos[self.axis_index]
            if abs(reached - target) >= tol:
                raise LinkTimeout(
                    f"{self.device}: stopped at {reached:.4f} deg, expected {target:.4f}"
                )
        if self.config.settle_s > 0:
            time.sleep(self.config.settle_s)
        return self.status().mpos[self.axis_index] % 360.0

    def _move_timeout(self, distance_deg: float) -> float:
        assert self.motion is not None
        return self.motion.move_time_s(distance_deg, self.config.feed_deg_min) * 2.0 + 2.0
