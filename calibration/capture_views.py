"""The merged views of a capture that calibration reads: ``hdr/<part>/a<AAA>_l<LL>.exr``."""

from __future__ import annotations

import hashlib
import json
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calibration.images import DetectionImage, from_linear
from rig.capture_dir import CaptureDir
from rig.errors import CaptureDirError
from rig.exr import read_exr
from rig.rig_config import RigConfig
from rig.target_config import Targets


@dataclass(frozen=True)
class AngleImage:
    """One turntable angle (or board pose) of a part: its journaled angle, the sum of its
    lights' HDR images as a detection image, and the EXRs it came from."""

    part: str
    angle_index: int
    angle_deg: float
    image: DetectionImage
    files: list[Path]

    @property
    def name(self) -> str:
        """``part/aAAA``."""
        return f"{self.part}/a{self.angle_index:03d}"


def rig_config(capture: CaptureDir) -> RigConfig:
    """The rig config the capture was taken with."""
    return capture.config("rig", RigConfig)


def targets(capture: CaptureDir) -> Targets:
    """The rig's calibration targets; a clear error when the rig config has none."""
    rig = rig_config(capture)
    if rig.targets is None:
        raise CaptureDirError(f"{capture.root / 'capture.json'}: configs.rig.targets: missing; "
                              "calibration needs the rig's [targets] (plate print, board, "
                              "spheres) in the rig config the capture was taken with")
    return rig.targets


def exr_files(capture: CaptureDir, part: str) -> dict[int, list[Path]]:
    """HDR files of a part by angle index (all its lights)."""
    out: dict[int, list[Path]] = defaultdict(list)
    for path in sorted((capture.root / "hdr" / part).glob("a*_l*.exr")):
        out[int(path.name[1:4])].append(path)
    return dict(out)


def angle_images(capture: CaptureDir, part: str,
                 each: Callable[[Path, dict[str, Any], dict[str, Any]], None] | None = None,
                 ) -> list[AngleImage]:
    """Per angle index of ``part``, the sum over its lights (radiance is linear in the
    lights, so this is the view under all of them at once, with fewer shadows). ``each``
    (optional) is called with every view's path, channels and metadata as it is read, so
    that what else a view is needed for takes no second read of a 2048x1536 EXR (0.3 s)."""
    images = []
    for index, files in sorted(exr_files(capture, part).items()):
        total = None
        angle = 0.0
        for path in files:
            channels, meta = read_exr(path)
            if each is not None:
                each(path, channels, meta)
            total = channels["RGB"] if total is None else total + channels["RGB"]
            angle = float(meta.get("angle_deg", 0.0))
        assert total is not None
        images.append(AngleImage(part, index, angle, from_linear(total), files))
    return images


def inputs_digest(capture: CaptureDir, parts: tuple[str, ...]) -> dict[str, Any]:
    """What a calibration depends on: the journaled hashes of the raw files of ``parts``, the
    HDR views merged from them (name, size, modification time: a re-merge counts) and the rig
    config; a calibration with the same digest (and
    config and software version) is up to date."""
    raws = {r.file: r.sha256 for k, r in capture.shots().items() if k.part in parts}
    views = sorted((str(p.relative_to(capture.root)), p.stat().st_size, p.stat().st_mtime_ns)
                   for part in parts for files in exr_files(capture, part).values()
                   for p in files)
    rig = capture.metadata()["configs"]["rig"]
    digest = hashlib.sha256(json.dumps([raws, views, rig], sort_keys=True).encode()).hexdigest()
    return {"sha256": digest, "raw_files": len(raws), "hdr_views": len(views)}
