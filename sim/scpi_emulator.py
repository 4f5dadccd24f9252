"""An emulated multi-channel LED driver speaking SCPI, behind a pseudo-terminal.

Commands (case-insensitive, short or long forms): ``*IDN?``, ``*RST``, ``*CLS``, ``*OPC?``,
``SYST:ERR?``, ``SOUR<n>:CURR <A>`` / ``?``, ``SOUR<n>:CURR:LIM <A>`` / ``?``,
``OUTP<n> ON|OFF|1|0`` / ``?``. Settings are silent; errors go to a queue of at most 16 entries
read with ``SYST:ERR?`` (``-113`` undefined header, ``-222`` data out of range, ``-224``
illegal parameter value, ``-350`` queue overflow). Channel states are written to the shared
world, so the simulated camera sees which LEDs are lit.
"""

from __future__ import annotations

import re

from sim.faults import Faults, Outbox
from sim.world import World

IDENTITY = "LUMIRIG,LED8-SIM,SN000001,1.0"
QUEUE_MAX = 16
HARD_LIMIT_A = 2.0
ERRORS = {
    -113: "Undefined header",
    -222: "Data out of range",
    -224: "Illegal parameter value",
    -350: "Queue overflow",
}
CURR = re.compile(r"^SOUR(?:CE)?(\d+):CURR(?:ENT)?(:LIM(?:IT)?)?(\?)?(?:\s+(\S+))?$")
OUTP = re.compile(r"^OUTP(?:UT)?(\d+)(\?)?(?:\s+(\S+))?$")


class ScpiEmulator:
    """The LED driver; :class:`sim.pty_port.PtyPort` feeds it bytes and time."""

    def __init__(self, world: World, channels: int = 8, faults: Faults | None = None,
                 identity: str = IDENTITY) -> None:
        self.world = world
        self.channels = channels
        self.faults = faults or Faults()
        self.identity = identity
        self.port = None
        self.rx = bytearray()
        self.errors: list[int] = []
        self.limit = dict.fromkeys(range(1, channels + 1), HARD_LIMIT_A)
        self.outbox = Outbox(self.faults)
        self.commands: list[str] = []
        self._reset()

    def _reset(self) -> None:
        with self.world.lock:
            for ch in range(1, self.channels + 1):
                self.world.led_current_a[ch] = 0.0
                self.world.led_on[ch] = False

    def _error(self, code: int) -> None:
        if len(self.errors) >= QUEUE_MAX:
            self.errors[-1] = -350
        else:
            self.errors.append(code)

    def _reply(self, text: str, now: float) -> None:
        self.outbox.reply(text.encode() + b"\n", now)

    def on_open(self, now: float) -> None:
        """Opening the port does not reset this device; stale input is discarded."""
        self.rx.clear()
        self.outbox.clear()

    def on_bytes(self, data: bytes, now: float) -> None:
        """Collect bytes into lines and execute each."""
        self.rx.extend(data)
        while b"\n" in self.rx:
            idx = self.rx.index(b"\n")
            line = bytes(self.rx[:idx]).decode("ascii", "replace").strip()
            del self.rx[: idx + 1]
            if line:
                self.commands.append(line)
                self._execute(line.upper(), now)

    def _channel(self, text: str) -> int | None:
        ch = int(text)
        if not 1 <= ch <= self.channels:
            self._error(-224)
            return None
        return ch

    def _execute(self, line: str, now: float) -> None:
        if line == "*IDN?":
            return self._reply(self.identity, now)
        if line == "*OPC?":
            return self._reply("1", now)
        if line == "*RST":
            return self._reset()
        if line == "*CLS":
            self.errors.clear()
            return None
        if line in ("SYST:ERR?", "SYSTEM:ERROR?", "SYST:ERR:NEXT?"):
            code = self.errors.pop(0) if self.errors else 0
            return self._reply(f'{code},"{ERRORS.get(code, "No error")}"', now)
        m = CURR.match(line)
        if m:
            return self._current(m, now)
        m = OUTP.match(line)
        if m:
            return self._output(m, now)
        return self._error(-113)

    def _current(self, m: re.Match, now: float) -> None:
        ch = self._channel(m.group(1))
        if ch is None:
            return
        is_limit, query, value = m.group(2), m.group(3), m.group(4)
        if query:
            v = self.limit[ch] if is_limit else self.world.led_current_a[ch]
            return self._reply(f"{v:.4f}", now)
        try:
            amps = float(value)
        except (TypeError, ValueError):
            return self._error(-224)
        if is_limit:
            if not 0 <= amps <= HARD_LIMIT_A:
                return self._error(-222)
            self.limit[ch] = amps
            with self.world.lock:
                self.world.led_current_a[ch] = min(self.world.led_current_a[ch], amps)
            return None
        if not 0 <= amps <= self.limit[ch]:
            return self._error(-222)
        with self.world.lock:
            self.world.led_current_a[ch] = amps
        return None

    def _output(self, m: re.Match, now: float) -> None:
        ch = self._channel(m.group(1))
        if ch is None:
            return
        if m.group(2):
            return self._reply("1" if self.world.led_on[ch] else "0", now)
        value = m.group(3)
        if value in ("ON", "1"):
            state = True
        elif value in ("OFF", "0"):
            state = False
        else:
            return self._error(-224)
        with self.world.lock:
            self.world.led_on[ch] = state
        return None

    def tick(self, now: float) -> None:
        """Send replies that are due."""
        self.outbox.flush(now, self.port)
