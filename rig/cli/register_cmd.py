"""``lumirig register``: the object's masks, visual hull and a scan registered to the views."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table


def register(
    capture_dir: Annotated[Path, typer.Argument(help="capture directory (after hdr and "
                                                     "calibrate; with an empty part)")],
    scan: Annotated[Path | None, typer.Option(
        help="the object's scan (PLY, OBJ, STL, ...) in the scanner's frame and units; "
        "without it the visual hull is the mesh")] = None,
    units: Annotated[str, typer.Option(
        help="the scan's length unit: mm, cm, m, in, or auto (scale from the silhouettes)")]
        = "auto",
    out: Annotated[Path | None, typer.Option(
        help="output folder (default DIR/geometry)")] = None,
    voxel_mm: Annotated[float, typer.Option(min=0.1, max=20.0,
                                            help="the visual hull's grid, mm")] = 1.0,
    calibration: Annotated[Path | None, typer.Option(
        help="calibration file (default DIR/calibration/calibration.json)")] = None,
    smooth: Annotated[int, typer.Option(
        min=0, max=100, help="rounds of local surface fits (jets) of the hull and the "
        "registered scan, against noise and facets (0: as carved and scanned)")] = 3,
    scan_accuracy_mm: Annotated[float, typer.Option(
        min=0.0, max=10.0, help="the scanner's stated accuracy, mm: a scan's shape error that "
        "its silhouettes cannot show, included in the pose's standard deviations")] = 0.05,
    force: Annotated[bool, typer.Option(
        "--force", help="redo outputs that are up to date")] = False,
) -> None:
    """Mask the object in every object view (against the empty plate), carve its visual hull
    and register a scan to the calibrated views by its silhouettes."""
    from reconstruct.geometry import run

    console = Console(soft_wrap=True)
    with console.status("masks, visual hull" + (", registration" if scan else "")):
        outputs = run(capture_dir, scan, units, out, voxel_mm / 1000.0, calibration,
                      smooth, force, scan_accuracy_mm / 1000.0)
    if outputs.up_to_date:
        console.print(f"{outputs.out}: up to date (same images, calibration, scan and "
                      "settings; --force redoes it)")
    reg = outputs.registration
    if reg is not None:
        table = Table(title=f"{scan} registered to {capture_dir}")
        for col in ("view", "IoU", "contour mean px", "contour max px", "inside shown"):
            table.add_column(col)
        for a in reg.views:
            table.add_row(a.name, f"{a.iou:.4f}", f"{a.contour_mean_px:.2f}",
                          f"{a.contour_max_px:.2f}", f"{100 * a.inside_share:.2f}%")
        console.print(table)
        console.print(f"scale {reg.pose.s:.6g} m per scan unit; residual RMS {reg.rms_px:.3f} "
                      f"px over {reg.points} outline points; rotation sigma "
                      f"{max(reg.rotation_std_deg):.3f} deg, translation sigma "
                      f"{max(reg.translation_std_mm):.3f} mm"
                      + ("" if reg.scale_std_rel is None
                         else f", scale sigma {100 * reg.scale_std_rel:.3f}%")
                      + f" (scan accuracy {reg.scan_accuracy_mm:g} mm included)")
    console.print(f"{len(outputs.masks)} masks; mesh for reconstruction: {outputs.mesh}")
    if reg is None:
        console.print("[yellow]no scan[/]: the visual hull fills every concavity that no view's "
                      "outline shows, and reconstruction on it puts those points' colours and "
                      "normals where the object is not (docs/decisions/0017); register a scan "
                      "with --scan for a measurement")
