"""The gphoto2 camera backend (python-gphoto2, which bundles libgphoto2): the one module that
talks to gphoto2.

Exposure is set through the camera's ``shutterspeed`` choices: a request maps to the nearest
choice (in EV) and the seconds of that choice are reported as the exposure used. A capture
downloads the new file, optionally deletes it from the camera, and drains the event queue so a
second file of the same shot (RAW+JPEG) is downloaded or deleted too and cannot leak into the
next shot. Errors: -110 (I/O in progress, busy) is retried with doubling back-off; -105 and -52
(camera gone) re-initialise the camera; others are raised.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import time
from pathlib import Path
from typing import Any

from rig.camera import CameraBusy, CameraError, Capture, Exposure
from rig.camera_widgets import WIDGET_NAMES, expected_kind, file_kind, match_choice
from rig.rig_config import Camera as CameraConfig
from rig.shutter import nearest_choice

log = logging.getLogger("lumirig.camera")

BUSY = -110
NO_MEMORY = -3
UNSPECIFIED = -1
GONE = (-105, -52)
EVENT_DRAIN_MS = 200
REINIT_ATTEMPTS = 3


class Gphoto2Camera:
    """A camera on USB through libgphoto2. ``gp`` is the gphoto2 module (tests pass a fake of
    its surface; the product imports the real one)."""

    def __init__(self, config: CameraConfig, gp: Any = None, name: str = "camera") -> None:
        if gp is None:
            import gphoto2 as gp
        self.gp = gp
        self.config = config
        self.device = f"{name} ({name}.backend gphoto2)"
        self.camera: Any = None
        self.shutter_choices: list[str] = []
        self.summary: dict[str, Any] = {}
        self.applied: dict[str, str] = {}
        self.skipped: list[str] = []
        self.widgets: dict[str, str] = {}
        self._store_full = False

    # -- connection ---------------------------------------------------------------------------

    def connect(self) -> None:
        """Initialise the camera and apply ISO, aperture, image format and capture target,
        each under the widget name the camera's family uses (:mod:`rig.camera_widgets`);
        every setting the camera lacks or refuses is named in one error."""
        self._init()
        settings = {"iso": str(self.config.iso), "imageformat": self.config.image_format,
                    "capturetarget": {"sdram": "Internal RAM", "card": "Memory card"}[
                        self.config.capture_target]}
        if self.config.aperture is not None:
            settings["aperture"] = self.config.aperture
        config = self._call(self.camera.get_config)
        found = {name: self._find(config, name) for name in settings}
        self.skipped = sorted(name for name in settings if name in self.config.skip_settings
                              and found[name] is None)
        if self.skipped:
            log.info("%s: the camera has no %s setting; skipped (camera.skip_settings)",
                     self.device, ", ".join(self.skipped))
        self.widgets = {name: found[name][0] for name in settings if name not in self.skipped
                        and found[name] is not None}
        problems = [self._problem(name, value, found[name]) for name, value in settings.items()
                    if name not in self.skipped]
        problems = [p for p in problems if p]
        if problems:
            raise CameraError(
                f"{self.device}: the {self.summary.get('model', 'camera')} cannot take the "
                f"rig config's camera settings: {'; '.join(problems)}. Set camera.skip_settings "
                "for a setting the camera lacks; configs/rig/lab.toml gives values for Canon "
                "EOS, Nikon and Sony bodies")
        self._apply({self.widgets[n]: match_choice(n, v, found[n][1])
                     for n, v in settings.items() if n in self.widgets})
        self.applied = self._read_back()
        self.shutter_choices = self._choices("shutterspeed")

    def _find(self, config: Any, name: str) -> tuple[str, list[str]] | None:
        """The widget name lumirig ``name`` has on this camera and its choices, or None."""
        for widget_name in WIDGET_NAMES[name]:
            widget = self._widget(config, widget_name)
            if widget is not None:
                return widget_name, [str(c) for c in widget.get_choices()]
        return None

    @staticmethod
    def _problem(name: str, value: str, found: tuple[str, list[str]] | None) -> str | None:
        if found is None:
            return f"no {name} setting (looked for {' or '.join(WIDGET_NAMES[name])!s})"
        widget, choices = found
        if match_choice(name, value, choices) is None:
            return f"{name} {value!r} is not offered ({widget} offers {choices})"
        return None

    def _read_back(self) -> dict[str, str]:
        """What the camera reports for each setting applied, after applying it."""
        config = self._call(self.camera.get_config)
        return {name: self._value(config, widget) or "?" for name, widget in self.widgets.items()}

    def _init(self) -> None:
        gp = self.gp
        camera = gp.Camera()
        where = "on any port (camera.port not set)"
        if self.config.port is not None:
            where = f"on camera.port {self.config.port!r}"
            ports = gp.PortInfoList()
            ports.load()
            try:
                index = ports.lookup_path(self.config.port)
            except gp.GPhoto2Error:
                known = [ports[i].get_path() for i in range(len(ports))]
                raise CameraError(f"{self.device}: camera.port {self.config.port!r} is no port "
                                  f"gphoto2 knows ({known}, each with an address such as "
                                  "usb:001,004; `gphoto2 --auto-detect` lists the cameras)"
                                  ) from None
            camera.set_port_info(ports[index])
        try:
            self._call(camera.init)
        except CameraError as exc:
            raise CameraError(f"{self.device}: no camera found {where} ({exc}); is it on and "
                              "in PC mode, and not claimed by another program (gvfs)?") from None
        self.camera = camera
        config = self._call(camera.get_config)
        model = self._value(config, "cameramodel") or self._value(config, "model") or "unknown"
        if self.config.model is not None and self.config.model not in model:
            raise CameraError(f"{self.device}: the camera is a {model!r}, camera.model expects "
                              f"{self.config.model!r}")
        self.summary = {"model": model, "serial": self._value(config, "serialnumber")}

    def close(self) -> None:
        """Release the camera."""
        if self.camera is not None:
            with contextlib.suppress(self.gp.GPhoto2Error):
                self.camera.exit()
            self.camera = None

    def describe(self) -> dict[str, Any]:
        """Model, serial and the fixed settings as the camera reported them after they were
        applied (None: skipped, so unknown), with the widget each was set through."""
        return {**self.summary, "iso": self.applied.get("iso"),
                "aperture": self.applied.get("aperture"),
                "image_format": self.applied.get("imageformat"), "backend": "gphoto2",
                "settings_applied": dict(self.applied), "settings_skipped": list(self.skipped),
                "setting_widgets": dict(self.widgets)}

    # -- config tree --------------------------------------------------------------------------

    def _widget(self, config: Any, name: str) -> Any:
        ok, widget = self.gp.gp_widget_get_child_by_name(config, name)
        return widget if ok >= self.gp.GP_OK else None

    def _value(self, config: Any, name: str) -> str | None:
        widget = self._widget(config, name)
        return None if widget is None else str(widget.get_value())

    def _choices(self, name: str) -> list[str]:
        config = self._call(self.camera.get_config)
        widget = self._widget(config, name)
        if widget is None:
            raise CameraError(f"{self.device}: the camera has no {name!r} setting")
        return [str(c) for c in widget.get_choices()]

    def _apply(self, settings: dict[str, str]) -> None:
        """Set widgets (by their camera names) to values among their choices."""
        config = self._call(self.camera.get_config)
        for name, value in settings.items():
            widget = self._widget(config, name)
            if widget is None:
                raise CameraError(f"{self.device}: the camera has no {name!r} setting")
            widget.set_value(value)
        self._call(self.camera.set_config, config)

    # -- capture ------------------------------------------------------------------------------

    def exposure_for(self, exposure_s: float) -> float:
        """Seconds of the shutter choice nearest to ``exposure_s``."""
        return nearest_choice(self.shutter_choices, exposure_s)[1]

    def trigger(self, exposure_s: float, label: str = "") -> Exposure:
        """Set the nearest shutter choice and capture; the file stays on the camera."""
        choice, seconds = nearest_choice(self.shutter_choices, exposure_s)
        self._apply({"shutterspeed": choice})
        path = self._call(self.camera.capture, self.gp.GP_CAPTURE_IMAGE)
        log.info("%s: %s exposed %s (%s)", self.device, label, choice, path.name)
        return Exposure(path, seconds, exposure_s,
                        {**self.describe(), "shutterspeed": choice, "camera_file": path.name})

    def download(self, exposure: Exposure, dest: Path) -> Capture:
        """Download to ``dest``, delete on the camera if asked, drain events (a second file of
        the same shot is deleted, never downloaded into ``dest``)."""
        self._download(exposure.handle.folder, exposure.handle.name, Path(dest))
        self._drain_events()
        return Capture(Path(dest), exposure.exposure_s, exposure.nominal_exposure_s,
                       exposure.metadata)

    def capture(self, exposure_s: float, dest: Path, label: str = "") -> Capture:
        """Trigger, then download to ``dest``."""
        return self.download(self.trigger(exposure_s, label), dest)

    def _download(self, folder: str, name: str, dest: Path) -> None:
        dest.parent.mkdir(parents=True, exist_ok=True)
        camera_file = self._call(self.camera.file_get, folder, name, self.gp.GP_FILE_TYPE_NORMAL)
        tmp = dest.with_name(dest.name + ".part")
        camera_file.save(str(tmp))
        with open(tmp, "rb") as fh:
            kind = file_kind(fh.read(16))
        wanted = expected_kind(self.config.image_format)
        if wanted is not None and kind != wanted:
            tmp.unlink()
            raise CameraError(
                f"{self.device}: the camera delivered {name} as {kind} data where "
                f"camera.image_format {self.config.image_format!r} asks for {wanted}; the shot "
                "is not kept. Set the camera's image format (or quality) to "
                f"{self.config.image_format!r} on the body, or camera.image_format to what it "
                "delivers")
        shutil.move(tmp, dest)
        if self.config.delete_from_card:
            self._call(self.camera.file_delete, folder, name)

    def _drain_events(self) -> None:
        """Consume queued events; files added by the same shot (JPEG of RAW+JPEG) are deleted
        on the camera so they do not arrive with the next shot."""
        gp = self.gp
        while True:
            kind, data = self._call(self.camera.wait_for_event, EVENT_DRAIN_MS)
            if kind == gp.GP_EVENT_TIMEOUT:
                return
            if kind == gp.GP_EVENT_FILE_ADDED:
                log.info("%s: extra file %s/%s from the same shot", self.device, data.folder,
                         data.name)
                if self.config.delete_from_card:
                    self._call(self.camera.file_delete, data.folder, data.name)

    # -- error policy -------------------------------------------------------------------------

    def _call(self, fn: Any, *args: Any) -> Any:
        """Call a gphoto2 function: retry busy (-110) with back-off, re-initialise after the
        camera went away (-105, -52), raise everything else as CameraError."""
        gp = self.gp
        delay = self.config.busy_backoff_s
        busy = reinit = 0
        while True:
            try:
                return fn(*args)
            except gp.GPhoto2Error as exc:
                if exc.code == BUSY and busy < self.config.busy_retries:
                    busy += 1
                    log.warning("%s: busy (-110), retry %d in %.2f s", self.device, busy, delay)
                    time.sleep(delay)
                    delay *= 2
                    continue
                if exc.code in GONE and reinit < REINIT_ATTEMPTS and self.camera is not None:
                    reinit += 1
                    log.warning("%s: camera gone (%d), re-initialising", self.device, exc.code)
                    self._reinit()
                    fn = getattr(self.camera, fn.__name__)
                    continue
                if exc.code == BUSY:
                    raise CameraBusy(f"{self.device}: still busy after {busy} retries") from None
                if exc.code == NO_MEMORY or (exc.code == UNSPECIFIED and self._store_full):
                    self._store_full = True
                    raise CameraError(
                        f"{self.device}: the camera's store is full (gphoto2 error {exc.code}: "
                        f"{exc}; capture target {self.config.capture_target!r}). Free its card "
                        "or RAM: keep camera.delete_from_card = true, set camera.capture_target "
                        "to 'card' if its RAM fills, and power-cycle the camera; then rerun to "
                        "resume") from None
                raise CameraError(f"{self.device}: gphoto2 error {exc.code}: {exc}") from None

    def _reinit(self) -> None:
        with contextlib.suppress(self.gp.GPhoto2Error):
            self.camera.exit()
        camera = self.gp.Camera()
        camera.init()
        self.camera = camera
