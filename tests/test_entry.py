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
