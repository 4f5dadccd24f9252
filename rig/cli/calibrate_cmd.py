"""``lumirig calibrate``: target detection on any image, calibration of a capture, checks."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from rig.cli.config_kinds import load_any

app = typer.Typer(help="Calibrate the rig from captures; check a calibration.",
                  no_args_is_help=True)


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
    from calibration.config import Detection
    from calibration.detect_report import detect_files, detection_json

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
    for path, det in found:
        boards = ", ".join(f"{name}: {len(b.ids)}" for name, b in det.boards.items()) or "-"
        table.add_row(str(path), f"{det.width}x{det.height}", str(len(det.tags.ids)), boards)
    console.print(table)


def _targets(rig):
    from calibration.targets import Target

    if rig.targets is None:
        return []
    out = [Target.of("plate", rig.targets.plate)]
    if rig.targets.board is not None:
        out.append(Target.of("board", rig.targets.board))
    return out
