"""How long a command takes before it does anything, and `calibrate detect` on one view.

Prints the median of 5 runs (fresh processes) of `lumirig --help`, `lumirig --version`,
`lumirig calibrate --help` and `lumirig calibrate detect IMAGE` on a 2048x1536 image of 48
AprilTag 36h11 tags, each against the goals of issue #26 (0.3 s, 0.3 s, -, 1 s). Baselines
(named, same run): the interpreter alone (`python -c pass`), and the detection itself, timed
inside one process after its imports (what `calibrate detect` would cost if starting were
free).

Run: .venv/bin/python bench/cli_start.py
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LUMIRIG = [sys.executable, "-c", "import sys; from rig.cli.main import main; "
           "sys.exit(main(sys.argv[1:]))"]
GOALS = {"--help": 0.3, "--version": 0.3, "calibrate detect": 1.0}


def tag_sheet(path: Path) -> None:
    """A 2048x1536 grey image of 8 x 6 tags (ids 0-47, 150 px each), slightly blurred."""
    import cv2
    import numpy as np

    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    image = np.full((1536, 2048), 235, np.uint8)
    for k in range(48):
        tag = cv2.aruco.generateImageMarker(dictionary, k, 150)
        row, col = divmod(k, 8)
        y, x = 60 + row * 240, 70 + col * 245
        image[y:y + 150, x:x + 150] = np.where(tag > 0, 235, 20)
    cv2.imwrite(str(path), cv2.GaussianBlur(image, (0, 0), 1.0))


def median_s(args: list[str], runs: int = 5) -> float:
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def detection_only_s(image: Path, runs: int = 5) -> float:
    from calibration.config import Detection
    from calibration.detect_report import detect_files

    detect_files([image], [], Detection())  # warm: imports, numba caches
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        found = detect_files([image], [], Detection())
        times.append(time.perf_counter() - t)
    assert found, "the tag sheet gave no detection"
    return statistics.median(times)


def main() -> None:
    sys.path[0] = str(ROOT)  # not bench/, whose calibration.py would shadow the package
    with tempfile.TemporaryDirectory() as tmp:
        image = Path(tmp) / "tags.png"
        tag_sheet(image)
        rows = [("python -c pass (baseline)", median_s([sys.executable, "-c", "pass"]), None),
                ("--help", median_s([*LUMIRIG, "--help"]), GOALS["--help"]),
                ("--version", median_s([*LUMIRIG, "--version"]), GOALS["--version"]),
                ("calibrate --help", median_s([*LUMIRIG, "calibrate", "--help"]), None),
                ("calibrate detect", median_s([*LUMIRIG, "calibrate", "detect", str(image)]),
                 GOALS["calibrate detect"])]
        alone = detection_only_s(image)
    print(f"{'command':28s} {'median s':>9s} {'goal s':>7s} {'x interpreter':>14s}")
    base = rows[0][1]
    for name, seconds, goal in rows:
        verdict = "" if goal is None else ("  ok" if seconds <= goal else "  over")
        print(f"{name:28s} {seconds:9.3f} {goal or float('nan'):7.2f} {seconds / base:14.1f}"
              f"{verdict}")
    print(f"{'detection in-process (baseline)':28s} {alone:9.3f}        "
          f"calibrate detect / detection alone: {rows[-1][1] / alone:.1f}x")


if __name__ == "__main__":
    main()
