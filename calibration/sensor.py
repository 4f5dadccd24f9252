"""Photon transfer: the camera's gain, read noise and levels from a capture's sensor part.

Two frames of the same still scene at one exposure differ only by noise, so half the variance
of their difference is a photosite's noise variance, ``g * signal + r^2`` (DN^2) for a gain g
(DN per electron) and a read noise r (DN). The dark pair gives the black level per CFA channel
and r; the lit pairs, binned by mean signal over all levels (photosites unclipped in both
frames), give points of the photon-transfer curve, and a weighted straight-line fit gives g,
with the standard errors of the fit. The white level is the raw file's. Quantisation (1/12
DN^2) is part of the read noise measured here, as it is of every frame the HDR merge weighs.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rig import __version__
from rig.atomic import write_atomic
from rig.capture_dir import CaptureDir
from rig.errors import CaptureDirError, LumirigError
from rig.hdr import read_raw

FORMAT_VERSION = 1
BINS = 40
MIN_BIN = 200
CLIP = 0.9


@dataclass(frozen=True)
class SensorModelFit:
    """Measured ``gain_dn_per_e`` and ``read_noise_dn`` with standard errors, the black level
    per CFA channel (R, G, B, DN), the white level (DN), the ISO, and the curve's points."""

    gain_dn_per_e: float
    gain_std: float
    read_noise_dn: float
    read_noise_std: float
    black_dn: list[float]
    white_dn: float
    iso: int | None
    curve_signal_dn: list[float]
    curve_variance_dn2: list[float]


def photon_transfer(lit_pairs: list[tuple[np.ndarray, np.ndarray]],
                    dark: tuple[np.ndarray, np.ndarray], cfa: np.ndarray,
                    white: float) -> SensorModelFit:
    """Fit the noise model to frame pairs (each (H, W) raw DN) and a dark pair."""
    d0, d1 = (np.asarray(x, dtype=np.float64) for x in dark)
    black = np.array([np.mean((d0 + d1)[cfa == c]) / 2 for c in range(3)])
    diff = (d0 - d1).ravel()
    mad = np.median(np.abs(diff - np.median(diff))) * 1.4826
    core = np.abs(diff) < 6 * mad + 1
    read_var = float(np.var(diff[core]) / 2)
    read_std = read_var * np.sqrt(2.0 / core.sum())
    signal, variance = [], []
    for a, b in lit_pairs:
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        ok = (a < CLIP * white) & (b < CLIP * white)
        mean = ((a + b) / 2 - black[cfa])[ok]
        signal.append(mean)
        variance.append(((a - b) ** 2 / 2)[ok])
    s, v = np.concatenate(signal), np.concatenate(variance)
    positive = s > 0
    if positive.sum() < 10 * MIN_BIN:
        raise LumirigError(f"sensor: {positive.sum()} lit photosites; the sensor part needs a "
                           "lit scene (check its light_channels and exposures)")
    s, v = s[positive], v[positive]
    edges = np.geomspace(max(s.min(), 1.0), s.max(), BINS + 1)
    which = np.clip(np.digitize(s, edges) - 1, 0, BINS - 1)
    count = np.bincount(which, minlength=BINS)
    mean_s = np.bincount(which, s, BINS) / np.maximum(count, 1)
    mean_v = np.bincount(which, v, BINS) / np.maximum(count, 1)
    use = count >= MIN_BIN
    x, y, n = mean_s[use], mean_v[use] - read_var, count[use]
    # The variance of a bin's mean variance is about 2 v^2 / n: weigh by n / v^2.
    w = n / np.maximum(mean_v[use], 1e-9) ** 2
    gain = float((w * x * y).sum() / (w * x * x).sum())
    resid = y - gain * x
    dof = max(len(x) - 1, 1)
    gain_std = float(np.sqrt((w * resid**2).sum() / dof / (w * x * x).sum()))
    return SensorModelFit(gain, gain_std, float(np.sqrt(read_var)),
                          float(read_std / (2 * np.sqrt(read_var))), black.tolist(),
                          float(white), None, x.tolist(), (y + read_var).tolist())


def measure(capture_dir: Path) -> SensorModelFit:
    """Photon transfer from the sensor part of a capture (docs/formats.md, raw file names)."""
    capture = CaptureDir.open(capture_dir)
    shots = {k: r for k, r in capture.shots().items() if k.part == "sensor"}
    if not shots:
        raise CaptureDirError(f"{capture.root}: no sensor part in the journal (add 'sensor' to "
                              "the plan's parts and a [sensor] table)")
    problems = capture.verify(list(shots.values()))
    if problems:
        raise CaptureDirError("; ".join(problems))
    levels = sorted({k.angle for k in shots if k.light == 0})
    dark_keys = sorted(k for k in shots if k.light == 1)
    if len(dark_keys) < 2 or len(levels) < 3:
        raise CaptureDirError(f"{capture.root}: the sensor part has {len(levels)} lit levels and "
                              f"{len(dark_keys)} dark frames; 3 levels and 2 dark frames needed")

    def frame(key):
        return read_raw(capture.root / shots[key].file, shots[key].exposure_s)

    first = frame(dark_keys[0])
    dark = (first.mosaic, frame(dark_keys[1]).mosaic)
    pairs = []
    for level in levels:
        keys = sorted(k for k in shots if k.light == 0 and k.angle == level)
        if len(keys) >= 2:
            pairs.append((frame(keys[0]).mosaic, frame(keys[1]).mosaic))
    fit = photon_transfer(pairs, dark, first.cfa, first.white)
    iso = shots[dark_keys[0]].camera.get("iso")
    return SensorModelFit(**{**asdict(fit), "iso": iso})


def default_output(capture_dir: Path) -> Path:
    """``DIR/calibration/sensor.json``."""
    return Path(capture_dir) / "calibration" / "sensor.json"


def write(path: Path, fit: SensorModelFit, capture_dir: Path) -> Path:
    """Write the measured sensor model."""
    data = {"format_version": FORMAT_VERSION, "software": {"lumirig": __version__},
            "capture": str(capture_dir), **asdict(fit)}
    write_atomic(Path(path), json.dumps(data, indent=1).encode() + b"\n")
    return Path(path)


def load(path: Path) -> dict[str, Any]:
    """Read a sensor model; another format version is an error."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LumirigError(f"{path}: not a readable sensor model ({exc})") from None
    if data.get("format_version") != FORMAT_VERSION:
        raise LumirigError(f"{path}: format_version: expected {FORMAT_VERSION}, found "
                           f"{data.get('format_version')!r}")
    return data
