"""EXR files: a window of rows reads back exactly what the whole file holds there, and the
header alone the same metadata."""

from __future__ import annotations

import numpy as np
import pytest

from rig.errors import LumirigError
from rig.exr import exr_intact, read_exr, read_exr_meta, read_exr_rows, write_exr


@pytest.fixture(params=["RLE", "ZIP", "NONE"])
def exr(tmp_path, request):
    """A written file, in each lossless compression (views merged before 0034 are ZIP)."""
    rng = np.random.default_rng(3)
    channels = {"RGB": rng.random((70, 90, 3)), "sigma": rng.random((70, 90)),
                "saturated": (rng.random((70, 90)) > 0.9).astype(np.float32)}
    path = tmp_path / "a.exr"
    write_exr(path, channels, {"cfa_2x2": [[0, 1], [1, 2]]}, compression=request.param)
    back, _ = read_exr(path)
    for name, array in channels.items():
        np.testing.assert_array_equal(back[name], array.astype(np.float32))
    return path


def test_an_unknown_compression_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="expected one of RLE, ZIP, NONE, found 'PIZ'"):
        write_exr(tmp_path / "a.exr", {"x": np.zeros((2, 2))}, {}, compression="PIZ")
    assert not (tmp_path / "a.exr").exists()


@pytest.mark.parametrize("threads", [1, 2])
def test_a_window_of_rows_matches_the_whole_image(exr, threads: int) -> None:
    whole, meta = read_exr(exr)
    # 17 to 40 straddles ZIP's 16-row blocks on both sides (RLE's and NONE's are one row).
    rows, meta_rows = read_exr_rows(exr, ["RGB", "sigma"], 17, 40, threads)
    assert meta_rows == meta == {"cfa_2x2": [[0, 1], [1, 2]]}
    assert set(rows) == {"RGB", "sigma"}
    assert rows["RGB"].shape == (24, 90, 3) and rows["RGB"].dtype == np.float32
    np.testing.assert_array_equal(rows["RGB"], whole["RGB"][17:41])
    np.testing.assert_array_equal(rows["sigma"], whole["sigma"][17:41])
    last, _ = read_exr_rows(exr, ["saturated"], 69, 69)
    np.testing.assert_array_equal(last["saturated"], whole["saturated"][69:70])


def test_a_missing_channel_or_row_is_named(exr, tmp_path) -> None:
    with pytest.raises(LumirigError, match=r"a\.exr: no channel depth \(the file has B, G, R"):
        read_exr_rows(exr, ["RGB", "depth"], 0, 3)
    with pytest.raises(LumirigError, match="rows 60 to 70 asked for, the image has rows 0 to 69"):
        read_exr_rows(exr, ["sigma"], 60, 70)
    with pytest.raises(LumirigError, match="no such EXR file"):
        read_exr_rows(tmp_path / "b.exr", ["sigma"], 0, 1)


def test_the_header_alone_gives_the_metadata(exr, tmp_path) -> None:
    assert read_exr_meta(exr) == read_exr(exr)[1] == {"cfa_2x2": [[0, 1], [1, 2]]}
    with pytest.raises(LumirigError, match=r"b\.exr: no such EXR file"):
        read_exr_meta(tmp_path / "b.exr")


@pytest.mark.parametrize("keep", [0.999, 0.7, 0.3, 0.05])
def test_a_file_cut_short_is_not_intact_and_reads_as_one_clear_error(exr, tmp_path,
                                                                    keep: float) -> None:
    """Cut anywhere after its header, a file still gives its metadata, so only the check of
    its chunks tells it from a whole one; reading its pixels names the file."""
    whole = exr.read_bytes()
    assert exr_intact(exr)
    cut = tmp_path / "cut.exr"
    cut.write_bytes(whole[: int(len(whole) * keep)])
    assert not exr_intact(cut)
    with pytest.raises(LumirigError, match=r"cut\.exr: a damaged or truncated EXR image"):
        read_exr(cut)
    with pytest.raises(LumirigError, match=r"cut\.exr: a damaged or truncated EXR image"):
        read_exr_rows(cut, ["sigma"], 60, 69)
    (tmp_path / "zeros.exr").write_bytes(bytes(len(whole)))
    assert not exr_intact(tmp_path / "zeros.exr")


def test_a_header_longer_than_the_first_read_is_judged_whole(tmp_path) -> None:
    path = tmp_path / "long.exr"
    write_exr(path, {"RGB": np.zeros((40, 30, 3))}, {"notes": "x" * 300_000})
    assert exr_intact(path)
    whole = path.read_bytes()
    path.write_bytes(whole[:-10])
    assert not exr_intact(path)
    (tmp_path / "text.exr").write_text("not an image\n" * 10_000)
    assert not exr_intact(tmp_path / "text.exr")
