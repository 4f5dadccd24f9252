"""Lafortune fitting and split clustering: evaluation speed, one fit, the seed's bird scale.

Prints:
- residuals plus Jacobian of the fitting cost per RGB sample, against the plain numpy
  evaluation of the same model (``reconstruct.lafortune.reflectance``; 62 ns per RGB sample
  on this machine class); goal within 2x;
- one cluster's fit (200 000 noisy samples) through Ceres against
  ``scipy.optimize.least_squares`` (trf, with the same bounds and the same analytic
  Jacobian) on the same problem, as a ratio from one run, with their parameter agreement;
- split clustering at the seed's bird scale (1.9 million lumitexels, 6.3 samples each,
  M = 3, synthetic samples of three Lafortune materials with 10% variation and 1% noise):
  time of each step (goal: under 45 s on 2 cores), peak memory (goal under 4 GB), and the
  clusters' agreement with the materials.

Run: .venv/bin/python bench/fit.py [--lumitexels N]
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

from reconstruct.brdf_error import ErrorMetric
from reconstruct.cluster import (
    ClusterSettings,
    assign_all,
    choose_subset,
    cluster,
    refit_on_sample,
)
from reconstruct.fit import ChannelCost, MixedCost, bounds, channel_indices, fit_brdf
from reconstruct.lafortune import reflectance
from reconstruct.lumitexels import Lumitexels, Samples

MATERIALS = np.array([
    [0.55, 0.25, 0.12, -0.95, -0.95, -0.95, 0.95, 0.95, 0.95, 20.0, 20.0, 20.0],
    [0.10, 0.30, 0.55, -1.00, -1.00, -1.00, 1.00, 1.00, 1.00, 60.0, 60.0, 60.0],
    [0.40, 0.42, 0.38, -0.90, -0.90, -0.90, 0.90, 0.90, 0.90, 8.0, 8.0, 8.0],
])


def hemisphere(n: int, rng: np.random.Generator, min_cos: float = 0.26) -> np.ndarray:
    """Unit vectors (n, 3) uniform in solid angle within ``acos(min_cos)`` of +z."""
    z = rng.uniform(min_cos, 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    r = np.sqrt(1 - z**2)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def synthetic(n_lumitexels: int, samples_per: float, seed: int) -> tuple[Lumitexels, np.ndarray]:
    """Lumitexels of three materials (their truth labels too), ragged sample counts."""
    rng = np.random.default_rng(seed)
    counts = np.maximum(rng.poisson(samples_per, n_lumitexels), 1)
    offsets = np.r_[0, np.cumsum(counts)].astype(np.int64)
    s = int(offsets[-1])
    material = rng.integers(0, 3, n_lumitexels)
    params = MATERIALS[material].copy()
    params[:, :3] *= 1 + 0.1 * rng.uniform(-1, 1, (n_lumitexels, 1))
    params[:, 9:] *= 1 + 0.1 * rng.uniform(-1, 1, (n_lumitexels, 1))
    owner = np.repeat(np.arange(n_lumitexels), counts)
    u, v = hemisphere(s, rng), hemisphere(s, rng)
    value = np.empty((s, 3), dtype=np.float32)
    sigma = np.empty((s, 3), dtype=np.float32)
    chunk = 1 << 21
    for lo in range(0, s, chunk):
        sl = slice(lo, lo + chunk)
        a = params[owner[sl]]
        cos_i, cos_o = u[sl, 2], v[sl, 2]
        zz = cos_i * cos_o
        xy = np.einsum("ij,ij->i", u[sl], v[sl]) - zz
        base = np.maximum(a[:, 3:6] * xy[:, None] + a[:, 6:9] * zz[:, None], 0.0)
        clean = (a[:, :3] / np.pi + base ** a[:, 9:]) * cos_i[:, None]
        sig = 0.01 * clean + 1e-3
        value[sl] = clean + rng.normal(size=clean.shape) * sig
        sigma[sl] = sig
    lt = Lumitexels(
        position=np.zeros((n_lumitexels, 3)), normal=np.tile([0, 0, 1.0], (n_lumitexels, 1)),
        face=np.zeros(n_lumitexels, np.int32), bary=np.zeros((n_lumitexels, 3), np.float32),
        best_view=np.zeros(n_lumitexels, np.int16), offsets=offsets,
        light_dir=u.astype(np.float32), view_dir=v.astype(np.float32), value=value,
        sigma=sigma, view=np.zeros(s, np.int16), meta={})
    return lt, material


def evaluation(samples: Samples, a: np.ndarray, repeat: int = 10) -> None:
    metric = ErrorMetric()
    w = metric.weights(samples)
    costs = [ChannelCost(samples, w, c, 1) for c in range(3)]
    jac = [np.empty((len(samples), 4)) for _ in range(3)]
    blocks = [a[channel_indices(1, c)] for c in range(3)]
    t0 = time.perf_counter()
    for _ in range(repeat):
        for cost, block, j in zip(costs, blocks, jac, strict=True):
            cost.evaluate(block, j)
    ours = (time.perf_counter() - t0) / repeat / len(samples) * 1e9
    t0 = time.perf_counter()
    for _ in range(repeat):
        reflectance(a, samples.cos_i, samples.cos_o, samples.cos_io)
    plain = (time.perf_counter() - t0) / repeat / len(samples) * 1e9
    mixed = MixedCost(samples, ErrorMetric(intensity_weight=0.5), 1)
    full = np.empty((len(samples), 3, 12))
    t0 = time.perf_counter()
    for _ in range(repeat):
        mixed.evaluate(a, full)
    coupled = (time.perf_counter() - t0) / repeat / len(samples) * 1e9
    print(f"residuals + Jacobian: {ours:.0f} ns per RGB sample; plain evaluation (baseline): "
          f"{plain:.0f} ns; ratio {ours / plain:.2f} (goal <= 2)")
    print(f"  with s != 1 (channels coupled, one 3S x P block): {coupled:.0f} ns, ratio "
          f"{coupled / plain:.2f}")


def one_fit(samples: Samples, truth: np.ndarray) -> None:
    from scipy.optimize import least_squares

    metric = ErrorMetric()
    start = truth * np.r_[[1.2] * 3, [0.95] * 6, [0.7] * 3]
    t0 = time.perf_counter()
    ours = fit_brdf(samples, metric, start=start, covariance=False)
    t_ours = time.perf_counter() - t0
    cost = MixedCost(samples, metric, 1)
    jac = np.empty((len(samples), 3, 12))

    def fun(a):
        return cost.evaluate(a, None).ravel()

    def jacobian(a):
        cost.evaluate(a, jac)
        return jac.reshape(-1, 12)

    lower, upper = bounds(1)
    t0 = time.perf_counter()
    ref = least_squares(fun, start, jac=jacobian, bounds=(lower, upper), method="trf",
                        ftol=1e-10, xtol=1e-10, gtol=1e-12)
    t_ref = time.perf_counter() - t0
    diff = np.abs(ours.params / ref.x - 1).max()
    print(f"one fit, {len(samples)} samples: Ceres {t_ours:.2f} s ({ours.iterations} steps); "
          f"scipy least_squares trf (baseline) {t_ref:.2f} s ({ref.nfev} evaluations); "
          f"ratio {t_ref / t_ours:.1f}x faster; parameters agree to {diff:.1e}")


def bird(n_lumitexels: int) -> None:
    t0 = time.perf_counter()
    lt, material = synthetic(n_lumitexels, 6.3, 1)
    print(f"bird scale: {len(lt)} lumitexels, {lt.n_samples} samples "
          f"({lt.n_samples / len(lt):.1f} each), made in {time.perf_counter() - t0:.1f} s")
    metric = ErrorMetric()
    settings = ClusterSettings(clusters=5)
    rng = np.random.default_rng(0)
    times = {}
    t0 = time.perf_counter()
    subset = choose_subset(lt, 0.1, 6, rng, maximum=50000)
    times["subset"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    state = cluster(lt, subset, metric, settings)
    times["clustering"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fits = refit_on_sample(state.fits, lt, metric, settings, rng, 20000)
    times["refit"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    labels, _, _ = assign_all(np.stack([f.params for f in fits]), lt, metric)
    times["assignment"] = time.perf_counter() - t0
    total = sum(times.values())
    from sim.reconstruction_errors import adjusted_rand_index

    table = np.zeros((5, 3), dtype=np.int64)
    np.add.at(table, (labels, material), 1)
    ari = adjusted_rand_index(table.argmax(axis=1)[labels], material)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print("  " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))
    print(f"  total {total:.1f} s (goal < 45 s on 2 cores), subset {len(subset)} lumitexels, "
          f"peak memory {peak:.2f} GB (goal < 4 GB), ARI {ari:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lumitexels", type=int, default=1_917_043)
    args = parser.parse_args()
    lt, _ = synthetic(200_000 // 6, 6.0, 0)
    samples = lt.samples()
    one = Samples(samples.cos_i, samples.cos_o, samples.cos_io,
                  reflectance(MATERIALS[0], samples.cos_i, samples.cos_o, samples.cos_io)
                  * (1 + 0.01 * np.random.default_rng(2).normal(size=(len(samples), 3))),
                  np.abs(0.01 * reflectance(MATERIALS[0], samples.cos_i, samples.cos_o,
                                            samples.cos_io)) + 1e-3, samples.owner)
    evaluation(lt.samples(), MATERIALS[0])
    one_fit(one, MATERIALS[0])
    bird(args.lumitexels)


if __name__ == "__main__":
    main()
