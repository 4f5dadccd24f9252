"""Where the held-out relighting error comes from: the reconstruction against oracles.

Takes the output folder of ``lumirig demo`` (reconstructed) and predicts its held-out samples
four ways, each against the simulator's noise-free radiance at the sample (as the demo's
held-out figure is measured, ``sim.relight_errors``):
- measured: the HDR sample itself (the noise floor, the baseline every ratio divides by);
- reconstructed: each lumitexel's own BRDF (its weights over its cluster's basis);
- true BRDF: the truth's BRDF at the lumitexel, with the pipeline's geometry (its normal, its
  calibrated light and view directions);
- true BRDF and normal: the same with the local frame turned onto the true surface's normal
  (a figurine's implicit gradient, or the simulator's mesh's interpolated vertex normal).
A reconstruction at the level of the true BRDF has no BRDF left to gain: what remains is the
geometry's and the directions'. Per row: RMS (1/sr), its ratio to the floor, and the share of
the squared error held by the worst 1% of samples.

Run: .venv/bin/python bench/heldout_oracle.py DEMO_OUT
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _demo_out import demo_folders

from reconstruct.lumitexels import Lumitexels, local_frames
from reconstruct.relight import predict
from sim.figurine import FIGURINES, figurine_normals
from sim.relight_errors import noise_free_samples
from sim.truth import material_field


def true_normals(capture: Path, truth: dict, positions: np.ndarray) -> np.ndarray:
    """The true surface's unit normal (N, 3) nearest each of ``positions`` (N, 3)."""
    obj = truth["scene"]["object"]
    if obj.get("mesh") in FIGURINES:
        return figurine_normals(obj["mesh"], float(obj["height_m"]), positions)
    import trimesh

    mesh = trimesh.load(capture / "truth" / "object.ply", process=False)
    closest, _, face = trimesh.proximity.closest_point(mesh, positions)
    tri = mesh.triangles[face]
    bary = trimesh.triangles.points_to_barycentric(tri, closest)
    n = np.einsum("nk,nkj->nj", bary, np.asarray(mesh.vertex_normals)[mesh.faces[face]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def turned(held: Lumitexels, normals: np.ndarray) -> Lumitexels:
    """``held`` with every lumitexel's local frame turned onto ``normals`` (L, 3)."""
    rot = local_frames(normals) @ np.transpose(local_frames(held.normal.astype(np.float64)),
                                               (0, 2, 1))
    owner = held.sample_owner()
    light = np.einsum("sij,sj->si", rot[owner], held.light_dir.astype(np.float64))
    view = np.einsum("sij,sj->si", rot[owner], held.view_dir.astype(np.float64))
    return dataclasses.replace(held, normal=normals.astype(np.float32),
                               light_dir=light.astype(np.float32),
                               view_dir=view.astype(np.float32))


def true_prediction(held: Lumitexels, known: np.ndarray, field) -> np.ndarray:
    """The truth's f_r cos(theta_i) (n, 3) at the samples ``known`` (S,) of ``held``."""
    owner = held.sample_owner()[known]
    light = held.light_dir[known].astype(np.float64)
    view = held.view_dir[known].astype(np.float64)
    cos_i, cos_o = np.maximum(light[:, 2], 0.0), np.maximum(view[:, 2], 0.0)
    return field.brdf(held.position[owner], cos_i, cos_o,
                      (light * view).sum(axis=1)) * cos_i[:, None]


def main() -> None:
    demo, capture, rec = demo_folders(__doc__.splitlines()[0])
    truth = json.loads((capture / "truth" / "truth.json").read_text())
    held = Lumitexels.load(rec / "heldout.npz")
    projection = np.load(rec / "projection.npz")
    bases = np.array(json.loads((rec / "bases.json").read_text())["bases"])
    predicted, known = predict(held, projection["labels"], projection["weights"], bases)
    reference = noise_free_samples(capture, held)[known]
    field = material_field(truth)
    rows = {"measured (noise floor)": held.value[known].astype(np.float64),
            "reconstructed": predicted,
            "true BRDF, pipeline's geometry": true_prediction(held, known, field)}
    normals = true_normals(capture, truth, held.position)
    rows["true BRDF and normal"] = true_prediction(turned(held, normals), known, field)
    ok = np.isfinite(reference).all(axis=1)
    floor = None
    print(f"{demo}: {int(ok.sum())} held-out samples")
    print(f"{'prediction':34s} {'RMS 1/sr':>9s} {'/ floor':>8s} {'worst 1%':>9s}")
    for name, values in rows.items():
        square = ((values[ok] - reference[ok]) ** 2).sum(axis=1)
        rms = float(np.sqrt(square.mean() / 3))
        floor = floor or rms
        worst = square[square >= np.percentile(square, 99)].sum() / square.sum()
        print(f"{name:34s} {rms:9.5f} {rms / floor:8.2f} {worst:9.1%}")


if __name__ == "__main__":
    main()
