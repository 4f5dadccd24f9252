"""``calibration.json``: what a calibration found, with uncertainties (docs/formats.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rig.atomic import write_atomic
from rig.errors import LumirigError

FORMAT_VERSION = 1


def write(path: Path, data: dict[str, Any]) -> Path:
    """Write a calibration document atomically."""
    write_atomic(Path(path), json.dumps(data, indent=1, sort_keys=False).encode() + b"\n")
    return Path(path)


def load(path: Path) -> dict[str, Any]:
    """Read a calibration document; another format version or a broken file is an error."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise LumirigError(f"{path}: no such calibration file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LumirigError(f"{path}: not a calibration JSON file ({exc})") from None
    if not isinstance(data, dict) or data.get("format_version") != FORMAT_VERSION:
        found = data.get("format_version") if isinstance(data, dict) else type(data).__name__
        raise LumirigError(f"{path}: format_version: expected {FORMAT_VERSION}, found {found!r}")
    return data


def camera_matrices(data: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """K (3, 3) and the distortion coefficients of a calibration document."""
    cam = data["camera"]
    return np.array(cam["K"]), np.array(cam["distortion"]["coefficients"])


def view_poses(data: dict[str, Any]) -> dict[str, np.ndarray]:
    """``cam_from_object`` (4, 4) per view name (``part/aAAA``)."""
    return {v["name"]: np.array(v["cam_from_object"]) for v in data["views"]}
