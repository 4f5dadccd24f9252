"""Reprocessing on Dask: throughput with 1 and 2 local workers, and the Dask path's overhead
against the single-process path on one capture.

Captures: the 640x480 calibration scene of the tests (8 board poses; 4 angles x 3 LEDs of
the spheres and of the object), captured once through the simulated rig and copied. Every
run redoes every stage (``force``): HDR merge, calibration, reconstruction.

Prints:
- baseline: the single-process path (the functions ``lumirig hdr``, ``calibrate`` and
  ``reconstruct`` call, in this process) on one capture;
- the Dask path on the same capture with one local worker, and its overhead against the
  baseline (goal: under 10%); the cluster's start is timed apart;
- throughput (captures per minute) of N captures with 1 and with 2 workers.

Run: .venv/bin/python bench/reprocess.py [--captures N]
"""

from __future__ import annotations

import argparse
import logging
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rich.console import Console

from rig.cli.main import main
from rig.cli.reprocess_cmd import jobs, run_jobs
from rig.cli.reprocess_stages import calibrate, hdr, reconstruct
from tests.rigs import (
    CALIBRATION_CONFIG,
    CALIBRATION_SPHERES,
    CALIBRATION_TARGETS,
    calibration_scene_file,
    plan_file,
    sim_rig_file,
)

RECONSTRUCT = 'kind = "reconstruct"\nname = "bench"\n[clustering]\nmaterials = 1\n'


def make_capture(tmp: Path) -> Path:
    """One raw capture of the calibration scene, with the configs beside it."""
    rig = sim_rig_file(tmp, time_scale=100.0, scene=calibration_scene_file(tmp),
                       targets=CALIBRATION_TARGETS)
    plan = plan_file(tmp, angles=4, channels=(1, 5, 7), exposures=(0.004, 0.016),
                     parts=("intrinsics", "lights", "object"), board_poses=8,
                     extra=CALIBRATION_SPHERES)
    out = tmp / "raw"
    if main(["capture", str(rig), str(plan), "--out", str(out)]) != 0:
        raise SystemExit("bench: the capture failed")
    (tmp / "calibration.toml").write_text(CALIBRATION_CONFIG)
    (tmp / "reconstruct.toml").write_text(RECONSTRUCT)
    return out


def copies(raw: Path, prefix: str, n: int) -> list[Path]:
    """``n`` fresh copies of the raw capture."""
    out = []
    for i in range(n):
        dest = raw.parent / f"{prefix}{i}"
        shutil.copytree(raw, dest)
        out.append(dest)
    return out


def job_list(raw: Path, captures: list[Path]):
    return jobs(captures, Path("truth/object.ply"), raw.parent / "calibration.toml",
                raw.parent / "reconstruct.toml", force=True)


def on_dask(raw: Path, captures: list[Path], workers: int) -> tuple[float, float]:
    """(cluster start, reprocessing) seconds of ``captures`` on a local cluster."""
    import distributed

    todo = job_list(raw, captures)
    t0 = time.perf_counter()
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as client:
        start = time.perf_counter() - t0
        t0 = time.perf_counter()
        results = run_jobs(client, todo, Console(quiet=True))
        took = time.perf_counter() - t0
    failed = [c for c, r in results.items() if r["error"]]
    if failed:
        raise SystemExit(f"bench: {failed[0]}: {results[failed[0]]['error']}")
    return start, took


def main_bench() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--captures", type=int, default=3)
    args = parser.parse_args()
    logging.getLogger("distributed").setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory(prefix="lumirig-bench-") as tmp:
        raw = make_capture(Path(tmp))
        [single] = copies(raw, "single", 1)
        [job] = job_list(raw, [single])
        t0 = time.perf_counter()
        reconstruct(job, calibrate(job, hdr(job)))
        baseline = time.perf_counter() - t0
        print(f"single process, 1 capture (baseline): {baseline:.1f} s")
        start, took = on_dask(raw, copies(raw, "one", 1), 1)
        print(f"Dask, 1 worker, 1 capture: {took:.1f} s (cluster start {start:.1f} s apart); "
              f"overhead {100 * (took / baseline - 1):+.1f}% against the baseline (goal: "
              "under 10%)")
        rates = {}
        for workers in (1, 2):
            start, took = on_dask(raw, copies(raw, f"w{workers}_", args.captures), workers)
            rates[workers] = args.captures / took * 60
            print(f"Dask, {workers} worker(s), {args.captures} captures: {took:.1f} s, "
                  f"{rates[workers]:.2f} captures/min")
        print(f"2 workers against 1: {rates[2] / rates[1]:.2f}x throughput")


if __name__ == "__main__":
    main_bench()
