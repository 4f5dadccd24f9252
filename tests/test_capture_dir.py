"""The capture directory: snapshot, atomic raw files, journal records, brackets, hashes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rig.capture_dir import CaptureDir, ShotKey, ShotRecord, ViewKey, now_iso
from rig.errors import CaptureDirError

CONFIGS = {"rig": {"name": "r"}, "plan": {"name": "p", "bracket": [0.01, 0.02]}}


def shoot(cap: CaptureDir, key: ShotKey, payload: bytes) -> ShotRecord:
    staged = cap.staging_path(key)
    staged.write_bytes(payload)
    rel, digest, size = cap.store(key, staged)
    record = ShotRecord(
        key=key, file=rel, sha256=digest, size_bytes=size, exposure_s=0.0101,
        exposure_nominal_s=0.01, angle_deg=90.0, led_current_a={"1": 0.5},
        t_start=now_iso(), t_end=now_iso(), camera={"model": "sim"},
    )
    cap.record(record)
    return record


def test_layout_records_and_brackets(tmp_path: Path) -> None:
    cap = CaptureDir.create(tmp_path / "cap", CONFIGS)
    keys = [ShotKey("object", a, li, e) for a in range(2) for li in range(2) for e in (1, 0)]
    for k in keys:
        shoot(cap, k, f"raw {k}".encode())
    cap.close()
    snapshot = json.loads((tmp_path / "cap" / "capture.json").read_text())
    assert snapshot["configs"] == CONFIGS
    assert snapshot["format_version"] == 1 and "lumirig" in snapshot["software"]
    assert (tmp_path / "cap" / "raw" / "object" / "a001_l00_e01.dng").read_bytes() == (
        f"raw {ShotKey('object', 1, 0, 1)}".encode()
    )
    reread = CaptureDir.open(tmp_path / "cap")
    brackets = reread.brackets()
    assert list(brackets) == [ViewKey("object", a, li) for a in range(2) for li in range(2)]
    assert [r.key.exposure for r in brackets[ViewKey("object", 1, 1)]] == [0, 1]
    assert reread.shots()[keys[0]].led_current_a == {"1": 0.5}
    assert reread.verify() == []
    assert not list((tmp_path / "cap").rglob(".tmp-*"))


def test_verify_finds_corrupt_and_missing_files(tmp_path: Path) -> None:
    cap = CaptureDir.create(tmp_path, CONFIGS)
    a = shoot(cap, ShotKey("lights", 0, 0, 0), b"aaaa")
    b = shoot(cap, ShotKey("lights", 0, 0, 1), b"bbbb")
    (tmp_path / a.file).write_bytes(b"aaab")
    (tmp_path / b.file).unlink()
    problems = cap.verify()
    assert len(problems) == 2
    assert "content hash differs" in problems[0]
    assert "missing" in problems[1]


def test_journaled_file_is_never_overwritten(tmp_path: Path) -> None:
    cap = CaptureDir.create(tmp_path, CONFIGS)
    key = ShotKey("object", 3, 1, 2)
    shoot(cap, key, b"first")
    staged = cap.staging_path(key)
    staged.write_bytes(b"second")
    with pytest.raises(CaptureDirError, match="already journaled"):
        cap.store(key, staged)
    assert (tmp_path / key.relpath()).read_bytes() == b"first"


def test_reopening_with_other_configs_is_refused_once_a_shot_exists(tmp_path: Path) -> None:
    cap = CaptureDir.create(tmp_path, CONFIGS)
    assert CaptureDir.create(tmp_path, json.loads(json.dumps(CONFIGS))).rebound == []
    shoot(cap, ShotKey("object", 0, 0, 0), b"raw")
    cap.close()
    with pytest.raises(CaptureDirError,
                       match=r"other settings \(plan\.bracket, plan\.name differ\)"):
        CaptureDir.create(tmp_path, {"rig": {"name": "r"}, "plan": {"name": "q"}})


def test_a_session_without_shots_takes_the_new_configs(tmp_path: Path) -> None:
    """A start that failed before its first shot (a camera absent, a port mistyped) must not
    hold the directory to the broken settings."""
    CaptureDir.create(tmp_path, CONFIGS)
    fixed = {"rig": {"name": "r2"}, "plan": CONFIGS["plan"]}
    cap = CaptureDir.create(tmp_path, fixed)
    assert cap.rebound == ["rig.name"]
    assert json.loads((tmp_path / "capture.json").read_text())["configs"] == fixed
    (tmp_path / "raw" / "object").mkdir(parents=True)
    (tmp_path / "raw" / "object" / "a000_l00_e00.dng").write_bytes(b"unjournaled")
    with pytest.raises(CaptureDirError, match="other settings"):
        CaptureDir.create(tmp_path, CONFIGS)  # a raw file exists: something was taken


def test_open_requires_a_capture_directory(tmp_path: Path) -> None:
    with pytest.raises(CaptureDirError, match="not a capture directory"):
        CaptureDir.open(tmp_path)


def test_shot_key_validation() -> None:
    with pytest.raises(ValueError, match="part must be one of"):
        ShotKey("objects", 0, 0, 0)
    with pytest.raises(ValueError, match="exposure index"):
        ShotKey("object", 0, 0, 1000)
