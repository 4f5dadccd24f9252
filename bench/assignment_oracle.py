"""How far the lumitexels' own samples can tell their materials apart: the reconstruction's
assignment against the same assignment handed the truth's BRDFs.

Takes the output folder of ``lumirig demo`` (reconstructed) and prints, over the lumitexels
with samples:
- the pipeline: its clusters mapped to materials by majority, the adjusted Rand index, the
  share of lumitexels on the wrong material, the share its own samples decided
  (``reconstruct.assignment``) and the wrong share among decided and undecided ones;
- the oracle: :func:`reconstruct.assignment.assign` run on sums taken under the truth's
  materials themselves (each one's parameters averaged over its lumitexels: one BRDF per
  material, as a cluster has, but the true one), with the same figures: the index these
  samples allow under this rule (a clustering lands a little above or below it, as the
  neighbour vote follows whichever lumitexels its clusters decided);
- per material, the share of lumitexels with a sample within ``MIRROR_DEG`` of the mirror
  direction (where a lobe shows, and so where two materials that differ only in their lobe
  can be told apart), and the most any plan could give on this rig: every LED at every
  ``5`` degrees of the turntable, occlusion ignored, on the true surface's normals.

Run: .venv/bin/python bench/assignment_oracle.py DEMO_OUT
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
from heldout_oracle import true_normals

from reconstruct.assignment import LevelSums, assign
from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import assign_all
from reconstruct.lumitexels import Lumitexels
from sim.reconstruction_errors import adjusted_rand_index
from sim.truth import material_field

MIRROR_DEG = 35.0  # a Lafortune lobe of exponent 12 still holds 30% of a 0.5 albedo here
TURNTABLE_STEP_DEG = 5.0
MIN_COS_I, MIN_COS_O = 0.1, np.cos(np.radians(75.0))  # lit, and within the grazing limit


def mean_brdf(field, m: int, positions: np.ndarray, count: int):
    """Material ``m``'s parameters averaged over ``positions`` (K, 3), repeated ``count``
    times (a Lafortune or GGX object of ``count`` rows)."""
    params = field.params(m, positions)
    return type(params)(**{
        f.name: np.broadcast_to(np.asarray(getattr(params, f.name)).mean(axis=0),
                                (count, *np.asarray(getattr(params, f.name)).shape[1:]))
        for f in dataclasses.fields(params)})


def truth_sums(lumitexels: Lumitexels, has: np.ndarray, field, region: np.ndarray,
               metric: ErrorMetric) -> LevelSums:
    """:class:`LevelSums` (n, M) of the lumitexels ``has`` (n,) under each true material's
    mean BRDF, weighted and mixed as in fitting."""
    samples = lumitexels.samples(has)
    weights = metric.weights(samples)
    r = metric.mix(samples.value * weights)
    n, materials = len(has), len(field.materials)
    sums = [np.zeros((n, materials)) for _ in range(3)]
    rr = np.bincount(samples.owner, (r * r).sum(axis=1), n)
    for m in range(materials):
        own = lumitexels.position[region == m]
        brdf = mean_brdf(field, m, own, len(samples))
        f = brdf.eval(samples.cos_i, samples.cos_o, samples.cos_io) * samples.cos_i[:, None]
        p = metric.mix(f * weights)
        sums[0][:, m] = np.bincount(samples.owner, (p * p).sum(axis=1), n)
        sums[1][:, m] = np.bincount(samples.owner, (p * r).sum(axis=1), n)
        sums[2][:, m] = rr
    return LevelSums(*sums)


def mirror_angles(lumitexels: Lumitexels) -> np.ndarray:
    """Each lumitexel's smallest angle (L,) in degrees between a sample's view direction and
    the mirror of its light direction (180 without samples)."""
    light = lumitexels.light_dir.astype(np.float64)
    view = lumitexels.view_dir.astype(np.float64)
    mirrored = light * np.array([-1.0, -1.0, 1.0])
    angle = np.degrees(np.arccos(np.clip((mirrored * view).sum(axis=1), -1.0, 1.0)))
    best = np.full(len(lumitexels), 180.0)
    np.minimum.at(best, lumitexels.sample_owner(), angle)
    return best


def rig_mirror_angles(truth: dict, positions: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The smallest mirror angle (N,) in degrees any LED of the rig gives the points
    ``positions`` with unit ``normals`` (N, 3), object frame, at any turntable angle on a
    grid of ``TURNTABLE_STEP_DEG``, occlusion ignored."""
    cam = np.array(truth["camera"]["cam_from_world"])
    centre = -cam[:3, :3].T @ cam[:3, 3]
    leds = np.array([led["position_world_m"] for led in truth["leds"]])
    best = np.full(len(positions), 180.0)
    for angle in np.radians(np.arange(0.0, 360.0, TURNTABLE_STEP_DEG)):
        c, s = np.cos(-angle), np.sin(-angle)
        object_from_world = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        view = object_from_world @ centre - positions
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        cos_o = (view * normals).sum(axis=1)
        for led in leds:
            light = object_from_world @ led - positions
            light /= np.linalg.norm(light, axis=1, keepdims=True)
            cos_i = (light * normals).sum(axis=1)
            mirrored = 2.0 * cos_i[:, None] * normals - light
            a = np.degrees(np.arccos(np.clip((mirrored * view).sum(axis=1), -1.0, 1.0)))
            best = np.where((cos_i > MIN_COS_I) & (cos_o > MIN_COS_O), np.minimum(best, a), best)
    return best


def assignment_figures(labels: np.ndarray, region: np.ndarray, decided: np.ndarray
                       ) -> dict[str, float]:
    """Clusters ``labels`` (n,) mapped to materials by majority against the true ``region``
    (n,): the index, the wrong share, the share ``decided`` (n,) and the wrong share among the
    decided and the undecided (NaN where there are none)."""
    table = np.zeros((labels.max() + 1, region.max() + 1), dtype=np.int64)
    np.add.at(table, (labels, region), 1)
    material = table.argmax(axis=1)[labels]
    wrong = material != region

    def share(x: np.ndarray) -> float:
        return float(x.mean()) if len(x) else float("nan")

    return {"index": adjusted_rand_index(material, region), "wrong": share(wrong),
            "decided": share(decided), "wrong_decided": share(wrong[decided]),
            "wrong_undecided": share(wrong[~decided])}


def oracle(capture: Path) -> dict:
    """The figures of the module docstring for the reconstructed ``capture``: ``pipeline``
    and ``oracle`` (:func:`assignment_figures`), and per material ``materials`` (family,
    share of the lumitexels, share with a mirror sample in this plan and in any plan)."""
    rec = capture / "reconstruction"
    truth = json.loads((capture / "truth" / "truth.json").read_text())
    field = material_field(truth)
    doc = json.loads((rec / "clusters.json").read_text())
    metric = ErrorMetric(doc["error"]["intensity_weight"], doc["error"]["sigma_floor_rel"])
    lumitexels = Lumitexels.load(rec / "lumitexels.npz")
    has = np.nonzero(lumitexels.counts > 0)[0]
    region_all = field.region(lumitexels.position)
    region = region_all[has]
    params = np.array([c["params"] for c in doc["clusters"]])
    pipeline = assign_all(params, lumitexels, metric)[2]  # assignment.npz lacks "decided"
    truth_assigned = assign(truth_sums(lumitexels, has, field, region_all, metric),
                            lumitexels.counts[has], lumitexels.position[has])
    seen = mirror_angles(lumitexels)[has]
    normals = true_normals(capture, truth, lumitexels.position[has])
    possible = rig_mirror_angles(truth, lumitexels.position[has], normals)
    return {"lumitexels": len(has), "clusters": len(params),
            "pipeline": assignment_figures(pipeline.labels, region, pipeline.decided),
            "oracle": assignment_figures(truth_assigned.labels, region,
                                         truth_assigned.decided),
            "materials": [{"family": material.family, "share": float((region == m).mean()),
                           "mirror_this_plan": float((seen[region == m] < MIRROR_DEG).mean()),
                           "mirror_any_plan": float((possible[region == m] < MIRROR_DEG).mean())}
                          for m, material in enumerate(field.materials)]}


def main() -> None:
    demo, capture, _ = demo_folders(__doc__.splitlines()[0])
    result = oracle(capture)
    print(f"{demo}: {result['lumitexels']} lumitexels with samples, "
          f"{len(result['materials'])} materials, {result['clusters']} clusters")
    print(f"{'assignment':30s} {'index':>7s} {'wrong':>7s} {'decided':>7s} "
          f"{'w|dec':>7s} {'w|undec':>7s}")
    for key, label in (("pipeline", "pipeline (its clusters)"),
                       ("oracle", "oracle (the true materials)")):
        f = result[key]
        print(f"{label:30s} {f['index']:7.4f} {f['wrong']:7.1%} {f['decided']:7.1%} "
              f"{f['wrong_decided']:7.1%} {f['wrong_undecided']:7.1%}")
    print(f"lumitexels with a sample within {MIRROR_DEG:.0f} deg of the mirror direction "
          "(this plan / any plan on this rig)")
    for m, material in enumerate(result["materials"]):
        print(f"  material {m} ({material['family']}, {material['share']:5.1%} of the "
              f"lumitexels): {material['mirror_this_plan']:6.1%} / "
              f"{material['mirror_any_plan']:6.1%}")


if __name__ == "__main__":
    main()
