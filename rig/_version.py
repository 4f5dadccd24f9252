"""lumirig's version, the one source of it: the package metadata reads it from here
(``pyproject.toml``), and ``lumirig --version`` prints it without importing
``importlib.metadata`` (0.1 s)."""

__version__ = "0.1.0"
