"""How many views a visual hull needs: volume IoU against the true object per view count.

Takes the output folder of ``lumirig demo`` and carves the hull from N views evenly spaced
around the turntable at the capture's own camera (its calibration's first object view turned
about the axis), each with the true object's silhouette drawn by the registration's
rasterizer, so that what is measured is the hull's geometric limit at one elevation, not the
masks. Prints, per N, the volume IoU with the true object, the share of the object inside the
hull and the carving time (s), beside the capture's own hull (its masks and views).

Run: .venv/bin/python bench/hull_views.py DEMO_OUT [--views 4 8 16 24 36] [--points 200000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mesh_sources import volume_overlap  # bench/, the script's own folder

from calibration import result
from reconstruct.camera import rot_z
from reconstruct.geometry import _camera
from reconstruct.silhouette import MaskField, MeshSilhouettes
from reconstruct.visual_hull import SilhouetteView, carve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("demo", type=Path, help="a lumirig demo's --out folder")
    parser.add_argument("--views", type=int, nargs="+", default=[4, 8, 16, 24, 36])
    parser.add_argument("--points", type=int, default=200_000)
    args = parser.parse_args()
    capture = args.demo / "capture"
    cal = result.load(capture / "calibration" / "calibration.json")
    camera = _camera(cal)
    true_mesh = trimesh.load(capture / "truth" / "object.ply", process=False)
    first = np.asarray(next(v for v in cal["views"] if v["part"] == "object")["cam_from_object"])
    drawn = MeshSilhouettes(camera, true_mesh)
    own = trimesh.load(capture / "geometry" / "hull.ply", process=False)
    iou, inside = volume_overlap(own, true_mesh, args.points)
    print(f"{'views':>12} {'vol IoU':>8} {'inside':>7} {'carve s':>8}")
    print(f"{'capture':>12} {iou:>8.3f} {inside:>7.4f} {'-':>8}")
    for n in args.views:
        views = []
        for k in range(n):
            cam_from_object = first @ rot_z(2 * np.pi * k / n)
            mask = drawn.mask(cam_from_object, np.eye(4))
            views.append(SilhouetteView(f"view {k}", cam_from_object, MaskField.of(mask)))
        start = time.perf_counter()
        hull = carve(views, camera, 0.001)
        seconds = time.perf_counter() - start
        iou, inside = volume_overlap(hull, true_mesh, args.points)
        print(f"{n:>12} {iou:>8.3f} {inside:>7.4f} {seconds:>8.1f}", flush=True)


if __name__ == "__main__":
    main()
