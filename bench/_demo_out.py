"""The command line of the benchmarks that read one ``lumirig demo`` output folder (a helper,
not a benchmark: `make bench` skips names that start with an underscore)."""

from __future__ import annotations

import argparse
from pathlib import Path


def demo_folders(description: str) -> tuple[Path, Path, Path]:
    """From the command line ``DEMO_OUT``: the folder, its capture and the capture's
    reconstruction."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("demo_out", type=Path)
    demo = parser.parse_args().demo_out
    return demo, demo / "capture", demo / "capture" / "reconstruction"
