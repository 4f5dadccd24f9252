"""Model mismatch: the reconstruction (Lafortune lobes) of a capture whose materials follow
GGX, beside the same capture with Lafortune materials (the baseline, in the same run).

For each: the seed's table figures (1-RMS, C-RMS, P-RMS, F-RMS in 1/sr), the held-out
relighting error against the simulator's noise-free radiance with the floor sensor noise
leaves and their ratio (goal for the matching model: at most 2x), the adjusted Rand index of
the clusters against the true materials and each lumitexel's BRDF error against the truth.
640x480, 6 angles x 8 LEDs, one HDR image in 8 held out; about 5 minutes on 2 cores.

Run: .venv/bin/python bench/mismatch.py
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from reconstruct.config import ReconstructConfig
from reconstruct.lumitexels import Lumitexels
from reconstruct.reconstruction import run
from reconstruct.relight import predict
from sim.reconstruction_errors import cluster_errors, lumitexel_brdf_errors
from sim.relight_errors import relight_errors
from sim.truth import material_field
from tests.materials_scene import THREE_MATERIALS, capture_three_materials, three_ggx_materials

CONFIG = ReconstructConfig(name="bench", clustering={"materials": 3},
                           lumitexels={"heldout_every": 8})


def figures(tmp: Path, scene_text: str) -> dict[str, float]:
    """Capture, reconstruct and evaluate one scene."""
    start = time.monotonic()
    capture = capture_three_materials(tmp, scene_text=scene_text)
    rec = run(CONFIG, capture, capture / "truth" / "object.ply")
    truth = json.loads((capture / "truth" / "truth.json").read_text())
    field = material_field(truth)
    lt = np.load(rec.lumitexels)["position"]
    projection = np.load(rec.projection)
    bases = np.array(json.loads(rec.bases.read_text())["bases"])
    params = np.array([c["params"] for c in json.loads(rec.clusters.read_text())["clusters"]])
    clusters = cluster_errors(params, np.load(rec.assignment)["labels"], lt, field)
    own = lumitexel_brdf_errors(lt, projection["labels"], projection["weights"], bases, field)
    heldout = Lumitexels.load(rec.lumitexels.parent / "heldout.npz")
    predicted, known = predict(heldout, projection["labels"], projection["weights"], bases)
    relit = relight_errors(capture, heldout, predicted, known)
    s = rec.summary
    return {"one_rms": s["one_rms"], "c_rms": s["c_rms"], "p_rms": s["p_rms"],
            "f_rms": s["f_rms"], "heldout": relit["heldout_vs_noise_free_rms"],
            "floor": relit["noise_floor_rms"], "ratio": relit["ratio_to_floor"],
            "ari": clusters["ari"], "brdf_median": own["median"], "brdf_p90": own["p90"],
            "seconds": time.monotonic() - start}


def main() -> None:
    rows = {}
    for name, text in (("Lafortune truth (baseline)", THREE_MATERIALS),
                       ("GGX truth (mismatch)", three_ggx_materials())):
        with tempfile.TemporaryDirectory() as tmp:
            rows[name] = figures(Path(tmp), text)
    keys = ["one_rms", "c_rms", "p_rms", "f_rms", "heldout", "floor", "ratio", "ari",
            "brdf_median", "brdf_p90", "seconds"]
    print(f"{'':28s}" + "".join(f"{k:>12s}" for k in keys))
    for name, row in rows.items():
        print(f"{name:28s}" + "".join(f"{row[k]:12.4f}" for k in keys))
    base, ggx = rows.values()
    print(f"held-out error, GGX / baseline: {ggx['heldout'] / base['heldout']:.2f}x; "
          f"to the noise floor: {ggx['ratio']:.2f}x (baseline {base['ratio']:.2f}x)")


if __name__ == "__main__":
    main()
