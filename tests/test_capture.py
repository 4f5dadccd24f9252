"""Capture sessions on the simulated rig: journal, resume after SIGKILL, faults, settling."""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rig.capture_dir import CaptureDir
from rig.configfile import load_config
from rig.devices import PositionLost
from rig.engine import Engine
from rig.errors import CaptureDirError
from rig.exr import read_exr
from rig.journal import encode_line
from rig.light import ScpiLight
from rig.plan import plan_shots
from rig.plan_config import PlanConfig
from rig.turntable import GrblTurntable
from sim.faults import Faults
from sim.virtual_rig import FaultPlan, VirtualRig
from tests.conftest import ROOT
from tests.rigs import plan_file, sim_rig, sim_rig_file, small_scene_file


def lumirig(*args: str, **kw) -> subprocess.Popen:
    exe = Path(sys.executable).parent / "lumirig"
    return subprocess.Popen([str(exe), *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def journal_lines(out: Path) -> int:
    path = out / "journal.jsonl"
    return path.read_bytes().count(b"\n") if path.exists() else 0


def hdr_images(out: Path) -> dict[str, np.ndarray]:
    return {p.name: read_exr(p)[0]["RGB"] for p in sorted((out / "hdr").rglob("*.exr"))}


def test_sigkill_at_random_moments_then_resume(tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=6, channels=(1, 4, 6), exposures=(0.004, 0.016))
    reference = tmp_path / "reference"
    run = lumirig("capture", str(rig), str(plan), "--out", str(reference))
    assert run.wait(timeout=300) == 0, run.stderr.read()
    out = tmp_path / "killed"
    rng = random.Random(5)
    kills = 0
    while kills < 10:
        before = journal_lines(out)
        proc = lumirig("capture", str(rig), str(plan), "--out", str(out))
        deadline = time.monotonic() + 60
        while journal_lines(out) <= before and proc.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.08))
        if proc.poll() is not None:
            break
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        kills += 1
    final = lumirig("capture", str(rig), str(plan), "--out", str(out))
    assert final.wait(timeout=300) == 0, final.stderr.read()
    assert kills == 10
    cap = CaptureDir.open(out)
    planned = {s.key for s in plan_shots(load_config(plan, PlanConfig))}
    journal = [line for line in (out / "journal.jsonl").read_text().splitlines()]
    assert len(journal) == len(planned) == 36, "every planned shot exactly once"
    assert set(cap.shots()) == planned
    assert cap.verify() == []
    for run_dir in (reference, out):
        hdr = lumirig("hdr", str(run_dir))
        assert hdr.wait(timeout=300) == 0, hdr.stderr.read()
    ref, got = hdr_images(reference), hdr_images(out)
    assert ref.keys() == got.keys() and len(ref) == 18
    for name in ref:
        np.testing.assert_array_equal(got[name], ref[name])


def run_engine(tmp_path: Path, faults: FaultPlan, angles: int, channels, exposures):
    config = sim_rig(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = load_config(plan_file(tmp_path, angles, channels, exposures), PlanConfig)
    cap = CaptureDir.create(tmp_path / "out", {"rig": config.model_dump(mode="json")})
    with VirtualRig(config, faults=faults) as virtual:
        tt, led = GrblTurntable(config.turntable), ScpiLight(config.light)
        tt.connect()
        led.connect()
        engine = Engine(tt, led, virtual.camera, cap)
        shots = plan_shots(plan)
        engine.run(shots)
        tt.close()
        led.close()
    return cap, shots, virtual


def test_100_shots_under_faults_lose_and_duplicate_nothing(tmp_path: Path) -> None:
    faults = FaultPlan(
        turntable=Faults(drop_p=0.02, delay_p=0.02, delay_s=0.45, disconnect_every=5,
                         alarm_on_moves={3}, seed=1),
        light=Faults(drop_p=0.02, delay_p=0.02, delay_s=0.45, seed=2),
        camera=Faults(camera_busy_p=0.05, camera_timeout_p=0.03, seed=3),
    )
    cap, shots, virtual = run_engine(tmp_path, faults, angles=5, channels=(1, 3, 5, 7, 8),
                                     exposures=(0.002, 0.008, 0.032, 0.128))
    assert len(shots) == 100
    records = cap.shots()
    assert set(records) == {s.key for s in shots}
    lines = (cap.root / "journal.jsonl").read_text().splitlines()
    assert len(lines) == 100
    assert cap.verify() == []
    assert virtual.ports[0].replugs >= 1
    for shot in shots:
        truth = virtual.camera.truth[shot.key.relpath()]
        assert not truth["plate_moving"]
        assert truth["plate_angle_deg"] == pytest.approx(shot.angle_deg, abs=1e-3)
        assert truth["lit_channels"] == list(shot.channels)
        assert records[shot.key].exposure_s == truth["exposure_nominal_s"]


def test_a_camera_whose_downloads_all_fail_ends_the_session_after_its_attempts(
        tmp_path: Path) -> None:
    """From the fourth shot on nothing downloads: the shot is taken CAPTURE_ATTEMPTS times in
    all, then the session stops naming it; the three shots before it stay journaled."""
    from rig.engine import CAPTURE_ATTEMPTS, EngineError

    faults = FaultPlan(camera=Faults(download_fail_after=3))
    with pytest.raises(EngineError, match=f"the download failed {CAPTURE_ATTEMPTS} times"):
        run_engine(tmp_path, faults, angles=2, channels=(1, 3), exposures=(0.002, 0.008))
    cap = CaptureDir.open(tmp_path / "out")
    assert len(cap.shots()) == 3 and cap.verify() == []


def test_a_power_cycle_without_homing_stops_the_capture_which_resumes(tmp_path: Path) -> None:
    """Homing off, the controller unplugged with the plate at 180 deg: it comes back at MPos 0
    there. The capture stops with PositionLost (lights off, journal intact) instead of shooting
    every later angle 180 deg off; after the plate is back at zero it resumes."""
    base = sim_rig(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    tt_config = base.turntable.model_copy(update={
        "homing": False, "firmware": base.turntable.firmware | {"$22": 0.0}})
    config = base.model_copy(update={"turntable": tt_config})
    plan = load_config(plan_file(tmp_path, 2, (1,), (0.004, 0.016)), PlanConfig)
    shots = plan_shots(plan)
    cap = CaptureDir.create(tmp_path / "out", {"rig": config.model_dump(mode="json")})
    lit_at_end = []

    def session(unplug_after: int | None):
        with VirtualRig(config) as virtual:  # a fresh controller: the plate at its zero
            tt, led = GrblTurntable(config.turntable), ScpiLight(config.light)
            tt.connect()
            led.connect()
            engine = Engine(tt, led, virtual.camera, cap)

            def progress(p) -> None:
                if p.done == unplug_after:
                    virtual.ports[0].replug()

            try:
                engine.run(shots, progress)
            finally:
                lit_at_end.append(virtual.world.lit())
                tt.close()
                led.close()
            return virtual

    with pytest.raises(PositionLost, match="turn the plate back to its zero mark"):
        session(unplug_after=3)
    assert len(cap.shots()) == 3 and cap.verify() == []
    session(unplug_after=None)
    assert set(cap.shots()) == {s.key for s in shots}
    assert len((cap.root / "journal.jsonl").read_text().splitlines()) == 4
    assert lit_at_end == [{}, {}], "lights off at the stop and at the end"
    assert {r.plate_zero for r in cap.shots().values()} == {"power-up"}


def _shot_after(tmp_path: Path, disturb) -> tuple[dict, float]:
    """One shot's truth (and its planned angle) after ``disturb(turntable, virtual rig)``
    has moved the plate behind the engine's back, once the engine had put it in place."""
    config = sim_rig(tmp_path, time_scale=20.0, scene=small_scene_file(tmp_path))
    plan = load_config(plan_file(tmp_path, 1, (2,), (0.004,)), PlanConfig)
    cap = CaptureDir.create(tmp_path / "out", {"x": 1})
    with VirtualRig(config) as virtual:
        tt, led = GrblTurntable(config.turntable), ScpiLight(config.light)
        tt.connect()
        led.connect()
        virtual.camera.connect()
        engine = Engine(tt, led, virtual.camera, cap)
        (shot,) = plan_shots(plan)
        engine._position(shot)
        disturb(tt, virtual)
        engine.run([shot])
        tt.close()
        led.close()
    return virtual.camera.truth[shot.key.relpath()], shot.angle_deg


def test_engine_waits_for_a_moving_plate(tmp_path: Path) -> None:
    """Provoke a shot while the plate moves (a move the engine did not order, fast time
    scale): the engine must wait until it stands still at the planned angle."""
    def turn_away(tt: GrblTurntable, virtual: VirtualRig) -> None:
        tt.command("G1 X90 F3600")
        time.sleep(0.01)
        assert virtual.world.plate_moving_at(time.monotonic())

    truth, angle = _shot_after(tmp_path, turn_away)
    assert not truth["plate_moving"]
    assert truth["plate_angle_deg"] == pytest.approx(angle, abs=1e-3)


def test_engine_does_not_shoot_a_plate_passing_through_the_planned_angle(
        tmp_path: Path) -> None:
    """A plate that crosses the planned angle while turning (a slow move the engine did not
    order, from half a degree before the angle to half a degree after) is at the angle for a
    moment but not still: the shot waits until it stands still at the angle."""
    def cross(tt: GrblTurntable, virtual: VirtualRig) -> None:
        x = tt.status().mpos[0]
        tt.command(f"G1 X{x - 0.5:.3f} F3600")
        tt.wait_idle(30)
        tt.command(f"G1 X{x + 0.5:.3f} F3")

    truth, angle = _shot_after(tmp_path, cross)
    assert not truth["plate_moving"]
    assert truth["plate_angle_deg"] == pytest.approx(angle, abs=1e-3)


def test_full_disk_stops_before_the_shot_and_keeps_what_exists(tmp_path: Path) -> None:
    config = sim_rig(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = load_config(plan_file(tmp_path, 1, (2,), (0.004, 0.008)), PlanConfig)
    cap = CaptureDir.create(tmp_path / "out", {"x": 1})
    with VirtualRig(config) as virtual:
        tt, led = GrblTurntable(config.turntable), ScpiLight(config.light)
        tt.connect()
        led.connect()
        shots = plan_shots(plan)
        Engine(tt, led, virtual.camera, cap).run(shots[:1])
        full = Engine(tt, led, virtual.camera, cap, min_free_bytes=2**62)
        with pytest.raises(CaptureDirError, match="MiB free"):
            full.run(shots)
        tt.close()
        led.close()
    assert len(cap.shots()) == 1 and cap.verify() == []


def test_capture_bad_input_stops_before_anything_moves(cli, tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, scene=small_scene_file(tmp_path))
    too_long = plan_file(tmp_path, exposures=(0.01, 100.0))
    code, _, err = cli("capture", str(rig), str(too_long), "--out", str(tmp_path / "a"))
    assert code == 2
    assert "bracket.exposures_s[1]: the camera cannot expose 100.0 s" in err
    assert not (tmp_path / "a" / "journal.jsonl").exists()
    hot = plan_file(tmp_path, current=1.5)
    code, _, err = cli("capture", str(rig), str(hot), "--out", str(tmp_path / "b"))
    assert code == 2 and "lights.current_a: 1.5 A is above channel 1" in err
    assert not (tmp_path / "b").exists()


def test_resume_refuses_changed_configs_and_retakes_damaged_files(cli, tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=1, channels=(2,), exposures=(0.004, 0.008))
    out = tmp_path / "out"
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    first = sorted((out / "raw").rglob("*.dng"))[0]
    original = first.read_bytes()
    first.write_bytes(b"corrupt")
    code, stdout, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    assert f"1 shot taken again: {first.relative_to(out)} (" in stdout  # the console says so
    assert first.read_bytes() == original, "the damaged shot was retaken identically"
    assert CaptureDir.open(out).verify() == []
    other = plan_file(tmp_path, angles=2, channels=(2,), exposures=(0.004, 0.008))
    journal = (out / "journal.jsonl").read_bytes()
    code, _, err = cli("capture", str(rig), str(other), "--out", str(out))
    assert code == 2 and "started with other settings (plan.turntable.count differ)" in err
    assert (out / "journal.jsonl").read_bytes() == journal, "nothing captured is touched"
    assert journal.count(b"\n") == 3, "two shots and one retake"


def test_intrinsics_part_shows_the_board_in_its_truth_poses(cli, tmp_path: Path) -> None:
    import json

    import cv2

    from rig.hdr import demosaic, read_raw
    from sim.charuco_print import opencv_board

    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=1, channels=(2,), exposures=(0.008,),
                     parts=("intrinsics", "object"), board_poses=3)
    out = tmp_path / "out"
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    shots = CaptureDir.open(out).shots()
    truth = json.loads((out / "truth" / "truth.json").read_text())
    board = truth["board"]
    cv_board = opencv_board(tuple(board["board_squares"]), board["square_m"], board["marker_m"],
                            board["marker_ids"][0])
    K = np.array(truth["camera"]["K"])
    dist = np.array(truth["camera"]["distortion_k1_k2_p1_p2_k3"])
    shot_truth = {}
    for line in (out / "truth" / "shots.jsonl").read_text().splitlines():
        entry = json.loads(line)
        shot_truth[entry["label"]] = entry
    for key, record in shots.items():
        if key.part != "intrinsics":
            assert shot_truth[key.relpath()]["board_pose"] is None
            continue
        assert shot_truth[key.relpath()]["board_pose"] == key.angle
        assert sorted(record.led_current_a) == ["2", "4", "6"]
        frame = read_raw(out / record.file, record.exposure_s)
        rgb = demosaic(frame.mosaic - frame.black, frame.cfa)
        gray = np.clip(rgb.mean(axis=2) / np.percentile(rgb, 99) * 230, 0, 255).astype(np.uint8)
        corners, ids, _, _ = cv2.aruco.CharucoDetector(cv_board).detectBoard(gray)
        assert ids is not None and len(ids) >= 12
        pose = np.array(truth["board_poses"][key.angle]["cam_from_board"])
        obj = np.c_[np.array(board["chessboard_corners_board_m"])[ids.ravel()],
                    np.zeros(len(ids))]
        expected, _ = cv2.projectPoints(obj, cv2.Rodrigues(pose[:3, :3])[0], pose[:3, 3], K,
                                        dist)
        err = np.linalg.norm(corners.reshape(-1, 2) - expected.reshape(-1, 2), axis=1)
        assert np.median(err) < 0.5, f"pose {key.angle}: median corner error {np.median(err)}"


def test_metering_chooses_unclipped_short_and_snr_long_exposures(cli, tmp_path: Path) -> None:
    from rig.hdr import read_raw

    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=2, channels=(2, 7), exposures=(0.05,))
    plan.write_text(plan.read_text() + "[metering]\nenabled = true\ntarget_snr = 20.0\n"
                    "max_exposure_s = 1.0\nev_step = 2.0\n")
    out = tmp_path / "out"
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    cap = CaptureDir.open(out)
    brackets = cap.brackets()
    assert len(brackets) == 4
    for records in brackets.values():
        bracket = records[0].bracket_s
        assert len(records) == len(bracket) >= 2
        assert [r.exposure_nominal_s for r in records] == bracket
        short = read_raw(out / records[0].file, records[0].exposure_s)
        assert np.mean(short.mosaic >= short.white * 0.98) <= 1e-4
        long = read_raw(out / records[-1].file, records[-1].exposure_s)
        signal = long.mosaic - long.black
        lit = signal[(signal > 8) & (long.mosaic < long.white * 0.98)]
        dark_e = np.percentile(lit, 10) / 0.55
        assert dark_e >= 20.0**2 * 0.9 or bracket[-1] >= 1.0 / 1.26
    code, out_text, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0 and "0 shots taken this run" in out_text
    code, out_text, _ = cli("hdr", str(out))
    assert code == 0 and "4 views merged" in out_text


def test_a_metered_session_takes_the_board_away_after_the_intrinsics(cli, tmp_path: Path) -> None:
    """The metered views ran in a loop of their own that never asked the operator to remove
    the intrinsics board: every object shot of a metered session had the board in view."""
    import json

    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=2, channels=(2,), exposures=(0.05,),
                     parts=("intrinsics", "object"), board_poses=3)
    plan.write_text(plan.read_text() + "[metering]\nenabled = true\ntarget_snr = 10.0\n"
                    "max_exposure_s = 0.5\nev_step = 2.0\n")
    out = tmp_path / "out"
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    truth = [json.loads(line) for line in (out / "truth" / "shots.jsonl").read_text().splitlines()]
    intrinsics = [t for t in truth if t["label"].startswith("raw/intrinsics/")]
    objects = [t for t in truth if t["label"].startswith(("raw/object/", "meter/object/"))]
    assert intrinsics and all(t["board_pose"] is not None for t in intrinsics)
    assert objects and all(t["board_pose"] is None for t in objects)


def test_a_metered_session_keeps_the_spheres_own_bracket_and_current(cli, tmp_path: Path) -> None:
    """Metering chose the lights part's brackets too, for the plate's dark regions: the
    full-scale demo's spheres were shot at 1 to 67 ms instead of their 0.125 to 8 ms, their
    highlights clipped and light calibration found none."""
    import json

    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=2, channels=(2,), exposures=(0.05,),
                     parts=("lights", "object"),
                     extra="[spheres]\ncurrent_a = 0.02\nexposures_s = [0.000125, 0.002]\n"
                           "[metering]\nenabled = true\ntarget_snr = 10.0\n"
                           "max_exposure_s = 0.5\nev_step = 2.0\n")
    out = tmp_path / "out"
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    shots = [json.loads(line) for line in (out / "journal.jsonl").read_text().splitlines()]
    lights = [s for s in shots if s["file"].startswith("raw/lights/")]
    objects = [s for s in shots if s["file"].startswith("raw/object/")]
    assert len(lights) == 2 * 2
    assert sorted({s["exposure_nominal_s"] for s in lights}) == [0.000125, 0.002]
    assert all(s["led_current_a"] == {"2": 0.02} for s in lights)
    assert objects and all(s["bracket_s"] for s in objects)  # metered
    assert {s["exposure_nominal_s"] for s in objects} != {0.05}


def stop_once(rig: Path, plan: Path, out: Path, stop: int, after_lines: int,
              delay_s: float = 0.0) -> None:
    """Start a capture (SIGINT ignored, as a background job of a non-interactive shell), send
    ``stop`` once the journal holds ``after_lines`` lines and ``delay_s`` more have passed;
    check the clean stop: exit 130, a resume hint, an intact journal, every LED off after the
    last one switched on (the byte log)."""
    log = out / "log" / "session.log"
    logged = log.stat().st_size if log.exists() else 0
    proc = lumirig("capture", str(rig), str(plan), "--out", str(out),
                   preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 60
    # From the session log's first line on, the run is past its start-up (handlers installed).
    while (journal_lines(out) < after_lines or not log.exists()
           or log.stat().st_size <= logged) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(delay_s)
    if proc.poll() is not None:  # finished before the signal came
        assert proc.returncode == 0, proc.stderr.read()
        return
    proc.send_signal(stop)
    code = proc.wait(timeout=30)
    if code in (0, -stop):
        # The session had completed: the signal came before the exit (0) or while the
        # interpreter shut down, which restores the default handlers (killed by it).
        assert len(CaptureDir.open(out).shots()) == len(plan_shots(load_config(plan,
                                                                               PlanConfig)))
        return
    assert code == 130, proc.stderr.read()
    assert "rerun the same command to resume" in proc.stderr.read()
    assert CaptureDir.open(out).verify() == []
    sent = [line for line in (out / "log" / "session.log").read_text().splitlines()
            if "> b'OUTP" in line]
    ons = [i for i, line in enumerate(sent) if " ON\\n" in line]
    if ons:
        after = "\n".join(sent[ons[-1] + 1:])
        assert all(f"OUTP{c} OFF" in after for c in range(1, 9)), "lights off after the stop"


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_stop_signal_stops_cleanly_and_the_session_resumes(tmp_path: Path, stop) -> None:
    """SIGTERM and SIGHUP did no clean-up (exit 143, a real LED left lit)."""
    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=6, channels=(1, 4, 6), exposures=(0.004, 0.016))
    out = tmp_path / "out"
    stop_once(rig, plan, out, stop, after_lines=5)
    assert 5 <= len(CaptureDir.open(out).shots()) < 36
    again = lumirig("capture", str(rig), str(plan), "--out", str(out))
    assert again.wait(timeout=300) == 0
    assert len(CaptureDir.open(out).shots()) == 36


@pytest.mark.slow
def test_every_stop_signal_ten_times_at_random_moments(tmp_path: Path) -> None:
    """The issue's acceptance run: SIGINT, SIGTERM and SIGHUP, each 10 times at random
    moments of one session (during connect, moves, exposures, downloads); every stop clean,
    then the resume completes with every planned shot exactly once."""
    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=12, channels=(1, 4, 6, 8), exposures=(0.004, 0.016))
    out = tmp_path / "out"
    rng = random.Random(7)
    for stop in [signal.SIGINT, signal.SIGTERM, signal.SIGHUP] * 10:
        stop_once(rig, plan, out, stop, after_lines=0, delay_s=rng.uniform(0.0, 1.5))
    final = lumirig("capture", str(rig), str(plan), "--out", str(out))
    assert final.wait(timeout=300) == 0, final.stderr.read()
    lines = (out / "journal.jsonl").read_text().splitlines()
    assert len(lines) == 96 and len(CaptureDir.open(out).shots()) == 96


def simultaneous_starts(tmp_path: Path, n: int) -> None:
    """``n`` starts at once with different rigs: exactly one runs, the others exit 2 naming
    the directory and the pid that holds it; the directory is the winner's alone."""
    import json

    scene = small_scene_file(tmp_path)
    plan = plan_file(tmp_path, angles=4, channels=(1, 2), exposures=(0.004, 0.016))
    out = tmp_path / "out"
    procs = []
    for k in range(n):
        folder = tmp_path / f"rig{k}"
        folder.mkdir()
        rig = sim_rig_file(folder, time_scale=100.0, scene=scene, seed=k)
        procs.append(lumirig("capture", str(rig), str(plan), "--out", str(out)))
    codes = [p.wait(timeout=300) for p in procs]
    errors = [p.stderr.read() for p in procs]
    assert sorted(codes) == [0] + [2] * (n - 1), errors
    for code, err in zip(codes, errors, strict=True):
        if code == 2:
            assert f"{out} is in use by pid" in err and "lumirig capture" in err
    winner = codes.index(0)
    meta = json.loads((out / "capture.json").read_text())
    assert meta["configs"]["rig"]["simulation"]["seed"] == winner
    assert len(CaptureDir.open(out).shots()) == 16 and CaptureDir.open(out).verify() == []
    assert not (out / ".lumirig.lock").exists()


def test_simultaneous_captures_on_one_directory_run_one_at_a_time(tmp_path: Path) -> None:
    simultaneous_starts(tmp_path, 5)


@pytest.mark.slow
def test_ten_simultaneous_captures_on_one_directory(tmp_path: Path) -> None:
    """The issue's acceptance run: ten starts at once."""
    simultaneous_starts(tmp_path, 10)


def test_a_scene_edited_between_two_runs_is_refused_on_resume(cli, tmp_path: Path) -> None:
    """The scene was bound by path: editing it between runs mixed old-scene and new-scene
    shots into one session. Its resolved content is now part of the session."""
    scene = small_scene_file(tmp_path)
    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=scene)
    plan = plan_file(tmp_path, angles=4)
    out = tmp_path / "out"
    proc = lumirig("capture", str(rig), str(plan), "--out", str(out))
    deadline = time.monotonic() + 60
    while journal_lines(out) < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 130
    scene.write_text(scene.read_text().replace("diffuse = [0.5, 0.3, 0.2]",
                                               "diffuse = [0.2, 0.3, 0.5]"))
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 2
    assert "scene.config.object.materials" in err and "differ" in err


def test_a_capture_and_a_dry_run_leave_no_temporary_folder(cli, tmp_path: Path) -> None:
    """The simulated camera holds shots in a temporary folder until their download; it is
    made when the camera connects and removed when it closes, and a folder whose process was
    killed is removed by the next camera, so nothing is left behind."""
    import os
    import tempfile

    def spools() -> set[str]:  # this process's: other workers' cameras come and go meanwhile
        mine = f"lumirig-simcam-{os.getpid()}-*"
        return {p.name for p in Path(tempfile.gettempdir()).glob(mine)}

    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead = Path(tempfile.gettempdir()) / f"lumirig-simcam-{done.stdout.strip()}-killed"
    alive = Path(tempfile.gettempdir()) / "lumirig-simcam-1-alive"
    dead.mkdir(exist_ok=True)
    alive.mkdir(exist_ok=True)
    before = spools()
    rig = sim_rig_file(tmp_path, time_scale=200.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=1, channels=(1,), exposures=(0.004,))
    out = tmp_path / "capture"
    assert cli("capture", str(rig), str(plan), "--out", str(out), "--dry-run")[0] == 0
    code, stdout, _ = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0 and "1 shot taken this run" in stdout
    assert len(CaptureDir.open(out).shots()) == 1
    assert spools() - before == set()
    assert not dead.exists() and alive.exists()  # a killed run's folder goes, a live one stays
    alive.rmdir()


def test_a_dry_run_checks_out_as_a_capture_would(cli, tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, time_scale=200.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=1, channels=(1,), exposures=(0.004,))
    out = tmp_path / "capture"
    code, stdout, _ = cli("capture", str(rig), str(plan), "--out", str(out), "--dry-run")
    assert code == 0 and "a new session" in stdout and not out.exists()
    assert cli("capture", str(rig), str(plan), "--out", str(out))[0] == 0
    code, stdout, _ = cli("capture", str(rig), str(plan), "--out", str(out), "--dry-run")
    assert code == 0 and "resumes (1 shot journaled)" in stdout
    (tmp_path / "other").mkdir()
    other = plan_file(tmp_path / "other", angles=2, channels=(1,), exposures=(0.004,))
    code, _, err = cli("capture", str(rig), str(other), "--out", str(out), "--dry-run")
    assert code == 2 and "plan.turntable.count differ" in err
    foreign = tmp_path / "foreign"
    (foreign / "raw").mkdir(parents=True)
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(foreign), "--dry-run")
    assert code == 2 and "not a lumirig session" in err


def test_hdr_reports_a_raw_libraw_cannot_read_and_merges_the_other_views(
        cli, tmp_path: Path) -> None:
    """A camera that delivered a truncated file: its hash is the journal's, so only LibRaw
    finds it out. One line naming it, exit 2, and every other view merged."""
    import hashlib
    import json

    rig = sim_rig_file(tmp_path, time_scale=200.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=2, channels=(1,), exposures=(0.004,))
    out = tmp_path / "capture"
    assert cli("capture", str(rig), str(plan), "--out", str(out))[0] == 0
    raw = out / "raw" / "object" / "a001_l00_e00.dng"
    raw.write_bytes(raw.read_bytes()[:5000])
    lines = []
    for line in (out / "journal.jsonl").read_text().splitlines():
        entry = json.loads(line)
        entry.pop("crc32")
        if entry.get("file") == "raw/object/a001_l00_e00.dng":
            entry["sha256"] = hashlib.sha256(raw.read_bytes()).hexdigest()
            entry["size_bytes"] = raw.stat().st_size
        lines.append(encode_line(entry))
    (out / "journal.jsonl").write_bytes(b"".join(lines))
    code, _, err = cli("hdr", str(out))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "a001_l00_e00.dng: not a readable raw file (LibRaw" in err and "Traceback" not in err
    assert (out / "hdr" / "object" / "a000_l00.exr").is_file()
    assert not (out / "hdr" / "object" / "a001_l00.exr").exists()


def _fail_fsync_after(monkeypatch, calls: int) -> None:
    """From the ``calls``-th fsync on, the disk is full (ENOSPC), as on a real full disk."""
    import errno
    import os

    real, count = os.fsync, [0]

    def fsync(fd: int) -> None:
        count[0] += 1
        if count[0] >= calls:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)

    monkeypatch.setattr(os, "fsync", fsync)


def test_a_full_disk_mid_capture_is_one_message_and_the_resume_completes(
        cli, tmp_path: Path, monkeypatch) -> None:
    rig = sim_rig_file(tmp_path, time_scale=200.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=2, channels=(1, 2), exposures=(0.004,))
    out = tmp_path / "capture"
    with monkeypatch.context() as m:
        _fail_fsync_after(m, 20)
        code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 2 and "no space left" in err.lower()
    assert "journaled and safe; free space and rerun" in err
    assert "Traceback" not in err and "Logging error" not in err
    assert len([line for line in err.splitlines() if line.strip()]) <= 2
    assert not list(out.rglob(".tmp-*"))
    safe = len(CaptureDir.open(out).shots())
    assert 0 < safe < 4
    assert cli("capture", str(rig), str(plan), "--out", str(out))[0] == 0
    assert len(CaptureDir.open(out).shots()) == 4 and CaptureDir.open(out).verify() == []


def test_a_full_disk_during_hdr_is_one_message_and_leaves_no_temporary_file(
        cli, tmp_path: Path, monkeypatch) -> None:
    import errno

    import rig.exr

    rig_file = sim_rig_file(tmp_path, time_scale=200.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=2, channels=(1,), exposures=(0.004,))
    out = tmp_path / "capture"
    assert cli("capture", str(rig_file), str(plan), "--out", str(out))[0] == 0
    real, count = rig.exr.commit, [0]

    def commit(src, path):
        count[0] += 1
        if count[0] >= 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(src, path)

    with monkeypatch.context() as m:
        m.setattr(rig.exr, "commit", commit)
        code, _, err = cli("hdr", str(out))
    assert code == 2 and "no space left on the device" in err and "rerun lumirig hdr" in err
    assert len(err.strip().splitlines()) == 1
    assert len(list((out / "hdr").rglob("*.exr"))) == 1
    assert not list(out.rglob(".tmp-*"))
    assert cli("hdr", str(out))[0] == 0 and len(list((out / "hdr").rglob("*.exr"))) == 2


def test_hdr_tells_what_is_left_and_a_raw_gone_from_a_merged_view(cli, tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, time_scale=200.0, scene=small_scene_file(tmp_path))
    small = plan_file(tmp_path, angles=2, channels=(1,), exposures=(0.004,))
    out = tmp_path / "capture"
    assert cli("capture", str(rig), str(small), "--out", str(out))[0] == 0
    code, stdout, _ = cli("hdr", str(out))
    assert code == 0 and "2 views merged, 0 up to date; every planned view captured" in stdout
    (out / "raw" / "object" / "a001_l00_e00.dng").unlink()
    code, stdout, err = cli("hdr", str(out))
    assert code == 2 and "a001_l00_e00.dng: missing or changed since it was merged" in err
    assert (out / "hdr" / "object" / "a001_l00.exr").is_file()
    assert "1 up to date" in stdout


def test_hdr_of_a_partial_session_counts_the_views_not_captured(cli, tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, time_scale=200.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=2, channels=(1,), exposures=(0.004, 0.008))
    out = tmp_path / "capture"
    assert cli("capture", str(rig), str(plan), "--out", str(out))[0] == 0
    lines = (out / "journal.jsonl").read_bytes().splitlines(keepends=True)
    (out / "journal.jsonl").write_bytes(b"".join(lines[:1]))  # as if it stopped after one
    code, stdout, _ = cli("hdr", str(out))
    assert code == 0
    assert "0 views merged, 0 up to date; 1 incomplete bracket and 1 view not captured yet" \
        in stdout


@pytest.fixture
def small_fs(tmp_path: Path):
    """A tmpfs of its own, above the 200 MiB a session keeps free (needs the right to mount:
    skipped where there is none)."""
    where = tmp_path / "fs"
    where.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256m", "tmpfs", str(where)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a filesystem here")
    yield where
    subprocess.run(["umount", "-l", str(where)], check=False)


def test_read_only_filesystems_are_one_line_and_exit_2(cli, tmp_path: Path, small_fs) -> None:
    """--out on a read-only filesystem, and hdr of a session whose filesystem went read-only:
    one message naming the path, exit 2, nothing changed (both were tracebacks)."""
    rig = sim_rig_file(tmp_path, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=1, channels=(1,), exposures=(0.004,))
    out = small_fs / "session"
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    subprocess.run(["mount", "-o", "remount,ro", str(small_fs)], check=True)
    code, _, err = cli("hdr", str(out))
    assert code == 2 and "Read-only file system" in err and str(out) in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(small_fs / "new"))
    assert code == 2 and "Read-only file system" in err and "Traceback" not in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
