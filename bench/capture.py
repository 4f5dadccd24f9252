"""Capture engine and HDR merge: overhead, resume start-up, merge throughput and accuracy.

Prints:
- the engine's overhead per shot beyond device time (moves, light, exposures, waits for
  downloads, which overlap the next move), on the simulated rig (goal < 20 ms);
- the start-up time to resume from a 1000-shot journal, scan and full hash verification of its
  files (goal < 1 s);
- the HDR merge of one 2048x1536 view of four DNG frames, step by step (decoding, merge,
  demosaic, EXR writing) in megapixels of raw input per second, and its accuracy against the
  simulator's noise-free truth; baseline (named, same run): OpenCV's MergeDebevec with a
  response recovered by CalibrateDebevec on the same frames tone-mapped to 8 bit, as that API
  needs (goal of issue #26: merge and demosaic >= 30 MP/s).

Run: .venv/bin/python bench/capture.py
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def engine_overhead(tmp: Path) -> tuple[float, int]:
    from rig.capture_dir import CaptureDir
    from rig.configfile import load_config
    from rig.engine import Engine
    from rig.light import ScpiLight
    from rig.plan import plan_shots
    from rig.plan_config import PlanConfig
    from rig.turntable import GrblTurntable
    from sim.virtual_rig import VirtualRig
    from tests.rigs import plan_file, sim_rig, small_scene_file

    config = sim_rig(tmp, time_scale=1000.0, scene=small_scene_file(tmp))
    plan = load_config(plan_file(tmp, 3, (1, 2, 3, 4), (0.001, 0.002, 0.004, 0.008)), PlanConfig)
    cap = CaptureDir.create(tmp / "out", {"bench": 1})
    device = 0.0
    with VirtualRig(config) as virtual:
        tt, led = GrblTurntable(config.turntable), ScpiLight(config.light)
        tt.connect()
        led.connect()
        camera = virtual.camera
        camera.connect()
        engine = Engine(tt, led, camera, cap)

        def timed(owner, name):
            inner = getattr(owner, name)

            def call(*args, **kw):
                nonlocal device
                t = time.perf_counter()
                try:
                    return inner(*args, **kw)
                finally:
                    device += time.perf_counter() - t

            setattr(owner, name, call)

        # Device time: moves, light changes, exposures, and waits for the camera's download
        # (which runs in the background during the next move).
        timed(tt, "move_to")
        timed(led, "light_set")
        timed(camera, "trigger")
        timed(engine, "_settle_download")
        shots = plan_shots(plan)
        t = time.perf_counter()
        engine.run(shots)
        total = time.perf_counter() - t
    return (total - device) / len(shots), len(shots)


def resume_startup(tmp: Path, n: int = 1000) -> tuple[float, float]:
    from rig.capture_dir import CaptureDir, ShotKey, ShotRecord, now_iso
    from rig.engine import Engine
    from rig.plan import Shot

    cap = CaptureDir.create(tmp / "resume", {"bench": 1})
    shots = []
    for i in range(n):
        key = ShotKey("object", i // 40, (i // 4) % 10, i % 4)
        staged = cap.staging_path(key)
        staged.write_bytes(np.random.default_rng(i).bytes(600_000))
        rel, digest, size = cap.store(key, staged)
        cap.record(ShotRecord(key, rel, digest, size, 0.01, 0.01, 0.0, {"1": 0.5}, now_iso(),
                              now_iso()))
        shots.append(Shot(key, 0.0, 1, 0.5, 0.01))
    cap.close()
    t = time.perf_counter()
    reopened = CaptureDir.open(tmp / "resume")
    reopened.shots()
    scan = time.perf_counter() - t
    t = time.perf_counter()
    todo, _ = Engine(None, None, None, reopened).pending(shots)
    full = time.perf_counter() - t
    assert todo == []
    return scan, full


def hdr_bench(tmp: Path, width: int = 2048, height: int = 1536) -> dict:
    """One view's bracket at ``width`` x ``height``: four DNG files written by the simulated
    camera's writer, then each step of ``lumirig hdr`` on them timed (median of 3) and the
    merged image judged against the noise-free truth; MergeDebevec on the same frames."""
    import cv2

    from rig.exr import write_exr
    from rig.hdr import NoiseModel, demosaic, merge, read_raw
    from sim.dng import write_dng
    from sim.render import SceneRenderer
    from sim.sensor import SensorModel
    from tests.scenes import scene

    f = 1100.0 * width / 640
    sc = scene(camera={"width": width, "height": height, "fx": f, "fy": f})
    with SceneRenderer(sc) as renderer:
        radiance = renderer.radiance(20.0, {2: 0.5})
    sensor = SensorModel(sc.config.sensor)
    rng = np.random.default_rng(0)
    cfa = sensor.channel_map(height, width)
    exposures = [0.002, 0.008, 0.032, 0.128]
    paths = []
    for e in exposures:
        dn = sensor.expose(radiance, e, 100, rng)
        paths.append(tmp / f"bracket_{e}.dng")
        write_dng(paths[-1], dn.astype(np.uint16), black_level=sc.config.sensor.black_level,
                  white_level=sensor.white_level, exposure_s=e, iso=100, camera_model="bench")
    gain = sensor.gain(100)
    noise = NoiseModel(gain, np.sqrt((sensor.config.read_noise_e * gain) ** 2 + 1 / 12))

    def timed(fn):
        times, out = [], None
        for _ in range(3):
            t = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t)
        return statistics.median(times), out

    steps = {}
    steps["decode"], frames = timed(lambda: [read_raw(q, e) for q, e in
                                             zip(paths, exposures, strict=True)])
    steps["merge"], merged = timed(lambda: merge(frames, noise))
    steps["demosaic"], rgb = timed(lambda: demosaic(merged.rate, merged.cfa))
    channels = {"RGB": rgb, "valid_frames": merged.valid.astype(np.float32),
                "saturated": merged.saturated.astype(np.float32),
                "sigma": np.where(np.isfinite(merged.sigma), merged.sigma, -1.0)}
    steps["EXR"], _ = timed(lambda: write_exr(tmp / "view.exr", channels, {"bench": 1}))
    truth = demosaic(sensor.mean_electrons(radiance, 1.0) * gain, cfa)
    mask = (truth.min(axis=2) > 0) & ~cv2.dilate(merged.saturated.astype(np.uint8),
                                                 np.ones((3, 3))).astype(bool)
    err_ours = np.median(np.abs(rgb[mask] / truth[mask] - 1))

    eight = []
    for fr in frames:
        lin = demosaic((fr.mosaic - fr.black) / (fr.white - fr.black), cfa)
        eight.append((np.clip(lin, 0, 1) ** (1 / 2.2) * 255).astype(np.uint8)[..., ::-1].copy())
    t_exp = np.array(exposures, dtype=np.float32)
    response = cv2.createCalibrateDebevec().process(eight, t_exp)
    steps["MergeDebevec"], debevec = timed(
        lambda: cv2.createMergeDebevec().process(eight, t_exp, response)[..., ::-1])
    scale = np.median(truth[mask] / np.maximum(debevec[mask], 1e-12))
    err_deb = np.median(np.abs(debevec[mask] * scale / truth[mask] - 1))
    return {"raw_mp": len(exposures) * height * width / 1e6, "steps": steps,
            "err_ours": err_ours, "err_debevec": err_deb}


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        overhead, n = engine_overhead(Path(tmp))
        scan, full = resume_startup(Path(tmp))
        r = hdr_bench(Path(tmp))
    print(f"engine overhead per shot beyond device time ({n} shots): {overhead * 1e3:.2f} ms "
          f"(goal < 20 ms: {'met' if overhead < 0.02 else 'not met'})")
    print(f"resume from a 1000-shot journal: scan {scan * 1e3:.0f} ms, scan + SHA-256 of every "
          f"file (600 kB each) {full * 1e3:.0f} ms (goal < 1 s: "
          f"{'met' if full < 1 else 'not met'})")
    mp, st = r["raw_mp"], r["steps"]
    print(f"HDR merge of one 2048x1536 view, 4 frames ({mp:.1f} MP of raw input), "
          "MP/s of raw input (seconds):")
    for name, seconds in st.items():
        print(f"  {name:>13}: {mp / seconds:7.1f} MP/s ({seconds:.3f} s)")
    compute = st["merge"] + st["demosaic"]
    print(f"  merge + demosaic {mp / compute:.1f} MP/s (goal >= 30), "
          f"{st['MergeDebevec'] / compute:.2f}x the speed of MergeDebevec (baseline, 8-bit "
          f"input, no demosaic); the whole view {mp / (compute + st['decode'] + st['EXR']):.1f}"
          " MP/s with decoding and writing")
    print(f"median relative error vs truth: lumirig {r['err_ours'] * 100:.2f}%, "
          f"MergeDebevec on 8-bit frames (best scale) {r['err_debevec'] * 100:.2f}%")


if __name__ == "__main__":
    main()
