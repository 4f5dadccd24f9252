"""``lumirig calibrate``: target detection on any image, calibration of a capture, checks."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
from rich.table import Table
from typer.core import TyperGroup

from rig.cli.config_kinds import load_any
from rig.errors import LumirigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


class _RunByDefault(TyperGroup):
    """``lumirig calibrate DIR`` runs ``calibrate run DIR``; named subcommands stay."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and not args[0].startswith("-"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


app = typer.Typer(cls=_RunByDefault, no_args_is_help=True, rich_markup_mode=None,
                  help="Calibrate the rig from a capture (lumirig calibrate DIR), check a "
                       "calibration, detect targets in images.")


def _config(config_file: Path | None):
    from calibration.config import CalibrationConfig

    path = config_file or CONFIGS / "calibration" / "default.toml"
    _, config = load_any(path, expect="calibration")
    assert isinstance(config, CalibrationConfig)
    return config


@app.command("run")
def run(
    capture_dir: Annotated[Path, typer.Argument(help="capture directory (after lumirig hdr)")],
    out: Annotated[Path | None, typer.Option(
        help="calibration file to write (default DIR/calibration/calibration.json)")] = None,
    config_file: Annotated[Path | None, typer.Option(
        "--config", help="calibration config (default configs/calibration/default.toml)")] = None,
    intrinsics: Annotated[Path | None, typer.Option(
        help="reuse this calibration's camera instead of the capture's intrinsics part")] = None,
    force: Annotated[bool, typer.Option(help="calibrate even when up to date")] = False,
) -> None:
    """Calibrate intrinsics, per-view poses, the turntable axis and the LEDs from a capture."""
    from calibration.calibrate import run as calibrate

    console = Console(soft_wrap=True)
    config = _config(config_file)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  console=console, transient=True) as bar:
        tasks: dict[str, int] = {}

        def tick(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(f"detecting the {stage}", total=total)
            bar.update(tasks[stage], completed=done)

        outputs = calibrate(config, capture_dir, out, intrinsics, tick, force)
    _summary(console, outputs)


@app.command("sensor")
def sensor(
    capture_dir: Annotated[Path, typer.Argument(help="capture directory with a sensor part")],
    out: Annotated[Path | None, typer.Option(
        help="file to write (default DIR/calibration/sensor.json, which lumirig hdr uses)")] = None,
) -> None:
    """Measure gain, read noise and levels by photon transfer from the sensor part."""
    from calibration.sensor import default_output, measure, write

    fit = measure(capture_dir)
    path = write(out or default_output(capture_dir), fit, capture_dir)
    console = Console(soft_wrap=True)
    console.print(f"{path}: gain {fit.gain_dn_per_e:.4f} +- {fit.gain_std:.4f} DN/e, read noise "
                  f"{fit.read_noise_dn:.3f} +- {fit.read_noise_std:.3f} DN, black "
                  f"{', '.join(f'{b:.1f}' for b in fit.black_dn)} DN, white {fit.white_dn:.0f} DN"
                  f" at ISO {fit.iso}")


CHECK_UNMEASURED = 3


@app.command("check")
def check(
    capture_dir: Annotated[Path, typer.Argument(help="a fresh calibration capture (after hdr)")],
    against: Annotated[Path, typer.Option(help="the stored calibration.json")],
    config_file: Annotated[Path | None, typer.Option(
        "--config", help="calibration config (default configs/calibration/default.toml)")] = None,
) -> None:
    """Calibrate CAPTURE_DIR and compare every quantity with the stored calibration: PASS,
    DRIFT or NOT MEASURABLE (its tolerance too wide for a pass to mean anything) per item;
    exit 0 when all pass, 1 on drift, 3 when nothing drifted but some item could not be
    measured, 2 on bad input. Without an intrinsics part in the capture, the stored camera is
    used and only the rest is checked."""
    from calibration.calibrate import run as calibrate
    from calibration.capture_views import exr_files
    from calibration.check import compare
    from calibration.result import load
    from rig.capture_dir import CaptureDir

    console = Console(soft_wrap=True)
    config = _config(config_file)
    stored = load(against)
    cap = CaptureDir.open(capture_dir)
    reuse = None if exr_files(cap, "intrinsics") else against
    outputs = calibrate(config, capture_dir, None, reuse, force=True)
    try:
        items = compare(stored, load(outputs.calibration), config.acceptance)
    except KeyError as exc:
        raise LumirigError(f"{against}: key {exc} missing: a calibration from an older lumirig? "
                           "calibrate the reference capture again") from None
    table = Table(title=f"{capture_dir} against {against}")
    for col in ("quantity", "difference", "tolerance", "result"):
        table.add_column(col)
    styles = {"PASS": "green", "DRIFT": "bold red", "NOT MEASURABLE": "yellow"}
    for item in items:
        table.add_row(item.name, f"{item.difference:.4g} {item.unit}",
                      f"{item.tolerance:.4g} {item.unit}",
                      f"[{styles[item.status]}]{item.status}[/]")
    console.print(table)
    if reuse is not None:
        console.print("camera intrinsics: not checked (this capture has no intrinsics part; "
                      "the stored camera was used)")
    drift = [i.name for i in items if i.status == "DRIFT"]
    unmeasured = [i for i in items if i.status == "NOT MEASURABLE"]
    for item in unmeasured:
        console.print(f"NOT MEASURABLE: {item.name}: this capture pins it down to "
                      f"{item.tolerance:.3g} {item.unit} only (a useful check needs "
                      f"{item.limit:.3g} {item.unit} or less); it needs {item.need}")
    if drift:
        console.print(f"DRIFT: {', '.join(drift)}")
        raise typer.Exit(1)
    if unmeasured:
        console.print(f"NOT MEASURABLE: {len(unmeasured)} of {len(items)} quantities; no drift "
                      "among the rest")
        raise typer.Exit(CHECK_UNMEASURED)
    console.print("PASS: every quantity within its tolerance")


def _summary(console: Console, outputs) -> None:
    from calibration.result import load

    data = load(outputs.calibration)
    cam, tt = data["camera"], data["turntable"]
    state = "up to date" if outputs.up_to_date else "written"
    console.print(f"{outputs.calibration}: {state}")
    table = Table(title="calibration")
    for col in ("quantity", "value", "standard deviation"):
        table.add_column(col)
    K = cam["K"]
    std = cam.get("std", {})
    table.add_row("focal length fx, fy", f"{K[0][0]:.2f}, {K[1][1]:.2f} px",
                  f"{std.get('fx', float('nan')):.3f}, {std.get('fy', float('nan')):.3f} px")
    table.add_row("principal point cx, cy", f"{K[0][2]:.2f}, {K[1][2]:.2f} px",
                  f"{std.get('cx', float('nan')):.3f}, {std.get('cy', float('nan')):.3f} px")
    table.add_row("distortion", f"{cam['distortion']['model']}", "-")
    table.add_row("intrinsics reprojection RMS",
                  f"{cam.get('reprojection_rms_px', float('nan')):.3f} px", "-")
    table.add_row("turntable reprojection RMS", f"{tt['reprojection_rms_px']:.3f} px",
                  f"{tt['points_used']} points, {tt['outliers']} outliers")
    axis = tt["axis_direction_cam"]
    table.add_row("axis direction (camera)", ", ".join(f"{a:.5f}" for a in axis),
                  f"{tt['axis_direction_std_deg']:.4f} deg")
    table.add_row("plate tilt on the axis", ", ".join(f"{a:.4f}" for a in tt["plate_tilt_deg"])
                  + " deg", "-")
    table.add_row("views", f"{len(data['views'])} posed", f"skipped: "
                  f"{', '.join(outputs.skipped_views) or 'none'}")
    console.print(table)
    for plot in outputs.plots:
        console.print(f"plot: {plot}")


@app.command("detect")
def detect(
    images: Annotated[list[Path], typer.Argument(help="PNG, JPEG, TIFF, EXR or raw files")],
    rig_file: Annotated[
        Path | None, typer.Option("--rig", help="rig config whose [targets] boards to find")
    ] = None,
    config_file: Annotated[
        Path | None, typer.Option("--config", help="calibration config (detection settings)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON (docs/formats.md)")] = False,
) -> None:
    """Print every AprilTag 36h11 tag with its 4 corners and every board corner with its id."""
    import numpy as np

    from calibration.config import Detection
    from calibration.detect_report import detect_files, detection_json, duplicated_ids

    targets = []
    if rig_file is not None:
        _, rig = load_any(rig_file, expect="rig")
        targets = _targets(rig)
    settings = Detection()
    if config_file is not None:
        _, calib = load_any(config_file, expect="calibration")
        settings = calib.detection
    found = detect_files(images, targets, settings)
    if as_json:
        typer.echo(json.dumps(detection_json(found), indent=1))
        return
    console = Console(soft_wrap=True)
    table = Table(title="targets found")
    for col in ("image", "size", "tags", "board corners"):
        table.add_column(col)
    notes = []
    for path, det in found:
        boards = ", ".join(f"{name}: {len(b.ids)}" for name, b in det.boards.items()) or "-"
        every = det.every_tag.ids
        repeated = duplicated_ids(every)
        count = str(len(every))
        if len(repeated):
            count += f" ({int(np.isin(every, repeated).sum())} share {len(repeated)} ids)"
            notes.append(f"{path}: ids {', '.join(map(str, repeated[:10]))} appear more than "
                         f"once; all {len(every)} tags are listed (--json), and calibration "
                         f"locates its targets with one per id ({len(det.tags.ids)}), the "
                         "largest")
        table.add_row(str(path), f"{det.width}x{det.height}", count, boards)
    console.print(table)
    for note in notes:
        console.print(note)


def _targets(rig):
    from calibration.targets import Target

    if rig.targets is None:
        return []
    out = [Target.of("plate", rig.targets.plate)]
    if rig.targets.board is not None:
        out.append(Target.of("board", rig.targets.board))
    return out
