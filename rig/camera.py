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


@dataclass(frozen=True)
class Exposure:
    """A shot taken but not yet downloaded: the backend's ``handle`` (file on the camera),
    the exposure used and asked for (s), and what the camera said about it."""

    handle: Any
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

    def trigger(self, exposure_s: float, label: str = "") -> Exposure:
        """Expose for (about) ``exposure_s``; returns once the shutter has closed. ``label``
        names the shot in logs (and seeds a simulator's noise, so a retake is identical)."""

    def download(self, exposure: Exposure, dest: Path) -> Capture:
        """Fetch a triggered shot's raw file to ``dest`` (may run while other devices move)."""

    def capture(self, exposure_s: float, dest: Path, label: str = "") -> Capture:
        """:meth:`trigger` then :meth:`download`."""
