"""The import-linter contracts of DESIGN.md section 2 hold, and fail on a forbidden import."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGES = ("rig", "calibration", "reconstruct", "sim")


def lint_imports(tree: Path) -> subprocess.CompletedProcess[str]:
    exe = Path(sys.executable).parent / "lint-imports"
    return subprocess.run(
        [str(exe), "--no-cache"], cwd=tree, capture_output=True, text=True, timeout=120
    )


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    for name in PACKAGES:
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    return tmp_path


def test_contracts_hold(tree: Path) -> None:
    result = lint_imports(tree)
    assert result.returncode == 0, result.stdout
    assert "broken" in result.stdout and " 0 broken" in result.stdout


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("rig/bad.py", "import sim.scene_config\n", "rig imports none of"),
        ("calibration/bad.py", "from reconstruct import config\n", "calibration imports only rig"),
        ("reconstruct/bad.py", "def f():\n    import sim\n", "reconstruct imports only rig"),
        ("sim/bad.py", "import calibration.config\n", "sim imports only rig and reconstruct"),
    ],
)
def test_forbidden_import_breaks_a_contract(
    tree: Path, module: str, line: str, contract: str
) -> None:
    (tree / module).write_text(line)
    result = lint_imports(tree)
    assert result.returncode != 0
    assert contract in result.stdout
    assert "BROKEN" in result.stdout


def test_the_command_line_starts_without_the_simulator_or_the_pipeline() -> None:
    """Every command's options are known without the packages its work needs: a real-rig
    capture runs without ``sim``, and no command pays for importing what it does not use."""
    heavy = ("sim", "trimesh", "scipy", "cv2", "pyrender", "pycolmap", "pyceres", "dask")
    probe = ("import sys, rig.cli.main; print(' '.join(sorted({m.split('.')[0] for m in "
             "sys.modules})))")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True, cwd=ROOT, timeout=120)
    loaded = set(run.stdout.split())
    assert "typer" in loaded
    assert loaded.isdisjoint(heavy), sorted(loaded & set(heavy))
