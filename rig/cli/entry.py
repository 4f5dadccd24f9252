"""The ``lumirig`` console script. The stop handlers go in before the commands are imported
(seconds of numpy, trimesh, OpenCV, pyrender and numba), so a signal during start-up stops the
command as cleanly as one later, with the same message and exit status, and again after."""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import signal
import sys
from types import ModuleType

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


class ReclaimAfterGlog(importlib.abc.MetaPathFinder):
    """Puts the stop handlers back right after pyceres or pycolmap is imported: both load
    glog, whose failure handler takes SIGTERM at import (a stack trace, then death by the
    signal) from under Python's. The commands import them only when they need them."""

    NAMES = frozenset({"pyceres", "pycolmap"})

    def find_spec(self, name: str, path, target: ModuleType | None = None):
        """The usual spec of ``name``, its loader made to reclaim the handlers after it."""
        if name not in self.NAMES:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path, target)
        if spec is None or spec.loader is None:
            return spec
        load = spec.loader.exec_module

        def load_and_reclaim(module: ModuleType) -> None:
            load(module)
            install_stop_handlers()

        spec.loader.exec_module = load_and_reclaim  # type: ignore[method-assign]
        return spec


def take_stop_signals() -> None:
    """The stop handlers, now and after every later import of pyceres or pycolmap."""
    install_stop_handlers()
    if not any(isinstance(f, ReclaimAfterGlog) for f in sys.meta_path):
        sys.meta_path.insert(0, ReclaimAfterGlog())


def entry() -> None:
    """Console-script entry point."""
    take_stop_signals()
    try:
        from rig.cli.main import main
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    sys.exit(main())
