"""The final assignment against the seed's plain least error, on one reconstruction.

Takes the output folder of ``lumirig demo`` (reconstructed) and assigns every lumitexel to the
clusters of its ``clusters.json`` twice: by the seed's ``argmin_j E_fj(L)`` (the baseline) and
by :mod:`reconstruct.assignment` (the BRDF's shape under a brightness factor, the neighbours
where undecided). Prints, for each, the adjusted Rand index against the true materials and
the cluster x material table, and the time of each with its ratio to the baseline's.

Run: .venv/bin/python bench/assignment.py DEMO_OUT
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _demo_out import demo_folders

from reconstruct.cluster import assign_all, error_matrix, sample_chunks
from reconstruct.config import ReconstructConfig
from reconstruct.lumitexels import Lumitexels
from reconstruct.reconstruction import _metric
from sim.reconstruction_errors import cluster_errors
from sim.truth import material_field


def main() -> None:
    demo, capture, rec = demo_folders(__doc__.splitlines()[0])
    lumitexels = Lumitexels.load(rec / "lumitexels.npz")
    doc = json.loads((rec / "clusters.json").read_text())
    params = np.array([c["params"] for c in doc["clusters"]])
    metric = _metric(ReconstructConfig.model_validate(doc["config"]))
    field = material_field(json.loads((capture / "truth" / "truth.json").read_text()))

    warm = np.arange(min(len(lumitexels), 1000))  # compile both kernels before timing
    error_matrix(params, lumitexels.samples(warm), len(warm), metric)
    assign_all(params, lumitexels, metric)
    start = time.perf_counter()
    plain = np.full(len(lumitexels), -1, dtype=np.int32)
    for sel in sample_chunks(lumitexels):
        errors = error_matrix(params, lumitexels.samples(sel), len(sel), metric)
        has = lumitexels.counts[sel] > 0
        plain[sel[has]] = errors[has].argmin(axis=1)
    baseline = time.perf_counter() - start
    start = time.perf_counter()
    labels, _, assigned = assign_all(params, lumitexels, metric)
    ours = time.perf_counter() - start

    print(f"{demo}: {len(lumitexels)} lumitexels, {len(params)} clusters")
    for name, lab, seconds in (("plain least error (baseline)", plain, baseline),
                               ("shape and neighbours", labels, ours)):
        e = cluster_errors(params, lab, lumitexels.position, field)
        print(f"\n{name}: adjusted Rand index {e['ari']:.4f}, {seconds:.1f} s "
              f"({seconds / baseline:.2f}x the baseline); clusters x materials, mapped to "
              f"{e['mapping']}:")
        print(np.array(e["table"]))
    print(f"\ndecided by their own samples: {assigned.decided.mean():.3f}; brightness spread "
          f"per cluster: {np.round(assigned.spread, 3).tolist()}")


if __name__ == "__main__":
    main()
