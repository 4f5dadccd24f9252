"""lumirig's rig package: transport, device drivers, plans, engine, capture-directory format.

Importing this package stays light: heavy dependencies are imported inside the modules that
need them, and ``__version__`` is read from the installed metadata when first asked for
(``importlib.metadata`` alone costs 0.1 s, a third of a `lumirig --help`).
"""

from __future__ import annotations

from functools import cache

__all__ = ["__version__"]


@cache
def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("lumirig")
    except PackageNotFoundError:  # running from a source tree that was not installed
        return "0.0.0+unknown"


def __getattr__(name: str) -> str:
    if name == "__version__":
        return _version()
    raise AttributeError(f"module 'rig' has no attribute {name!r}")
