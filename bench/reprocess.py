"""Reprocessing on Dask: throughput with 1 and 2 local workers, and the Dask path's overhead
against the single-process path on one capture.

Captures: the 640x480 calibration scene of the tests (8 board poses; 4 angles x 3 LEDs of
the spheres and of the object), captured once through the simulated rig and copied. Every
run redoes every stage (``force``): HDR merge, calibration, reconstruction.

Prints:
- baseline: the single-process path (the functions ``lumirig hdr``, ``calibrate`` and
  ``reconstruct`` call, in this process, which starts as cold as a worker) on N captures one
  after another, with each capture's stage times;
- the Dask path (``lumirig reprocess``'s local cluster) on N copies with 1 and with 2 workers:
  time, captures per minute, the first capture's stage times (a worker's cold start); the
  cluster's start is timed apart;
- the overhead of the Dask path with one worker against the baseline (goal: under 10%) and
  the throughput of 2 workers against 1.

Run: .venv/bin/python bench/reprocess.py [--captures N]
"""

from __future__ import annotations

import argparse
import logging
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rich.console import Console

from calibration import calibrate as calibration
from reconstruct.reconstruction import run
from rig.cli.capture_cmd import merge_capture
from rig.cli.reprocess_cmd import cluster_client, jobs, run_jobs
from tests.rigs import calibration_session

RECONSTRUCT = 'kind = "reconstruct"\nname = "bench"\n[clustering]\nmaterials = 1\n'


def make_capture(tmp: Path) -> Path:
    """One raw capture of the calibration scene, with the configs beside it."""
    rig, plan = calibration_session(tmp)
    out = tmp / "raw"
    # In a process of its own: this one then starts as cold as a worker (no OpenGL context,
    # no imports of the stages yet).
    lumirig = Path(sys.executable).parent / "lumirig"
    subprocess.run([str(lumirig), "capture", str(rig), str(plan), "--out", str(out)],
                   check=True, stdout=subprocess.DEVNULL)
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


def on_dask(raw: Path, captures: list[Path],
            workers: int) -> tuple[float, float, dict[str, float]]:
    """(cluster start, reprocessing) seconds of ``captures`` on a local cluster, and the
    first capture's seconds per stage."""
    todo = job_list(raw, captures)
    t0 = time.perf_counter()
    with cluster_client(None, workers) as client:  # the command's own local cluster
        start = time.perf_counter() - t0
        t0 = time.perf_counter()
        results = run_jobs(client, todo, Console(quiet=True))
        took = time.perf_counter() - t0
    failed = [c for c, r in results.items() if r["error"]]
    if failed:
        raise SystemExit(f"bench: {failed[0]}: {results[failed[0]]['error']}")
    first = results[str(todo[0].capture)]["stages"]
    return start, took, {k: first[k]["seconds"] for k in ("hdr", "calibrate", "reconstruct")}


def single_process(job) -> dict[str, float]:
    """What ``lumirig hdr``, ``calibrate`` and ``reconstruct`` run, in this process; seconds
    per stage."""
    times = {}
    t0 = time.perf_counter()
    merge_capture(job.capture, force=True).raise_failures()
    times["hdr"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    calibration.run(job.calibration, job.capture, force=True)
    times["calibrate"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    run(job.reconstruct, job.capture, job.mesh, force=True)
    times["reconstruct"] = time.perf_counter() - t0
    return times


def stages(times: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:.1f} s" for k, v in times.items())


def main_bench() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--captures", type=int, default=3)
    args = parser.parse_args()
    logging.getLogger("distributed").setLevel(logging.ERROR)
    with tempfile.TemporaryDirectory(prefix="lumirig-bench-") as tmp:
        raw = make_capture(Path(tmp))
        n = args.captures
        t0 = time.perf_counter()
        for k, job in enumerate(job_list(raw, copies(raw, "single", n))):
            times = single_process(job)
            print(f"  single process, capture {k + 1}: {stages(times)}")
        baseline = time.perf_counter() - t0
        print(f"single process (baseline), {n} captures one after another: {baseline:.1f} s")
        took = {}
        for workers in (1, 2):
            start, took[workers], times = on_dask(raw, copies(raw, f"w{workers}_", n), workers)
            print(f"Dask, {workers} worker(s), {n} captures: {took[workers]:.1f} s, "
                  f"{n / took[workers] * 60:.2f} captures/min (cluster start {start:.1f} s "
                  f"apart; first capture: {stages(times)})")
        print(f"overhead of the Dask path (1 worker) against the baseline: "
              f"{100 * (took[1] / baseline - 1):+.1f}% (goal: under 10%); 2 workers against 1: "
              f"{took[1] / took[2]:.2f}x throughput")

if __name__ == "__main__":
    main_bench()
