"""One view's HDR merge from its journaled DNG files to its EXR: the pixels, what the EXR
says about them, when a view is up to date, and raw files that are damaged or gone."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from rig.capture_dir import CaptureDir, ShotKey, ShotRecord, ViewKey, now_iso
from rig.errors import CaptureDirError
from rig.exr import read_exr
from rig.hdr import NoiseModel, hdr_path, merge_view, read_raw
from sim.dng import write_dng

BLACK, WHITE = 512, 16383
EXPOSURES = (0.01, 0.04, 0.16)
NOISE = NoiseModel(gain_dn_per_e=0.5, read_noise_dn=2.0)
H, W = 48, 64
VIEW = ViewKey("object", 3, 1)


def _rates() -> np.ndarray:
    """DN/s (H, W): a ramp over four decades, and a patch that clips even at 10 ms."""
    y, x = np.mgrid[0:H, 0:W]
    rate = 10 ** (2.5 + 3.0 * x / (W - 1)) * (1 + 0.2 * np.sin(y / 3.0))
    rate[:6, :8] = 4e6
    return rate


def _capture(root: Path, seed: int = 0) -> tuple[CaptureDir, list[ShotRecord]]:
    cap = CaptureDir.create(root, {"rig": {"name": "test"}, "plan": {"name": "one view"}})
    rng = np.random.default_rng(seed)
    rate = _rates()
    records = []
    for e, t in enumerate(EXPOSURES):
        signal = rate * t
        dn = BLACK + signal + rng.normal(size=signal.shape) * np.sqrt(
            NOISE.gain_dn_per_e * signal + NOISE.read_noise_dn**2)
        key = ShotKey(VIEW.part, VIEW.angle, VIEW.light, e)
        staged = cap.staging_path(key)
        staged.parent.mkdir(parents=True, exist_ok=True)
        write_dng(staged, np.clip(np.round(dn), 0, WHITE).astype(np.uint16), black_level=BLACK,
                  white_level=WHITE, exposure_s=t, iso=100, camera_model="lumirig test")
        rel, digest, size = cap.store(key, staged)
        record = ShotRecord(key, rel, digest, size, t, t, 36.0, {"ch1": 0.35}, now_iso(),
                            now_iso(), camera={"model": "lumirig test"})
        cap.record(record)
        records.append(record)
    return cap, records


@pytest.fixture
def capture(tmp_path: Path) -> Iterator[tuple[CaptureDir, list[ShotRecord]]]:
    cap, records = _capture(tmp_path / "capture")
    yield cap, records
    cap.close()


def test_a_merged_view_holds_the_rates_within_their_sigma_and_says_how_it_was_made(
        capture) -> None:
    cap, records = capture
    assert merge_view(cap, VIEW, records, NOISE)
    path = hdr_path(cap, VIEW)
    assert path == cap.root / "hdr" / "object" / "a003_l01.exr"
    channels, meta = read_exr(path)
    rate = _rates()
    frame = read_raw(cap.root / records[0].file, EXPOSURES[0])
    measured = np.take_along_axis(channels["RGB"], frame.cfa[..., None], axis=2)[..., 0]
    sigma = channels["sigma"]
    clipped = np.zeros((H, W), dtype=bool)
    clipped[:6, :8] = True
    z = (measured - rate)[~clipped] / sigma[~clipped]
    # ~3000 photosites: the spread's own standard error is 1.3%, the mean's 0.018.
    assert 0.93 < z.std() < 1.07 and abs(z.mean()) < 0.09
    # Frames used: those below the white level less the margin, counted per photosite.
    limit = (1 - 0.02) * (WHITE - BLACK)
    want = sum((rate * t + 4 * np.sqrt(NOISE.gain_dn_per_e * rate * t) < limit).astype(int)
               for t in EXPOSURES)
    sure = np.abs(rate[None] * np.array(EXPOSURES)[:, None, None] - limit).min(axis=0) > \
        6 * np.sqrt(NOISE.gain_dn_per_e * limit)
    np.testing.assert_array_equal(channels["valid_frames"][sure & ~clipped], want[sure & ~clipped])
    np.testing.assert_array_equal(channels["saturated"] > 0, clipped)
    assert (channels["valid_frames"][clipped] == 0).all() and (sigma[clipped] == -1).all()
    assert meta["saturated_fraction"] == clipped.mean()
    assert meta["raw_sha256"] == [r.sha256 for r in records]
    assert meta["raw_files"] == [r.file for r in records]
    assert meta["exposures_nominal_s"] == list(EXPOSURES)
    np.testing.assert_allclose(meta["exposures_s"], EXPOSURES, rtol=2e-3)
    assert meta["view"] == {"part": "object", "angle_index": 3, "light_index": 1}
    assert meta["angle_deg"] == 36.0 and meta["led_current_a"] == {"ch1": 0.35}
    assert meta["cfa_2x2"] == [[0, 1], [1, 2]] and meta["shutter_rel"] == 0.0
    assert meta["noise_model"] == {"gain_dn_per_e": 0.5, "read_noise_dn": 2.0}
    assert meta["configs"] == {"rig": {"name": "test"}, "plan": {"name": "one view"}}
    assert meta["camera"] == {"model": "lumirig test"} and "lumirig" in meta["software"]


def test_a_view_is_merged_again_exactly_when_what_it_was_merged_from_changed(capture) -> None:
    cap, records = capture
    path = hdr_path(cap, VIEW)
    assert merge_view(cap, VIEW, records, NOISE)
    stamp = path.stat().st_mtime_ns
    assert not merge_view(cap, VIEW, records, NOISE)
    assert path.stat().st_mtime_ns == stamp
    assert merge_view(cap, VIEW, records, NoiseModel(0.5, 3.0))  # another read noise
    assert merge_view(cap, VIEW, records, NoiseModel(0.6, 3.0))  # another gain
    assert not merge_view(cap, VIEW, records, NoiseModel(0.6, 3.0))
    assert merge_view(cap, VIEW, records, NoiseModel(0.6, 3.0), force=True)
    assert merge_view(cap, VIEW, records, NoiseModel(0.6, 3.0), shutter_rel=0.004)
    assert not merge_view(cap, VIEW, records, NoiseModel(0.6, 3.0), shutter_rel=0.004)
    assert merge_view(cap, VIEW, records, NoiseModel(0.6, 3.0), shutter_rel=0.002)  # smaller
    other = [records[0], records[1], records[1]]  # another set of raws for the view
    assert merge_view(cap, VIEW, other, NoiseModel(0.6, 3.0), shutter_rel=0.002)


def test_a_merged_file_cut_short_is_merged_again(capture, caplog) -> None:
    cap, records = capture
    assert merge_view(cap, VIEW, records, NOISE)
    path = hdr_path(cap, VIEW)
    whole = read_exr(path)[0]["RGB"]
    path.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    with caplog.at_level(logging.WARNING, logger="lumirig.hdr"):
        assert merge_view(cap, VIEW, records, NOISE)
    assert "cut short" in caplog.text and str(path) in caplog.text
    np.testing.assert_array_equal(read_exr(path)[0]["RGB"], whole)


def test_a_raw_file_lost_after_the_merge_is_named_and_the_merged_view_kept(capture) -> None:
    cap, records = capture
    assert merge_view(cap, VIEW, records, NOISE)
    path = hdr_path(cap, VIEW)
    kept = path.read_bytes()
    raw = cap.root / records[1].file
    raw.write_bytes(raw.read_bytes()[:-10])
    with pytest.raises(CaptureDirError, match=r"a003_l01_e01\.dng: missing or changed .*kept"):
        merge_view(cap, VIEW, records, NOISE)
    raw.unlink()
    with pytest.raises(CaptureDirError, match=r"a003_l01_e01\.dng: missing"):
        merge_view(cap, VIEW, records, NOISE)
    assert path.read_bytes() == kept


def test_a_raw_file_damaged_before_the_merge_stops_it_before_anything_is_written(
        capture) -> None:
    cap, records = capture
    raw = cap.root / records[2].file
    data = bytearray(raw.read_bytes())
    data[-100] ^= 0xFF  # same size, other content
    raw.write_bytes(bytes(data))
    with pytest.raises(CaptureDirError, match="a003_l01_e02"):
        merge_view(cap, VIEW, records, NOISE)
    assert not hdr_path(cap, VIEW).exists()


def test_a_file_that_is_not_raw_is_refused_by_name(tmp_path: Path) -> None:
    bad = tmp_path / "a000_l00_e00.dng"
    bad.write_bytes(b"not a raw file at all" * 20)
    with pytest.raises(CaptureDirError, match=r"a000_l00_e00\.dng: not a readable raw file"):
        read_raw(bad, 0.01)


def test_a_raw_file_is_read_with_its_own_levels_and_mosaic(capture) -> None:
    cap, records = capture
    frame = read_raw(cap.root / records[1].file, 0.04)
    assert frame.mosaic.shape == (H, W) and frame.exposure_s == 0.04
    assert frame.white == WHITE and (frame.black == BLACK).all()
    np.testing.assert_array_equal(frame.cfa[:2, :2], [[0, 1], [1, 2]])
    np.testing.assert_array_equal(frame.cfa, np.tile([[0, 1], [1, 2]], (H // 2, W // 2)))
    lit = frame.mosaic[10:, 10:] - BLACK
    np.testing.assert_allclose(lit.mean(), (_rates()[10:, 10:] * 0.04).clip(
        max=WHITE - BLACK).mean(), rtol=2e-3)  # shot noise leaves 3e-4 at most over seeds


def test_a_frame_pair_with_too_few_well_exposed_photosites_keeps_its_nominal_ratio() -> None:
    """The first frame of a dim bracket sits below the ratio's floor (50 x the read noise)
    everywhere, so its ratio to the second stays nominal; the second pair's is measured (the
    third frame's shutter ran 0.3% long); the times keep the nominal geometric mean."""
    from rig.hdr import Frame, measured_exposures

    rng = np.random.default_rng(3)
    nominal = np.array([0.001, 0.004, 0.016])
    actual = nominal * [1.0, 1.0, 1.003]
    frames = []
    for t_nom, t in zip(nominal, actual, strict=True):
        signal = np.full((200, 200), 5e4 * t)  # 50, 200 and 802 DN
        dn = BLACK + signal + rng.normal(size=signal.shape) * np.sqrt(0.5 * signal + 4.0)
        frames.append(Frame(dn, float(t_nom), np.full((200, 200), float(BLACK)), float(WHITE),
                            np.tile([[0, 1], [1, 2]], (100, 100))))
    times = measured_exposures(frames, NOISE)
    assert times[1] / times[0] == pytest.approx(4.0, rel=1e-12)
    # Shot noise leaves the measured ratio 2.8e-4 (1 sigma) from the true one.
    assert times[2] / times[1] == pytest.approx(4.0 * 1.003, rel=1.5e-3)
    assert np.exp(np.log(times).mean()) == pytest.approx(np.exp(np.log(nominal).mean()),
                                                         rel=1e-12)
