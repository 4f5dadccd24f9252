"""A reconstruction finds its capture and mesh again from anywhere, and refuses changed ones."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from reconstruct.provenance import check_inputs, recorded_capture, recorded_mesh, recorded_paths
from rig.atomic import sha256_file
from rig.errors import LumirigError


def _capture(root: Path) -> tuple[Path, Path, dict]:
    """A capture folder with a mesh inside it and a reconstruction's meta, as recorded from a
    relative working directory."""
    capture = root / "cap"
    (capture / "geometry").mkdir(parents=True)
    (capture / "capture.json").write_text("{}")
    mesh = capture / "geometry" / "registered.ply"
    mesh.write_bytes(b"ply mesh v1")
    here = Path.cwd()
    os.chdir(root)
    try:
        meta = recorded_paths(Path("cap"), Path("cap/geometry/registered.ply"))
    finally:
        os.chdir(here)
    meta["stamp"] = {"mesh_sha256": sha256_file(mesh), "inputs": {"sha256": "a"}}
    return capture, mesh, meta


def test_paths_are_recorded_absolute_and_the_mesh_also_inside_the_capture(
        tmp_path: Path) -> None:
    capture, mesh, meta = _capture(tmp_path)
    assert meta["capture"] == str(capture.resolve()) and meta["mesh"] == str(mesh.resolve())
    assert meta["mesh_in_capture"] == "geometry/registered.ply"
    out = capture / "reconstruction"
    assert recorded_capture(meta, out) == capture.resolve()
    assert recorded_mesh(meta, capture, out) == mesh.resolve()


def test_a_capture_moved_with_its_reconstruction_and_mesh_inside_is_followed(
        tmp_path: Path) -> None:
    capture, _, meta = _capture(tmp_path)
    moved = tmp_path / "archive" / "cap"
    moved.parent.mkdir()
    shutil.move(capture, moved)
    out = moved / "reconstruction"
    assert recorded_capture(meta, out) == moved
    assert recorded_mesh(meta, moved, out) == moved / "geometry" / "registered.ply"


def test_a_changed_or_missing_mesh_and_other_images_are_refused(tmp_path: Path) -> None:
    capture, mesh, meta = _capture(tmp_path)
    out = capture / "reconstruction"
    mesh.write_bytes(b"ply mesh v2, another scan")
    with pytest.raises(LumirigError, match=r"registered.ply: the mesh .* has changed since"):
        recorded_mesh(meta, capture, out)
    mesh.unlink()
    with pytest.raises(LumirigError, match=r"is gone; put it back or reconstruct again"):
        recorded_mesh(meta, capture, out)
    with pytest.raises(LumirigError, match=r"other images or another calibration"):
        check_inputs(meta, {"sha256": "b"}, capture, out)
    check_inputs(meta, {"sha256": "a"}, capture, out)
    shutil.rmtree(capture)
    with pytest.raises(LumirigError, match=r"its capture .* is gone"):
        recorded_capture(meta, tmp_path / "elsewhere" / "reconstruction")
