"""Scan registration: silhouette alignment against ICP of the scan onto the visual hull.

Captures the 640x480 gourd of ``tests/geometry_scene.py`` (empty and object parts, six angles,
three LEDs; a calibration made of the truth), scans the object with the simulated scanner at a
few seeds, and registers each scan two ways from the same start (the best-scored candidate of
``reconstruct.registration.candidates``):
- baseline: point-to-point ICP of scan points onto the visual hull (a surface that no view's outline
  carves where the object is concave);
- lumirig: silhouette alignment (``reconstruct.registration.register``).
Prints time per view and in all, and each result's errors against the truth (to the nearest
symmetry of the object): rotation, translation, surface RMS.

With ``--demo DIR`` it registers a ``lumirig demo`` output's own scan instead (its capture,
calibration and hull, the scan smoothed by the jets as ``lumirig register`` does), at the
demo's scale.

Run: .venv/bin/python bench/register.py [--seeds 3] [--demo DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from calibration import result
from reconstruct.geometry import _camera, object_views
from reconstruct.registration import Pose, candidates, clean_scan, register
from reconstruct.visual_hull import carve
from sim.registration_errors import registration_errors
from sim.scanner import ScannerSettings, scan_object
from tests.geometry_scene import capture_gourd


def _icp(scan: trimesh.Trimesh, hull: trimesh.Trimesh, start: Pose,
         rounds: int = 50) -> Pose:
    """Point-to-point ICP (scale fixed) of scan points onto dense samples of the hull."""
    points = np.asarray(trimesh.sample.sample_surface(scan, 5000, seed=0)[0])
    target = np.asarray(trimesh.sample.sample_surface(hull, 200_000, seed=0)[0])
    tree = cKDTree(target)
    pose = start
    for _ in range(rounds):
        moved = pose.apply(points)
        _, i = tree.query(moved, workers=-1)
        a, b = moved - moved.mean(axis=0), target[i] - target[i].mean(axis=0)
        u, _, vt = np.linalg.svd(a.T @ b)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        t = target[i].mean(axis=0) - R @ moved.mean(axis=0)
        pose = Pose(pose.s, R @ pose.R, R @ pose.t + t)
    return pose


def _compare(label: str, scan: trimesh.Trimesh, truth: dict, hull: trimesh.Trimesh,
             views: list, masks: list, camera, true_mesh: trimesh.Trimesh) -> None:
    """Register ``scan`` (cleaned, millimetres) both ways from the same start; print a row
    for each."""
    start = candidates(scan, hull, views, camera, 0.001)[0]
    t0 = time.perf_counter()
    icp = _icp(scan, hull, start)
    t_icp = time.perf_counter() - t0
    t0 = time.perf_counter()
    reg = register(scan, hull, views, [m.mask for m in masks], camera, 0.001)
    t_sil = time.perf_counter() - t0
    for name, pose, t in (("ICP (hull)", icp, t_icp), ("silhouette", reg.pose, t_sil)):
        err = registration_errors(pose.matrix(), truth, pose.apply(np.asarray(scan.vertices)),
                                  true_mesh)
        print(f"{label:>6} {name:>11} {t / len(views):>7.2f} {t:>6.1f} "
              f"{err['rotation_err_deg']:>8.3f} {err['translation_err_mm']:>8.3f} "
              f"{err['surface_rms_mm']:>8.3f}")


def _header(views: list, camera, faces: str) -> None:
    print(f"{len(views)} views, {camera.width}x{camera.height}, scan {faces}")
    print(f"{'scan':>6} {'method':>11} {'s/view':>7} {'s':>6} {'rot deg':>8} "
          f"{'trans mm':>8} {'surf mm':>8}")


def _demo(out: Path) -> None:
    """The demo's own capture, calibration, hull and scan, the scan smoothed by its jets as
    ``lumirig register`` smooths it."""
    import json

    from reconstruct.geometry import SMOOTH_ROUNDS
    from reconstruct.jet_fit import jet_smoothed

    capture = out / "capture"
    cal = result.load(capture / "calibration" / "calibration.json")
    camera = _camera(cal)
    views, masks = object_views(capture, cal)
    hull = trimesh.load(capture / "geometry" / "hull.ply", process=False)
    true_mesh = trimesh.load(capture / "truth" / "object.ply", process=False)
    raw = trimesh.load(out / "scan" / "scan.ply")
    scan = jet_smoothed(clean_scan(raw)[0], SMOOTH_ROUNDS)
    _header(views, camera, f"{len(raw.faces)} faces")
    truth = json.loads((capture / "truth" / "scan.json").read_text())
    _compare("demo", scan, truth, hull, views, masks, camera, true_mesh)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--demo", type=Path, help="a lumirig demo output (any scale): "
                        "register its scan instead of the 640x480 scene's")
    args = parser.parse_args()
    if args.demo is not None:
        _demo(args.demo)
        return
    with tempfile.TemporaryDirectory(prefix="lumirig-bench-register-") as tmp:
        capture = capture_gourd(Path(tmp))
        cal = result.load(capture / "calibration" / "calibration.json")
        camera = _camera(cal)
        views, masks = object_views(capture, cal)
        hull = carve(views, camera, 0.001)
        true_mesh = trimesh.load(capture / "truth" / "object.ply", process=False)
        _header(views, camera, f"{ScannerSettings().voxel_mm} mm grid")
        for seed in range(args.seeds):
            scan = scan_object(true_mesh, ScannerSettings(), seed)
            _compare(str(seed), clean_scan(scan.mesh)[0], scan.truth(), hull, views, masks,
                     camera, true_mesh)


if __name__ == "__main__":
    main()
