"""Camera settings under the names libgphoto2 gives them, and the file types cameras deliver.

libgphoto2's ptp2 driver names a setting after the camera family's own property, so one
lumirig setting has several widget names (measured on libgphoto2 2.5.34):

=============  =================================  ========================================
lumirig        widget                             families
=============  =================================  ========================================
iso            ``iso``                            all
aperture       ``aperture``                       Canon EOS, Fuji, Olympus, Nikon 1
aperture       ``f-number``                       Nikon DSLR and Z, Sony, generic PTP
imageformat    ``imageformat``                    Canon EOS
imageformat    ``imagequality``                   Nikon, Sony, Fuji, generic PTP
capturetarget  ``capturetarget``                  all
=============  =================================  ========================================

A setting is looked up under each of its names in that order. Values are matched to the
widget's choices exactly, or by meaning where the families spell them differently: an
aperture by its f-number (``8`` is ``f/8`` on a ``f-number`` widget), an ISO by its number
(``100`` is ``ISO 100``), the image format ``RAW`` by the one raw-only choice (Nikon's ``NEF
(Raw)``, Canon's and Sony's ``RAW``).
"""

from __future__ import annotations

import re

WIDGET_NAMES: dict[str, tuple[str, ...]] = {
    "iso": ("iso",),
    "aperture": ("aperture", "f-number"),
    "imageformat": ("imageformat", "imagequality"),
    "capturetarget": ("capturetarget",),
}

RAW_NAMES = ("raw", "nef", "dng", "cr2", "cr3", "arw", "orf", "rw2", "raf", "pef")
JPEG_NAMES = ("jpeg", "jpg", "fine", "normal", "basic")


def _number(text: str) -> float | None:
    m = re.search(r"\d+(?:\.\d+)?", text)
    return float(m.group()) if m else None


def _is_raw(choice: str) -> bool:
    low = choice.lower()
    return any(n in low for n in RAW_NAMES)


def _is_jpeg(choice: str) -> bool:
    low = choice.lower()
    return any(n in low for n in JPEG_NAMES)


def match_choice(setting: str, wanted: str, choices: list[str]) -> str | None:
    """The choice of ``choices`` that means ``wanted`` for lumirig ``setting``, or None."""
    if not choices or wanted in choices:
        return wanted
    if setting in ("aperture", "iso"):
        number = _number(wanted)
        same = [c for c in choices if number is not None and _number(c) == number]
        return same[0] if len(same) == 1 else None
    if setting == "imageformat" and wanted.strip().lower() == "raw":
        raw_only = [c for c in choices if _is_raw(c) and not _is_jpeg(c) and "+" not in c]
        return raw_only[0] if len(raw_only) == 1 else None
    return None


def expected_kind(image_format: str) -> str | None:
    """What a shot of ``camera.image_format`` downloads first: ``raw``, ``jpeg``, or None
    where it may be either (RAW+JPEG)."""
    raw, jpeg = _is_raw(image_format), _is_jpeg(image_format)
    if raw and not jpeg:
        return "raw"
    if jpeg and not raw:
        return "jpeg"
    return None


def file_kind(head: bytes) -> str:
    """The type of a file from its first bytes (16 suffice): ``jpeg``, ``raw`` (TIFF-based raw
    and DNG, CR3, RAF, ORF, RW2, CRW, MRW, X3F), ``heif`` or ``unknown``."""
    if head.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if head[4:8] == b"ftyp":
        return "raw" if head[8:12] == b"crx " else "heif"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"IIRO", b"IIRS", b"MMOR", b"IIU\x00") or \
            head.startswith((b"FUJIFILMCCD-RAW", b"\x00MRM", b"FOVb")) or head[6:14] == b"HEAPCCDR":
        return "raw"
    return "unknown"
