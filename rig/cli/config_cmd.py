"""``lumirig config check``: validate config files and print them resolved."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from rig.cli.config_kinds import load_any
from rig.errors import ConfigError, LumirigError

app = typer.Typer(help="Validate and inspect config files.", no_args_is_help=True,
                  rich_markup_mode=None)


def _referenced(kind: str, model, path: Path) -> list[str]:
    """Problems of the files a config points to: a simulated rig's scene."""
    simulation = getattr(model, "simulation", None) if kind == "rig" else None
    if simulation is None:
        return []
    scene = Path(simulation.scene)
    if not scene.is_absolute():
        scene = path.parent / scene
    if not scene.is_file():
        return [f"{path}: simulation.scene: no such file {scene}"]
    from rig.cli.rig_factory import check_scene_mesh

    try:
        _, scene_config = load_any(scene, expect="scene")
        check_scene_mesh(scene, scene_config)
    except LumirigError as exc:
        return [f"{path}: simulation.scene: {exc}"]
    return []


@app.command("check")
def check(
    files: Annotated[list[Path], typer.Argument(help="TOML config files of any kind")],
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only errors")] = False,
    as_json: Annotated[bool, typer.Option(
        "--json", help="print one JSON document: per file its kind, validity, error and "
                       "resolved config")] = False,
) -> None:
    """Validate each FILE (and the files it refers to) and print its resolved config
    (defaults filled in) as JSON."""
    out = Console(soft_wrap=True)
    problems = []
    results = []
    for path in files:
        try:
            kind, model = load_any(path)
        except LumirigError as exc:
            problems.append(str(exc))
            results.append({"path": str(path), "valid": False, "error": str(exc)})
            continue
        found = _referenced(kind, model, path)
        problems += found
        results.append({"path": str(path), "kind": kind, "valid": not found,
                        "error": "; ".join(found) or None,
                        "config": model.model_dump(mode="json")})
        if quiet or as_json:
            continue
        out.rule(f"{path} ({kind})")
        out.print_json(json.dumps(model.model_dump(mode="json")))
    if as_json:
        print(json.dumps({"files": results, "valid": not problems}, indent=1))
        if problems:
            raise typer.Exit(2)
        return
    if problems:
        raise ConfigError("\n".join(problems))
    if quiet:
        out.print(f"{len(files)} config file(s) valid")
