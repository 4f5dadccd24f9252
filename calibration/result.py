"""``calibration.json``: what a calibration found, with uncertainties (docs/formats.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from rig.atomic import write_atomic
from rig.configfile import format_validation_error
from rig.errors import LumirigError

FORMAT_VERSION = 1


def write(path: Path, data: dict[str, Any]) -> Path:
    """Write a calibration document atomically."""
    write_atomic(Path(path), json.dumps(data, indent=1, sort_keys=False).encode() + b"\n")
    return Path(path)


Finite = Annotated[float, Field(allow_inf_nan=False)]


def _shaped(rows: int, cols: int):
    def check(m: list[list[float]]) -> list[list[float]]:
        if len(m) != rows or any(len(r) != cols for r in m):
            raise ValueError(f"expected a {rows} x {cols} matrix")
        return m
    return AfterValidator(check)


Matrix3 = Annotated[list[list[Finite]], _shaped(3, 3)]
Matrix4 = Annotated[list[list[Finite]], _shaped(4, 4)]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow")


class _Distortion(_Open):
    model: str
    coefficients: list[Finite]


class _Camera(_Open):
    K: Matrix3
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    distortion: _Distortion


class _Turntable(_Open):
    cam_from_axis: Matrix4 | None = None


class _View(_Open):
    name: str
    cam_from_object: Matrix4


class _Light(_Open):
    index: int
    position_world_m: Vector3


class _Scale(_Open):
    index: int
    k_dn_per_s: list[Finite] | Finite


class _Radiometry(_Open):
    lights: list[_Scale]


class _Spheres(_Open):
    radius_m: Finite = Field(gt=0)
    centres_object_m: list[Vector3] = []


class _Document(_Open):
    """What the commands read of a calibration: finite numbers of the right shapes."""

    camera: _Camera
    turntable: _Turntable
    views: list[_View]
    lights: list[_Light] = []
    radiometry: _Radiometry | None = None
    spheres: _Spheres | None = None


def load(path: Path) -> dict[str, Any]:
    """Read a calibration document; another format version, a broken file, or a value of the
    wrong type, shape or not finite (hand-edited) is an error naming the key."""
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
    try:
        _Document.model_validate(data)
    except ValidationError as exc:
        lines = format_validation_error(path, exc).splitlines()
        more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
        raise LumirigError(lines[0] + more) from None
    return data


def camera_matrices(data: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """K (3, 3) and the distortion coefficients of a calibration document."""
    cam = data["camera"]
    return np.array(cam["K"]), np.array(cam["distortion"]["coefficients"])


def view_poses(data: dict[str, Any]) -> dict[str, np.ndarray]:
    """``cam_from_object`` (4, 4) per view name (``part/aAAA``)."""
    return {v["name"]: np.array(v["cam_from_object"]) for v in data["views"]}
