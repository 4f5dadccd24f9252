"""``lumirig config check``: validate config files and print them resolved."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from rig.cli.config_kinds import load_any
from rig.errors import ConfigError, LumirigError

app = typer.Typer(help="Validate and inspect config files.", no_args_is_help=True)


@app.command("check")
def check(
    files: Annotated[list[Path], typer.Argument(help="TOML config files of any kind")],
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only errors")] = False,
) -> None:
    """Validate each FILE and print its resolved config (defaults filled in) as JSON."""
    out = Console(soft_wrap=True)
    problems = []
    for path in files:
        try:
            kind, model = load_any(path)
        except LumirigError as exc:
            problems.append(str(exc))
            continue
        if quiet:
            continue
        out.rule(f"{path} ({kind})")
        out.print_json(json.dumps(model.model_dump(mode="json")))
    if problems:
        raise ConfigError("\n".join(problems))
    if quiet:
        out.print(f"{len(files)} config file(s) valid")
