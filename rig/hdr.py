"""HDR merge of raw exposure brackets into linear OpenEXR images.

Per photosite, each frame gives a rate ``(v - black) / t`` in DN/s. Frames within
``saturation_margin`` of the white level are left out (per CFA channel, before any white
balance). The rest are combined with inverse-variance weights under the sensor's noise model
``var(v) = g (v - black) + r^2`` (DN^2; g the gain in DN per electron, r the read noise in
DN): a first pass pools counts over time, ``x0 = sum(v - black) / sum(t)``, the second weighs
each frame by ``t^2 / (g x0 t + r^2)``. The result is demosaiced bilinearly and written with a
valid-frame count and a mask of photosites saturated in every frame.

A camera reports only its nominal shutter times, and a real shutter is off by a fraction of a
percent. The frames' times relative to each other are measured from the pixels (the ratio of
summed signal between consecutive frames over photosites well exposed and unclipped in both);
the bracket's absolute scale is anchored so that the geometric mean of the times equals that
of the nominal ones. What remains is one error common to the view, the shutter's relative
error over the square root of the frame count, added to every photosite's ``sigma``.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np

from rig import __version__
from rig.capture_dir import CaptureDir, ShotRecord, ViewKey
from rig.errors import CaptureDirError
from rig.exr import exr_intact, read_exr_meta, write_exr

log = logging.getLogger("lumirig.hdr")


@dataclass(frozen=True)
class NoiseModel:
    """Sensor noise for the weights: ``gain_dn_per_e`` and ``read_noise_dn``."""

    gain_dn_per_e: float = 0.55
    read_noise_dn: float = 2.0


@dataclass(frozen=True)
class Frame:
    """One decoded raw frame: mosaic (H, W) DN, exposure s, black and white levels, CFA
    channel of each photosite (H, W) with 0 R, 1 G, 2 B."""

    mosaic: np.ndarray
    exposure_s: float
    black: np.ndarray
    white: float
    cfa: np.ndarray


def read_raw(path: Path, exposure_s: float) -> Frame:
    """Decode a raw file with rawpy, keeping the file's own black and white levels."""
    import rawpy

    try:
        with rawpy.imread(str(path)) as raw:
            mosaic = raw.raw_image_visible.astype(np.float64)
            colors = raw.raw_colors_visible
            desc = raw.color_desc.decode()
            black_per = np.asarray(raw.black_level_per_channel, dtype=np.float64)
            white = float(raw.white_level)
    except rawpy.LibRawError as exc:
        detail = exc.args[0].decode() if exc.args and isinstance(exc.args[0], bytes) else exc
        raise CaptureDirError(f"{path}: not a readable raw file (LibRaw: {detail})") from None
    cfa = np.array(["RGB".index(desc[c]) if desc[c] in "RGB" else 1
                    for c in range(len(desc))])[colors]
    return Frame(mosaic, exposure_s, black_per[colors], white, cfa)


@dataclass(frozen=True)
class Merged:
    """A merged bracket: ``rate`` (H, W) DN/s per photosite, ``sigma`` (H, W) its predicted
    standard deviation, ``valid`` (H, W) frames used, ``saturated`` (H, W) True where every
    frame was saturated, ``cfa`` (H, W) channel indices, ``exposures_s`` (F,) the frames'
    measured times."""

    rate: np.ndarray
    sigma: np.ndarray
    valid: np.ndarray
    saturated: np.ndarray
    cfa: np.ndarray
    exposures_s: np.ndarray


MIN_RATIO_PHOTOSITES = 100
# Views merge two at a time (one decodes, hashes or writes while the other computes), and the
# compiled kernels, which use every core, run for one view at a time: numba's fallback
# threading layer (workqueue) must not be entered by two threads at once.
_KERNELS = threading.Lock()


def measured_exposures(frames: list[Frame], noise: NoiseModel,
                       saturation_margin: float = 0.02) -> np.ndarray:
    """Exposure times (F,) s of the frames, relative to each other from the pixels, anchored
    to the nominal times' geometric mean (module docstring). A pair of frames without 100
    photosites well exposed in both keeps its nominal ratio. Photosites are selected on the
    mean of a pair's rates, well inside both frames' range: a cut on one noisy frame alone
    would bias the ratio at the cut."""
    return _exposures(*_stacked(frames), noise, saturation_margin)


def _stacked(frames: list[Frame]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The bracket as arrays: mosaics and black levels (F, H, W), white levels and nominal
    times (F,)."""
    return (np.stack([f.mosaic for f in frames]), np.stack([f.black for f in frames]),
            np.array([f.white for f in frames], dtype=np.float64),
            np.array([f.exposure_s for f in frames], dtype=np.float64))


def _exposures(mosaic: np.ndarray, black: np.ndarray, white: np.ndarray, nominal: np.ndarray,
               noise: NoiseModel, saturation_margin: float) -> np.ndarray:
    from rig.hdr_kernel import well_exposed_sums

    log_t = np.log(nominal)
    order = np.argsort(nominal)
    floor = 50.0 * max(noise.read_noise_dn, 1.0)
    for a, b in pairwise(order):
        sum_a, sum_b, count = well_exposed_sums(mosaic, black, int(a), int(b), nominal, white,
                                                saturation_margin, floor)
        if count >= MIN_RATIO_PHOTOSITES:
            log_t[b] = log_t[a] + np.log(sum_b / sum_a)
        else:
            log_t[b] = log_t[a] + np.log(nominal[b] / nominal[a])
    log_t += np.log(nominal).mean() - log_t.mean()
    return np.exp(log_t)


def merge(frames: list[Frame], noise: NoiseModel, saturation_margin: float = 0.02,
          shutter_rel: float = 0.0, measure: bool = True) -> Merged:
    """Merge frames of one view (same size and CFA) in the raw domain; ``frames`` carry
    nominal times, ``shutter_rel`` is the shutter's relative standard deviation. With
    ``measure`` False the frames' times are taken as exact (a camera that reports the time it
    really exposed)."""
    from rig.hdr_kernel import merge_photosites  # numba: compiled on first use

    mosaic, black, white, nominal = _stacked(frames)
    times = _exposures(mosaic, black, white, nominal, noise, saturation_margin) if measure \
        else nominal
    rate, sigma, valid, saturated = merge_photosites(
        mosaic, black, times, white, saturation_margin, noise.gain_dn_per_e,
        noise.read_noise_dn, shutter_rel / np.sqrt(len(frames)))
    return Merged(rate, sigma, valid, saturated, frames[0].cfa, times)


def demosaic(mosaic: np.ndarray, cfa: np.ndarray) -> np.ndarray:
    """Bilinear demosaic of a float mosaic (H, W) with channel map ``cfa`` to (H, W, 3)."""
    from rig.hdr_kernel import demosaic_bilinear

    return demosaic_bilinear(mosaic, cfa)


def hdr_path(capture: CaptureDir, view: ViewKey) -> Path:
    """Where the merged image of a view goes: ``hdr/<part>/a<AAA>_l<LL>.exr``."""
    return capture.root / "hdr" / view.part / f"a{view.angle:03d}_l{view.light:02d}.exr"


def merge_view(capture: CaptureDir, view: ViewKey, records: list[ShotRecord],
               noise: NoiseModel, force: bool = False, shutter_rel: float = 0.0) -> bool:
    """Merge one view's bracket into its EXR; False if it was up to date (same raw hashes,
    and the EXR holds every chunk it promises: one cut short is merged again)."""
    out = hdr_path(capture, view)
    hashes = [r.sha256 for r in records]
    noise_meta = {"gain_dn_per_e": noise.gain_dn_per_e, "read_noise_dn": noise.read_noise_dn}
    if out.exists() and not force and not exr_intact(out):
        log.warning("%s: damaged or cut short; merged again", out)
    elif out.exists() and not force:
        meta = read_exr_meta(out)
        if meta.get("raw_sha256") == hashes and meta.get("noise_model") == noise_meta and \
                meta.get("shutter_rel") == shutter_rel:
            gone = [r.file for r in records if not (capture.root / r.file).is_file()
                    or (capture.root / r.file).stat().st_size != r.size_bytes]
            if gone:  # the merged view stays valid, but the session has lost its raw data
                raise CaptureDirError(f"{capture.root / gone[0]}: missing or changed since "
                                      f"it was merged into {out.name} (kept)")
            return False
    problems = capture.verify(records)
    if problems:
        raise CaptureDirError("; ".join(problems))
    frames = [read_raw(capture.root / r.file, r.exposure_s) for r in records]
    with _KERNELS:
        merged = merge(frames, noise, shutter_rel=shutter_rel)
        rgb = demosaic(merged.rate, merged.cfa)
    first = records[0]
    meta = {
        "software": {"lumirig": __version__},
        "configs": capture.metadata()["configs"],
        "view": {"part": view.part, "angle_index": view.angle, "light_index": view.light},
        "angle_deg": first.angle_deg,
        "led_current_a": first.led_current_a,
        "exposures_nominal_s": [r.exposure_s for r in records],
        "exposures_s": merged.exposures_s.tolist(),
        "shutter_rel": shutter_rel,
        "raw_files": [r.file for r in records],
        "raw_sha256": hashes,
        "camera": first.camera,
        "units": "DN/s above black at the capture's ISO, linear",
        "colour_space": "camera RGB (raw, no white balance), bilinear demosaic",
        "cfa_2x2": merged.cfa[:2, :2].tolist(),
        "noise_model": noise_meta,
        "saturated_fraction": float(merged.saturated.mean()),
    }
    write_exr(out, {"RGB": rgb, "valid_frames": merged.valid.astype(np.float32),
                    "saturated": merged.saturated.astype(np.float32),
                    "sigma": np.where(np.isfinite(merged.sigma), merged.sigma, -1.0)}, meta)
    return True
