"""Reprocessing a full-scale capture: HDR merge, calibration, registration and reconstruction of
the capture of ``lumirig demo --scale full``, each stage run as the command a user runs, timed
with its peak memory.

The stages work on a copy of the demo's capture that holds its journal, its configs and its raw
files (hard links: no stage writes a raw file) and not its ``truth/``, so the run also shows that
reprocessing reads nothing the simulator alone knows. Every stage starts from nothing: the copy
has no HDR images, calibration, geometry or reconstruction yet.

Prints, per stage: wall time, the child process's peak resident memory, and the stage's time
against the baseline, named and measured in the same run: decoding every raw frame of the
capture once with rawpy (the read the HDR merge cannot avoid), in one process. Then the sum of
HDR, calibration and reconstruction (registration apart, and with it) against issue #26's goals:
under 10 minutes together, calibration under 3 minutes, peak memory under 4 GiB; and the demo's
own recorded times for the same stages beside them.

Run: .venv/bin/python bench/full_scale.py DEMO_OUT  (DEMO_OUT: a ``lumirig demo --scale full``
output folder; about 12 minutes on 2 cores, and 40 GB of free disk for the copy's
HDR images)
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._demo_out import demo_folders  # noqa: E402

GOAL_TOTAL_S = 600.0
GOAL_CALIBRATION_S = 180.0
GOAL_PEAK_MIB = 4096.0
COPIED = ("capture.json", "journal.jsonl", "configs", "raw", "log")


def raw_copy(capture: Path, into: Path) -> Path:
    """``capture``'s journal, configs and raw files under ``into``; raw files hard-linked
    where the filesystem allows."""
    dest = into / "capture"
    dest.mkdir()
    for name in COPIED:
        src = capture / name
        if not src.exists():
            continue
        if src.is_file():
            dest.joinpath(name).write_bytes(src.read_bytes())
            continue
        for path in sorted(src.rglob("*")):
            target = dest / path.relative_to(capture)
            if path.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(path, target)
            except OSError:
                target.write_bytes(path.read_bytes())
    return dest


def check_space(capture: Path, at: Path) -> None:
    """Exit unless ``at`` has room for the copy's HDR images, calibration and reconstruction:
    the demo's own ``hdr/`` and ``reconstruction/`` sizes again, or where the demo's HDR images
    are gone, 3 times its raw files (a full-scale view's EXR holds six float channels)."""
    def size(folder: Path) -> int:
        return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())

    hdr = size(capture / "hdr") if (capture / "hdr").is_dir() else int(3 * size(capture / "raw"))
    rec = size(capture / "reconstruction") if (capture / "reconstruction").is_dir() else 0
    need, free = 1.1 * (hdr + rec), shutil.disk_usage(at).free
    if free < need:
        raise SystemExit(f"bench: {at}: {free / 1e9:.1f} GB free, the reprocessing writes about "
                         f"{need / 1e9:.1f} GB; free some space first")


def decode_all(capture: Path) -> tuple[float, int]:
    """(seconds, frames): every raw file of ``capture`` decoded once, as the merge reads it."""
    from rig.hdr import read_raw

    files = sorted((capture / "raw").rglob("*.dng"))
    t0 = time.perf_counter()
    for path in files:
        read_raw(path, 1.0)
    return time.perf_counter() - t0, len(files)


def timed(args: list[str]) -> tuple[float, float]:
    """(seconds, peak resident MiB) of the command ``args`` run to its end; exits on failure.
    Its stderr goes to a file, which never fills as a pipe would while the bench waits."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        child = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(child.pid, 0)
        took = time.perf_counter() - t0
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            err.seek(0)
            tail = err.read().decode(errors="replace")[-2000:]
            raise SystemExit(f"bench: {' '.join(args)} exited {child.returncode}:\n{tail}")
    return took, usage.ru_maxrss / 1024.0


def main() -> None:
    demo, capture, _ = demo_folders(__doc__.split("\n")[0])
    metrics = json.loads((demo / "metrics.json").read_text())
    if metrics.get("scale") != "full":  # `make bench DEMO=DIR` hands every demo to every bench
        print(f"skipped: {demo / 'metrics.json'} is of a {metrics.get('scale')!r} demo; this "
              "bench reprocesses a `lumirig demo --scale full`")
        return
    scan = demo / "scan" / "scan.ply"
    lumirig = str(Path(sys.executable).parent / "lumirig")
    check_space(capture, demo.parent)
    with tempfile.TemporaryDirectory(prefix="lumirig-full-", dir=demo.parent) as tmp:
        copy = raw_copy(capture, Path(tmp))
        base_s, frames = decode_all(copy)
        print(f"baseline: decoding {frames} raw frames once (rawpy, one process): {base_s:.1f} s")
        stages = {
            "hdr": [lumirig, "hdr", str(copy)],
            "calibrate": [lumirig, "calibrate", "run", str(copy), "--config",
                          str(ROOT / "configs" / "calibration" / "default.toml")],
            "register": [lumirig, "register", str(copy), "--scan", str(scan), "--units", "mm"],
            "reconstruct": [lumirig, "reconstruct", str(copy), "--mesh",
                            str(copy / "geometry" / "registered.ply"), "--config",
                            str(ROOT / "configs" / "reconstruct" / "default.toml")],
        }
        took, peak = {}, {}
        for name, args in stages.items():
            took[name], peak[name] = timed(args)
            print(f"{name}: {took[name]:.1f} s ({took[name] / base_s:.2f}x the baseline), peak "
                  f"{peak[name]:.0f} MiB")
    recorded = metrics.get("timings_s", {})
    three = took["hdr"] + took["calibrate"] + took["reconstruct"]
    print(f"HDR + calibration + reconstruction: {three:.1f} s ({three / GOAL_TOTAL_S:.2f}x the "
          f"goal of {GOAL_TOTAL_S:.0f} s); with registration {three + took['register']:.1f} s")
    print(f"calibration: {took['calibrate']:.1f} s ({took['calibrate'] / GOAL_CALIBRATION_S:.2f}x "
          f"the goal of {GOAL_CALIBRATION_S:.0f} s)")
    print(f"peak memory: {max(peak.values()):.0f} MiB in {max(peak, key=peak.get)} "
          f"({max(peak.values()) / GOAL_PEAK_MIB:.2f}x the goal of {GOAL_PEAK_MIB:.0f} MiB)")
    print("the demo's own run of these stages: " + ", ".join(
        f"{k} {recorded[k]:.1f} s" for k in stages if recorded.get(k) is not None))


if __name__ == "__main__":
    main()
