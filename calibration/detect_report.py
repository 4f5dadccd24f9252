"""Detection of image files and its JSON form (``lumirig calibrate detect --json``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from calibration.config import Detection as DetectionConfig
from calibration.detect import Detection, detect
from calibration.images import load
from calibration.targets import FAMILY, Target


def detect_files(paths: list[Path], targets: list[Target],
                 config: DetectionConfig) -> list[tuple[Path, Detection]]:
    """Detect tags and target corners in each file, in order."""
    return [(Path(p), detect(load(Path(p)), targets, config)) for p in paths]


def duplicated_ids(ids: np.ndarray) -> np.ndarray:
    """The ids that occur more than once in ``ids``."""
    values, counts = np.unique(ids, return_counts=True)
    return values[counts > 1]


def detection_json(found: list[tuple[Path, Detection]]) -> dict[str, Any]:
    """The JSON document of detections (docs/formats.md, "Detections")."""
    images = []
    for path, det in found:
        every = det.every_tag
        kept = det.kept if det.kept is not None else np.ones(len(every.ids), bool)
        repeated = np.isin(every.ids, duplicated_ids(every.ids))
        images.append({
            "path": str(path),
            "width": det.width,
            "height": det.height,
            "tags": [{"family": FAMILY, "id": int(i), "corners": c.tolist(),
                      "duplicate_id": bool(r), "used": bool(k)}
                     for i, c, r, k in zip(every.ids, every.apriltag_corners(), repeated, kept,
                                           strict=True)],
            "board_corners": [{"target": name, "id": int(i), "uv": uv.tolist()}
                              for name, b in det.boards.items()
                              for i, uv in zip(b.ids, b.uv, strict=True)],
        })
    return {"format_version": 1, "pixel_convention": "OpenCV: pixel centres at integers",
            "tag_corner_order": "AprilTag reference", "images": images}
