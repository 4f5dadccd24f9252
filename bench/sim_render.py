"""Simulator speed and memory at 640x480 and 2048x1536.

Prints, per resolution: G-buffer time per angle, shading time per LED (first use of an LED at
an angle), sensor + DNG time per exposure, a cached-G-buffer shot (shading + sensor + DNG) and
peak resident memory, each against the goals of issues #3 and #26. Baseline (named, same run): one
pyrender lit colour frame of the same scene at the same size (uint8, no HDR, no shadows), the
cheapest thing pyrender itself can draw. Each resolution runs in its own process so that peak
memory is its own.

Run: .venv/bin/python bench/sim_render.py
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/reconstruct.py would shadow the reconstruct package
SIZES = [(640, 480, 1100.0), (2048, 1536, 3520.0)]
GOALS = {"cached_shot_640": 0.1, "gbuffer_2048": 0.5, "peak_gb_2048": 2.0,
         "lit_frame_2048": 1.0, "capture_s": 600.0}
# The full-scale demo's camera work (configs/session/full.toml, metered): views (16 board
# poses and 24 angles in each of three parts), unit images (an LED's first use at a view),
# triggers (2032 shots and 384 metering frames).
CAPTURE_COUNTS = {"views": 88, "unit_images": 624, "triggers": 2416}


def measure(width: int, height: int, focal: float) -> dict:
    import numpy as np

    from rig.configfile import load_config
    from sim.render import SceneRenderer
    from sim.scene import build_scene
    from sim.scene_config import SceneConfig
    from sim.shot import take_shot

    cfg = load_config(ROOT / "configs/scene/default.toml", SceneConfig)
    cfg = cfg.model_copy(update={"camera": cfg.camera.model_copy(
        update={"width": width, "height": height, "fx": focal, "fy": focal})})
    scene = build_scene(cfg)
    renderer = SceneRenderer(scene)
    renderer.view(0.0)  # first context and upload, not counted
    angles = [10.0, 20.0, 30.0]
    t = time.perf_counter()
    for a in angles:
        renderer.view(a)
    gbuffer = (time.perf_counter() - t) / len(angles)
    t = time.perf_counter()
    for led in range(4):
        renderer.unit_image(30.0, led)
    shading = (time.perf_counter() - t) / 4
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        take_shot(renderer, 30.0, {0: 0.5}, 0.01, 100, rng, Path(tmp) / "warm.dng")
        t = time.perf_counter()
        for i, e in enumerate([0.002, 0.008, 0.032, 0.128]):
            take_shot(renderer, 30.0, {0: 0.5}, e, 100, rng, Path(tmp) / f"e{i}.dng")
        sensor = (time.perf_counter() - t) / 4
    baseline = pyrender_lit_frame(scene, width, height)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    return {"size": f"{width}x{height}", "samples": len(renderer.rays.pixel),
            "gbuffer_s": gbuffer, "shading_per_led_s": shading, "sensor_dng_s": sensor,
            "cached_shot_s": shading + sensor, "pyrender_lit_s": baseline, "peak_gb": peak}


def pyrender_lit_frame(scene, width: int, height: int) -> float:
    """Seconds for one lit pyrender colour frame of the scene's meshes (the baseline)."""
    import numpy as np

    np.infty = np.inf
    import pyrender
    import trimesh

    from reconstruct.camera import rot_z

    part = scene.parts[0]
    mesh = pyrender.Mesh.from_trimesh(trimesh.Trimesh(part.vertices, part.faces, process=False))
    s = pyrender.Scene(ambient_light=[0.1, 0.1, 0.1])
    s.add(mesh, pose=rot_z(0.3))
    K = scene.camera.K
    cam = pyrender.IntrinsicsCamera(K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5)
    s.add(cam, pose=np.linalg.inv(scene.cam_from_world) @ np.diag([1.0, -1, -1, 1]))
    s.add(pyrender.PointLight(intensity=5.0), pose=np.eye(4))
    r = pyrender.OffscreenRenderer(width, height)
    r.render(s)
    t = time.perf_counter()
    for _ in range(3):
        r.render(s)
    elapsed = (time.perf_counter() - t) / 3
    r.delete()
    return elapsed


def main() -> None:
    if len(sys.argv) == 4:
        print(json.dumps(measure(int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]))))
        return
    rows = []
    for w, h, f in SIZES:
        out = subprocess.run([sys.executable, __file__, str(w), str(h), str(f)], cwd=ROOT,
                             capture_output=True, text=True, check=True)
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"{'size':>10} {'samples':>9} {'gbuffer':>9} {'shade/LED':>10} {'sensor+DNG':>11} "
          f"{'cached shot':>12} {'pyrender lit':>13} {'gbuf/lit':>9} {'peak GB':>8}")
    for r in rows:
        print(f"{r['size']:>10} {r['samples']:>9} {r['gbuffer_s']:>8.3f}s "
              f"{r['shading_per_led_s']:>9.3f}s {r['sensor_dng_s']:>10.3f}s "
              f"{r['cached_shot_s']:>11.3f}s {r['pyrender_lit_s']:>12.4f}s "
              f"{r['gbuffer_s'] / r['pyrender_lit_s']:>8.1f}x {r['peak_gb']:>8.2f}")
    small, big = rows
    print("\ngoals (issue #3):")
    print(f"  cached-G-buffer shot at 640x480 < {GOALS['cached_shot_640']} s: "
          f"{small['cached_shot_s']:.3f} s (first use of an LED; a further exposure of the "
          f"same view and LED costs {small['sensor_dng_s']:.3f} s)")
    print(f"  G-buffer at 2048x1536 < {GOALS['gbuffer_2048']} s: {big['gbuffer_s']:.3f} s "
          "(issue #26: with the shading samples drawn from it)")
    print(f"  lit frame at 2048x1536 < {GOALS['lit_frame_2048']} s (issue #26): "
          f"{big['cached_shot_s']:.3f} s (an LED's first shot at a view; a further exposure "
          f"{big['sensor_dng_s']:.3f} s)")
    print(f"  peak memory at 2048x1536 < {GOALS['peak_gb_2048']} GB: {big['peak_gb']:.2f} GB")
    n = CAPTURE_COUNTS
    camera = (n["views"] * big["gbuffer_s"] + n["unit_images"] * big["shading_per_led_s"]
              + n["triggers"] * big["sensor_dng_s"])
    print(f"  the full-scale capture's camera work ({n['views']} views, {n['unit_images']} unit "
          f"images, {n['triggers']} triggers) at these rates: {camera:.0f} s (issue #26: the "
          f"capture under {GOALS['capture_s']:.0f} s; the rig and its journal come on top)")


if __name__ == "__main__":
    main()
