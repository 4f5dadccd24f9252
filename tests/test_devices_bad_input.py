"""Bad device setups give a clear error within the configured timeout, never a hang."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from rig.light import LightError, ScpiLight
from rig.rig_config import LedChannel, Light, Turntable
from rig.transport import TransportError
from rig.turntable import GrblTurntable
from sim.grbl_emulator import GrblEmulator
from sim.pty_port import PtyPort
from sim.scpi_emulator import ScpiEmulator
from sim.world import World
from tests.conftest import CONFIGS
from tests.rigs import sim_rig_file


class Silent:
    """A device that never answers."""

    port = None

    def on_open(self, now: float) -> None: ...

    def on_bytes(self, data: bytes, now: float) -> None: ...

    def tick(self, now: float) -> None: ...


def grbl_driver(path: Path) -> GrblTurntable:
    return GrblTurntable(Turntable(port=str(path), connect_timeout_s=0.8, timeout_s=0.3))


def scpi_driver(path: Path) -> ScpiLight:
    return ScpiLight(Light(port=str(path), identity="LED8", connect_timeout_s=0.8,
                           channels=[LedChannel(index=1, name="a", max_current_a=1.0)]))


def test_missing_port(tmp_path: Path) -> None:
    tt = grbl_driver(tmp_path / "nope")
    with pytest.raises(TransportError, match=r"turntable \(turntable.port .*nope\): cannot open"):
        tt.connect()
    with pytest.raises(TransportError, match=r"light \(light.port .*nope\): cannot open"):
        scpi_driver(tmp_path / "nope").connect()


def test_scpi_device_on_the_turntable_port(tmp_path: Path) -> None:
    port = PtyPort(tmp_path / "tt", ScpiEmulator(World())).start()
    tt = grbl_driver(tmp_path / "tt")
    try:
        start = time.monotonic()
        with pytest.raises(TransportError, match=r"no GRBL banner within 0.8 s.*turntable"):
            tt.connect()
        # the banner is awaited once after opening and once after a soft reset; the margin
        # holds on a loaded 2-core machine
        assert time.monotonic() - start < 2 * 0.8 + 1.0
    finally:
        tt.close()
        port.stop()


def test_grbl_board_on_the_light_port(tmp_path: Path) -> None:
    port = PtyPort(tmp_path / "led", GrblEmulator(World(), boot_delay_s=0.0)).start()
    led = scpi_driver(tmp_path / "led")
    try:
        with pytest.raises(LightError, match=r"expected it to contain light.identity 'LED8'"):
            led.connect()
    finally:
        led.close()
        port.stop()


@pytest.mark.parametrize("kind", ["turntable", "light"])
def test_device_that_never_answers(tmp_path: Path, kind: str) -> None:
    port = PtyPort(tmp_path / kind, Silent()).start()
    driver = grbl_driver(tmp_path / kind) if kind == "turntable" else scpi_driver(tmp_path / kind)
    try:
        start = time.monotonic()
        with pytest.raises((TransportError, LightError), match=rf"{kind} \({kind}.port"):
            driver.connect()
        waits = 2 if kind == "turntable" else 1  # GRBL: after opening and after a reset
        assert time.monotonic() - start < waits * 0.8 + 1.0
    finally:
        driver.close()
        port.stop()


def test_devices_check_command(cli, tmp_path: Path) -> None:
    code, out, err = cli("devices", "check", str(sim_rig_file(tmp_path)))
    assert code == 0, err
    assert "GRBL 1.1h" in out and "LUMIRIG,LED8-SIM" in out and "simulated" in out
    code, out, err = cli("devices", "check", str(CONFIGS / "rig" / "lab.toml"))
    assert code == 2
    assert "turntable (turntable.port /dev/ttyUSB0): cannot open port" in err


def test_sim_serve_ports_are_used_by_devices_check(tmp_path: Path) -> None:
    import json
    import signal
    import subprocess
    import sys

    from tests.conftest import ROOT

    rig = sim_rig_file(tmp_path)
    exe = str(Path(sys.executable).parent / "lumirig")
    ports = tmp_path / "ports.json"
    serve = subprocess.Popen([exe, "sim", "serve", str(rig), "--ports-file", str(ports)],
                             cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not ports.exists():
            assert time.monotonic() < deadline and serve.poll() is None
            time.sleep(0.05)
        paths = json.loads(ports.read_text())
        assert Path(paths["turntable"]).exists() and Path(paths["light"]).exists()
        check = subprocess.run([exe, "devices", "check", str(rig), "--no-serve"], cwd=ROOT,
                               capture_output=True, text=True, timeout=60)
        assert check.returncode == 0, check.stderr
        assert "GRBL 1.1h" in check.stdout
    finally:
        serve.send_signal(signal.SIGINT)
        assert serve.wait(timeout=10) == 0
    assert not Path(paths["turntable"]).exists()


@pytest.mark.parametrize("args, names", [
    (["config", "check", "{binary}"], ["binary.toml", "not UTF-8"]),
    (["sim", "render", "{scene}", "--out", "{tmp}/x.dng", "--angle", "nan"], ["--angle"]),
    (["sim", "render", "{scene}", "--out", "{tmp}/x.dng", "--exposure", "inf"], ["--exposure"]),
    (["sim", "render", "{scene}", "--out", "{tmp}/x.dng", "--exposure", "1e6"], ["--exposure"]),
    (["sim", "render", "{scene}", "--out", "{tmp}/x.dng", "--seed", "-1"], ["--seed"]),
    (["sim", "truth", "{scene}", "--out", "{file}"], ["notes.txt", "a file in the way"]),
    (["sim", "truth", "{scene}", "--out", "{file}/sub"], ["notes.txt/sub", "a file in the way"]),
    (["demo", "--out", "{file}"], ["notes.txt", "a file in the way"]),
    (["render", "{tmp}", "--light", "1", "--angle", "0"], ["not a finished reconstruction"]),
])
def test_bad_input_is_one_line_and_exit_2(cli, tmp_path: Path, args, names) -> None:
    """Each of these gave a traceback (UnicodeDecodeError, IndexError, ValueError x3,
    FileExistsError, NotADirectoryError x2, FileNotFoundError); a user's file in the way is
    left as it was."""
    from tests.rigs import small_scene_file

    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00binary")
    notes = tmp_path / "notes.txt"
    notes.write_text("a user's notes\n")
    fill = {"binary": str(binary), "scene": str(small_scene_file(tmp_path)), "tmp": str(tmp_path),
            "file": str(notes)}
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = cli(*[a.format(**fill) for a in args])
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert all(n in err for n in names)
    assert not (tmp_path / "x.dng").exists()
    assert notes.read_text() == "a user's notes\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def _mesh_file(tmp: Path, kind: str) -> Path:
    import numpy as np
    import trimesh

    path = tmp / "object.ply"
    if kind == "missing":
        return tmp / "nothing.ply"
    if kind == "not a mesh":
        path.write_text("just some text\n")
        return path
    box = trimesh.creation.box((0.05, 0.05, 0.1))
    v = np.array(box.vertices)
    if kind == "nan vertex":
        v[0, 0] = np.nan
    elif kind == "flat":
        v[:, 2] = 0.0
    elif kind == "lying down":
        v = v[:, [2, 0, 1]] * [1.0, 1.0, 0.02]  # a long object with y up, scaled by its z
    path.write_bytes(trimesh.Trimesh(v, box.faces, process=False).export(file_type="ply"))
    return path


@pytest.mark.parametrize("kind, says", [("missing", "no such file"),
                                        ("not a mesh", "not a mesh file"),
                                        ("nan vertex", "not finite"),
                                        ("flat", "flat in z"),
                                        ("lying down", "more than the plate")])
def test_a_scene_mesh_the_simulator_cannot_use_is_refused_by_config_check_and_sim(
        cli, tmp_path: Path, kind: str, says: str) -> None:
    """`config check` passed these and `sim render` then crashed or rendered an empty scene."""
    from tests.rigs import SMALL_SCENE, sim_rig_file

    mesh = _mesh_file(tmp_path, kind)
    scene = tmp_path / "scene.toml"
    scene.write_text(SMALL_SCENE.replace("[object]\n", f'[object]\nmesh = "{mesh.name}"\n'))
    rig = sim_rig_file(tmp_path, scene=scene)
    code, _, err = cli("config", "check", str(rig))
    assert code == 2 and says in err and mesh.name in err and "Traceback" not in err, err
    code, _, err = cli("sim", "render", str(scene), "--out", str(tmp_path / "x.dng"))
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x.dng").exists()


@pytest.mark.parametrize("angles", ["0,,90", "nan", "0,inf", ""])
def test_sim_truth_refuses_angles_it_cannot_use(cli, tmp_path: Path, angles: str) -> None:
    from tests.rigs import small_scene_file

    code, _, err = cli("sim", "truth", str(small_scene_file(tmp_path)), "--out",
                       str(tmp_path / "truth"), "--angles", angles)
    assert code == 2 and "--angles" in err and "Traceback" not in err, err
    assert not (tmp_path / "truth").exists()


def test_a_stop_inside_a_ctypes_call_is_still_an_interrupt() -> None:
    """A KeyboardInterrupt raised by the stop handler inside a ctypes argument conversion
    (PyOpenGL's EGL calls) comes out as ctypes.ArgumentError; it is an interrupt (exit 130),
    not a crash with a traceback. Other errors stay errors."""
    import ctypes

    from rig.cli.main import stopped_by_signal

    class Interrupting:
        @classmethod
        def from_param(cls, value):
            raise KeyboardInterrupt("SIGTERM")

    fn = ctypes.CFUNCTYPE(None, Interrupting)(lambda x: None)
    with pytest.raises(ctypes.ArgumentError) as caught:
        fn(1)
    assert stopped_by_signal(caught.value)
    assert not stopped_by_signal(ctypes.ArgumentError("argument 1: TypeError: wrong type"))
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("clean-up failed while stopping")  # noqa: B904
    except RuntimeError as exc:
        assert not stopped_by_signal(exc), "an error during the clean-up stays an error"
