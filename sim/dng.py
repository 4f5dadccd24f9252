"""Writing raw mosaics as uncompressed DNG files that rawpy (LibRaw) decodes bit-exactly."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import tifffile

from rig.atomic import commit, temp_path

CFA_RGGB = (0, 1, 1, 2)


def _rational(x: float) -> tuple[int, int]:
    f = Fraction(x).limit_denominator(10**9)
    return f.numerator, f.denominator


def write_dng(
    path: Path, mosaic: np.ndarray, *, black_level: int, white_level: int, exposure_s: float,
    iso: int, camera_model: str, atomic: bool = True,
) -> None:
    """Write an RGGB mosaic (height, width) uint16 as a DNG 1.4 file.

    ``exposure_s`` is the exposure actually used. With ``atomic`` the file appears complete
    or not at all (temporary name, fsync, rename).
    """
    if mosaic.dtype != np.uint16 or mosaic.ndim != 2:
        raise ValueError(f"mosaic must be a 2-D uint16 array, got {mosaic.dtype} {mosaic.shape}")
    tags = [
        (50706, "B", 4, (1, 4, 0, 0), True),  # DNGVersion
        (50707, "B", 4, (1, 1, 0, 0), True),  # DNGBackwardVersion
        (33421, "H", 2, (2, 2), True),  # CFARepeatPatternDim
        (33422, "B", 4, CFA_RGGB, True),  # CFAPattern
        (50710, "B", 3, (0, 1, 2), True),  # CFAPlaneColor
        (50711, "H", 1, 1, True),  # CFALayout: rectangular
        (50708, "s", 0, camera_model, True),  # UniqueCameraModel
        (50714, "H", 1, int(black_level), True),  # BlackLevel
        (50717, "H", 1, int(white_level), True),  # WhiteLevel
        (50721, "2i", 9, (1, 1, 0, 1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 1, 0, 1, 1, 1), True),
        (50728, "2I", 3, (1, 1, 1, 1, 1, 1), True),  # AsShotNeutral
        (50778, "H", 1, 21, True),  # CalibrationIlluminant1: D65
        (33434, "2I", 1, _rational(exposure_s), True),  # ExposureTime
        (34855, "H", 1, min(int(iso), 65535), True),  # ISOSpeedRatings
    ]
    path = Path(path)
    target = temp_path(path) if atomic else path
    tifffile.imwrite(
        target, mosaic, photometric=32803, extratags=tags, compression=None, subfiletype=0,
        metadata=None, software="lumirig sim",
    )
    if atomic:
        commit(target, path)


def read_exposure(path: Path) -> float:
    """The ExposureTime tag of a DNG written by :func:`write_dng`, seconds."""
    with tifffile.TiffFile(path) as tif:
        num, den = tif.pages[0].tags[33434].value
    return num / den
