"""GRBL 1.1 protocol facts: messages, error and alarm codes, status reports."""

from __future__ import annotations

import re
from dataclasses import dataclass

from rig.errors import LumirigError

BANNER = re.compile(r"^Grbl (\d+\.\d+\w*) \['\$' for help\]$")
STATUS = re.compile(r"^<([A-Za-z]+)(?::(\d))?\|([^>]*)>$")
SETTING = re.compile(r"^\$(\d+)=([-+0-9.]+)$")

RESET = b"\x18"
STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_START = b"~"
JOG_CANCEL = b"\x85"
RX_BUFFER = 128

ERRORS = {
    1: "G-code words consist of a letter and a value. Letter was not found.",
    2: "Numeric value format is not valid or missing an expected value.",
    3: "Grbl '$' system command was not recognized or supported.",
    4: "Negative value received for an expected positive value.",
    5: "Homing cycle is not enabled via settings.",
    7: "EEPROM read failed. Reset and restored to default values.",
    8: "Grbl '$' command cannot be used unless Grbl is IDLE.",
    9: "G-code locked out during alarm or jog state.",
    11: "Max characters per line exceeded. Line was not processed and executed.",
    15: "Jog target exceeds machine travel. Command ignored.",
    20: "Unsupported or invalid g-code command found in block.",
    22: "Feed rate has not yet been set or is undefined.",
    33: "Motion command target is invalid.",
}

ALARMS = {
    1: "Hard limit triggered. Machine position is likely lost due to sudden stop.",
    2: "Soft limit alarm. G-code motion target exceeds machine travel.",
    3: "Reset while in motion. Position is likely lost. Re-homing is highly recommended.",
    4: "Probe fail.",
    5: "Probe fail.",
    6: "Homing fail. Reset during active homing cycle.",
    7: "Homing fail. Safety door was opened during active homing cycle.",
    8: "Homing fail. Cycle failed to clear limit switch when pulling off.",
    9: "Homing fail. Could not find limit switch within search distance.",
}


SETTING_NAMES = {
    0: "step pulse, us", 1: "step idle delay, ms", 2: "step port invert mask",
    3: "direction port invert mask", 4: "step enable invert", 5: "limit pins invert",
    6: "probe pin invert", 10: "status report mask (1: MPos)", 11: "junction deviation",
    12: "arc tolerance", 13: "report inches", 20: "soft limits", 21: "hard limits",
    22: "homing cycle", 23: "homing direction invert mask", 24: "homing feed (locate), /min",
    25: "homing seek, /min", 26: "homing debounce, ms", 27: "homing pull-off",
    30: "max spindle speed", 31: "min spindle speed", 32: "laser mode",
    100: "X steps per unit", 101: "Y steps per unit", 102: "Z steps per unit",
    110: "X max rate, /min", 111: "Y max rate, /min", 112: "Z max rate, /min",
    120: "X acceleration, /s^2", 121: "Y acceleration, /s^2", 122: "Z acceleration, /s^2",
    130: "X max travel", 131: "Y max travel", 132: "Z max travel",
}


class GrblError(LumirigError):
    """The firmware answered ``error:N`` to a line."""

    def __init__(self, device: str, code: int, line: str) -> None:
        self.code = code
        meaning = ERRORS.get(code, "unknown error")
        super().__init__(f"{device}: GRBL error:{code} ({meaning}) for line {line!r}")


class GrblAlarm(LumirigError):
    """The firmware raised ``ALARM:N``; it stays locked until unlocked or re-homed."""

    def __init__(self, device: str, code: int) -> None:
        self.code = code
        super().__init__(f"{device}: GRBL ALARM:{code} ({ALARMS.get(code, 'unknown alarm')})")

    @property
    def position_lost(self) -> bool:
        """Whether the machine position can no longer be trusted (re-home)."""
        return self.code in (1, 3, 6, 7, 8, 9)


class GrblReset(LumirigError):
    """The firmware printed its banner unexpectedly: it was reset and lost its state."""


@dataclass(frozen=True)
class Status:
    """A parsed status report: ``state`` (Idle, Run, Hold, Alarm, ...), ``substate`` (Hold:0
    stopped, Hold:1 stopping), machine position per axis in configured units."""

    state: str
    substate: int | None
    mpos: tuple[float, ...]

    @classmethod
    def parse(cls, line: str) -> Status | None:
        """Parse ``<Idle|MPos:1.000,0.000,0.000|FS:0,0>``; None if it is not a status."""
        m = STATUS.match(line)
        if not m:
            return None
        fields = dict(f.split(":", 1) for f in m.group(3).split("|") if ":" in f)
        pos = fields.get("MPos")
        if pos is None:
            return None
        try:
            mpos = tuple(float(v) for v in pos.split(","))
        except ValueError:
            return None
        sub = int(m.group(2)) if m.group(2) is not None else None
        return cls(m.group(1), sub, mpos)
