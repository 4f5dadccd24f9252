"""Entry point of the ``lumirig`` command."""

from __future__ import annotations

import ctypes
import errno
import sys
from typing import Annotated

import typer
from rich.console import Console
from rich.text import Text

from rig import __version__
from rig.cli import (
    calibrate_cmd,
    capture_cmd,
    config_cmd,
    demo_cmd,
    devices_cmd,
    reconstruct_cmd,
    register_cmd,
    reprocess_cmd,
    sim_cmd,
)
from rig.cli.entry import EXIT_INTERRUPTED, INTERRUPTED, stop_answered, stop_pending
from rig.errors import LumirigError

app = typer.Typer(
    name="lumirig",
    help="Capture, calibrate and reconstruct spatially varying materials.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # plain help: typer's rich help costs 0.17 s of imports
)
app.add_typer(config_cmd.app, name="config")
app.add_typer(sim_cmd.app, name="sim")
app.add_typer(devices_cmd.app, name="devices")
app.add_typer(calibrate_cmd.app, name="calibrate")
app.command("demo")(demo_cmd.demo)
app.command("capture")(capture_cmd.capture)
app.command("hdr")(capture_cmd.hdr)
app.command("register")(register_cmd.register)
app.command("reconstruct")(reconstruct_cmd.reconstruct)
app.command("render")(reconstruct_cmd.render)
app.command("reprocess")(reprocess_cmd.reprocess)

EXIT_BAD_INPUT = 2


def _version(value: bool) -> None:
    if value:
        print(f"lumirig {__version__}")
        raise typer.Exit()


@app.callback()
def root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="print the version"),
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="show tracebacks on errors")] = False,
) -> None:
    """lumirig: a capture rig for spatially varying materials (SVBRDFs)."""


UNWRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EDQUOT)
NOT_A_FOLDER = (errno.EEXIST, errno.ENOTDIR)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; bad input is one message on stderr and exit code 2, a stop (SIGINT,
    SIGTERM, SIGHUP) the resume hint and exit code 130."""
    code = _run(argv)
    if stop_pending() is not None:
        stop_answered()
        if code != EXIT_INTERRUPTED:  # swallowed by a library, and the command ran on
            Console(stderr=True).print(INTERRUPTED, highlight=False, soft_wrap=True)
            return EXIT_INTERRUPTED
    return code


def _run(argv: list[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if "--debug" in args[1:]:  # a root option, accepted after the subcommand too
        args = ["--debug", *(a for a in args if a != "--debug")]
    err = Console(stderr=True, highlight=False, soft_wrap=True)
    try:
        app(args=args, prog_name="lumirig")
    except LumirigError as exc:
        if "--debug" in args:
            raise
        err.print(Text("error: ", style="bold red") + Text(str(exc)))
        return EXIT_BAD_INPUT
    except OSError as exc:
        if exc.errno in NOT_A_FOLDER and "--debug" not in args:
            err.print(Text("error: ", style="bold red") + Text(
                f"{exc.filename}: {exc.strerror}: lumirig needs a folder of its own there and "
                "found a file in the way; nothing was changed. Choose another --out"))
            return EXIT_BAD_INPUT
        if exc.errno not in UNWRITABLE or "--debug" in args:
            raise
        where = exc.filename or "lumirig"
        err.print(Text("error: ", style="bold red") + Text(
            f"{where}: {exc.strerror}: lumirig cannot write there; nothing already written was "
            "changed. Choose a writable place (--out) or free space, and rerun"))
        return EXIT_BAD_INPUT
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if code == EXIT_INTERRUPTED:
            err.print(INTERRUPTED)
        return code
    except KeyboardInterrupt:
        err.print(INTERRUPTED)
        return EXIT_INTERRUPTED
    except Exception as exc:
        if not stopped_by_signal(exc):
            raise
        err.print(INTERRUPTED)
        return EXIT_INTERRUPTED
    return 0


def stopped_by_signal(exc: BaseException) -> bool:
    """Whether ``exc`` is the stop (a KeyboardInterrupt) in disguise: raised inside a ctypes
    call (PyOpenGL's EGL rendering), it comes out as ``ctypes.ArgumentError`` naming it; the
    clean-up on the way out has run as for the interrupt itself."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return True
        if isinstance(seen, ctypes.ArgumentError) and "KeyboardInterrupt" in str(seen):
            return True
        seen = seen.__cause__
    return False
