"""The built wheel holds exactly the four top-level packages and the console script."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from tests.conftest import ROOT


def test_wheel_contains_exactly_the_four_packages(tmp_path: Path) -> None:
    src = tmp_path / "src"
    shutil.copytree(
        ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "__pycache__", "*.egg-info",
                                                 "build", ".pytest_cache", ".ruff_cache", "runs")
    )
    subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(tmp_path)],
        cwd=src, check=True, capture_output=True, timeout=120,
    )
    (wheel,) = tmp_path.glob("lumirig-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if ".dist-info/" not in n}
    assert tops == {"rig", "calibration", "reconstruct", "sim"}
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "lumirig = rig.cli.entry:entry" in zipfile.ZipFile(wheel).read(entry_points).decode()
