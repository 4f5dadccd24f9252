"""``lumirig capture`` (run or dry-run a session) and ``lumirig hdr`` (merge brackets)."""

from __future__ import annotations

import logging
import math
import shutil
import sys
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from rig.atomic import is_disk_full
from rig.cli.config_kinds import load_any
from rig.errors import CaptureDirError, ConfigError, DiskFullError
from rig.lock_file import directory_lock

if TYPE_CHECKING:  # the session's modules load when a session runs, not for `--help`
    from rig.capture_dir import CaptureDir
    from rig.plan_config import PlanConfig

EV_TOLERANCE = 1 / 3 + 1e-6
HDR_VIEWS_IN_FLIGHT = 2


def _check_exposures(camera, plan: PlanConfig, plan_file: Path) -> None:
    brackets = [("bracket", plan.bracket.exposures_s)]
    if plan.spheres.exposures_s is not None:
        brackets.append(("spheres", plan.spheres.exposures_s))
    if plan.silhouettes is not None and plan.silhouettes.exposures_s is not None:
        brackets.append(("silhouettes", plan.silhouettes.exposures_s))
    for table, exposures in brackets:
        for i, e in enumerate(exposures):
            got = camera.exposure_for(e)
            if abs(math.log2(got / e)) > EV_TOLERANCE:
                raise ConfigError(
                    f"{plan_file}: {table}.exposures_s[{i}]: the camera cannot expose {e} s; "
                    f"the nearest it offers is {got} s"
                )


class _SessionLogHandler(logging.FileHandler):
    """The session log: a failed write (a full disk) must not fail the run or print a
    traceback per record; the first failure is said once on stderr, then it stays quiet."""

    failed = False

    def handleError(self, record: logging.LogRecord) -> None:  # noqa: N802 (logging API)
        if not self.failed:
            self.failed = True
            sys.stderr.write(f"warning: cannot write {self.baseFilename}; the session log "
                             "stops here\n")


def _session_log(out: Path) -> logging.Handler:
    (out / "log").mkdir(parents=True, exist_ok=True)
    handler = _SessionLogHandler(out / "log" / "session.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    handler.setLevel(logging.DEBUG)
    root = logging.getLogger("lumirig")
    root.setLevel(logging.DEBUG)
    root.addHandler(handler)
    return handler


def capture(
    rig_file: Annotated[Path, typer.Argument(help="rig config (TOML)")],
    plan_file: Annotated[Path, typer.Argument(help="capture plan config (TOML)")],
    out: Annotated[Path, typer.Option("--out", help="capture directory (created or resumed)")],
    dry_run: Annotated[bool, typer.Option(help="check and estimate, move nothing")] = False,
) -> None:
    """Run a capture session into OUT, or resume it: rerunning the same command continues
    from the first missing shot."""
    from rig.capture_dir import CaptureDir
    from rig.cli.rig_factory import camera_only, scene_snapshot
    from rig.estimate import estimate
    from rig.plan import plan_shots, require_valid

    console = Console(soft_wrap=True)
    if str(out) in ("", "."):
        raise ConfigError("--out: give the session its own directory (got the current one)")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: --out is a file, not a directory")
    _, rig = load_any(rig_file, expect="rig")
    _, plan = load_any(plan_file, expect="plan")
    require_valid(plan, rig, str(plan_file))
    shots = plan_shots(plan)
    configs = {"rig": rig.model_dump(mode="json"), "plan": plan.model_dump(mode="json")}
    scene = scene_snapshot(rig, rig_file)
    pixels = None
    if scene is not None:
        configs["scene"] = scene
        camera = scene["config"]["camera"]
        pixels = camera["width"] * camera["height"]
    cost = estimate(rig, plan, len(shots), pixels)
    if dry_run:
        table = Table(title=f"dry run: {plan.name} on {rig.name}")
        table.add_column("item")
        table.add_column("value")
        table.add_row("shots", str(len(shots)))
        table.add_row("views (angle x LED)", str(len(shots) // len(plan.bracket.exposures_s)))
        table.add_row("estimated duration", f"{cost.seconds / 60:.1f} min (moves "
                      f"{cost.moves_s / 60:.1f} min)")
        table.add_row("disk space", f"{_mib(cost.bytes)} raw, then {_mib(cost.hdr_bytes)} of "
                      f"HDR images (lumirig hdr); {_mib(shutil.disk_usage(_existing(out)).free)} "
                      "free")
        with camera_only(rig, rig_file) as camera:  # a dry run touches no port
            if camera is not None:
                _check_exposures(camera, plan, plan_file)
                table.add_row("exposures", "all offered by the camera")
            else:
                table.add_row("exposures", "checked when the camera is connected")
        table.add_row("LED currents", f"{plan.lights.current_a} A within every channel's limit")
        how, changed = CaptureDir.binding(out, configs)  # refuses what a capture would
        if how == "resume":
            state = f"resumes ({_count(len(CaptureDir.open(out).shots()), 'shot')} journaled)"
        elif how == "rebind":
            state = f"an empty session, rebound to these settings ({', '.join(changed[:6])})"
        else:
            state = "a new session"
        table.add_row("--out", state)
        console.print(table)
        return
    out.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(out).free
    if free < cost.bytes:
        raise ConfigError(f"{out}: the session needs about {_mib(cost.bytes)} (and its HDR "
                          f"images {_mib(cost.hdr_bytes)} more), only {_mib(free)} are free")
    with directory_lock(out, "capture"):
        try:
            _capture(console, rig, rig_file, plan, plan_file, shots, out, configs)
        except (DiskFullError, OSError) as exc:
            if not is_disk_full(exc):
                raise
            safe = len(CaptureDir.open(out).shots())
            where = str(exc) if isinstance(exc, DiskFullError) else f"{out}: {exc.strerror}"
            raise DiskFullError(f"{where}: {_count(safe, 'shot')} journaled and safe; free "
                                "space and rerun the same command to resume") from None


def _capture(console, rig, rig_file, plan, plan_file, shots, out, configs) -> None:
    """The capture session proper, with the directory locked."""
    from rig.capture_dir import CaptureDir
    from rig.cli.rig_factory import build_devices, record_truth
    from rig.engine import Engine
    from rig.operator import ConsoleOperator
    from rig.plan import metered, plan_views

    cap = CaptureDir.create(out, configs)
    if cap.rebound:
        console.print(f"{out}: no shot had been taken, so the session now uses the new "
                      f"settings ({', '.join(cap.rebound[:6])} changed)")
    handler = _session_log(out)
    try:
        with build_devices(rig, rig_file) as dev:
            record_truth(dev, out / "truth", plan.angles_deg())
            dev.camera.connect()
            _check_exposures(dev.camera, plan, plan_file)
            dev.turntable.connect()
            dev.light.connect()
            if dev.virtual is not None:
                operator = dev.virtual.operator
                if plan.intrinsics is not None and "intrinsics" in plan.parts and \
                        plan.intrinsics.poses > operator.poses:
                    raise ConfigError(
                        f"{plan_file}: intrinsics.poses: {plan.intrinsics.poses} poses asked, "
                        f"the simulated scene has {operator.poses} board poses (scene board.poses)"
                    )
            else:
                operator = ConsoleOperator()
            engine = Engine(dev.turntable, dev.light, dev.camera, cap, operator=operator)
            columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                       TimeRemainingColumn()]
            with Progress(*columns, console=console) as bar:
                if plan.metering.enabled:
                    fixed = [s for s in shots if not metered(plan, s.key.part)]
                    task = bar.add_task("fixed brackets", total=max(1, len(fixed)))
                    taken = engine.run(fixed, lambda p: bar.update(task, completed=p.done))
                    views = plan_views(plan)
                    task = bar.add_task("metered views", total=len(views))
                    taken += engine.run_metered(
                        views, plan.metering, plan.bracket.exposures_s[0],
                        lambda p: bar.update(task, completed=p.done))
                else:
                    todo, _ = engine.pending(shots)
                    task = bar.add_task("capturing", total=len(shots),
                                        completed=len(shots) - len(todo))
                    taken = engine.run(shots, lambda p: bar.update(task, completed=p.done))
            for device in (dev.turntable, dev.light, dev.camera):
                device.close()
    finally:
        cap.close()
        logging.getLogger("lumirig").removeHandler(handler)
        handler.close()
    console.print(f"{out}: {_count(taken, 'shot')} taken this run, "
                  f"{len(CaptureDir.open(out).shots())} journaled in all")
    if engine.retaken:
        shown = "; ".join(f"{f} ({why})" for f, why in list(engine.retaken.items())[:5])
        more = f"; and {len(engine.retaken) - 5} more" if len(engine.retaken) > 5 else ""
        console.print(f"{_count(len(engine.retaken), 'shot')} taken again: {shown}{more} "
                      "(details in log/session.log)")


def _mib(n: int) -> str:
    """Bytes as MiB below 10 GiB, else GiB."""
    return f"{n / 1024**2:.0f} MiB" if n < 10 * 1024**3 else f"{n / 1024**3:.1f} GiB"


def _existing(path: Path) -> Path:
    """``path`` or the nearest folder above it that exists (where its files would go)."""
    path = Path(path).absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _count(n: int, noun: str) -> str:
    """``1 shot``, ``2 shots``."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _noise_model(capture_dir: Path):
    """The measured noise model (``DIR/calibration/sensor.json`` from ``lumirig calibrate
    sensor``), else the default with a word on where it came from."""
    from calibration.sensor import default_output, load
    from rig.hdr import NoiseModel

    path = default_output(capture_dir)
    if path.is_file():
        data = load(path)
        return NoiseModel(data["gain_dn_per_e"], data["read_noise_dn"]), f"measured, {path}"
    return NoiseModel(), "default: run `lumirig calibrate sensor` on a sensor part to measure it"


def hdr(
    capture_dir: Annotated[Path, typer.Argument(help="capture directory")],
    force: Annotated[bool, typer.Option(help="merge even views that are up to date")] = False,
) -> Merged:
    """Merge every complete bracket of CAPTURE_DIR into hdr/<part>/a<AAA>_l<LL>.exr."""
    console = Console(soft_wrap=True)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=console) as bar:
        task = bar.add_task("merging", total=None)

        def tick(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        merged = merge_capture(capture_dir, force, tick)
    console.print(f"noise model: gain {merged.noise.gain_dn_per_e:.4f} DN/e, read noise "
                  f"{merged.noise.read_noise_dn:.3f} DN ({merged.noise_source})\n"
                  f"{capture_dir}: {merged.describe()}")
    merged.raise_failures()
    return merged


@dataclass(frozen=True)
class Merged:
    """What an HDR merge of a capture did: views ``merged`` now, ``up_to_date``, the
    brackets still ``incomplete`` and the planned views ``not_started``, the noise model
    used and where it came from, and a message per view whose raw files were damaged."""

    merged: int
    up_to_date: int
    incomplete: int
    not_started: int
    noise: Any
    noise_source: str
    failed: list[str]

    def describe(self) -> str:
        """One line: what was merged and what is left to capture."""
        left = (f"{_count(self.incomplete, 'incomplete bracket')} and "
                f"{_count(self.not_started, 'view')} not captured yet (rerun lumirig capture "
                "to finish)") if self.incomplete or self.not_started \
            else "every planned view captured"
        return f"{_count(self.merged, 'view')} merged, {self.up_to_date} up to date; {left}"

    def raise_failures(self) -> None:
        """A :class:`CaptureDirError` naming the damaged views, if any."""
        if self.failed:
            more = f" (and {len(self.failed) - 1} more views)" if len(self.failed) > 1 else ""
            raise CaptureDirError(f"{self.failed[0]}{more}; those views were not merged: "
                                  "retake them (move the damaged raw files away and rerun "
                                  "lumirig capture)")


def merge_capture(capture_dir: Path, force: bool = False,
                  progress: Callable[[int, int], None] | None = None) -> Merged:
    """Merge every complete bracket of ``capture_dir`` (the capture locked meanwhile);
    ``progress`` (optional) is called with (views done, views to do). A damaged raw stops its
    own view, not the others (see :attr:`Merged.failed`)."""
    from rig.capture_dir import CaptureDir

    cap = CaptureDir.open(capture_dir)
    with directory_lock(capture_dir, "hdr"):
        try:
            return _hdr(cap, capture_dir, force, progress or (lambda *a: None))
        except (DiskFullError, OSError) as exc:
            if not is_disk_full(exc):
                raise
            where = str(exc) if isinstance(exc, DiskFullError) else f"{capture_dir}: {exc}"
            raise DiskFullError(f"{where}; the views merged before it are kept: free space "
                                "and rerun lumirig hdr") from None


def _hdr(cap: CaptureDir, capture_dir: Path, force: bool,
         tick: Callable[[int, int], None]) -> Merged:
    """The merge proper, with the directory locked."""
    from rig.hdr import merge_view
    from rig.plan import plan_shots
    from rig.plan_config import PlanConfig
    from rig.rig_config import RigConfig

    plan = cap.config("plan", PlanConfig)
    rig_cfg = cap.config("rig", RigConfig)
    noise, source = _noise_model(capture_dir)
    brackets = cap.brackets()

    def wanted(records) -> int:
        if records[0].key.part == "intrinsics":
            return 1
        key = records[0].key
        return len(records[0].bracket_s) if records[0].bracket_s else len(
            plan.exposures_s(key.part, key.angle))

    complete = {v: r for v, r in brackets.items()
                if v.part != "sensor" and len(r) == wanted(r)}
    merged = skipped = 0
    failed: list[str] = []
    tick(0, len(complete))
    # Two views in flight: on a 2-core machine a view's merge left a third of the CPU idle
    # while it read raw files and wrote its EXR (decision 0034).
    with ThreadPoolExecutor(max_workers=HDR_VIEWS_IN_FLIGHT) as pool:
        pending: deque[Future[bool]] = deque()
        todo = iter(complete.items())
        done = 0
        while True:
            while len(pending) < HDR_VIEWS_IN_FLIGHT and (item := next(todo, None)):
                pending.append(pool.submit(merge_view, cap, item[0], item[1], noise, force,
                                           rig_cfg.camera.shutter_rel))
            if not pending:
                break
            try:  # a damaged raw stops its own view, not the others
                if pending.popleft().result():
                    merged += 1
                else:
                    skipped += 1
            except CaptureDirError as exc:
                failed.append(str(exc))
            done += 1
            tick(done, len(complete))
    planned = {(s.key.part, s.key.angle, s.key.light) for s in plan_shots(plan)
               if s.key.part != "sensor"}
    begun = {(v.part, v.angle, v.light) for v in brackets if v.part != "sensor"}
    return Merged(merged, skipped, len(begun) - len(complete), len(planned - begun), noise,
                  source, failed)
