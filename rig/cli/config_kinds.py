"""Which config model a file holds: its ``kind`` key, else the name of its folder."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig.errors import ConfigError

if TYPE_CHECKING:  # pydantic is imported when a config is read, not by `lumirig --help`
    from pydantic import BaseModel


def _rig() -> type[BaseModel]:
    from rig.rig_config import RigConfig

    return RigConfig


def _plan() -> type[BaseModel]:
    from rig.plan_config import PlanConfig

    return PlanConfig


def _scene() -> type[BaseModel]:
    from sim.scene_config import SceneConfig

    return SceneConfig


def _calibration() -> type[BaseModel]:
    from calibration.config import CalibrationConfig

    return CalibrationConfig


def _reconstruct() -> type[BaseModel]:
    from reconstruct.config import ReconstructConfig

    return ReconstructConfig


KINDS: dict[str, Callable[[], type[BaseModel]]] = {
    "rig": _rig,
    "plan": _plan,
    "scene": _scene,
    "calibration": _calibration,
    "reconstruct": _reconstruct,
}
FOLDER_KINDS = {"rig": "rig", "session": "plan", "plan": "plan", "scene": "scene",
                "calibration": "calibration", "reconstruct": "reconstruct"}


def detect_kind(path: Path, data: dict[str, Any]) -> str:
    """The config kind of a parsed file."""
    kind = data.get("kind")
    if kind is None:
        kind = FOLDER_KINDS.get(path.parent.name)
        if kind is None:
            raise ConfigError(
                f"{path}: kind: required key is missing (expected one of {sorted(KINDS)}; "
                "it may be left out only in a folder named after the kind)"
            )
    if kind not in KINDS:
        raise ConfigError(f"{path}: kind: expected one of {sorted(KINDS)}, got {kind!r}")
    return kind


def load_any(path: Path | str, expect: str | None = None) -> tuple[str, BaseModel]:
    """Load a config file of any kind (or of kind ``expect``); returns (kind, model)."""
    from rig.configfile import read_toml, validate

    path = Path(path)
    data = read_toml(path)
    kind = detect_kind(path, data)
    if expect is not None and kind != expect:
        raise ConfigError(f"{path}: kind: expected a {expect!r} config, got {kind!r}")
    data.pop("kind", None)
    return kind, validate(KINDS[kind](), data, path)
