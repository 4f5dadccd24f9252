"""The camera interface every backend implements: settings, capture, download, metadata."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from rig.errors import LumirigError


class CameraError(LumirigError):
    """The camera failed in a way a retry will not fix."""


class CameraBusy(CameraError):
    """The camera is busy (gphoto2 -110 I/O in progress); retry after a pause."""


@dataclass(frozen=True)
class Capture:
    """A shot downloaded to ``path``: the exposure the camera used (s), the one asked for, and
    the camera's metadata (model, serial, ISO, aperture, shutter choice string, ...)."""

    path: Path
    exposure_s: float
    nominal_exposure_s: float
    metadata: dict[str, Any] = field(default_factory=dict)


class Camera(Protocol):
    """A camera the engine can drive; only the shutter varies between shots of a bracket."""

    def connect(self) -> None:
        """Open the camera and apply the fixed settings (ISO, aperture, raw format)."""

    def close(self) -> None:
        """Release the camera."""

    def describe(self) -> dict[str, Any]:
        """Identity and settings: model, serial, ISO, aperture, image format."""

    def exposure_for(self, exposure_s: float) -> float:
        """The exposure the camera will really use when asked for ``exposure_s``."""

    def capture(self, exposure_s: float, dest: Path, label: str = "") -> Capture:
        """Expose for (about) ``exposure_s`` and download the raw file to ``dest``; ``label``
        names the shot in logs (and seeds a simulator's noise, so a retake is identical)."""
