"""A lumitexel file's metadata read alone, as a rerun reads it to judge the file its own."""

from __future__ import annotations

import numpy as np
import pytest

from reconstruct.lumitexels import Lumitexels, save_npz
from rig.errors import LumirigError


def _lumitexels() -> Lumitexels:
    rng = np.random.default_rng(1)
    counts = np.array([3, 0, 2])
    n = int(counts.sum())
    return Lumitexels(
        position=rng.normal(size=(3, 3)), normal=np.tile([0, 0, 1], (3, 1)).astype(np.float32),
        face=np.arange(3, dtype=np.int32), bary=np.full((3, 3), 1 / 3, np.float32),
        best_view=np.zeros(3, np.int16), offsets=np.r_[0, np.cumsum(counts)],
        light_dir=rng.normal(size=(n, 3)).astype(np.float32),
        view_dir=rng.normal(size=(n, 3)).astype(np.float32),
        value=rng.random((n, 3)).astype(np.float32), sigma=np.full((n, 3), 0.1, np.float32),
        view=np.zeros(n, np.int16), meta={"stamp": {"inputs": "x"}, "views": ["a000"]})


def test_the_metadata_alone_is_the_files_and_a_foreign_file_is_refused(tmp_path) -> None:
    path = _lumitexels().save(tmp_path / "lumitexels.npz")
    assert Lumitexels.read_meta(path) == Lumitexels.load(path).meta
    assert Lumitexels.read_meta(path)["stamp"] == {"inputs": "x"}
    save_npz(tmp_path / "other.npz", {"meta_json": np.array('{"format_version": 1}'),
                                      "position": np.zeros((1, 3))})
    with pytest.raises(LumirigError, match=r"other\.npz: not a lumitexel file \(no normal, face"):
        Lumitexels.read_meta(tmp_path / "other.npz")
    lt = _lumitexels()
    arrays = {k: getattr(lt, k) for k in ("position", "normal", "face", "bary", "best_view",
                                          "offsets", "light_dir", "view_dir", "value",
                                          "sigma", "view")}
    save_npz(tmp_path / "old.npz", {**arrays, "meta_json": np.array('{"format_version": 0}')})
    with pytest.raises(LumirigError, match=r"old\.npz: format_version: expected .*found 0"):
        Lumitexels.read_meta(tmp_path / "old.npz")
    (tmp_path / "text.npz").write_text("not a zip\n")
    with pytest.raises(LumirigError, match=r"text\.npz: not a lumitexel file"):
        Lumitexels.read_meta(tmp_path / "text.npz")
    with pytest.raises(LumirigError, match=r"none\.npz: no such lumitexel file"):
        Lumitexels.read_meta(tmp_path / "none.npz")
