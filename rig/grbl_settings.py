"""The settings of GRBL 1.1 (``$N``) and what each one means: data the rig config validates
against and ``devices configure`` prints, with no protocol behind it."""

from __future__ import annotations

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
