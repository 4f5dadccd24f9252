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
    6: "Minimum step pulse time must be greater than 3 us.",
    7: "EEPROM read failed. Reset and restored to default values.",
    8: "Grbl '$' command cannot be used unless Grbl is IDLE.",
    9: "G-code locked out during alarm or jog state.",
    10: "Soft limits cannot be enabled without homing also enabled.",
    11: "Max characters per line exceeded. Line was not processed and executed.",
    12: "Grbl '$' setting value exceeds the maximum step rate supported.",
    13: "Safety door detected as opened and door state initiated.",
    14: "Build info or startup line exceeded EEPROM line length limit.",
    15: "Jog target exceeds machine travel. Command ignored.",
    16: "Jog command with no '=' or contains prohibited g-code.",
    17: "Laser mode requires PWM output.",
    20: "Unsupported or invalid g-code command found in block.",
    21: "More than one g-code command from same modal group found in block.",
    22: "Feed rate has not yet been set or is undefined.",
    23: "G-code command in block requires an integer value.",
    24: "Two G-code commands that both require the use of the XYZ axis words were detected.",
    25: "A G-code word was repeated in the block.",
    26: "A G-code command implicitly or explicitly requires XYZ axis words in the block.",
    27: "N line number value is not within the valid range of 1 - 9,999,999.",
    28: "A G-code command was sent, but is missing some required P or L value words.",
    29: "Grbl supports six work coordinate systems G54-G59. G59.1, G59.2, and G59.3 are not "
        "supported.",
    30: "The G53 G-code command requires either a G0 seek or G1 feed motion mode to be active.",
    31: "There are unused axis words in the block and G80 motion mode cancel is active.",
    32: "A G2 or G3 arc was commanded but there are no XYZ axis words in the selected plane.",
    33: "Motion command target is invalid.",
    34: "Arc radius value is invalid.",
    35: "A G2 or G3 arc was commanded but there are no IJK offset words in the selected plane.",
    36: "There are unused, leftover G-code words that aren't used by any command in the block.",
    37: "The G43.1 dynamic tool length offset command cannot apply an offset to an axis other "
        "than its configured axis.",
    38: "Tool number greater than max supported value.",
}

ALARMS = {
    1: "Hard limit triggered. Machine position is likely lost due to sudden stop.",
    2: "Soft limit alarm. G-code motion target exceeds machine travel.",
    3: "Reset while in motion. Position is likely lost. Re-homing is highly recommended.",
    4: "Probe fail. The probe is not in the expected initial state before starting the probe "
       "cycle.",
    5: "Probe fail. The probe did not contact the workpiece within the programmed travel.",
    6: "Homing fail. Reset during active homing cycle.",
    7: "Homing fail. Safety door was opened during active homing cycle.",
    8: "Homing fail. Cycle failed to clear limit switch when pulling off.",
    9: "Homing fail. Could not find limit switch within search distance.",
    10: "Homing fail. On a dual-axis machine, the second limit switch did not trigger within "
        "the configured distance after the first.",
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
        return self.code in (1, 3, 6, 7, 8, 9, 10)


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
