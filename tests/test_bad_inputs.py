"""Bad input over every command, as one table: each case damages a copy of a small merged
capture (or writes a bad file beside it) and runs one command on it. Every case must give
exit code 2 and one line on stderr (one problem each) that names the file (or option) at
fault, no traceback, and leave every file that was there before unchanged."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from rig.cli.main import main
from tests.rigs import plan_file, sim_rig_file, small_scene_file


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A 320x240 capture of 2 angles x 2 LEDs, merged, with a calibration made of the
    truth; its rig and plan beside it."""
    from calibration.result import write
    from sim.truth_calibration import truth_calibration

    tmp = tmp_path_factory.mktemp("bad_inputs")
    rig = sim_rig_file(tmp, time_scale=200.0, scene=small_scene_file(tmp))
    plan = plan_file(tmp)
    out = tmp / "capture"
    assert main(["capture", str(rig), str(plan), "--out", str(out)]) == 0
    assert main(["hdr", str(out)]) == 0
    truth = json.loads((out / "truth" / "truth.json").read_text())
    write(out / "calibration" / "calibration.json", truth_calibration(truth, out))
    return tmp


def _edit_json(path: Path, change: Callable[[dict], object]) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _set(doc: dict, keys: list, value: object) -> None:
    for k in keys[:-1]:
        doc = doc[k]
    doc[keys[-1]] = value


def _nan_pose(doc: dict) -> None:
    doc["views"][0]["cam_from_object"][0][3] = float("nan")


def _rig_with(tmp: Path, key: str, value: str) -> Path:
    """The rig config with GRBL setting ``key`` set to ``value`` (TOML)."""
    lines = [line for line in (tmp / "rig.toml").read_text().splitlines()
             if not line.startswith(f'"{key}"')]
    at = lines.index("[turntable.firmware]") + 1
    bad = tmp / "bad_rig.toml"
    bad.write_text("\n".join([*lines[:at], f'"{key}" = {value}', *lines[at:]]) + "\n")
    return bad


def _scene_mesh(tmp: Path, content: bytes | None) -> Path:
    """A rig whose scene's object mesh is missing (None) or the given bytes."""
    scene = tmp / "scene.toml"
    mesh = tmp / "object_mesh.ply"
    if content is not None:
        mesh.write_bytes(content)
    text = scene.read_text()
    text = text.replace("[object]", f'[object]\nmesh = "{mesh}"', 1)
    bad_scene = tmp / "bad_scene.toml"
    bad_scene.write_text(text)
    rig = (tmp / "rig.toml").read_text().replace(str(scene), str(bad_scene))
    (tmp / "bad_rig.toml").write_text(rig)
    return tmp / "bad_rig.toml"


def _truncated_jpeg(tmp: Path) -> Path:
    import cv2

    image = (np.random.default_rng(0).uniform(0, 255, (240, 320, 3))).astype(np.uint8)
    ok, data = cv2.imencode(".jpg", image)
    assert ok
    path = tmp / "photo.jpg"
    path.write_bytes(data.tobytes()[: len(data) // 2])
    return path


def _sliver_tiff(tmp: Path) -> Path:
    import cv2

    path = tmp / "sliver.tiff"
    assert cv2.imwrite(str(path), np.zeros((1, 3_000_000), np.uint8))
    return path


def _foreign(path: Path, text: str = "the lab's own notes\n") -> Path:
    path.write_text(text)
    return path


# (id, what to do to the copy (returns the command's arguments), text stderr must contain)
CASES: list[tuple[str, Callable[[Path], list[str]], str]] = [
    ("capture.json not JSON",
     lambda t: (_foreign(t / "capture" / "capture.json", "{\"plan\": "),
                ["hdr", str(t / "capture")])[1], "capture.json"),
    ("capture.json a list",
     lambda t: (_foreign(t / "capture" / "capture.json", "[1, 2]"),
                ["hdr", str(t / "capture")])[1], "capture.json"),
    ("capture.json without its plan config",
     lambda t: (_edit_json(t / "capture" / "capture.json", lambda d: d["configs"].pop("plan")),
                ["hdr", str(t / "capture")])[1], "capture.json"),
    ("calibration K of the wrong type",
     lambda t: (_edit_json(t / "capture" / "calibration" / "calibration.json",
                           lambda d: _set(d, ["camera", "K"], "focal")),
                ["reconstruct", str(t / "capture"), "--mesh",
                 str(t / "capture" / "truth" / "object.ply"), "--out", str(t / "rec")])[1],
     "calibration.json"),
    ("calibration with a NaN pose",
     lambda t: (_edit_json(t / "capture" / "calibration" / "calibration.json", _nan_pose),
                ["reconstruct", str(t / "capture"), "--mesh",
                 str(t / "capture" / "truth" / "object.ply"), "--out", str(t / "rec")])[1],
     "calibration.json"),
    ("reconstruct on a mesh that is not there",
     lambda t: ["reconstruct", str(t / "capture"), "--mesh", str(t / "nowhere.ply"),
                "--out", str(t / "rec")], "nowhere.ply"),
    ("reconstruct on a text file as mesh",
     lambda t: ["reconstruct", str(t / "capture"), "--mesh",
                str(_foreign(t / "notes.ply")), "--out", str(t / "rec")], "notes.ply"),
    ("render a folder that is no reconstruction",
     lambda t: ["render", str(t / "capture"), "--light", "0", "--angle", "0"], "capture"),
    ("register a scan that is no mesh",
     lambda t: ["register", str(t / "capture"), "--scan", str(_foreign(t / "scan.ply")),
                "--out", str(t / "geo")], "scan.ply"),
    ("register an empty scan file",
     lambda t: ["register", str(t / "capture"), "--scan",
                str(_foreign(t / "scan.stl", "")), "--out", str(t / "geo")], "scan.stl"),
    ("register a capture without an empty part",
     lambda t: ["register", str(t / "capture"), "--out", str(t / "geo")], "empty"),
    ("calibrate --out onto a foreign file",
     lambda t: ["calibrate", str(t / "capture"), "--out",
                str(_foreign(t / "notes.json"))], "notes.json"),
    ("calibrate detect a truncated JPEG",
     lambda t: ["calibrate", "detect", str(_truncated_jpeg(t))], "photo.jpg"),
    ("calibrate detect a 1 x 3 000 000 TIFF",
     lambda t: ["calibrate", "detect", str(_sliver_tiff(t))], "sliver.tiff"),
    ("demo --out onto a file",
     lambda t: ["demo", "--out", str(_foreign(t / "demo.txt"))], "demo.txt"),
    ("demo --out below a file",
     lambda t: ["demo", "--out", str(_foreign(t / "demo.txt") / "sub")], "demo.txt"),
    ("sim truth --out onto a file",
     lambda t: ["sim", "truth", str(t / "scene.toml"), "--out",
                str(_foreign(t / "truth.txt"))], "truth.txt"),
    ("sim truth --angles nan",
     lambda t: ["sim", "truth", str(t / "scene.toml"), "--angles", "nan",
                "--out", str(t / "truth_out")], "--angles"),
    ("sim truth --angles 0,,90",
     lambda t: ["sim", "truth", str(t / "scene.toml"), "--angles", "0,,90",
                "--out", str(t / "truth_out")], "--angles"),
    ("config check: GRBL $999",
     lambda t: ["config", "check", str(_rig_with(t, "$999", "1"))], "$999"),
    ("config check: GRBL $100 = 1e300",
     lambda t: ["config", "check", str(_rig_with(t, "$100", "1e300"))], "$100"),
    ("config check: scene mesh missing",
     lambda t: ["config", "check", str(_scene_mesh(t, None))], "object_mesh.ply"),
    ("config check: scene mesh not a mesh",
     lambda t: ["config", "check", str(_scene_mesh(t, b"solid nothing\n"))], "object_mesh.ply"),
    ("capture with a broken plan",
     lambda t: ["capture", str(t / "rig.toml"), str(_foreign(t / "plan2.toml", "kind = ")),
                "--out", str(t / "cap2")], "plan2.toml"),
    ("reprocess a folder that is no capture",
     lambda t: ["reprocess", str(t / "truth_nowhere")], "truth_nowhere"),
    ("hdr on a folder that is no capture",
     lambda t: ["hdr", str(t / "capture" / "truth")], "truth"),
    ("calibrate check against a damaged calibration",
     lambda t: ["calibrate", "check", str(t / "capture"), "--against",
                str(_foreign(t / "stored.json", "{\"camera\": 3}"))], "stored.json"),
    ("calibrate sensor without a sensor part",
     lambda t: ["calibrate", "sensor", str(t / "capture")], "sensor"),
    ("devices check with a rig config of the wrong kind",
     lambda t: ["devices", "check", str(t / "plan.toml")], "plan.toml"),
    ("devices configure with GRBL $999",
     lambda t: ["devices", "configure", str(_rig_with(t, "$999", "1"))], "$999"),
    ("sim scan --out below a file",
     lambda t: ["sim", "scan", str(t / "scene.toml"), "--out",
                str(_foreign(t / "scan.txt") / "scan.ply")], "scan.txt"),
    ("sim render of a scene whose mesh is missing",
     lambda t: (_scene_mesh(t, None), ["sim", "render", str(t / "bad_scene.toml"), "--out",
                                       str(t / "frame.dng")])[1], "object_mesh.ply"),
    ("reconstruct with a broken config",
     lambda t: ["reconstruct", str(t / "capture"), "--mesh",
                str(t / "capture" / "truth" / "object.ply"), "--config",
                str(_foreign(t / "rec.toml", 'kind = "reconstruct"\nname = "bad"\n'
                             "[clustering]\nmaterials = 0\n")), "--out", str(t / "rec")],
     "rec.toml"),
    ("reconstruct --materials that is no count",
     lambda t: ["reconstruct", str(t / "capture"), "--mesh",
                str(t / "capture" / "truth" / "object.ply"), "--materials", "many", "--out",
                str(t / "rec")], "--materials"),
    ("config check of a file that is not TOML",
     lambda t: ["config", "check", str(_foreign(t / "notes.toml", "= = ="))], "notes.toml"),
]


def _snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize(("make", "named"), [pytest.param(m, n, id=i) for i, m, n in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(base: Path, tmp_path: Path,
                                                          capsys, make, named: str) -> None:
    work = tmp_path / "w"
    shutil.copytree(base, work, symlinks=True)
    rig = work / "rig.toml"
    rig.write_text(rig.read_text().replace(str(base), str(work)))
    args = make(work)
    before = _snapshot(work)
    capsys.readouterr()
    code = main(args)
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, out, err)
    assert "Traceback" not in out + err
    assert len(lines) == 1 and named in lines[0] and len(lines[0]) < 400, err
    after = _snapshot(work)
    assert {k: v for k, v in after.items() if k in before} == before
