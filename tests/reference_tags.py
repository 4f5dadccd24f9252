"""The AprilTag reference detector (pupil-apriltags), run in a child process.

In one pytest process with the render tests (Mesa's EGL) it aborted with heap corruption at
exit, though neither crashed alone, so tests call :func:`reference_detect`, which runs this
module on a folder of PNG images and reads back its JSON. The child leaves without running the
detector's destructor, where pupil-apriltags' single-threaded build corrupts the heap
(pupil-labs/apriltags#34; AprilRobotics/apriltag#184).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np


def reference_detect(images: list[np.ndarray], folder: Path) -> list[dict[int, np.ndarray]]:
    """Per image, tag id -> corners (4, 2) in the reference's order, OpenCV pixel centres."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, image in enumerate(images):
        path = folder / f"{k:03d}.png"
        cv2.imwrite(str(path), image)
        paths.append(str(path))
    run = subprocess.run([sys.executable, "-m", "tests.reference_tags", *paths],
                         capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    return [{int(tag): np.array(c) - 0.5 for tag, c in found.items()}
            for found in json.loads(run.stdout)]


def main(paths: list[str]) -> None:
    from pupil_apriltags import Detector

    detector = Detector(families="tag36h11", quad_decimate=1.0, refine_edges=True, nthreads=1)
    out = []
    for path in paths:
        image = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        out.append({d.tag_id: np.asarray(d.corners).tolist() for d in detector.detect(image)})
    sys.stdout.write(json.dumps(out))
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main(sys.argv[1:])
