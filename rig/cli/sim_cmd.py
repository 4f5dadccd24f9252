"""``lumirig sim``: the simulated rig (render single shots, write ground truth, scan the
object)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from rig import __version__
from rig.cli.config_kinds import load_any
from rig.cli.entry import stop_answered
from rig.errors import ConfigError

app = typer.Typer(help="The simulated rig.", no_args_is_help=True, rich_markup_mode=None)


def _scene(path: Path):
    from sim.scene import build_scene

    _, config = load_any(path, expect="scene")
    return build_scene(config, base=path.parent)


@app.command("render")
def render(
    scene_file: Annotated[Path, typer.Argument(help="scene config (TOML)")],
    out: Annotated[Path, typer.Option("--out", help="DNG file to write")],
    angle: Annotated[float, typer.Option(help="turntable angle, deg")] = 0.0,
    led: Annotated[int, typer.Option(help="LED to light, 1-based (the SCPI channel)")] = 1,
    current: Annotated[float, typer.Option(help="LED current, A")] = 0.5,
    exposure: Annotated[float, typer.Option(help="nominal exposure time, s")] = 0.01,
    iso: Annotated[int, typer.Option(help="ISO sensitivity")] = 100,
    seed: Annotated[int, typer.Option(help="noise seed")] = 0,
    noise: Annotated[bool, typer.Option(help="shot and read noise, shutter error")] = True,
    radiance: Annotated[
        Path | None, typer.Option(help="also write the noise-free radiance as EXR")
    ] = None,
) -> None:
    """Render one shot of SCENE_FILE as a raw DNG."""
    import numpy as np

    from rig.exr import write_exr
    from sim.render import SceneRenderer
    from sim.shot import take_shot

    scene = _scene(scene_file)
    n_leds = len(scene.led_positions)
    if not 1 <= led <= n_leds:
        raise ConfigError(f"--led: expected 1..{n_leds} (the scene has {n_leds} LEDs), got {led}")
    checks = [("--angle", angle, math.isfinite(angle), "a finite angle in degrees"),
              ("--exposure", exposure, 0 < exposure <= 3600, "seconds in (0, 3600]"),
              ("--current", current, 0 <= current <= 10, "amperes in [0, 10]"),
              ("--iso", iso, iso > 0, "> 0"), ("--seed", seed, seed >= 0, ">= 0")]
    for name, value, ok, expected in checks:
        if not ok:
            raise ConfigError(f"{name}: expected {expected}, got {value}")
    if out.suffix.lower() != ".dng":
        raise ConfigError(f"--out: expected a .dng file name, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed) if noise else None
    with SceneRenderer(scene) as renderer:
        shot = take_shot(renderer, angle, {led - 1: current}, exposure, iso, rng, out)
    console = Console(soft_wrap=True)
    console.print(f"wrote {out} (exposure used {shot.exposure_s:.6g} s)")
    if radiance is not None:
        meta = {
            "software": {"lumirig": __version__},
            "scene": scene.config.model_dump(mode="json"),
            "angle_deg": angle, "led": led, "current_a": current,
            "units": "W/(sr m^2)", "colour_space": "linear camera RGB",
        }
        write_exr(radiance, {"RGB": shot.radiance.image()}, meta)
        console.print(f"wrote {radiance} (noise-free radiance)")


@app.command("truth")
def truth(
    scene_file: Annotated[Path, typer.Argument(help="scene config (TOML)")],
    out: Annotated[Path, typer.Option("--out", help="folder to write the truth into")],
    angles: Annotated[
        str, typer.Option(help="comma-separated turntable angles of the views, deg")
    ] = "0",
) -> None:
    """Write the ground truth of SCENE_FILE (camera, poses, LEDs, spheres, board, materials)."""
    from sim.truth import write_truth

    try:
        angle_list = [float(a) for a in angles.split(",")]
    except ValueError:
        angle_list = []
    if not angle_list or not all(math.isfinite(a) for a in angle_list):
        raise ConfigError(f"--angles: expected finite numbers separated by commas (deg), got "
                          f"{angles!r}")
    path = write_truth(_scene(scene_file), out, angle_list)
    data = json.loads(path.read_text())
    Console(soft_wrap=True).print(
        f"wrote {path.parent}: {len(data['views'])} views, {len(data['leds'])} LEDs, "
        f"{len(data['spheres'])} spheres, {len(data['plate']['marker_ids'])} markers"
    )


@app.command("scan")
def scan(
    scene_file: Annotated[Path, typer.Argument(help="scene config (TOML)")],
    out: Annotated[Path, typer.Option("--out", help="scan file to write (.ply)")],
    seed: Annotated[int, typer.Option(min=0, help="seed of the scanner's pose and noise")] = 0,
    truth_file: Annotated[Path | None, typer.Option(
        "--truth", help="where the scan's true pose goes (default truth/<name>.json beside "
        "--out)")] = None,
    noise_mm: Annotated[float, typer.Option(min=0.0, max=5.0,
                                            help="noise along the normal, mm")] = 0.05,
    voxel_mm: Annotated[float, typer.Option(min=0.2, max=20.0,
                                            help="the scanner's grid, mm")] = 0.5,
    underside_deg: Annotated[float, typer.Option(
        min=0.0, max=90.0, help="faces within this angle of facing straight down are "
        "missing (0: none)")] = 30.0,
    strays: Annotated[int, typer.Option(min=0, max=1000, help="stray triangles")] = 5,
) -> None:
    """Scan the scene's object as a structured-light scanner would deliver it: its own
    triangulation, noise, holes, strays, a random pose, millimetres."""
    from rig.atomic import write_atomic
    from sim.scanner import ScannerSettings, scan_object

    if out.suffix.lower() != ".ply":
        raise ConfigError(f"--out: expected a .ply file name, got {out}")
    target = truth_file or out.parent / "truth" / f"{out.stem}.json"
    for path in (out, target):
        if path.exists():
            raise ConfigError(f"{path}: exists; lumirig sim scan writes new files only")
    for folder in (out.parent, target.parent):
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError) as exc:
            raise ConfigError(f"{folder}: cannot be made a folder: {exc}") from exc
    result = scan_object(_scene(scene_file).scanned_surface(),
                         ScannerSettings(voxel_mm, noise_mm, underside_deg, strays), seed)
    write_atomic(out, result.mesh.export(file_type="ply"))
    write_atomic(target, json.dumps(result.truth(), indent=1).encode() + b"\n")
    Console(soft_wrap=True).print(f"wrote {out} ({len(result.mesh.faces)} faces, mm, scanner "
                                  f"frame); its true pose in {target}")


@app.command("serve")
def serve(
    rig_file: Annotated[Path, typer.Argument(help="simulated rig config (TOML)")],
    ports_file: Annotated[
        Path | None, typer.Option(help="where to write the port paths as JSON")
    ] = None,
) -> None:
    """Serve the virtual rig of RIG_FILE on pseudo-terminals until Ctrl-C."""
    import time

    from sim.virtual_rig import VirtualRig

    _, rig = load_any(rig_file, expect="rig")
    virtual = VirtualRig(rig, rig_file).start()
    console = Console(soft_wrap=True)
    try:
        target = ports_file or Path(rig.turntable.port).parent / "ports.json"
        virtual.write_ports(target)
        for name, where in virtual.describe().items():
            console.print(f"{name}: {where}")
        console.print(f"port paths written to {target}; Ctrl-C stops")
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        stop_answered()  # a stop is how a server ends, not an interruption
        console.print("stopped")
    finally:
        virtual.stop()
