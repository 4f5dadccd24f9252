"""``lumirig demo``: its options; the run itself is :mod:`rig.cli.demo_run`, imported when the
command runs, so that every other command starts without the simulator and the pipeline."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


class Scale(StrEnum):
    """How big a demo session is."""

    quick = "quick"
    full = "full"


class DemoScene(StrEnum):
    """Which object a demo session captures: the gourd, or a figurine after the seed's."""

    default = "default"
    bird = "bird"
    angels = "angels"
    bust = "bust"


def demo(
    out: Annotated[Path, typer.Option(
        help="the run's folder: the capture session in capture/, the configs it used in "
        "configs/, metrics.json and report.html")] = Path("runs/demo"),
    scale: Annotated[Scale, typer.Option(
        help="quick: 1280x960, 4 angles x 4 LEDs and 16 silhouette angles; full: 2048x1536, "
             "24 angles x 8 LEDs")
    ] = Scale.quick,
    seed: Annotated[int, typer.Option(min=0, help="seed of every random choice of the "
                                      "simulator (noise, materials, jitter)")] = 0,
    scene: Annotated[DemoScene, typer.Option(
        help="default: the two-material gourd; bird, angels, bust: the seed's objects with their "
             "view counts, materials and clusters (configs/scene, session and reconstruct of "
             "that name), and the seed's table beside ours")] = DemoScene.default,
    configs: Annotated[Path, typer.Option(help="folder of configs to use")] = CONFIGS,
) -> None:
    """Run a whole simulated session: capture on the virtual rig through the real drivers,
    HDR, calibration, reconstruction; evaluate each stage against the simulator's truth and
    write metrics.json and report.html. A rerun reuses every stage whose inputs are unchanged."""
    from rig.cli.demo_run import run_demo

    run_demo(out, scale, seed, configs, scene)
