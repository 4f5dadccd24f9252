"""The product without the simulator: a rig of real device types captures, and the commands
load, with the `sim` package unavailable (blocked in the process that runs them).

The devices are what stands in for real ones without any lumirig simulator code in the
capturing process: the GRBL and SCPI emulators served by another process (`lumirig sim
serve`), and libgphoto2's own virtual PTP camera through the real ptp2 driver."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.conftest import ROOT
from tests.rigs import plan_file, sim_rig_file, small_scene_file

BLOCKED = ("import sys; sys.modules['sim'] = None; from rig.cli.main import main; "
           "sys.exit(main(sys.argv[1:]))")


def _lumirig_without_sim(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKED, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=180)


def _real_rig(tmp: Path, served: Path) -> Path:
    """The served rig's [turntable] and [light] tables, a gphoto2 camera, no [simulation]."""
    text = served.read_text()
    devices = text[:text.index("[camera]")]
    rig = tmp / "real.toml"
    rig.write_text(devices.replace('name = "test rig"', 'name = "real device types"')
                   + '[camera]\nbackend = "gphoto2"\nimage_format = "JPEG"\n'
                     'skip_settings = ["iso", "imageformat"]\n')
    return rig


def test_import_of_every_command_needs_no_sim() -> None:
    run = subprocess.run([sys.executable, "-c", "import sys; sys.modules['sim'] = None; "
                          "import rig.cli.main"], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_a_capture_with_real_device_types_runs_with_sim_blocked(tmp_path: Path) -> None:
    import gphoto2

    served = sim_rig_file(tmp_path, time_scale=50.0, scene=small_scene_file(tmp_path))
    ports = tmp_path / "ports.json"
    serve = subprocess.Popen([str(Path(sys.executable).parent / "lumirig"), "sim", "serve",
                              str(served), "--ports-file", str(ports)], cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    images = tmp_path / "camera"
    images.mkdir()
    cv2.imwrite(str(images / "img0.jpg"), np.full((48, 64, 3), 90, np.uint8))
    env = dict(os.environ, IOLIBS=str(Path(gphoto2.__file__).parent / "libgphoto2" / "vusb"),
               VCAMERADIR=str(images))
    try:
        deadline = time.monotonic() + 60
        while not ports.exists():
            assert time.monotonic() < deadline and serve.poll() is None, "sim serve did not start"
            time.sleep(0.05)
        rig = _real_rig(tmp_path, served)
        plan = plan_file(tmp_path, angles=2, channels=(1,), exposures=(0.01,))
        out = tmp_path / "capture"
        run = _lumirig_without_sim("capture", str(rig), str(plan), "--out", str(out), env=env)
        assert run.returncode == 0, run.stdout[-1500:] + run.stderr[-1500:]
        lines = (out / "journal.jsonl").read_text().splitlines()
        shots = [json.loads(line) for line in lines]
        assert len(shots) == 2 and {s["key"]["angle"] for s in shots} == {0, 1}
        assert all(s["camera"]["backend"] == "gphoto2" for s in shots)
        assert not (out / "truth").exists(), "real devices: no truth"
        check = _lumirig_without_sim("config", "check", "-q", str(rig))
        assert check.returncode == 0, check.stderr
    finally:
        serve.send_signal(signal.SIGINT)
        assert serve.wait(timeout=20) == 0


@pytest.mark.parametrize("command", [["hdr", "--help"], ["calibrate", "--help"],
                                     ["reconstruct", "--help"], ["register", "--help"],
                                     ["--version"]])
def test_offline_commands_start_with_sim_blocked(command: list[str]) -> None:
    run = _lumirig_without_sim(*command)
    assert run.returncode == 0, run.stderr[-1500:]
