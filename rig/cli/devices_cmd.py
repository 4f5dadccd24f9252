"""``lumirig devices check``: connect to every device of a rig config and report its state;
``lumirig devices configure``: the turntable firmware's settings against the rig config's."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from rig.cli.config_kinds import load_any
from rig.errors import LumirigError

app = typer.Typer(help="Check the rig's devices.", no_args_is_help=True,
                  rich_markup_mode=None)


class DevicesFailed(LumirigError):
    """At least one device did not answer as configured."""


@app.command("check")
def check(
    rig_file: Annotated[Path, typer.Argument(help="rig config (TOML)")],
    serve: Annotated[bool | None, typer.Option(
        "--serve/--no-serve",
        help="simulated rig: serve it in this process (default: only if its ports are absent)",
    )] = None,
) -> None:
    """Connect to the turntable, the light and the camera; exit 0 only if all answer as
    configured."""
    from rig.cli.rig_factory import build_devices

    _, rig = load_any(rig_file, expect="rig")
    table = Table(title=f"devices of {rig.name}")
    for col in ("device", "port", "identity", "state", "result"):
        table.add_column(col)
    failures = []
    with build_devices(rig, rig_file, serve) as dev:
        checks = [
            ("turntable", rig.turntable.port, _turntable, dev.turntable),
            ("light", rig.light.port, _light, dev.light),
            ("camera", rig.camera.port or rig.camera.backend, _camera, dev.camera),
        ]
        for name, port, fn, device in checks:
            t = time.monotonic()
            try:
                identity, state = fn(device)
                table.add_row(name, port, identity, state,
                              f"[green]ok[/] ({time.monotonic() - t:.2f} s)")
            except LumirigError as exc:
                failures.append(str(exc))
                table.add_row(name, port, "-", "-", "[red]failed[/]")
            finally:
                device.close()
    Console(width=None if sys.stdout.isatty() else 160).print(table)
    if failures:
        raise DevicesFailed("\n".join(failures))


@app.command("configure")
def configure(
    rig_file: Annotated[Path, typer.Argument(help="rig config (TOML)")],
    write: Annotated[bool, typer.Option(
        "--write", help="write the settings that differ (GRBL keeps them in its EEPROM)")] = False,
    serve: Annotated[bool | None, typer.Option(
        "--serve/--no-serve",
        help="simulated rig: serve it in this process (default: only if its ports are absent)",
    )] = None,
) -> None:
    """Show the GRBL settings the rig config asks for (turntable.firmware) against the
    firmware's; with --write, write those that differ. Exit 0 only if all match at the end."""
    from rig.cli.rig_factory import build_devices
    from rig.grbl_settings import SETTING_NAMES

    _, rig = load_any(rig_file, expect="rig")
    wanted = rig.turntable.firmware_settings()
    if not wanted:
        raise DevicesFailed(f"{rig_file}: turntable.firmware: no settings listed, nothing to "
                            "compare (add the $ settings the rig needs, e.g. \"$100\" = 40.0)")
    with build_devices(rig, rig_file, serve) as dev:
        tt = dev.turntable
        try:
            tt.open()
            before = dict(tt.motion.values)
            written = tt.write_settings() if write else []
            after = tt.motion.values
            left = tt.differences()
        finally:
            tt.close()
    table = Table(title=f"GRBL {tt.version} settings of {rig.name} ({rig.turntable.port})")
    for col in ("setting", "meaning", "firmware", "rig config", "result"):
        table.add_column(col)
    for key, want in sorted(wanted.items()):
        found = before.get(key)
        if key in written:
            result = f"[green]written[/] (now {after.get(key)})"
        elif any(k == key for k, _, _ in left):
            result = "[red]differs[/]"
        else:
            result = "[green]same[/]"
        table.add_row(f"${key}", SETTING_NAMES.get(key, "?"),
                      "-" if found is None else f"{found:g}", f"{want:g}", result)
    Console(width=None if sys.stdout.isatty() else 160).print(table)
    if left:
        hint = "" if write else "; rerun with --write to write them"
        raise DevicesFailed(f"{rig.turntable.port}: {len(left)} of {len(wanted)} settings "
                            f"differ from turntable.firmware{hint}")


def _turntable(tt) -> tuple[str, str]:
    tt.connect()
    status = tt.status()
    m = tt.motion
    return (f"GRBL {tt.version}",
            f"{status.state} at {status.mpos[tt.axis_index]:.3f} deg; {m.steps_per_deg:g} "
            f"steps/deg, max {m.max_rate_deg_min:g} deg/min, {m.accel_deg_s2:g} deg/s^2")


def _light(light) -> tuple[str, str]:
    light.connect()
    states = [f"{i}:{'on' if light.is_on(i) else 'off'} {light.current(i):.3f} A"
              for i in sorted(light.channels)]
    return light.identity or "?", ", ".join(states)


def _camera(camera) -> tuple[str, str]:
    camera.connect()
    d = camera.describe()
    unknown = "unknown (not set)"
    aperture = f", aperture {d['aperture']}" if d.get("aperture") is not None else ""
    return (f"{d.get('model')} ({d.get('serial')})",
            f"ISO {d.get('iso') or unknown}{aperture}, format {d.get('image_format') or unknown}")
