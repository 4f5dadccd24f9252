"""The console script's stop handlers hold after the native libraries that load glog."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from tests.conftest import ROOT

CHILD = """
import os, signal, sys, time
from rig.cli import entry
{setup}
import pycolmap, pyceres
try:
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(30)
except KeyboardInterrupt as exc:
    print("stopped by", exc)
"""


@pytest.mark.parametrize(("setup", "survives"), [
    ("entry.take_stop_signals()", True),
    ("entry.install_stop_handlers()", False),  # glog's handler, taken at their import, kills
])
def test_sigterm_after_importing_pyceres_and_pycolmap_stops_like_ctrl_c(
        setup: str, survives: bool) -> None:
    run = subprocess.run([sys.executable, "-c", CHILD.format(setup=setup)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    if survives:
        assert run.returncode == 0 and "stopped by SIGTERM" in run.stdout, run.stderr
    else:
        assert run.returncode == -signal.SIGTERM


SWALLOWER = """
import os, signal
try:  # as trimesh guards each optional import
    os.kill(os.getpid(), signal.SIGTERM)
except BaseException:
    pass
"""

IMPORTER = """
import sys
from rig.cli import entry
{setup}
sys.path.insert(0, {where!r})
try:
    import swallower
    print("imported")
except KeyboardInterrupt as exc:
    print("stopped by", exc)
"""


@pytest.mark.parametrize(("setup", "stops"), [
    ("entry.take_stop_signals()", True),
    ("entry.install_stop_handlers()", False),
])
def test_a_stop_swallowed_by_a_package_as_it_imports_is_raised_once_it_is_imported(
        tmp_path, setup: str, stops: bool) -> None:
    (tmp_path / "swallower.py").write_text(SWALLOWER)
    run = subprocess.run([sys.executable, "-c", IMPORTER.format(setup=setup, where=str(tmp_path))],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == ("stopped by SIGTERM" if stops else "imported")


def test_a_stop_swallowed_while_a_command_runs_still_ends_it_as_interrupted(
        monkeypatch, capsys) -> None:
    """A command that runs on to its end after a library swallowed the stop exits 130 with
    the resume hint, not 0: the operator asked it to stop."""
    from rig.cli import entry, main

    def swallowed(*args, **kwargs) -> None:
        entry._pending.append("SIGTERM")

    monkeypatch.setattr(main, "app", swallowed)
    assert main.main(["config", "show"]) == entry.EXIT_INTERRUPTED
    assert "interrupted" in capsys.readouterr().err
    assert entry.stop_pending() is None
    monkeypatch.setattr(main, "app", lambda *a, **k: None)
    assert main.main(["config", "show"]) == 0
