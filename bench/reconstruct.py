"""The whole reconstruction of one capture, stage by stage, against the seed's bird scale.

Runs ``lumirig reconstruct``'s stages (resampling, fitting and clustering, projection and
PFA, textures, report) on a merged and calibrated capture, into a temporary folder (the
capture is not touched), and prints each stage's time, the lumitexels and samples, peak
memory, and the time scaled to the seed's bird (1.9 million lumitexels, 12 million samples)
by samples (goal: under 90 s on 2 cores, under 4 GB). The default capture is the full-scale
demo's (``lumirig demo --scale full --out runs/full``; 2048x1536, 24 angles x 8 LEDs).

Run: .venv/bin/python bench/reconstruct.py [CAPTURE] [--mesh MESH] [--materials M]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from reconstruct.config import ReconstructConfig
from reconstruct.reconstruction import run
from rig.cli.config_kinds import load_any

BIRD_LUMITEXELS, BIRD_SAMPLES = 1_917_043, 12_077_371


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("capture", type=Path, nargs="?", default=ROOT / "runs/full/capture")
    parser.add_argument("--mesh", type=Path, help="default: CAPTURE/truth/object.ply (the "
                        "simulator's mesh, the scan's stand-in)")
    parser.add_argument("--materials", type=int)
    args = parser.parse_args()
    if not (args.capture / "calibration" / "calibration.json").is_file():
        print(f"skipped: {args.capture} has no calibration: run `lumirig demo --scale full "
              "--out runs/full` (or hdr and calibrate a capture) first")
        return
    _, config = load_any(ROOT / "configs" / "reconstruct" / "default.toml",
                         expect="reconstruct")
    assert isinstance(config, ReconstructConfig)
    if args.materials:
        config = config.model_copy(update={"clustering": config.clustering.model_copy(
            update={"materials": args.materials})})
    mesh = args.mesh or args.capture / "truth" / "object.ply"
    with tempfile.TemporaryDirectory(prefix="lumirig-bench-") as out:
        t0 = time.perf_counter()
        result = run(config, args.capture, mesh, Path(out), force=True)
        total = time.perf_counter() - t0
    s = result.summary
    samples = round(s["L"] * s["R"])
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"{args.capture}: T {s['T']}, V {s['V']}, L {s['L']}, {samples} samples "
          f"(R {s['R']:.1f}), C {s['C']}, B {s['B']}")
    print(f"1-RMS {s['one_rms']:.5f}, C-RMS {s['c_rms']:.5f}, P-RMS {s['p_rms']:.5f}, "
          f"F-RMS {s['f_rms']:.5f} (1/sr)")
    timings = s["timings_s"]
    print("stages: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items())
          + f"; total {total:.1f} s; peak memory {peak:.2f} GB")
    # The goal's stages: resampling, fitting and clustering, projection and PFA, textures.
    stages = sum(v for k, v in timings.items() if k != "report")
    factor = BIRD_SAMPLES / max(samples, 1)
    print(f"scaled to the bird by samples ({factor:.2f}x): {stages * factor:.0f} s without the "
          f"report, {total * factor:.0f} s with it (goal: under 90 s on 2 cores; peak memory "
          "goal under 4 GB)")


if __name__ == "__main__":
    main()
