"""The capture engine: runs a plan's shots on the devices and journals each one durably.

Order of work per shot: turn the plate (only when the angle changes; the driver waits until the
firmware reports Idle at the target and the settle time has passed), light the one LED (only
when it changes; currents are read back), confirm the plate stands still, expose and download
to a staging file, move the file into place (fsync, rename), then journal the shot with the
states read back. A shot is in the journal only once its file is complete; a crash at any moment
leaves at most a staging file, which is ignored, and the shot is taken again on resume.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass

from rig.camera import Camera, CameraBusy
from rig.capture_dir import CaptureDir, ShotRecord, now_iso
from rig.errors import CaptureDirError, LumirigError
from rig.hdr import read_raw
from rig.light import ScpiLight
from rig.metering import choose_bracket
from rig.operator import Operator
from rig.plan import Shot, ViewPlan
from rig.plan_config import Metering
from rig.turntable import GrblTurntable

log = logging.getLogger("lumirig.engine")

CAPTURE_ATTEMPTS = 4
STILL_POLLS = 200


class EngineError(LumirigError):
    """A shot could not be taken after retries; the journal holds everything before it."""


@dataclass
class Progress:
    """What the engine reports after each shot: done and total counts, the shot, seconds."""

    done: int
    total: int
    shot: Shot
    elapsed_s: float


class Engine:
    """Takes the shots of a plan that a capture directory does not hold yet."""

    def __init__(self, turntable: GrblTurntable, light: ScpiLight, camera: Camera,
                 capture: CaptureDir, min_free_bytes: int = 200 * 1024**2,
                 operator: Operator | None = None) -> None:
        self.turntable = turntable
        self.light = light
        self.camera = camera
        self.capture = capture
        self.min_free_bytes = min_free_bytes
        self.operator = operator
        self._board: int | None = None
        self._angle: float | None = None
        self._reported = 0.0
        self._lit: tuple[int, float] | None = None
        self._readback: dict[str, float] = {}

    def pending(self, shots: list[Shot]) -> tuple[list[Shot], dict]:
        """Shots still to take (missing, or damaged on disk) and the damaged ones' attempts."""
        journaled = self.capture.shots()
        damaged = {}
        for record, why in self.capture.damaged():
            log.warning("will retake %s: %s", record.key.relpath(), why)
            damaged[record.key] = record.attempt + 1
        todo = [s for s in shots if s.key not in journaled or s.key in damaged]
        return todo, damaged

    def run(self, shots: list[Shot], progress: Callable[[Progress], None] | None = None) -> int:
        """Take every pending shot; returns how many were taken. Lights are off at the end."""
        todo, retakes = self.pending(shots)
        done_before = len(shots) - len(todo)
        start = time.monotonic()
        boards = sum(1 for s in shots if s.board_pose is not None)
        try:
            for i, shot in enumerate(todo):
                self._board_for(shot, boards)
                self._take(shot, retakes.get(shot.key, 0))
                if progress is not None:
                    progress(Progress(done_before + i + 1, len(shots), shot,
                                      time.monotonic() - start))
        finally:
            self._lights_off()
        return len(todo)

    def run_metered(self, views: list[ViewPlan], metering: Metering, start_s: float,
                    progress: Callable[[Progress], None] | None = None) -> int:
        """Take every view with a bracket chosen by metering when the view is reached; a view
        already begun keeps the bracket its journal entries record. Returns shots taken."""
        journaled = self.capture.shots()
        damaged = {rec.key: rec.attempt + 1 for rec, _ in self.capture.damaged()}
        taken = 0
        start = time.monotonic()
        try:
            for i, view in enumerate(views):
                begun = [r for k, r in journaled.items()
                         if (k.part, k.angle, k.light) == (view.part, view.angle_index,
                                                           view.light_index)]
                if begun and begun[0].bracket_s:
                    bracket = begun[0].bracket_s
                else:
                    bracket = self._meter_view(view, metering, start_s)
                for shot in view.shots(bracket):
                    if shot.key in journaled and shot.key not in damaged:
                        continue
                    self._take(shot, damaged.get(shot.key, 0), bracket)
                    taken += 1
                if progress is not None:
                    progress(Progress(i + 1, len(views), view.shots(bracket)[-1],
                                      time.monotonic() - start))
        finally:
            self._lights_off()
        return taken

    def _lights_off(self) -> None:
        try:
            self.light.all_off()
        except LumirigError as exc:
            log.warning("could not switch the lights off: %s", exc)

    def _meter_view(self, view: ViewPlan, metering: Metering, start_s: float) -> list[float]:
        probe = view.shots([metering.max_exposure_s])[0]
        self._position(probe)
        self._lighting(probe)
        self._ensure_still(probe)
        path = self.capture.root / "log" / ".meter.dng"
        path.parent.mkdir(parents=True, exist_ok=True)

        def meter(t: float):
            got = self.camera.capture(t, path, label=f"meter/{probe.key.relpath()}/{t:.6g}")
            return read_raw(path, got.exposure_s)

        bracket = choose_bracket(meter, metering, start_s, self.camera.exposure_for)
        path.unlink(missing_ok=True)
        log.info("metered %s: bracket %s s", probe.key.relpath(), bracket)
        return bracket

    def _board_for(self, shot: Shot, total: int) -> None:
        """Have the operator place (or remove) the board before the shot needs it."""
        if shot.board_pose == self._board:
            return
        if self.operator is None:
            raise EngineError("intrinsics shots need an operator to place the board")
        if shot.board_pose is None:
            self.operator.remove_board()
        else:
            self.operator.place_board(shot.board_pose, total)
        self._board = shot.board_pose

    def _check_disk(self) -> None:
        free = shutil.disk_usage(self.capture.root).free
        if free < self.min_free_bytes:
            raise CaptureDirError(
                f"{self.capture.root}: only {free / 1024**2:.0f} MiB free, below the "
                f"{self.min_free_bytes / 1024**2:.0f} MiB the session keeps in reserve; "
                "free space and rerun the same command to resume"
            )

    def _position(self, shot: Shot) -> float:
        if self._angle is None or abs(self._angle - shot.angle_deg) > 1e-9:
            reported = self.turntable.move_to(shot.angle_deg)
            self._angle = shot.angle_deg
            self._reported = reported
        return self._reported

    def _lighting(self, shot: Shot) -> dict[str, float]:
        if self._lit != (shot.channels, shot.current_a):
            self._readback = self.light.light_set(shot.channels, shot.current_a)
            self._lit = (shot.channels, shot.current_a)
        return self._readback

    def _ensure_still(self, shot: Shot) -> float:
        """The plate must stand still at the target when the shutter opens."""
        tol = self.turntable.config.position_tolerance_deg
        for _ in range(STILL_POLLS):
            status = self.turntable.status()
            angle = status.mpos[self.turntable.axis_index] % 360.0
            off = min(abs(angle - shot.angle_deg % 360), 360 - abs(angle - shot.angle_deg % 360))
            if status.state == "Idle" and off < tol:
                return angle
            if status.state == "Idle":
                self._angle = None  # the plate is somewhere else: move again
                self._position(shot)
            else:
                time.sleep(0.02)
        raise EngineError(f"turntable did not stand still at {shot.angle_deg} deg")

    def _take(self, shot: Shot, attempt: int, bracket: list[float] | None = None) -> None:
        self._check_disk()
        last: Exception | None = None
        for _ in range(CAPTURE_ATTEMPTS):
            try:
                self._position(shot)
                readback = self._lighting(shot)
                angle = self._ensure_still(shot)
                staged = self.capture.staging_path(shot.key)
                t_start = now_iso()
                got = self.camera.capture(shot.exposure_s, staged, label=shot.key.relpath())
                rel, digest, size = self.capture.store(shot.key, staged, retake=attempt > 0)
                self.capture.record(ShotRecord(
                    key=shot.key, file=rel, sha256=digest, size_bytes=size,
                    exposure_s=got.exposure_s, exposure_nominal_s=shot.exposure_s,
                    angle_deg=angle, led_current_a=readback, t_start=t_start, t_end=now_iso(),
                    camera=got.metadata, attempt=attempt, bracket_s=bracket,
                ))
                return
            except CameraBusy as exc:
                last = exc
                time.sleep(0.1)
            except CaptureDirError:
                raise
            except LumirigError as exc:
                last = exc
                log.warning("shot %s failed (%s); retrying", shot.key, exc)
                self._angle = None
                self._lit = None
        raise EngineError(f"shot {shot.key.relpath()} failed {CAPTURE_ATTEMPTS} times: {last}")
