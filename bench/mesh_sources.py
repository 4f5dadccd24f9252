"""Reconstruction on each mesh a lab can have, against the simulator's exact mesh.

Takes the output folder of ``lumirig demo`` (its capture, calibrated and registered) and
reconstructs the object three times with the same capture, calibration and config:
- baseline: the simulator's own mesh (``truth/object.ply``), which no lab has;
- the registered scan (``geometry/registered.ply``);
- the visual hull (``geometry/hull.ply``), for a rig without a scanner.
Prints, per mesh, its volume IoU with the true object and the share of the object inside
it (closed meshes only), the reconstruction's C-RMS, P-RMS, F-RMS (1/sr), its held-out
relighting error against the noise-free radiance, the adjusted Rand index of the clusters
and the worst material's BRDF error, each as a value and as a ratio to the baseline's. The
reconstruct config is the demo's scene's (``configs/reconstruct/NAME.toml``) or the default.

Run: .venv/bin/python bench/mesh_sources.py DEMO_OUT [--points 200000]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from reconstruct import reconstruction
from reconstruct.lumitexels import Lumitexels
from reconstruct.relight import predict
from rig.cli.config_kinds import load_any
from sim.reconstruction_errors import cluster_errors
from sim.relight_errors import relight_errors
from sim.surface_distance import SurfaceDistance
from sim.truth import material_field


def volume_overlap(mesh: trimesh.Trimesh, true_mesh: trimesh.Trimesh, points: int
                   ) -> tuple[float, float]:
    """Volume IoU of two closed meshes and the share of the true volume inside ``mesh``, from
    ``points`` uniform points in the boxes' union (seeded)."""
    lo = np.minimum(mesh.bounds[0], true_mesh.bounds[0])
    hi = np.maximum(mesh.bounds[1], true_mesh.bounds[1])
    p = np.random.default_rng(0).uniform(lo, hi, (points, 3))
    inside_true = SurfaceDistance(true_mesh, 2e-4)(p) < 0
    inside = SurfaceDistance(mesh, 2e-4)(p) < 0
    return (float((inside & inside_true).sum() / (inside | inside_true).sum()),
            float((inside & inside_true).sum() / inside_true.sum()))


def reconstruct_config(demo: Path) -> Path:
    """The reconstruct config the demo in ``demo`` used: its scene's own (``lumirig demo
    --scene``), else the default."""
    try:
        scene = json.loads((demo / "metrics.json").read_text()).get("scene", "default")
    except (OSError, ValueError):
        scene = "default"
    path = ROOT / "configs" / "reconstruct" / f"{scene}.toml"
    return path if path.is_file() else ROOT / "configs" / "reconstruct" / "default.toml"


def figures(capture: Path, mesh_path: Path, out: Path, truth: dict, config_path: Path
            ) -> dict[str, float]:
    """Reconstruct ``capture`` on ``mesh_path`` into ``out`` with the config at
    ``config_path`` and judge it against the truth."""
    _, config = load_any(config_path, expect="reconstruct")
    rec = reconstruction.run(config, capture, mesh_path, out=out)
    s = rec.summary
    positions = np.load(rec.lumitexels)["position"]
    params = np.array([c["params"] for c in json.loads(rec.clusters.read_text())["clusters"]])
    labels = np.load(rec.assignment)["labels"]
    err = cluster_errors(params, labels, positions, material_field(truth))
    row = {"c_rms": s["c_rms"], "p_rms": s["p_rms"], "f_rms": s["f_rms"],
           "ari": err["ari"], "brdf_err_max": max(e for e in err["brdf_err_rel"] if e is not None)}
    if s.get("heldout_samples"):
        projection = np.load(rec.projection)
        bases = np.array(json.loads(rec.bases.read_text())["bases"])
        heldout = Lumitexels.load(out / "heldout.npz")
        predicted, known = predict(heldout, projection["labels"], projection["weights"], bases)
        row["heldout"] = relight_errors(capture, heldout, predicted,
                                        known)["heldout_vs_noise_free_rms"]
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demo", type=Path, help="a lumirig demo's --out folder")
    parser.add_argument("--points", type=int, default=200_000)
    args = parser.parse_args()
    capture = args.demo / "capture"
    truth = json.loads((capture / "truth" / "truth.json").read_text())
    true_path = capture / "truth" / "object.ply"
    true_mesh = trimesh.load(true_path, process=False)
    meshes = {"exact (baseline)": true_path,
              "registered scan": capture / "geometry" / "registered.ply",
              "visual hull": capture / "geometry" / "hull.ply"}
    keys = ["c_rms", "p_rms", "f_rms", "heldout", "ari", "brdf_err_max"]
    print(f"{'mesh':>17} {'vol IoU':>8} {'inside':>7} " + " ".join(f"{k:>14}" for k in keys))
    base = None
    with tempfile.TemporaryDirectory(prefix="lumirig-bench-meshes-") as tmp:
        for n, (name, path) in enumerate(meshes.items()):
            mesh = trimesh.load(path, process=False)
            volume = (f"{'-':>8} {'-':>7}" if not mesh.is_watertight else  # an open scan
                      "{:>8.3f} {:>7.3f}".format(*volume_overlap(mesh, true_mesh, args.points)))
            row = figures(capture, path, Path(tmp) / str(n), truth,
                          reconstruct_config(args.demo))
            base = base or row
            cells = [f"{row[k]:.4f} ({row[k] / base[k]:.2f}x)" if k in row else "-"
                     for k in keys]
            print(f"{name:>17} {volume} " + " ".join(f"{c:>14}" for c in cells), flush=True)


if __name__ == "__main__":
    main()
