"""The ``lumirig`` console script. The stop handlers go in before the commands are imported
(seconds of numpy, trimesh, OpenCV, pyrender and numba), so a signal during start-up stops the
command as cleanly as one later, with the same message and exit status, and again after."""

from __future__ import annotations

import signal
import sys

EXIT_INTERRUPTED = 130
INTERRUPTED = ("interrupted: everything finished is kept (shots are journaled, outputs written "
               "atomically); rerun the same command to resume")


def _stop(signum: int, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def install_stop_handlers() -> None:
    """SIGINT, SIGTERM and SIGHUP all stop a command the way Ctrl-C does (lights off, the shot
    in flight journaled, a resume hint), installed explicitly: a process started with SIGINT
    ignored (a background job of a non-interactive shell) would otherwise ignore Ctrl-C."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _stop)


def entry() -> None:
    """Console-script entry point."""
    install_stop_handlers()
    try:
        from rig.cli.main import main
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    # Again: glog, loaded with pyceres, puts its own SIGTERM handler (a stack trace, then
    # death by the signal) underneath Python's at import.
    install_stop_handlers()
    sys.exit(main())
