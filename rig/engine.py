"""The capture engine: runs a plan's shots on the devices and journals each one durably.

Order of work per shot: turn the plate (only when the angle changes; the driver waits until the
firmware reports Idle at the target and the settle time has passed), light the LEDs (only when
they change; currents are read back), wait for the previous shot's download, confirm the plate
stands still, expose; then, in a background thread while the next shot's move and lighting go
on, download to a staging file, move the file into place (fsync, rename) and journal the shot
with the states read back. Shots reach the journal in order, one at a time. A shot is in the
journal only once its file is complete; a crash at any moment leaves at most a staging file (or
an unjournaled file), which is ignored, and the shot is taken again on resume.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

from rig.camera import Camera, CameraBusy, Exposure
from rig.capture_dir import CaptureDir, ShotRecord, now_iso
from rig.devices import Light, PositionLost, Turntable
from rig.errors import CaptureDirError, LumirigError
from rig.hdr import read_raw
from rig.metering import choose_bracket
from rig.operator import Operator
from rig.plan import Shot, ViewPlan
from rig.plan_config import Metering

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

    def __init__(self, turntable: Turntable, light: Light, camera: Camera,
                 capture: CaptureDir, min_free_bytes: int = 200 * 1024**2,
                 operator: Operator | None = None) -> None:
        self.turntable = turntable
        self.light = light
        self.camera = camera
        self.capture = capture
        self.min_free_bytes = min_free_bytes
        self.operator = operator
        self._board: int | None = None
        self._object: bool | None = None  # unknown until the empty part asks for it
        self._angle: float | None = None
        self._reported = 0.0
        self._lit: tuple[tuple[int, ...], float] | None = None
        self._readback: dict[str, float] = {}
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="download")
        self._inflight: tuple[Shot, int, list[float] | None, Future] | None = None
        self.retaken: dict[str, str] = {}  # raw file -> why it was taken again

    def pending(self, shots: list[Shot]) -> tuple[list[Shot], dict]:
        """Shots still to take (missing, or damaged on disk) and the damaged ones' attempts."""
        journaled = self.capture.shots()
        damaged = self._retakes()
        todo = [s for s in shots if s.key not in journaled or s.key in damaged]
        return todo, damaged

    def _retakes(self) -> dict:
        """Journaled shots whose file is missing or damaged, with their next attempt number."""
        damaged = {}
        for record, why in self.capture.damaged():
            log.warning("will retake %s: %s", record.key.relpath(), why)
            damaged[record.key] = record.attempt + 1
            self.retaken[record.key.relpath()] = why
        return damaged

    def run(self, shots: list[Shot], progress: Callable[[Progress], None] | None = None) -> int:
        """Take every pending shot; returns how many were taken. Lights are off at the end."""
        boards = sum(1 for s in shots if s.board_pose is not None)
        steps = [lambda s=s: ([s], None) for s in shots]
        return self._run(steps, self.capture.shots(), boards, progress)

    def run_metered(self, views: list[ViewPlan], metering: Metering, start_s: float,
                    progress: Callable[[Progress], None] | None = None) -> int:
        """Take every view with a bracket chosen by metering when the view is reached; a view
        already begun keeps the bracket its journal entries record. Returns shots taken."""
        journaled = self.capture.shots()

        def step(view: ViewPlan) -> Callable[[], tuple[list[Shot], list[float]]]:
            def shots() -> tuple[list[Shot], list[float]]:
                begun = [r for k, r in journaled.items()
                         if (k.part, k.angle, k.light) == (view.part, view.angle_index,
                                                           view.light_index)]
                if begun and begun[0].bracket_s:
                    bracket = begun[0].bracket_s
                else:
                    bracket = self._meter_view(view, metering, start_s)
                return view.shots(bracket), bracket
            return shots

        return self._run([step(v) for v in views], journaled, 0, progress)

    def _run(self, steps: list[Callable[[], tuple[list[Shot], list[float] | None]]],
             journaled: dict, boards: int, progress: Callable[[Progress], None] | None) -> int:
        """The one step loop: each step yields its shots (and their bracket) when reached;
        shots journaled and intact are skipped, damaged ones retaken; progress per step."""
        damaged = self._retakes()
        taken = 0
        start = time.monotonic()
        try:
            for i, step in enumerate(steps):
                shots, bracket = step()
                for shot in shots:
                    if shot.key in journaled and shot.key not in damaged:
                        continue
                    self._board_for(shot, boards)
                    self._object_for(shot.key.part)
                    self._take(shot, damaged.get(shot.key, 0), bracket)
                    taken += 1
                if progress is not None:
                    progress(Progress(i + 1, len(steps), shots[-1], time.monotonic() - start))
            self._settle_download()  # the last shot too must reach the journal, or it is an error
        finally:
            self._lights_off()
        return taken

    def _lights_off(self) -> None:
        """End of a run, also an interrupted or failed one: let a shot still in flight reach
        the journal if it can, then switch the lights off."""
        try:
            self._settle_download()
        except LumirigError as exc:
            log.warning("the last shot could not be completed: %s", exc)
        try:
            self.light.all_off()
        except LumirigError as exc:
            log.warning("could not switch the lights off: %s", exc)

    def _meter_view(self, view: ViewPlan, metering: Metering, start_s: float) -> list[float]:
        probe = view.shots([metering.max_exposure_s])[0]
        self._object_for(probe.key.part)
        self._position(probe)
        self._lighting(probe)
        self._settle_download()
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

    def _object_for(self, part: str) -> None:
        """Have the operator take the object off the plate for the empty part and put it back
        for the parts after it. A session without an empty part never asks, nor does a
        resumed one whose empty part is complete (the object stands on the plate)."""
        want = part != "empty"
        if want == self._object or (self._object is None and want):
            return
        if self.operator is None:
            raise EngineError(f"the {part} part needs an operator to "
                              f"{'put the object on' if want else 'take the object off'} "
                              "the plate")
        if want:
            self.operator.place_object()
        else:
            self.operator.remove_object()
        self._object = want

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
        tol = self.turntable.tolerance_deg
        for _ in range(STILL_POLLS):
            angle, still = self.turntable.where()
            off = min(abs(angle - shot.angle_deg % 360), 360 - abs(angle - shot.angle_deg % 360))
            if still and off < tol:
                return angle
            if still:
                self._angle = None  # the plate is somewhere else: move again
                self._position(shot)
            else:
                time.sleep(0.02)
        raise EngineError(f"turntable did not stand still at {shot.angle_deg} deg")

    def _take(self, shot: Shot, attempt: int, bracket: list[float] | None = None) -> None:
        """Expose ``shot``; its download and journaling run in the background while the next
        shot's move and lighting happen, and must finish before the next exposure."""
        self._check_disk()
        last: Exception | None = None
        for _ in range(CAPTURE_ATTEMPTS):
            try:
                self._position(shot)
                readback = self._lighting(shot)
                self._settle_download()
                angle = self._ensure_still(shot)
                t_start = now_iso()
                exposure = self.camera.trigger(shot.exposure_s, label=shot.key.relpath())
                future = self._pool.submit(self._finish, shot, exposure, attempt, bracket, angle,
                                           readback, t_start)
                self._inflight = (shot, attempt, bracket, future)
                return
            except CameraBusy as exc:
                last = exc
                time.sleep(0.1)
            except (CaptureDirError, PositionLost):
                raise
            except LumirigError as exc:
                last = exc
                log.warning("shot %s failed (%s); retrying", shot.key, exc)
                self._angle = None
                self._lit = None
        raise EngineError(f"shot {shot.key.relpath()} failed {CAPTURE_ATTEMPTS} times: {last}")

    def _finish(self, shot: Shot, exposure: Exposure, attempt: int, bracket: list[float] | None,
                angle: float, readback: dict[str, float], t_start: str) -> None:
        staged = self.capture.staging_path(shot.key)
        got = self.camera.download(exposure, staged)
        rel, digest, size = self.capture.store(shot.key, staged, retake=attempt > 0)
        self.capture.record(ShotRecord(
            key=shot.key, file=rel, sha256=digest, size_bytes=size,
            exposure_s=got.exposure_s, exposure_nominal_s=shot.exposure_s, angle_deg=angle,
            led_current_a=readback, t_start=t_start, t_end=now_iso(), camera=got.metadata,
            attempt=attempt, bracket_s=bracket, plate_zero=self.turntable.zero,
        ))

    def _settle_download(self) -> None:
        """Wait for the shot in flight to be downloaded and journaled; retake it if that
        failed (the plate and light are set up again for it), at most ``CAPTURE_ATTEMPTS``
        times, then stop with an error naming the shot (everything journaled is kept)."""
        failures = 0
        while self._inflight is not None:
            shot, attempt, bracket, future = self._inflight
            self._inflight = None
            try:
                future.result()
            except CaptureDirError:
                raise
            except LumirigError as exc:
                failures += 1
                if failures >= CAPTURE_ATTEMPTS:
                    raise EngineError(f"shot {shot.key.relpath()}: the download failed "
                                      f"{failures} times ({exc}); every shot journaled before "
                                      "it is kept, rerun to resume") from None
                log.warning("download of %s failed (%s); taking it again", shot.key.relpath(),
                            exc)
                self.retaken[shot.key.relpath()] = f"download failed: {exc}"
                self._angle = None
                self._lit = None
                self._take(shot, attempt, bracket)
        if failures:
            self._angle = None
            self._lit = None
