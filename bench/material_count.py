"""The material count from the data on scenes of two and three materials, Lafortune and GGX.

Each scene is captured at the tests' scale (640x480, 6 angles x 8 LEDs, the gourd with a ball
beside it, a calibration made of the truth), resampled once, and clustered with
``materials = "auto"``; printed per scene: the count found against the scene's, and each
split's net share of lumitexels explained better (the rule counts a split at 3% or more).
Given a ``lumirig demo`` folder, its reconstruction is judged the same way. About 6 minutes
on 2 cores.

Run: .venv/bin/python bench/material_count.py [runs/demo]
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import choose_subset
from reconstruct.config import ReconstructConfig
from reconstruct.lumitexels import Lumitexels
from reconstruct.material_count import count_and_cluster
from reconstruct.reconstruction import clustering_settings, run
from tests.materials_scene import (
    GGX_MATERIALS,
    THREE_MATERIALS,
    TWO_GGX,
    TWO_LAFORTUNE,
    capture_three_materials,
    with_materials,
)

SCENES = {"2 Lafortune (the default scene's)": (with_materials(TWO_LAFORTUNE), 2),
          "2 GGX (the mismatch scene's)": (with_materials(TWO_GGX), 2),
          "3 Lafortune": (THREE_MATERIALS, 3),
          "3 GGX": (with_materials(GGX_MATERIALS), 3)}


def judge(rec: Path) -> tuple[int, list[float], float]:
    """Count found, each split's share, seconds, for the reconstruction folder ``rec``."""
    config = ReconstructConfig.model_validate(json.loads((rec / "clusters.json").read_text())
                                              ["config"])
    auto = config.model_copy(update={"clustering": config.clustering.model_copy(
        update={"materials": "auto"})})
    lt = Lumitexels.load(rec / "lumitexels.npz")
    subset = choose_subset(lt, auto.clustering.subset_fraction, auto.lumitexels.min_samples,
                           np.random.default_rng(auto.seed), maximum=auto.clustering.subset_max)
    settings, rule = clustering_settings(auto)
    t0 = time.perf_counter()
    _, count = count_and_cluster(lt, subset, ErrorMetric(), settings, None, rule)
    return count.found, [r["better_share"] for r in count.splits[1:]], \
        time.perf_counter() - t0


def main() -> None:
    rows = []
    config = ReconstructConfig(name="bench", clustering={"materials": 1},
                               lumitexels={"heldout_every": 8}, projection={"pfa": False})
    for name, (text, true_m) in SCENES.items():
        with tempfile.TemporaryDirectory() as tmp:
            capture = capture_three_materials(Path(tmp), scene_text=text)
            rec = run(config, capture, capture / "truth" / "object.ply")
            rows.append((name, true_m, *judge(rec.clusters.parent)))
    demo = sys.argv[1] if len(sys.argv) > 1 else None
    if demo:
        rows.append((f"quick demo {demo}", 2,
                     *judge(Path(demo) / "capture" / "reconstruction")))
    print(f"{'scene':40s} {'true':>4s} {'found':>5s} {'s':>6s}  share explained better per "
          "split (from 2 clusters)")
    for name, true_m, found, shares, seconds in rows:
        print(f"{name:40s} {true_m:4d} {found:5d} {seconds:6.1f}  "
              + " ".join(f"{s:+.3f}" for s in shares))
    wrong = [r[0] for r in rows if r[1] != r[2]]
    print("every count right" if not wrong else f"wrong count: {', '.join(wrong)}")


if __name__ == "__main__":
    main()
