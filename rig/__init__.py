"""lumirig's rig package: transport, device drivers, plans, engine, capture-directory format.

Importing this package stays light: heavy dependencies are imported inside the modules that
need them.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("lumirig")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
