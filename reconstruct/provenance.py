"""Where a reconstruction's inputs are now, checked by content.

A reconstruction records the capture and mesh it was made from as absolute paths, the mesh
also relative to the capture when it lies inside it (``geometry/registered.ply``), and their
content in its stamp (the capture's images and calibration digest, the mesh's SHA-256). A
later command (``render``, ``reprocess``) finds them again from any working directory, follows
a capture that moved with its reconstruction inside it, and refuses inputs that changed since
rather than rendering against other images or another mesh.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rig.atomic import sha256_file
from rig.errors import LumirigError


def recorded_paths(capture_dir: Path, mesh_path: Path) -> dict[str, str | None]:
    """The ``capture``, ``mesh`` and ``mesh_in_capture`` entries of a reconstruction's meta."""
    capture, mesh = Path(capture_dir).resolve(), Path(mesh_path).resolve()
    inside = mesh.relative_to(capture).as_posix() if mesh.is_relative_to(capture) else None
    return {"capture": str(capture), "mesh": str(mesh), "mesh_in_capture": inside}


def recorded_capture(meta: dict[str, Any], out: Path) -> Path:
    """The capture a reconstruction in ``out`` was made from: as recorded, or the folder
    holding ``out`` where the capture moved with its reconstruction inside it."""
    capture = Path(meta["capture"])
    if not capture.is_absolute():
        capture = (Path(out) / ".." / capture).resolve()
    if not (capture / "capture.json").is_file() and (Path(out).parent / "capture.json").is_file():
        capture = Path(out).parent
    if not (capture / "capture.json").is_file():
        raise LumirigError(f"{out}: its capture {meta['capture']} is gone (no capture.json); "
                           "move the capture back or reconstruct again")
    return capture


def recorded_mesh(meta: dict[str, Any], capture: Path, out: Path) -> Path:
    """The mesh a reconstruction in ``out`` was made on, found as recorded (or inside the
    capture) and with the content it had then; a mesh gone or changed is a LumirigError."""
    wanted = meta.get("stamp", {}).get("mesh_sha256")
    candidates = [Path(meta["mesh"])]
    if meta.get("mesh_in_capture"):
        candidates.append(Path(capture) / meta["mesh_in_capture"])
    for path in candidates:
        if path.is_file() and (wanted is None or sha256_file(path) == wanted):
            return path
    there = [p for p in candidates if p.is_file()]
    if there:
        raise LumirigError(f"{there[0]}: the mesh {out} was reconstructed on has changed since "
                           "(its SHA-256 differs from the one recorded); reconstruct again "
                           "with that mesh")
    raise LumirigError(f"{out}: the mesh it was reconstructed on, {meta['mesh']}, is gone; "
                       "put it back or reconstruct again")


def check_inputs(meta: dict[str, Any], digest: dict[str, Any], capture: Path,
                 out: Path) -> None:
    """Refuse a capture whose images or calibration are not those ``out`` was made from."""
    recorded = meta.get("stamp", {}).get("inputs")
    if recorded is not None and recorded != digest:
        raise LumirigError(f"{out}: was reconstructed from other images or another "
                           f"calibration than {capture} holds now (their digest differs); "
                           "reconstruct again, or render the reconstruction of this capture")
