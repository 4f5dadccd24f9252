"""Projection onto BRDF bases: batched NNLS against SciPy, and projection + PFA at scale.

Prints:
- the production projection (``reconstruct.projection_kernel``: every lumitexel's weighted
  design rows from the basis BRDFs, their normal equations and the exact NNLS) against
  ``scipy.optimize.nnls`` in a Python loop (baseline) on the same rows, given to it ready: a
  basis of 6 BRDFs and 24 rows (8 samples) per lumitexel; time per lumitexel and the ratio
  (goal: at least 20x and at least 1 million lumitexels per second);
- projection of synthetic bird-scale lumitexels (``bench/fit.py``'s three materials) onto
  4-BRDF bases built from the materials, then PFA on 5000 lumitexels per cluster: time of
  each, peak memory.

Run: .venv/bin/python bench/project.py [--lumitexels N]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.fit import MATERIALS, synthetic
from reconstruct.brdf_error import ErrorMetric
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Samples
from reconstruct.pfa import pfa
from reconstruct.projection import cluster_bases, project
from reconstruct.projection_kernel import project_lumitexels, project_rows
from reconstruct.threads import cores


def _directions(n: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def nnls_ratio(n: int = 400_000, reference: int = 20_000) -> None:
    """The production projection (design rows, normal equations and exact NNLS of every
    lumitexel, compiled) against ``scipy.optimize.nnls`` per lumitexel on the same rows."""
    from scipy.optimize import nnls

    rng = np.random.default_rng(0)
    basis = cluster_bases(MATERIALS, 6)[0]
    per = 8  # samples: 24 rows in 3 channels
    u, v = _directions(n * per, rng), _directions(n * per, rng)
    cos = u[:, 2], v[:, 2], np.einsum("ij,ij->i", u, v)
    design = np.stack([reflectance(a, *cos) for a in basis], axis=-1)  # (S, 3, 6)
    truth = rng.uniform(0, 1, (n, 6)) * (rng.random((n, 6)) < 0.6)
    owner = np.repeat(np.arange(n), per)
    value = np.einsum("scb,sb->sc", design, truth[owner])
    value += 0.02 * np.abs(value) * rng.normal(size=value.shape)
    s = Samples(*cos, value, np.full(value.shape, 1e-3), owner)
    metric = ErrorMetric(sigma_floor_rel=0.0)
    project_lumitexels(basis[None], np.zeros(100, dtype=np.int64),
                       s.take(owner < 100), metric)  # compiled (or loaded) here
    t0 = time.perf_counter()
    t = project_lumitexels(basis[None], np.zeros(n, dtype=np.int64), s, metric)[0]
    ours = (time.perf_counter() - t0) / n
    weighted = design * metric.weights(s)[:, :, None]
    targets = value * metric.weights(s)
    offsets = np.arange(n + 1) * per
    weighted = np.ascontiguousarray(weighted.transpose(0, 2, 1))  # (S, 6, 3)
    project_rows(weighted[:100 * per], targets[:100 * per], offsets[:101])
    t0 = time.perf_counter()
    t_rows = project_rows(weighted, targets, offsets)
    solve = (time.perf_counter() - t0) / n
    rows = weighted.transpose(0, 2, 1).reshape(n, per * 3, 6)
    target = targets.reshape(n, per * 3)
    t0 = time.perf_counter()
    ref = np.array([nnls(rows[i], target[i])[0] for i in range(reference)])
    theirs = (time.perf_counter() - t0) / reference

    def cost(x: np.ndarray) -> np.ndarray:
        return ((np.einsum("nrb,nb->nr", rows[:reference], x) - target[:reference]) ** 2).sum(1)

    scale = np.maximum((target[:reference] ** 2).sum(1), 1e-300)
    worse = max(((cost(x[:reference]) - cost(ref)) / scale).max() for x in (t, t_rows))
    print(f"projection, basis 6, 24 rows, {cores()} threads; scipy.optimize.nnls in a loop "
          f"on the rows, given ready (baseline): {theirs * 1e6:.2f} us per lumitexel")
    print(f"  from the rows, given ready (project_rows: normal equations and exact NNLS): "
          f"{solve * 1e6:.2f} us, {1 / solve / 1e6:.2f} million per s, ratio "
          f"{theirs / solve:.1f}x (goal >= 20x, >= 1 million/s)")
    print(f"  production (project_lumitexels: the rows from the 6 BRDFs at the 8 samples, "
          f"144 Lafortune evaluations, then the same): {ours * 1e6:.2f} us, "
          f"{1 / ours / 1e6:.2f} million per s, ratio {theirs / ours:.1f}x")
    print(f"  objective at most {worse:.1e} (relative to |target|^2) above SciPy's")


def at_scale(n_lumitexels: int) -> None:
    lt, material = synthetic(n_lumitexels, 6.3, 1)
    metric = ErrorMetric()
    params = MATERIALS[[0, 1, 2, 0, 1]] * np.r_[[1.05] * 3, [1.0] * 6, [0.95] * 3]
    bases = cluster_bases(params, 4)
    labels = np.array([0, 1, 2])[material]
    t0 = time.perf_counter()
    first = project(lt, labels, bases, metric, 3, 0.01)
    t_project = time.perf_counter() - t0
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    for j in range(3):
        members = np.sort(rng.choice(np.nonzero(labels == j)[0], 5000, replace=False))
        bases[j] = pfa(bases[j], lt.samples(members), len(members), metric, max_rounds=3,
                       prior=0.01).basis
    t_pfa = time.perf_counter() - t0
    t0 = time.perf_counter()
    final = project(lt, labels, bases, metric, 3, 0.01)
    t_again = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print(f"{len(lt)} lumitexels, {lt.n_samples} samples: projection {t_project:.1f} s "
          f"({len(lt) / t_project / 1e6:.2f} million lumitexels per s, all steps), PFA "
          f"{t_pfa:.1f} s, projection again {t_again:.1f} s; P-RMS {first.rms:.5f}, F-RMS "
          f"{final.rms:.5f}; peak memory {peak:.2f} GB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lumitexels", type=int, default=1_917_043)
    args = parser.parse_args()
    nnls_ratio()
    at_scale(args.lumitexels)


if __name__ == "__main__":
    main()
