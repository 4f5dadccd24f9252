"""``lumirig demo``: the pipeline on the simulated rig, through the real drivers, as far as it
is built, with the accuracy of each stage against the simulator's truth."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from rig.capture_dir import CaptureDir
from rig.cli import capture_cmd
from rig.cli.config_kinds import load_any
from rig.exr import read_exr

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

NOT_BUILT = [
    ("calibration", "intrinsics, poses, turntable axis, lights (next issues)"),
    ("reconstruction", "lumitexels, Lafortune fit, clustering, projection (next issues)"),
    ("intrinsics part", "ChArUco board poses in capture plans"),
]


def demo(
    out: Annotated[Path, typer.Option(help="where the demo capture goes")] = Path("out/demo"),
    configs: Annotated[Path, typer.Option(help="folder of configs to use")] = CONFIGS,
) -> None:
    """Validate the configs, capture the quick plan on the simulated rig (resumable), merge
    HDR, and compare what the drivers and the merge report with the simulator's truth."""
    console = Console(soft_wrap=True)
    files = sorted(configs.glob("**/*.toml"))
    for path in files:
        load_any(path)
    console.print(f"[green]ok[/] {len(files)} configs valid")
    rig_file, plan_file = configs / "rig" / "sim.toml", configs / "session" / "quick.toml"
    capture_cmd.capture(rig_file, plan_file, out, dry_run=True)
    capture_cmd.capture(rig_file, plan_file, out, dry_run=False)
    capture_cmd.hdr(out, force=False)

    cap = CaptureDir.open(out)
    truth = json.loads((out / "truth" / "truth.json").read_text())
    shots = cap.shots()
    angle_err = max(abs(((r.camera["sim_plate_angle_deg"] - truth["views"][k.angle]["angle_deg"])
                         + 180) % 360 - 180) for k, r in shots.items())
    moving = sum(bool(r.camera.get("sim_plate_moving")) for r in shots.values())
    exposure_dev = max(abs(r.exposure_s / r.exposure_nominal_s - 1) for r in shots.values())
    problems = cap.verify()
    sat = []
    for exr in sorted((out / "hdr").rglob("*.exr")):
        channels, _ = read_exr(exr)
        sat.append(float(channels["saturated"].mean()))
    table = Table(title="lumirig demo: stages on the simulated rig")
    for col in ("stage", "result", "against truth"):
        table.add_column(col)
    table.add_row("configs", f"{len(files)} valid", "-")
    table.add_row("devices + capture", f"{len(shots)} shots journaled, files verified: "
                  f"{'ok' if not problems else problems[0]}",
                  f"worst plate angle error at exposure {angle_err:.4f} deg; {moving} shots "
                  "while moving")
    table.add_row("camera", "exposure used vs nominal",
                  f"worst deviation {exposure_dev * 100:.2f}% (third-stop shutter + jitter)")
    table.add_row("HDR merge", f"{len(sat)} EXR views",
                  f"saturated-everywhere pixels: {np.mean(sat) * 100:.3f}% on average")
    for name, what in NOT_BUILT:
        table.add_row(name, "[yellow]not built yet[/]", what)
    console.print(table)
