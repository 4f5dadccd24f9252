"""``lumirig demo``: run every stage that exists on the simulated rig and say what is missing."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from rig.cli.config_kinds import load_any

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

STAGES = [
    ("configs", "validate every shipped config", True),
    ("simulator", "render the scene, write raw DNGs and ground truth (issue #3)", False),
    ("devices", "GRBL / SCPI drivers against firmware emulators on ptys (issue #4)", False),
    ("capture", "capture session with journal, resume and HDR merge (issue #5)", False),
    ("calibration", "intrinsics, poses, turntable axis, lights", False),
    ("reconstruction", "lumitexels, Lafortune fit, clustering, projection", False),
]


def demo(
    configs: Annotated[Path, typer.Option(help="folder of configs to use")] = CONFIGS,
) -> None:
    """Run the pipeline on the simulated rig as far as it is built."""
    out = Console(soft_wrap=True)
    files = sorted(configs.glob("**/*.toml"))
    for path in files:
        kind, _ = load_any(path)
        out.print(f"[green]ok[/] {path.relative_to(configs)} ({kind})")
    table = Table(title="lumirig demo: pipeline stages")
    table.add_column("stage")
    table.add_column("what it does")
    table.add_column("status")
    for name, what, built in STAGES:
        table.add_row(name, what, "[green]ran[/]" if built else "[yellow]not built yet[/]")
    out.print(table)
    out.print(f"{len(files)} configs valid; stages marked 'not built yet' did not run.")
