"""``lumirig reconstruct``: lumitexels, Lafortune fits and split clustering of a capture."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
from rich.table import Table

from rig.cli.config_kinds import load_any
from rig.errors import ConfigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
STAGES = {"visibility": "rendering the views", "samples": "sampling the HDR images",
          "clustering": "splitting clusters", "assignment": "assigning lumitexels",
          "projection": "projecting onto the bases", "pfa": "refining the bases (PFA)"}


def reconstruct(
    capture_dir: Annotated[Path, typer.Argument(help="capture directory (after hdr and "
                                                     "calibrate)")],
    mesh: Annotated[Path, typer.Option(help="the object's mesh in the calibration's object "
                                            "frame, metres (PLY, OBJ, STL, glTF)")],
    materials: Annotated[str | None, typer.Option(
        help="number of materials M (2M-1 clusters), 1 to 64, or auto: from the data "
             "(default from the config)")] = None,
    out: Annotated[Path | None, typer.Option(
        help="output directory (default DIR/reconstruction)")] = None,
    calibration: Annotated[Path | None, typer.Option(
        help="calibration file (default DIR/calibration/calibration.json)")] = None,
    config_file: Annotated[Path | None, typer.Option(
        "--config", help="reconstruction config (default configs/reconstruct/default.toml)")]
        = None,
    force: Annotated[bool, typer.Option(help="redo every step even when up to date")] = False,
) -> None:
    """Resample lumitexels, fit Lafortune BRDFs, cluster them into 2M-1 clusters for M
    materials (M from the data unless given), project every lumitexel onto its cluster's
    basis and refine the bases (PFA)."""
    from reconstruct.config import ReconstructConfig
    from reconstruct.reconstruction import run

    console = Console(soft_wrap=True)
    _, config = load_any(config_file or CONFIGS / "reconstruct" / "default.toml",
                         expect="reconstruct")
    assert isinstance(config, ReconstructConfig)
    if materials is not None:
        config = config.model_copy(update={"clustering": config.clustering.model_copy(
            update={"materials": _materials(materials)})})
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  console=console, transient=True) as bar:
        tasks: dict[str, int] = {}

        def tick(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(STAGES.get(stage, stage), total=total)
            bar.update(tasks[stage], completed=done, total=total)

        outputs = run(config, capture_dir, mesh, out, calibration, tick, force)
    s = outputs.summary
    table = Table(title=f"reconstruction of {capture_dir}")
    for key in ("T", "V", "L", "R", "C"):
        table.add_column(key, justify="right")
    table.add_column("B", justify="right")
    for name in ("1", "C", "P", "F"):
        table.add_column(f"{name}-RMS (rel)", justify="right")
    table.add_row(str(s["T"]), str(s["V"]), str(s["L"]), f"{s['R']:.1f}", str(s["C"]),
                  str(s["B"]), *(f"{s[k + '_rms']:.4f} ({s[k + '_rms_rel']:.3f})"
                                 for k in ("one", "c", "p", "f")))
    console.print(table)
    if "M" in s:
        source = "from the data" if s["materials_given"] is None else \
            f"given; the data show {s['materials_found']}"
        console.print(f"materials: M = {s['M']} ({source}), {s['C']} clusters")
    if s.get("materials_remark") and "clustering" not in outputs.redone:
        console.print(f"warning: {s['materials_remark']}")  # logged when clustering ran
    done = ", ".join(outputs.redone) if outputs.redone else "nothing (all up to date)"
    console.print(f"redone: {done}; outputs in {outputs.clusters.parent}")
    from reconstruct.fit_check import misfit_line

    line = misfit_line(outputs.summary.get("fit_by_light") or {})
    if line is not None and "projection" not in outputs.redone:
        console.print(f"warning: {line}")  # logged already when the projection ran
    if s.get("unphysical_remark") and "clustering" not in outputs.redone:
        console.print(f"warning: {s['unphysical_remark']}")  # logged when clustering ran


def _materials(text: str) -> int | str:
    """``--materials``: "auto" or a whole number 1 to 64."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 64:
        raise ConfigError(f"--materials: expected auto or a whole number 1 to 64, found "
                          f"{text!r}")
    return value


def render(
    out: Annotated[Path, typer.Argument(help="a reconstruction's output directory")],
    light: Annotated[int, typer.Option(help="LED (the plan's light index) to light it with")],
    view: Annotated[str | None, typer.Option(
        help="calibrated view, e.g. object/a002 (compared with its captured image)")] = None,
    angle: Annotated[float | None, typer.Option(
        help="or any plate angle, deg, posed by the calibrated turntable")] = None,
) -> None:
    """Render the reconstructed object under a calibrated view, or at any plate angle, lit by
    a calibrated LED (EXR in the HDR images' units, tone-mapped PNG; for a view also captured
    | rendered | error side by side)."""
    from reconstruct.relit_views import Relightable, render_angle, render_view

    if (view is None) == (angle is None):
        raise ConfigError("render: give either --view (a calibrated view) or --angle (deg)")
    if angle is not None and not math.isfinite(angle):
        raise ConfigError(f"--angle: expected a finite angle in degrees, found {angle}")
    console = Console(soft_wrap=True)
    what = view if view is not None else f"the plate at {angle:g} deg"
    with console.status(f"rendering {what} under LED {light}"):
        source = Relightable.load(out)
        rendered = (render_view(source, view, light) if view is not None
                    else render_angle(source, angle % 360.0, light))
    console.print("\n".join(str(p) for p in (rendered.exr, rendered.png, rendered.compare)
                            if p is not None))
    if rendered.rms_vs_captured is not None:
        console.print(f"RMS against the captured image: {rendered.rms_vs_captured:.4g} DN/s")
