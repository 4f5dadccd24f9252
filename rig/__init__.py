"""lumirig's rig package: transport, device drivers, plans, engine, capture-directory format.

Importing this package stays light: heavy dependencies are imported inside the modules that
need them.
"""

from rig._version import __version__

__all__ = ["__version__"]
