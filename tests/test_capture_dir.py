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


def test_a_journal_of_another_session_is_refused_not_adopted(tmp_path: Path, cli) -> None:
    """A 2-angle session's journal and raw files under a 4-angle session's capture.json: a
    view journaled at 180 deg stood where the plan wants 90, and `hdr` called it captured."""
    import shutil

    configs = _real_configs()
    two = CaptureDir.create(tmp_path / "two", configs)
    shoot(two, ShotKey("object", 1, 0, 0), b"raw of the other session")
    two.close()
    wider = dict(configs["plan"], name="four angles")
    four = CaptureDir.create(tmp_path / "four", {**configs, "plan": wider})
    four.close()
    shutil.copy(tmp_path / "two" / "journal.jsonl", tmp_path / "four" / "journal.jsonl")
    shutil.copytree(tmp_path / "two" / "raw", tmp_path / "four" / "raw")
    with pytest.raises(CaptureDirError, match=r"journal.jsonl: the shot .* was journaled by "
                                              r"session '[0-9a-f]{32}', not by this capture's"):
        CaptureDir.open(tmp_path / "four").shots()
    assert CaptureDir.open(tmp_path / "two").shots(), "its own session reads it"
    code, _, err = cli("hdr", str(tmp_path / "four"))
    assert code == 2 and "another capture" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def _real_configs() -> dict:
    """The resolved rig and plan configs a capture of the simulated rig stores."""
    from rig.configfile import load_config
    from rig.plan_config import PlanConfig
    from rig.rig_config import RigConfig
    from tests.conftest import CONFIGS as CONFIG_DIR

    rig = load_config(CONFIG_DIR / "rig" / "sim.toml", RigConfig)
    plan = load_config(CONFIG_DIR / "session" / "quick.toml", PlanConfig)
    return {"rig": rig.model_dump(mode="json"), "plan": plan.model_dump(mode="json")}


@pytest.mark.parametrize("damage", ["list", "no configs", "plan not a table", "bad plan"])
def test_a_hand_broken_capture_json_is_one_line_naming_the_key(tmp_path: Path, cli,
                                                               damage: str) -> None:
    CaptureDir.create(tmp_path, _real_configs()).close()
    path = tmp_path / "capture.json"
    data = json.loads(path.read_text())
    if damage == "list":
        data = [data]
    elif damage == "no configs":
        del data["configs"]
    elif damage == "plan not a table":
        data["configs"]["plan"] = "quick"
    else:
        data["configs"]["plan"]["turntable"]["count"] = "four"
    path.write_text(json.dumps(data))
    code, _, err = cli("hdr", str(tmp_path))
    assert code == 2 and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and str(path) in err
    if damage == "bad plan":
        assert "configs.plan" in err and "turntable.count" in err


def test_open_requires_a_capture_directory(tmp_path: Path) -> None:
    with pytest.raises(CaptureDirError, match="not a capture directory"):
        CaptureDir.open(tmp_path)


def test_shot_key_validation() -> None:
    with pytest.raises(ValueError, match="part must be one of"):
        ShotKey("objects", 0, 0, 0)
    with pytest.raises(ValueError, match="exposure index"):
        ShotKey("object", 0, 0, 1000)
