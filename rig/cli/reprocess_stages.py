"""The stages of reprocessing one capture, as functions a Dask worker runs: each calls the
same code as its single-machine command (``lumirig hdr``, ``calibrate``, ``reconstruct``)
and so writes the same files, skipping what is up to date."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rig.errors import LumirigError

if TYPE_CHECKING:
    from calibration.config import CalibrationConfig
    from reconstruct.config import ReconstructConfig

STAGES = ("hdr", "calibrate", "reconstruct")


@dataclass(frozen=True)
class Job:
    """One capture to reprocess: its directory (absolute: workers may run elsewhere), the
    mesh to reconstruct on, the two configs and whether to redo up-to-date stages."""

    capture: Path
    mesh: Path | None
    calibration: CalibrationConfig
    reconstruct: ReconstructConfig
    force: bool = False

    @property
    def name(self) -> str:
        """The capture's directory name, for messages."""
        return self.capture.name


def recorded_mesh(capture: Path) -> Path | None:
    """The mesh the capture's last reconstruction used (from its ``lumitexels.npz``), found
    as recorded and unchanged since; None when the capture has no reconstruction. A recorded
    mesh that is gone or changed is a LumirigError saying so."""
    import numpy as np

    from reconstruct.provenance import recorded_mesh as find

    out = capture / "reconstruction"
    path = out / "lumitexels.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta_json"]))
    except (OSError, ValueError, KeyError):
        return None
    if not meta.get("mesh"):
        return None
    return find(meta, capture, out)


def hdr(job: Job) -> dict[str, Any]:
    """Merge the capture's brackets (``lumirig hdr``); a damaged raw fails the capture."""
    from rig.cli.capture_cmd import merge_capture

    t0 = time.perf_counter()
    merged = merge_capture(job.capture, job.force)
    merged.raise_failures()
    return {"stage": "hdr", "seconds": time.perf_counter() - t0,
            "did": f"{merged.merged} views merged, {merged.up_to_date} up to date"}


def calibrate(job: Job, _after: dict[str, Any]) -> dict[str, Any]:
    """Calibrate the capture (``lumirig calibrate run``) after its HDR merge."""
    from calibration import calibrate as calibration

    t0 = time.perf_counter()
    out = calibration.run(job.calibration, job.capture, force=job.force)
    return {"stage": "calibrate", "seconds": time.perf_counter() - t0,
            "did": "up to date" if out.up_to_date else
            f"calibrated ({len(out.skipped_views)} views skipped)"}


def reconstruct(job: Job, _after: dict[str, Any]) -> dict[str, Any]:
    """Reconstruct the capture (``lumirig reconstruct``) after its calibration, with the
    resampling, assignment and projection pieces as tasks on the same cluster."""
    from reconstruct.reconstruction import run
    from rig.cli.dask_chunks import DaskChunks

    mesh = job.mesh or recorded_mesh(job.capture)
    if mesh is None:
        raise LumirigError(f"{job.capture}: no mesh: give --mesh (this capture has no earlier "
                           "reconstruction that names one)")
    t0 = time.perf_counter()
    out = run(job.reconstruct, job.capture, mesh, force=job.force, chunks=DaskChunks.here())
    s = out.summary
    return {"stage": "reconstruct", "seconds": time.perf_counter() - t0,
            "did": ("redone: " + ", ".join(out.redone)) if out.redone else "up to date",
            "summary": {k: s.get(k) for k in ("L", "C", "B", "c_rms", "p_rms", "f_rms")}}
