"""Shutter-speed choice strings as cameras list them, and the nearest choice to a request."""

from __future__ import annotations

import math
import re

_FRACTION = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*/\s*(\d+(?:\.\d+)?)\s*s?\s*$")
_NUMBER = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*(?:s|\"|'')?\s*$")


def parse_shutter(choice: str) -> float | None:
    """Seconds of a choice such as "1/125", "0.3", "2", "30s" or '2"'; None for "bulb" etc."""
    m = _FRACTION.match(choice)
    if m:
        den = float(m.group(2))
        return float(m.group(1)) / den if den > 0 else None
    m = _NUMBER.match(choice)
    if m:
        value = float(m.group(1))
        return value if value > 0 else None
    return None


def nearest_choice(choices: list[str], exposure_s: float) -> tuple[str, float]:
    """The choice closest to ``exposure_s`` in log scale (EV): (choice string, seconds)."""
    timed = [(c, t) for c in choices if (t := parse_shutter(c)) is not None]
    if not timed:
        raise ValueError(f"no timed shutter speeds among {choices!r}")
    return min(timed, key=lambda ct: abs(math.log2(ct[1] / exposure_s)))
