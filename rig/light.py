"""The light driver: a multi-channel LED driver speaking SCPI (IEEE 488.2 common commands).

Setting commands are silent, so every setting is followed by ``SYST:ERR?`` and a device error
becomes a :class:`LightError` naming the command. Currents are checked against the config's
per-channel limits before anything is sent, and the limits are also programmed into the device
(``SOUR<n>:CURR:LIM``) so the hardware enforces them too.
"""

from __future__ import annotations

import logging
import time

from rig.errors import LumirigError
from rig.rig_config import Light
from rig.transport import LineLink, LinkSettings, LinkTimeout, PortLost

log = logging.getLogger("lumirig.light")

QUERY_ATTEMPTS = 3


class LightError(LumirigError):
    """The LED driver refused a setting, or a setting is outside the configured limits."""


class ScpiLight:
    """LED driver on a serial port; channels are addressed by their SCPI number (1-based)."""

    def __init__(self, config: Light, name: str = "light") -> None:
        self.config = config
        self.device = f"{name} ({name}.port {config.port})"
        self.link = LineLink(LinkSettings(config.port, config.baudrate, self.device,
                                          config.reconnect_attempts, config.reconnect_delay_s))
        self.channels = {c.index: c for c in config.channels}
        self.identity: str | None = None

    def connect(self) -> None:
        """Open, check the identity, clear errors, program limits, switch everything off."""
        self.link.open()
        try:
            self._setup()
        except LumirigError:
            self.link.close()
            raise

    def _setup(self) -> None:
        self.link.drain(0.02)
        try:
            idn = self.query("*IDN?", timeout_s=self.config.connect_timeout_s, attempts=1)
        except LinkTimeout:
            raise LightError(
                f"{self.device}: no answer to *IDN? within {self.config.connect_timeout_s} s; "
                f"is the LED driver on this port, at light.baudrate {self.config.baudrate}?"
            ) from None
        if self.config.identity not in idn:
            raise LightError(
                f"{self.device}: *IDN? answered {idn!r}, expected it to contain "
                f"light.identity {self.config.identity!r}: is another device on this port?"
            )
        self.identity = idn
        self.link.send_line("*CLS")
        for ch in self.channels.values():
            self.setting(f"SOUR{ch.index}:CURR:LIM {ch.max_current_a:.4f}")
        self.all_off()

    def close(self) -> None:
        """Close the port (outputs keep their state)."""
        self.link.close()

    def query(self, command: str, timeout_s: float | None = None,
              attempts: int = QUERY_ATTEMPTS) -> str:
        """Send a query and return its one-line answer; retried if the answer is lost."""
        timeout = self.config.timeout_s if timeout_s is None else timeout_s
        last: LinkTimeout | None = None
        for attempt in range(attempts):
            try:
                self.link.send_line(command)
                return self.link.read_line(timeout)
            except LinkTimeout as exc:
                last = exc
                if attempt + 1 < attempts:
                    self.link.drain(timeout)  # a late answer must not answer the next query
            except PortLost:
                self.link.reconnect()
        assert last is not None
        raise last

    def setting(self, command: str) -> None:
        """Send a setting command, then read the error queue; raises on a device error."""
        self.link.send_line(command)
        errors = []
        while True:
            reply = self.query("SYST:ERR?")
            code, _, message = reply.partition(",")
            try:
                value = int(code)
            except ValueError:
                raise LightError(f"{self.device}: SYST:ERR? answered {reply!r}") from None
            if value == 0:
                break
            errors.append(f"{value},{message}")
        if errors:
            raise LightError(f"{self.device}: {command!r} was refused: {'; '.join(errors)}")

    def _channel(self, index: int):
        if index not in self.channels:
            raise LightError(
                f"{self.device}: channel {index} is not in light.channels "
                f"(configured: {sorted(self.channels)})"
            )
        return self.channels[index]

    def set_current(self, index: int, amps: float) -> None:
        """Set a channel's current in A (checked against its max_current_a first)."""
        ch = self._channel(index)
        if not 0 <= amps <= ch.max_current_a:
            raise LightError(
                f"{self.device}: {amps} A on channel {index} ({ch.name}) is outside "
                f"light.channels max_current_a {ch.max_current_a} A"
            )
        self.setting(f"SOUR{index}:CURR {amps:.4f}")

    def output(self, index: int, on: bool) -> None:
        """Switch a channel's output."""
        self._channel(index)
        self.setting(f"OUTP{index} {'ON' if on else 'OFF'}")

    def current(self, index: int) -> float:
        """The current the device reports for a channel, A."""
        self._channel(index)
        return float(self.query(f"SOUR{index}:CURR?"))

    def is_on(self, index: int) -> bool:
        """Whether the device reports a channel's output on."""
        self._channel(index)
        return self.query(f"OUTP{index}?").strip() in ("1", "ON")

    def sync(self) -> None:
        """Wait until the device has applied every command (``*OPC?``)."""
        reply = self.query("*OPC?")
        if reply.strip() != "1":
            raise LightError(f"{self.device}: *OPC? answered {reply!r}, expected '1'")

    def all_off(self) -> None:
        """Switch every configured channel off."""
        for index in self.channels:
            self.output(index, False)
        self.sync()

    def light_only(self, index: int, amps: float) -> dict[str, float]:
        """Light one channel at ``amps`` with all others off; see :meth:`light_set`."""
        return self.light_set((index,), amps)

    def light_set(self, indices: tuple[int, ...], amps: float) -> dict[str, float]:
        """Light ``indices`` at ``amps`` each with all others off, wait the settle time, and
        return the currents read back from the device ``{"<n>": A}``."""
        for index in indices:
            ch = self._channel(index)
            if not 0 < amps <= ch.max_current_a:
                raise LightError(
                    f"{self.device}: {amps} A on channel {index} ({ch.name}) is outside "
                    f"(0, {ch.max_current_a}] A (light.channels max_current_a)"
                )
        for other in self.channels:
            if other not in indices:
                self.output(other, False)
        for index in indices:
            self.set_current(index, amps)
            self.output(index, True)
        self.sync()
        readback = {}
        for index in indices:
            if not self.is_on(index):
                raise LightError(f"{self.device}: channel {index} reports its output off")
            value = self.current(index)
            if abs(value - amps) > 1e-3 + 1e-3 * amps:
                raise LightError(
                    f"{self.device}: channel {index} reads back {value} A, set {amps} A"
                )
            readback[str(index)] = value
        time.sleep(self.config.settle_s)
        return readback
