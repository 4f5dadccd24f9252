"""Stage times of a rerun: a skipped stage keeps the time of the run that did its work."""

from __future__ import annotations

import json
from pathlib import Path

from rig.cli.stage_times import FILE, StageTimes


def test_a_rerun_keeps_the_time_of_the_run_that_did_the_work(tmp_path: Path) -> None:
    """The report's table showed a rerun's seconds: capture 13.2 s, total 15 s for a session
    that took 15 minutes."""
    first = StageTimes.load(tmp_path)
    first.record("capture", 840.0, did_work=True)
    first.record("reconstruct", 60.0, did_work=True)
    first.save()
    again = StageTimes.load(tmp_path)
    again.record("capture", 13.2, did_work=False)
    again.record("reconstruct", 1.8, did_work=False)
    metrics = again.metrics()
    assert metrics["timings_s"] == {"capture": 840.0, "reconstruct": 60.0, "total": 900.0}
    assert metrics["timings_this_run_s"]["total"] == 15.0
    assert metrics["stages_up_to_date"] == ["capture", "reconstruct"]
    rows = again.rows()
    assert rows[0][:2] == ["capture", "840.0"] and rows[0][3].startswith("up to date (ran ")
    assert rows[-1][:2] == ["total", "900.0"] and rows[-1][3:] == ["", "15.0"]
    redone = StageTimes.load(tmp_path)
    redone.record("capture", 500.0, did_work=True)
    assert redone.metrics()["timings_s"]["capture"] == 500.0 and redone.rows()[0][3] == "this run"


def test_a_run_that_dies_after_a_stage_keeps_that_stage_s_time(tmp_path: Path) -> None:
    """The full-scale demo that stopped in HDR on a full disk lost its 31 minutes of capture:
    the record was written only when the whole demo ended."""
    StageTimes.load(tmp_path).record("capture", 1860.0, did_work=True)
    rerun = StageTimes.load(tmp_path)
    rerun.record("capture", 52.7, did_work=False)
    assert rerun.metrics()["timings_s"]["capture"] == 1860.0


def test_an_unreadable_record_starts_afresh(tmp_path: Path) -> None:
    (tmp_path / FILE).write_text("{not json")
    times = StageTimes.load(tmp_path)
    times.record("hdr", 2.0, did_work=False)
    assert times.metrics()["timings_s"]["hdr"] == 2.0
    times.save()
    assert json.loads((tmp_path / FILE).read_text())["stages"]["hdr"]["seconds"] == 2.0


def test_each_stage_keeps_its_own_peak_memory(tmp_path: Path) -> None:
    """A stage that holds 400 MB records a peak at least that much above the memory in use
    before it; the stage after it, which holds nothing more, records less (the high-water
    mark starts afresh between stages); a rerun that skips both keeps their peaks."""
    import numpy as np

    from rig.cli.stage_times import peak_memory_mb, reset_peak_memory

    times = StageTimes.load(tmp_path)
    times.record("capture", 1.0, did_work=True)
    base = peak_memory_mb()
    block = np.ones(50_000_000)  # 400 MB, touched
    block += 1.0
    del block
    times.record("hdr", 2.0, did_work=True)
    times.record("calibrate", 3.0, did_work=True)
    peaks = times.metrics()["peak_memory_mb"]
    assert peaks["hdr"] >= base + 380, (base, peaks)
    if reset_peak_memory():  # Linux: the next stage's peak is its own
        assert peaks["calibrate"] < peaks["hdr"] - 300, peaks
    assert peaks["max"] == max(peaks["capture"], peaks["hdr"], peaks["calibrate"])
    times.save()
    again = StageTimes.load(tmp_path)
    for stage in ("capture", "hdr", "calibrate"):
        again.record(stage, 0.1, did_work=False)
    assert again.metrics()["peak_memory_mb"] == peaks
    assert again.rows()[1][2] == f"{peaks['hdr']:.0f}"
