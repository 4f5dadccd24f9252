"""The ``lumirig`` console script. The stop handlers go in before the commands are imported
(seconds of numpy, trimesh, OpenCV, pyrender and numba), so a signal during start-up stops the
command as cleanly as one later, with the same message and exit status, and again after."""

from __future__ import annotations

import importlib.abc
import signal
import sys
from types import ModuleType

EXIT_INTERRUPTED = 130
INTERRUPTED = ("interrupted: everything finished is kept (shots are journaled, outputs written "
               "atomically); rerun the same command to resume")

_pending: list[str] = []


def _stop(signum: int, frame) -> None:
    name = signal.Signals(signum).name
    _pending.append(name)
    raise KeyboardInterrupt(name)


def stop_pending() -> str | None:
    """The signal that asked this process to stop, if one did and nothing has answered it:
    a library that catches ``BaseException`` (trimesh around each optional import) swallows
    the KeyboardInterrupt the handler raises, so the request outlives the exception."""
    return _pending[-1] if _pending else None


def stop_answered() -> None:
    """The stop has been reported (its message printed, its exit status chosen)."""
    _pending.clear()


def raise_if_stop_swallowed() -> None:
    """Raise the stop again where a library swallowed it; not while it is on its way out
    (a ``finally`` or ``except`` of the clean-up sees it as the exception being handled)."""
    if _pending and not isinstance(sys.exc_info()[1], KeyboardInterrupt):
        raise KeyboardInterrupt(_pending[-1])


def install_stop_handlers() -> None:
    """SIGINT, SIGTERM and SIGHUP all stop a command the way Ctrl-C does (lights off, the shot
    in flight journaled, a resume hint), installed explicitly: a process started with SIGINT
    ignored (a background job of a non-interactive shell) would otherwise ignore Ctrl-C."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _stop)


class GuardedImports(importlib.abc.MetaPathFinder):
    """Makes the end of every top-level import a point where the stop holds: the handlers are
    put back after pyceres or pycolmap (both load glog, whose failure handler takes SIGTERM
    at import: a stack trace, then death by the signal), and a stop that the package
    swallowed while it imported is raised again."""

    GLOG = frozenset({"pyceres", "pycolmap"})

    def find_spec(self, name: str, path, target: ModuleType | None = None):
        """The spec the finders after this one give ``name``, its loader made to check the
        stop (and reclaim the handlers) once the module has run."""
        if "." in name:
            return None
        finders = sys.meta_path[sys.meta_path.index(self) + 1:] if self in sys.meta_path else []
        for finder in finders:
            find = getattr(finder, "find_spec", None)
            spec = find(name, path, target) if find is not None else None
            if spec is not None:
                break
        else:
            return None
        loader = spec.loader
        if loader is None or isinstance(loader, type) or not hasattr(loader, "exec_module"):
            return spec
        load = loader.exec_module
        glog = name in self.GLOG

        def load_and_check(module: ModuleType) -> None:
            load(module)
            if glog:
                install_stop_handlers()
            raise_if_stop_swallowed()

        loader.exec_module = load_and_check  # type: ignore[method-assign]
        return spec


def take_stop_signals() -> None:
    """The stop handlers, now and after every later top-level import."""
    install_stop_handlers()
    if not any(isinstance(f, GuardedImports) for f in sys.meta_path):
        sys.meta_path.insert(0, GuardedImports())


def entry() -> None:
    """Console-script entry point."""
    take_stop_signals()
    try:
        from rig.cli.main import main
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        sys.exit(EXIT_INTERRUPTED)
    sys.exit(main())
