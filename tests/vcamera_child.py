"""Runs the gphoto2 backend against libgphoto2's virtual PTP camera (the python-gphoto2 wheel's
``vusb`` port library) in a process of its own: the port library is chosen from the
environment when libgphoto2 loads. Prints a JSON summary of a short session.

Modes: ``session`` (three JPEG shots with the aperture set through the camera's ``f-number``
widget), ``raw`` (raw asked, the camera delivers JPEG), ``fill`` (shots until its store is
full, which the virtual camera reaches after about 26)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path


def main(images: str, out: str, mode: str) -> None:
    import gphoto2

    base = Path(gphoto2.__file__).parent / "libgphoto2"
    os.environ["IOLIBS"] = str(base / "vusb")
    os.environ["VCAMERADIR"] = images
    from rig.camera import CameraError
    from rig.camera_gphoto2 import Gphoto2Camera
    from rig.rig_config import Camera

    image_format = "RAW" if mode == "raw" else "JPEG"
    camera = Gphoto2Camera(Camera(backend="gphoto2", aperture="8", image_format=image_format,
                                  skip_settings=["iso", "imageformat"]))
    camera.connect()
    exposures = (0.0001, 0.02, 0.6) if mode == "session" else (0.01,) * 40
    shots, error = [], None
    for k, exposure in enumerate(exposures):
        try:
            got = camera.capture(exposure, Path(out) / f"shot{k}.jpg", label=f"shot{k}")
        except CameraError as exc:
            error = str(exc)
            break
        shots.append({"path": str(got.path), "exposure_s": got.exposure_s,
                      "nominal_s": got.nominal_exposure_s, "metadata": got.metadata,
                      "bytes": got.path.stat().st_size})
    camera.close()
    print(json.dumps({"choices": camera.shutter_choices, "shots": shots, "error": error,
                      "files": sorted(p.name for p in Path(out).iterdir())}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3])
