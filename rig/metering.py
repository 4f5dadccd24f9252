"""Metering: choose a view's exposure bracket from test shots.

The shortest exposure is the longest one (starting at the plan's shortest, shortened by
``ev_step``) at which at most 1e-4 of the photosites clip, so specular peaks and the chrome
spheres' highlights stay measurable. The longest is the one at which the dark end of the lit
photosites (``dark_percentile``) reaches ``target_snr`` in shot noise, ``SNR^2`` electrons,
capped at ``max_exposure_s``. Frames in between are spaced ``ev_step`` apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rig.hdr import Frame
from rig.plan_config import Metering

CLIP_FRACTION = 1e-4
SHORTEN_STEPS = 12
NOISE_FLOOR_DN = 8.0


def choose_bracket(meter: Callable[[float], Frame], metering: Metering, start_s: float,
                   snap: Callable[[float], float]) -> list[float]:
    """The bracket (s, increasing) for one view; ``meter(t)`` takes a test frame at ``t``
    and ``snap(t)`` gives the exposure the camera really offers nearest to ``t``."""
    t = snap(start_s)
    for _ in range(SHORTEN_STEPS):
        frame = meter(t)
        clipped = np.mean(frame.mosaic >= frame.white * 0.98)
        shorter = snap(max(t / 2**metering.ev_step, metering.min_exposure_s))
        if clipped <= CLIP_FRACTION or shorter >= t:
            break
        t = shorter
    short = t
    signal = frame.mosaic - frame.black
    lit = signal[(signal > NOISE_FLOOR_DN) & (frame.mosaic < frame.white * 0.98)]
    dark_dn = float(np.percentile(lit, metering.dark_percentile)) if lit.size else 1.0
    needed_dn = metering.target_snr**2 * metering.gain_dn_per_e
    long = min(metering.max_exposure_s, short * max(1.0, needed_dn / max(dark_dn, 1e-3)))
    steps = math.ceil(math.log2(long / short) / metering.ev_step - 1e-9) if long > short else 0
    steps = min(steps, metering.max_frames - 1)
    bracket = sorted({snap(short * 2 ** (k * metering.ev_step)) for k in range(steps + 1)})
    return [b for b in bracket if b <= metering.max_exposure_s * 1.26] or [short]
