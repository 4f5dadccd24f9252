"""The gphoto2 backend's logic against a fake of python-gphoto2.

This file uses the suite's one test double (tests/fake_gphoto2.py): no camera exists on the
machines the tests run on. Everything above the gphoto2 calls is the product's real code.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.camera import CameraBusy, CameraError
from rig.camera_gphoto2 import Gphoto2Camera
from rig.rig_config import Camera as CameraConfig
from rig.shutter import nearest_choice, parse_shutter
from tests import fake_gphoto2 as gp


def camera(**settings) -> tuple[Gphoto2Camera, gp.FakeBody]:
    body = gp.reset()
    config = CameraConfig(backend="gphoto2", iso=200, aperture="8", busy_backoff_s=0.001,
                          **settings)
    return Gphoto2Camera(config, gp=gp), body


def test_shutter_choices_parse_and_map_to_the_nearest_ev() -> None:
    assert parse_shutter("1/125") == pytest.approx(0.008)
    assert parse_shutter("0.3") == 0.3 and parse_shutter('2"') == 2.0
    assert parse_shutter("30s") == 30.0 and parse_shutter("bulb") is None
    choices = ["bulb", "1", "1/2", "1/4", "1/8"]
    assert nearest_choice(choices, 0.3) == ("1/4", 0.25)
    assert nearest_choice(choices, 0.36) == ("1/2", 0.5)  # log scale: 0.36 is nearer 0.5
    assert nearest_choice(choices, 100.0) == ("1", 1.0)


def test_connect_applies_settings_and_capture_downloads_and_cleans_up(tmp_path: Path) -> None:
    cam, body = camera(image_format="RAW + Large Fine JPEG")
    cam.connect()
    assert body.settings["iso"].value == "200"
    assert body.settings["aperture"].value == "8"
    assert body.settings["capturetarget"].value == "Internal RAM"
    shot = cam.capture(0.01, tmp_path / "a.cr3")
    assert shot.exposure_s == pytest.approx(1 / 125) and shot.nominal_exposure_s == 0.01
    assert shot.metadata["shutterspeed"] == "1/125"
    assert shot.metadata["model"] == "Canon EOS 90D"
    assert (tmp_path / "a.cr3").read_bytes() == gp.raw_bytes(1, "1/125")
    assert body.card == {}, "raw deleted, the JPEG of the same shot drained and deleted"
    second = cam.capture(0.6, tmp_path / "b.cr3")
    assert second.exposure_s == 0.5
    assert (tmp_path / "b.cr3").read_bytes() == gp.raw_bytes(2, "0.5")
    assert not list(tmp_path.glob("*.part"))


def test_busy_is_retried_with_backoff(tmp_path: Path) -> None:
    cam, body = camera()
    cam.connect()
    body.fail["capture"] = [-110, -110]
    cam.capture(0.01, tmp_path / "a.raw")
    assert body.calls.count("capture") == 3


def test_a_busy_download_waits_with_doubling_backoff(tmp_path: Path, monkeypatch) -> None:
    """A download that fails busy is retried only after the back-off (a camera still writing
    its card needs the time; retrying at once would burn the retries in microseconds)."""
    cam, body = camera()
    cam.connect()
    slept: list[float] = []
    monkeypatch.setattr("rig.camera_gphoto2.time.sleep", slept.append)
    body.fail["file_get"] = [-110, -110]
    cam.capture(0.01, tmp_path / "a.raw")
    backoff = cam.config.busy_backoff_s
    assert slept == [backoff, 2 * backoff]
    assert (tmp_path / "a.raw").read_bytes() == gp.raw_bytes(1, "1/125")


def test_busy_too_long_is_an_error(tmp_path: Path) -> None:
    cam, body = camera(busy_retries=2)
    cam.connect()
    body.fail["capture"] = [-110, -110, -110]
    with pytest.raises(CameraBusy, match="still busy after 2 retries"):
        cam.capture(0.01, tmp_path / "a.raw")
    assert not (tmp_path / "a.raw").exists()


@pytest.mark.parametrize("code", [-105, -52])
def test_camera_gone_is_reinitialised(tmp_path: Path, code: int) -> None:
    cam, body = camera()
    cam.connect()
    body.fail["file_get"] = [code]
    cam.capture(0.01, tmp_path / "a.raw")
    assert body.inits == 2
    assert (tmp_path / "a.raw").read_bytes() == gp.raw_bytes(1, "1/125")


def test_other_errors_and_bad_settings_are_clear(tmp_path: Path) -> None:
    cam, body = camera()
    body.fail["init"] = [-105]
    with pytest.raises(CameraError, match="no camera found"):
        cam.connect()
    cam, body = camera(model="Nikon")
    with pytest.raises(CameraError, match=r"camera\.model expects 'Nikon'"):
        cam.connect()
    cam, body = camera(image_format="NEF")
    with pytest.raises(CameraError, match="imageformat 'NEF' is not offered"):
        cam.connect()
    cam, body = camera()
    cam.connect()
    body.fail["capture"] = [-10]
    with pytest.raises(CameraError, match="gphoto2 error -10"):
        cam.capture(0.01, tmp_path / "a.raw")


def _vcamera(tmp_path: Path, mode: str) -> dict:
    """A session of ``tests.vcamera_child`` in ``mode``; its JSON summary."""
    import json
    import subprocess
    import sys

    import cv2
    import numpy as np

    images = tmp_path / "camera"
    images.mkdir()
    for k in range(2):
        cv2.imwrite(str(images / f"img{k}.jpg"), np.full((48, 64, 3), 60 * k, np.uint8))
    out = tmp_path / "out"
    out.mkdir()
    run = subprocess.run([sys.executable, "-m", "tests.vcamera_child", str(images), str(out),
                          mode], capture_output=True, text=True, timeout=120,
                         cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr[-2000:]
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_backend_on_libgphoto2s_virtual_camera(tmp_path: Path) -> None:
    """The real libgphoto2 and its ptp2 driver, through the wheel's virtual USB camera: the
    aperture is set through its `f-number` widget (the choice `f/8` for the configured `8`)
    and recorded as read back, the missing ISO and image-format widgets are skipped as
    configured and recorded as unknown, shutter choices are parsed, three captures download
    as the camera's JPEG files."""
    import cv2

    summary = _vcamera(tmp_path, "session")
    assert summary["error"] is None
    assert "1.0000s" in summary["choices"]
    exposures = [s["exposure_s"] for s in summary["shots"]]
    # 0.6 s is not offered: the nearest choice in EV is 1 s.
    assert exposures[0] <= 0.0002 and exposures[1] == pytest.approx(0.02) and exposures[2] == 1.0
    for shot in summary["shots"]:
        meta = shot["metadata"]
        assert meta["settings_skipped"] == ["imageformat", "iso"]
        assert meta["iso"] is None and meta["image_format"] is None, "skipped: unknown"
        assert meta["aperture"] == "f/8" and meta["setting_widgets"]["aperture"] == "f-number"
        assert "capturetarget" in meta["settings_applied"]
        assert shot["bytes"] > 0 and cv2.imread(shot["path"]) is not None


def test_a_jpeg_delivered_where_raw_was_asked_is_refused_before_it_is_kept(
        tmp_path: Path) -> None:
    summary = _vcamera(tmp_path, "raw")
    assert summary["shots"] == [] and summary["files"] == [], "nothing kept, no .part left"
    assert "delivered" in summary["error"] and "as jpeg data" in summary["error"]
    assert "camera.image_format 'RAW' asks for raw" in summary["error"]


def test_a_full_store_then_unspecified_errors_say_the_store_is_full(tmp_path: Path) -> None:
    cam, body = camera()
    cam.connect()
    body.fail["capture"] = [-3, -1]
    for _ in range(2):
        with pytest.raises(CameraError, match=r"store is full \(gphoto2 error -[31].*"
                                              r"capture_target"):
            cam.capture(0.01, tmp_path / "a.raw")
    body.fail["capture"] = [-1]
    cam, body = camera()
    cam.connect()
    body.fail["capture"] = [-1]
    with pytest.raises(CameraError, match=r"gphoto2 error -1") as err:
        cam.capture(0.01, tmp_path / "a.raw")
    assert "store" not in str(err.value), "a -1 alone says nothing about the store"


@pytest.mark.slow
def test_a_full_camera_store_says_so_and_what_to_set(tmp_path: Path) -> None:
    """The virtual camera's RAM fills after about 26 shots: -3 Out of memory, then -1 (25 s:
    each shot waits out the events its settings queue)."""
    summary = _vcamera(tmp_path, "fill")
    assert 20 <= len(summary["shots"]) < 40
    assert "store is full" in summary["error"] and "capture_target" in summary["error"]


def test_a_nikon_body_sets_its_aperture_and_raw_under_its_own_widget_names(
        tmp_path: Path) -> None:
    body = gp.reset().as_nikon()
    cam = Gphoto2Camera(CameraConfig(backend="gphoto2", iso=200, aperture="8",
                                     image_format="RAW", busy_backoff_s=0.001), gp=gp)
    cam.connect()
    assert body.settings["f-number"].value == "f/8"
    assert body.settings["imagequality"].value == "NEF (Raw)"
    assert cam.describe()["aperture"] == "f/8" and cam.describe()["image_format"] == "NEF (Raw)"
    assert cam.describe()["setting_widgets"] == {"iso": "iso", "imageformat": "imagequality",
                                                 "capturetarget": "capturetarget",
                                                 "aperture": "f-number"}
    cam.capture(0.01, tmp_path / "a.nef")
    assert (tmp_path / "a.nef").read_bytes() == gp.raw_bytes(1, "1/125")


def test_every_setting_the_camera_cannot_take_is_named_in_one_message() -> None:
    body = gp.reset().as_nikon()
    del body.settings["capturetarget"]
    cam = Gphoto2Camera(CameraConfig(backend="gphoto2", iso=250, aperture="3.5",
                                     image_format="TIFF"), gp=gp)
    with pytest.raises(CameraError) as err:
        cam.connect()
    text = str(err.value)
    assert "Nikon D750" in text and "\n" not in text
    for part in ("iso '250' is not offered", "aperture '3.5' is not offered (f-number offers",
                 "imageformat 'TIFF' is not offered (imagequality", "no capturetarget setting",
                 "lab.toml"):
        assert part in text, part


def test_a_port_that_is_not_there_is_named() -> None:
    gp.reset()
    cam = Gphoto2Camera(CameraConfig(backend="gphoto2", port="usb9"), gp=gp)
    with pytest.raises(CameraError, match=r"camera.port 'usb9' is no port gphoto2 knows "
                                          r"\(\['usb:', 'serial:'\]"):
        cam.connect()
    gp.reset().fail["init"] = [-105]
    cam = Gphoto2Camera(CameraConfig(backend="gphoto2", port="usb:009,009"), gp=gp)
    with pytest.raises(CameraError, match=r"no camera found on camera.port 'usb:009,009'"):
        cam.connect()
    gp.reset().fail["init"] = [-105]
    cam = Gphoto2Camera(CameraConfig(backend="gphoto2"), gp=gp)
    with pytest.raises(CameraError, match=r"no camera found on any port \(camera.port not set"):
        cam.connect()
