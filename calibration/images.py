"""Images for detection: PNG, JPEG, TIFF, OpenEXR and raw files as grey float and 8-bit.

Linear sources (EXR, raw) are scaled so that their 99.5th percentile maps to 0.9 and given a
1/2.2 gamma, which is what 8-bit photographs already carry; detection then sees the same kind of
image whatever the source, and sub-pixel refinement runs on the float version.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig.errors import LumirigError

RAW_SUFFIXES = {".dng", ".cr2", ".cr3", ".nef", ".arw", ".raf", ".orf", ".rw2", ".pef"}
GAMMA = 1 / 2.2
MIN_SIDE_PX = 16
TAIL_BYTES = 4096


@dataclass(frozen=True)
class DetectionImage:
    """A grey image: ``gray`` (H, W) float32 in [0, 1] and ``gray8`` (H, W) uint8 of it."""

    gray: np.ndarray
    gray8: np.ndarray

    @property
    def width(self) -> int:
        """Width, px."""
        return int(self.gray.shape[1])

    @property
    def height(self) -> int:
        """Height, px."""
        return int(self.gray.shape[0])


def from_linear(rgb_or_gray: np.ndarray) -> DetectionImage:
    """A detection image of linear values (H, W) or (H, W, C) in any unit."""
    gray = rgb_or_gray.mean(axis=2) if rgb_or_gray.ndim == 3 else rgb_or_gray
    gray = np.nan_to_num(np.asarray(gray, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    top = np.percentile(gray, 99.5)
    scaled = np.clip(gray / top * 0.9 if top > 0 else gray, 0.0, 1.0) ** GAMMA
    return _pack(scaled)


def from_display(image: np.ndarray) -> DetectionImage:
    """A detection image of display-encoded values (8 or 16 bit, or float in [0, 1])."""
    gray = image.mean(axis=2) if image.ndim == 3 else image
    if np.issubdtype(image.dtype, np.integer):
        gray = gray / float(np.iinfo(image.dtype).max)
    return _pack(np.clip(np.asarray(gray, dtype=np.float64), 0.0, 1.0))


def _pack(gray: np.ndarray) -> DetectionImage:
    return DetectionImage(gray.astype(np.float32), np.rint(gray * 255).astype(np.uint8))


def load(path: Path) -> DetectionImage:
    """Read an image file for detection; anything unreadable is a LumirigError naming it."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise LumirigError(f"{path}: no such image file")
    suffix = path.suffix.lower()
    if suffix == ".exr":
        return from_linear(_read_exr(path))
    if suffix in RAW_SUFFIXES:
        return from_linear(_read_raw(path))
    _check_complete(path)
    try:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        text = str(exc)
        why = ("its size exceeds what OpenCV reads (CV_IO_MAX_IMAGE_WIDTH, _HEIGHT, _PIXELS)"
               if "CV_IO_MAX_IMAGE" in text else text.strip().splitlines()[-1] or "error")
        raise LumirigError(f"{path}: OpenCV refuses to read it: {why}") from None
    if image is None or image.size == 0:
        raise LumirigError(f"{path}: not an image OpenCV can read (PNG, JPEG, TIFF expected)")
    if min(image.shape[:2]) < MIN_SIDE_PX:
        raise LumirigError(f"{path}: {image.shape[1]}x{image.shape[0]} px is no photo of a "
                           f"target (each side needs {MIN_SIDE_PX} px or more)")
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[..., :3]
    if np.issubdtype(image.dtype, np.floating):
        return from_linear(image)
    return from_display(image)


def _check_complete(path: Path) -> None:
    """Refuse a JPEG or PNG cut short (OpenCV reads those as grey to the end, with only a
    warning): a JPEG ends in its EOI marker (trailing padding allowed), a PNG in IEND."""
    with open(path, "rb") as fh:
        head = fh.read(8)
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - TAIL_BYTES))
        tail = fh.read()
    if head.startswith(b"\xff\xd8") and b"\xff\xd9" not in tail:
        raise LumirigError(f"{path}: the JPEG is cut short (no end-of-image marker in its last "
                           f"{TAIL_BYTES} bytes, {size} bytes in all): copy it again")
    if head.startswith(b"\x89PNG") and b"IEND" not in tail[-12:]:
        raise LumirigError(f"{path}: the PNG is cut short (it does not end in IEND, {size} "
                           "bytes in all): copy it again")


def _read_exr(path: Path) -> np.ndarray:
    from rig.exr import read_exr

    try:
        channels, _ = read_exr(path)
    except LumirigError:
        raise
    except Exception as exc:
        raise LumirigError(f"{path}: not a readable OpenEXR file ({exc})") from None
    if "RGB" in channels:
        return channels["RGB"]
    for name in ("Y", "G", "R"):
        if name in channels:
            return channels[name]
    raise LumirigError(f"{path}: the EXR has no RGB or Y channels (found {sorted(channels)})")


def _read_raw(path: Path) -> np.ndarray:
    from rig.hdr import demosaic, read_raw

    try:
        frame = read_raw(path, 1.0)
    except Exception as exc:
        raise LumirigError(f"{path}: not a raw file LibRaw can read ({exc})") from None
    return demosaic(np.maximum(frame.mosaic - frame.black, 0.0), frame.cfa)
