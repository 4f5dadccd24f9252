"""Runs the gphoto2 backend against libgphoto2's virtual PTP camera (the python-gphoto2 wheel's
``vusb`` port library) in a process of its own: the port library is chosen from the
environment when libgphoto2 loads. Prints a JSON summary of a short session."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path


def main(images: str, out: str) -> None:
    import gphoto2

    base = Path(gphoto2.__file__).parent / "libgphoto2"
    os.environ["IOLIBS"] = str(base / "vusb")
    os.environ["VCAMERADIR"] = images
    from rig.camera_gphoto2 import Gphoto2Camera
    from rig.rig_config import Camera

    camera = Gphoto2Camera(Camera(backend="gphoto2", skip_settings=["iso", "imageformat"]))
    camera.connect()
    shots = []
    for k, exposure in enumerate((0.0001, 0.02, 0.6)):
        got = camera.capture(exposure, Path(out) / f"shot{k}.jpg", label=f"shot{k}")
        shots.append({"path": str(got.path), "exposure_s": got.exposure_s,
                      "nominal_s": got.nominal_exposure_s, "metadata": got.metadata,
                      "bytes": got.path.stat().st_size})
    camera.close()
    print(json.dumps({"choices": camera.shutter_choices, "shots": shots}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
