"""The simulated camera: renders the shared world at the moment of the shot, writes a DNG.

It implements the rig's camera interface (the one seam that cannot be lower here: there is no
USB camera to emulate), with a choice list of shutter speeds like a real camera's, the sensor
model of the scene, and an optional busy fault like gphoto2's -110.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import threading
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from rig.camera import CameraBusy, CameraError, Capture, Exposure
from rig.rig_config import Camera as CameraConfig
from rig.shutter import nearest_choice
from sim.faults import Faults
from sim.render import SceneRenderer
from sim.scene import Scene
from sim.shot import CAMERA_MODEL, take_shot
from sim.world import World

# Third-stop shutter speeds from 30 s to 1/8000 s, as a DSLR lists them.
SHUTTER_CHOICES = [
    "30", "25", "20", "15", "13", "10", "8", "6", "5", "4", "3.2", "2.5", "2", "1.6", "1.3",
    "1", "0.8", "0.6", "0.5", "0.4", "0.3", "1/4", "1/5", "1/6", "1/8", "1/10", "1/13",
    "1/15", "1/20", "1/25", "1/30", "1/40", "1/50", "1/60", "1/80", "1/100", "1/125",
    "1/160", "1/200", "1/250", "1/320", "1/400", "1/500", "1/640", "1/800", "1/1000",
    "1/1250", "1/1600", "1/2000", "1/2500", "1/3200", "1/4000", "1/5000", "1/6400", "1/8000",
]


SPOOL_PREFIX = "lumirig-simcam-"


def _remove_stale_spools() -> None:
    """Remove spool folders of simulated cameras whose process is gone (killed before it
    could close): their names carry the pid, so a live process's folder is never touched."""
    for path in Path(tempfile.gettempdir()).glob(f"{SPOOL_PREFIX}*-*"):
        pid = path.name[len(SPOOL_PREFIX):].split("-", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(path, ignore_errors=True)
        except PermissionError:  # another user's live process
            continue


class SimulatedCamera:
    """A camera looking at the simulated world; thread-safe."""

    def __init__(self, config: CameraConfig, scene: Scene, world: World, seed: int = 0,
                 faults: Faults | None = None, exact_shutter: bool = False) -> None:
        self.config = config
        self.scene = scene
        self.world = world
        self.faults = faults or Faults()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.exact_shutter = exact_shutter
        self.renderer: SceneRenderer | None = None
        self._empty_renderer: SceneRenderer | None = None
        self._lock = threading.Lock()
        self._spool: Path | None = None  # made on connect, removed on close
        self.shots = 0
        self.downloads = 0
        self.truth: dict[str, dict[str, Any]] = {}
        self.truth_log: Path | None = None

    def connect(self) -> None:
        """Prepare the renderer and the folder that holds shots until their download."""
        if self._spool is None:
            _remove_stale_spools()
            self._spool = Path(tempfile.mkdtemp(prefix=f"{SPOOL_PREFIX}{os.getpid()}-"))
        if self.renderer is None:
            self.renderer = SceneRenderer(self.scene)

    def close(self) -> None:
        """Drop the renderer's caches and any shot never downloaded."""
        for renderer in (self.renderer, self._empty_renderer):
            if renderer is not None:
                renderer.close()
        self.renderer = self._empty_renderer = None
        if self._spool is not None:
            shutil.rmtree(self._spool, ignore_errors=True)
            self._spool = None

    def describe(self) -> dict[str, Any]:
        """Identity and fixed settings."""
        return {"model": CAMERA_MODEL, "serial": "SIM0001", "iso": self.config.iso,
                "aperture": self.config.aperture, "image_format": "DNG", "backend": "simulated"}

    def exposure_for(self, exposure_s: float) -> float:
        """The nominal seconds of the shutter choice nearest to ``exposure_s``."""
        if self.exact_shutter:
            return exposure_s
        return nearest_choice(SHUTTER_CHOICES, exposure_s)[1]

    def trigger(self, exposure_s: float, label: str = "") -> Exposure:
        """Expose the world as it is now (rendered into a file held until download). A
        ``label`` seeds the noise of this shot, so the same shot taken again is the same."""
        if self.faults.roll(self.faults.camera_busy_p):
            raise CameraBusy("camera (simulated): busy (-110)")
        if self.faults.roll(self.faults.camera_timeout_p):
            time.sleep(self.faults.camera_timeout_s)
            raise CameraError("camera (simulated): timeout (-10) waiting for the capture")
        self.connect()
        assert self.renderer is not None and self._spool is not None
        nominal = self.exposure_for(exposure_s)
        with self._lock:
            now = time.monotonic()
            angle = self.world.plate_angle(now)
            moving = self.world.plate_moving_at(now)
            currents = {ch - 1: a for ch, a in self.world.lit().items()
                        if ch - 1 < len(self.scene.led_positions)}
            rng = (np.random.default_rng([self.seed, zlib.crc32(label.encode())]) if label
                   else self.rng)
            board = self.world.board_pose
            present = self.world.object_present
            held = self._spool / f"shot{self.shots:06d}.dng"
            shot = take_shot(self._renderer(present), angle, currents, nominal,
                             self.config.iso, rng, held, board)
            self.shots += 1
        self._record_truth(label, {
            "exposure_nominal_s": nominal, "exposure_s": shot.exposure_s,
            "plate_angle_deg": angle, "plate_moving": moving, "board_pose": board,
            "object_present": present,
            "lit_channels": sorted(ch + 1 for ch in currents)})
        meta = {**self.describe(), "shutter": self.shutter_choice(exposure_s)}
        return Exposure(held, nominal, exposure_s, meta)

    def _renderer(self, object_present: bool) -> SceneRenderer:
        """The renderer of the world with or without the object on the plate."""
        assert self.renderer is not None
        if object_present:
            return self.renderer
        if self._empty_renderer is None:
            self._empty_renderer = SceneRenderer(self.scene.without_object())
        return self._empty_renderer

    def shutter_choice(self, exposure_s: float) -> str:
        """The shutter choice string a real camera would report for ``exposure_s``."""
        if self.exact_shutter:
            return f"{exposure_s:g}"
        return nearest_choice(SHUTTER_CHOICES, exposure_s)[0]

    def _record_truth(self, label: str, truth: dict[str, Any]) -> None:
        """What only the simulator knows about a shot: kept by label (the latest take) and,
        with ``truth_log`` set, appended to it as a JSON line (``truth/shots.jsonl``)."""
        self.truth[label] = truth
        if self.truth_log is not None:
            self.truth_log.parent.mkdir(parents=True, exist_ok=True)
            with self.truth_log.open("a") as fh:
                fh.write(json.dumps({"label": label, **truth}) + "\n")

    def download(self, exposure: Exposure, dest: Path) -> Capture:
        """Move the held file to ``dest``."""
        self.downloads += 1
        if 0 <= self.faults.download_fail_after < self.downloads:
            raise CameraError("camera (simulated): I/O error (-7) while downloading")
        shutil.move(exposure.handle, dest)
        return Capture(Path(dest), exposure.exposure_s, exposure.nominal_exposure_s,
                       exposure.metadata)

    def capture(self, exposure_s: float, dest: Path, label: str = "") -> Capture:
        """Trigger, then download to ``dest``."""
        return self.download(self.trigger(exposure_s, label), dest)
