"""The geometry stage, between calibration and reconstruction: the object's masks in every
object view, its visual hull, and a scan registered to the calibrated views by silhouettes.

Reads ``DIR/hdr/object`` and ``DIR/hdr/empty`` (the plate without the object) and
``DIR/calibration/calibration.json``; writes into OUT (default ``DIR/geometry``, formats in
``docs/formats.md``): ``masks/<view>.png`` with ``masks.json``, ``hull.ply``, and with a scan
``registered.ply`` and ``registration.json``, plus ``overlays/<view>.png`` (the mask's border
and the mesh's silhouette over the image). ``mesh`` in the returned outputs is what
reconstruction should use: the registered scan, or the hull when there is none.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from calibration import result
from reconstruct.camera import Camera
from reconstruct.jet_fit import jet_smoothed
from reconstruct.masks import UNKNOWN_GREY, UNSEEN_GREY, ViewMask, hdr_pairs, view_mask
from reconstruct.mesh_check import MIN_IOU
from reconstruct.reconstruction import load_mesh
from reconstruct.registration import (
    SCAN_ACCURACY_M,
    UNITS,
    Pose,
    Registration,
    ViewAgreement,
    clean_scan,
    register,
)
from reconstruct.silhouette import MaskField, MeshSilhouettes
from reconstruct.visual_hull import SilhouetteView, carve
from rig import __version__
from rig.atomic import sha256_file, write_atomic
from rig.errors import LumirigError
from rig.lock_file import directory_lock

FORMAT_VERSION = 1
MIN_VIEWS = 3
SMOOTH_ROUNDS = 3
WRITTEN = ("masks.json", "hull.ply", "registered.ply", "registration.json")


@dataclass(frozen=True)
class GeometryOutputs:
    """What the stage wrote: the folder, the mesh reconstruction should use, the
    registration (None without a scan), the masks' summary per view, and whether all of it
    was found up to date."""

    out: Path
    mesh: Path
    registration: Registration | None
    masks: dict[str, dict[str, Any]]
    up_to_date: bool = False


def _camera(cal: dict[str, Any]) -> Camera:
    K, dist = result.camera_matrices(cal)
    return Camera(K, dist, int(cal["camera"]["width"]), int(cal["camera"]["height"]))


def _guard(out: Path) -> None:
    """Refuse an OUT holding files of these names that this stage did not write."""
    stamp = out / "masks.json"
    ours = stamp.is_file() and _json(stamp).get("written_by") == "lumirig register"
    for name in WRITTEN:
        if (out / name).exists() and not ours:
            raise LumirigError(f"{out / name}: exists and was not written by lumirig register; "
                               "choose another --out (lumirig never replaces files it did not "
                               "create)")


def _json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def object_views(capture_dir: Path, cal: dict[str, Any]) -> tuple[list[SilhouetteView],
                                                                 list[ViewMask]]:
    """The masks of every calibrated object view that has an empty view beside it."""
    poses = result.view_poses(cal)
    views, masks = [], []
    for angle, pairs in sorted(hdr_pairs(capture_dir).items()):
        name = f"object/a{angle:03d}"
        if name not in poses:
            continue
        vm = view_mask(pairs)
        views.append(SilhouetteView(name, poses[name],
                                    MaskField.of(vm.mask, vm.coverage_sigma, vm.undecided)))
        masks.append(vm)
    if len(views) < MIN_VIEWS:
        raise LumirigError(f"{capture_dir}: {len(views)} object views have a mask and a pose; "
                           f"the geometry needs at least {MIN_VIEWS}")
    empty = [v.name for v, m in zip(views, masks, strict=True) if not m.mask.any()]
    if empty:
        raise LumirigError(f"{capture_dir / 'hdr' / empty[0]}: the object's mask is empty "
                           "(no pixel differs from the empty plate): was the object on the "
                           "plate, and the empty part shot without it?")
    return views, masks


def _stamp(capture_dir: Path, cal_path: Path, scan_path: Path | None, units: str,
           voxel_m: float, smooth_rounds: int, scan_accuracy_m: float) -> dict[str, Any]:
    """Everything the stage's outputs depend on: the object and empty HDR views (name, size,
    modification time), the calibration's and the scan's content, the settings, the
    software version. Not calibration's ``inputs_digest``: that needs the capture's journal,
    and the stage runs on HDR views and a calibration alone."""
    hdr = capture_dir / "hdr"
    views = sorted([str(p.relative_to(hdr)), p.stat().st_size, p.stat().st_mtime_ns]
                   for part in ("object", "empty") for p in (hdr / part).glob("*.exr"))
    return {"hdr_views": views, "calibration_sha256": sha256_file(cal_path),
            "scan_sha256": None if scan_path is None else sha256_file(Path(scan_path)),
            "units": units if scan_path is not None else None, "voxel_m": voxel_m,
            "smooth_rounds": smooth_rounds,
            "scan_accuracy_m": scan_accuracy_m if scan_path is not None else None,
            "software": {"lumirig": __version__}}


def _up_to_date(out: Path, stamp: dict[str, Any], scan: bool) -> GeometryOutputs | None:
    """The outputs of an earlier run with the same stamp, when every one is still there."""
    meta = _json(out / "masks.json")
    if meta.get("stamp") != stamp or not (out / "hull.ply").is_file() or not all(
            (out / v.get("file", "")).is_file() for v in meta.get("views", {}).values()):
        return None
    if not scan:
        return GeometryOutputs(out, out / "hull.ply", None, meta["views"], True)
    doc = _json(out / "registration.json")
    if doc.get("stamp") != stamp or not (out / "registered.ply").is_file():
        return None
    return GeometryOutputs(out, out / "registered.ply", registration_of(doc), meta["views"],
                           True)


def registration_of(doc: dict[str, Any]) -> Registration:
    """The registration a ``registration.json`` records."""
    m = np.asarray(doc["object_from_scan"], dtype=np.float64)
    s = float(doc["scale_m_per_unit"])
    std = doc["std"]
    return Registration(
        Pose(s, m[:3, :3] / s, m[:3, 3]), np.asarray(std["rotation_deg"]),
        np.asarray(std["translation_mm"]), std["scale_rel"],
        [ViewAgreement(v["name"], v["iou"], v["contour_mean_px"], v["contour_max_px"],
                       v["inside_share"]) for v in doc["views"]],
        float(doc["residual_rms_px"]), int(doc["outline_points"]),
        float(doc["scan_accuracy_mm"]))


def run(capture_dir: Path, scan_path: Path | None = None, units: str = "auto",
        out: Path | None = None, voxel_m: float = 0.001,
        calibration_path: Path | None = None,
        smooth_rounds: int = SMOOTH_ROUNDS, force: bool = False,
        scan_accuracy_m: float = SCAN_ACCURACY_M) -> GeometryOutputs:
    """Masks, visual hull and (with ``scan_path``) the registered scan of a capture.
    ``units``: the scan's length unit (a key of ``UNITS``) or ``"auto"`` to estimate its
    scale from the silhouettes; ``smooth_rounds``: rounds of jet fitting of the hull and of
    the scan before it is registered (:mod:`reconstruct.jet_fit`; 0: as carved and scanned,
    normals from the faces); ``scan_accuracy_m``: the scanner's accuracy (metres), part of
    the registration's standard deviations. Outputs whose inputs and settings have not
    changed since they were written are kept (``force`` redoes them); OUT is locked while
    the stage runs."""
    capture_dir = Path(capture_dir)
    if units != "auto" and units not in UNITS:
        raise LumirigError(f"--units: expected auto or one of {sorted(UNITS)}, found {units!r}")
    if not 0 <= scan_accuracy_m <= 0.01:
        raise LumirigError(f"--scan-accuracy-mm: expected 0 to 10 mm, found "
                           f"{scan_accuracy_m * 1000:g}")
    out = Path(out or capture_dir / "geometry")
    if out.exists() and not out.is_dir():
        raise LumirigError(f"{out}: exists and is not a folder")
    cal_path = Path(calibration_path or capture_dir / "calibration" / "calibration.json")
    cal = result.load(cal_path)
    camera = _camera(cal)
    scan = load_mesh(scan_path) if scan_path is not None else None
    if scan is not None:
        scan.merge_vertices()  # an STL repeats every vertex: pieces are found on shared ones
    _guard(out)
    stamp = _stamp(capture_dir, cal_path, scan_path, units, voxel_m, smooth_rounds,
                   scan_accuracy_m)
    if not force and (kept := _up_to_date(out, stamp, scan is not None)) is not None:
        return kept
    out.mkdir(parents=True, exist_ok=True)
    with directory_lock(out, "register"):
        return _run(capture_dir, cal_path, cal, camera, scan, scan_path, units, out, voxel_m,
                    smooth_rounds, scan_accuracy_m, stamp)


def _run(capture_dir: Path, cal_path: Path, cal: dict[str, Any], camera: Camera,
         scan: trimesh.Trimesh | None, scan_path: Path | None, units: str, out: Path,
         voxel_m: float, smooth_rounds: int, scan_accuracy_m: float,
         stamp: dict[str, Any]) -> GeometryOutputs:
    """The stage proper, OUT locked. ``masks.json`` gets the stamp once everything else is
    written: an interrupted or refused run is redone."""
    views, masks = object_views(capture_dir, cal)
    (out / "masks").mkdir(parents=True, exist_ok=True)
    summary = _write_masks(out, views, masks)
    hull = jet_smoothed(carve(views, camera, voxel_m), smooth_rounds)
    write_atomic(out / "hull.ply", hull.export(file_type="ply"))
    meta = {"format_version": FORMAT_VERSION, "written_by": "lumirig register",
            "software": {"lumirig": __version__}, "capture": str(capture_dir.resolve()),
            "calibration": str(cal_path.resolve()), "voxel_m": voxel_m, "views": summary,
            "hull": {"faces": len(hull.faces), "volume_m3": float(hull.volume),
                     "watertight": bool(hull.is_watertight)}}
    write_atomic(out / "masks.json", json.dumps(meta, indent=1).encode() + b"\n")
    registration = None
    mesh_path = out / "hull.ply"
    shown = hull
    if scan is not None:
        cleaned, strays = clean_scan(scan)
        smoothed = jet_smoothed(cleaned, smooth_rounds)
        scale = None if units == "auto" else UNITS[units]
        registration = register(smoothed, hull, views, [m.mask for m in masks], camera, scale,
                                scan_accuracy_m)
        worst = min(registration.views, key=lambda a: a.iou)
        if worst.iou < MIN_IOU:
            raise LumirigError(f"{scan_path}: the scan does not match the images: its best "
                               f"pose leaves {worst.name} at IoU {worst.iou:.3f} with its mask "
                               f"(mean contour distance {worst.contour_mean_px:.1f} px); is it "
                               "a scan of this object?")
        registered = trimesh.Trimesh(
            registration.pose.apply(np.asarray(smoothed.vertices)), np.asarray(smoothed.faces),
            vertex_normals=np.asarray(smoothed.vertex_normals) @ registration.pose.R.T,
            process=False)
        mesh_path = out / "registered.ply"
        digest = write_atomic(mesh_path, registered.export(file_type="ply"))
        doc = {**_registration_doc(registration, scan_path, units, strays, len(scan.faces)),
               "registered_sha256": digest}
        write_atomic(out / "registration.json", json.dumps(
            {**doc, "stamp": stamp}, indent=1).encode() + b"\n")
        shown = smoothed
    _overlays(out, capture_dir, camera, views, masks, shown,
              registration.pose.matrix() if registration is not None else np.eye(4))
    write_atomic(out / "masks.json", json.dumps({**meta, "stamp": stamp},
                                                indent=1).encode() + b"\n")
    return GeometryOutputs(out, mesh_path, registration, summary)


def _write_masks(out: Path, views: list[SilhouetteView], masks: list[ViewMask]
                 ) -> dict[str, dict[str, Any]]:
    import cv2

    summary = {}
    for view, vm in zip(views, masks, strict=True):
        name = view.name.replace("/", "_")
        grey = np.where(vm.unknown, UNKNOWN_GREY,
                        np.where(vm.unseen, UNSEEN_GREY, vm.mask.astype(np.uint8) * 255))
        ok, png = cv2.imencode(".png", grey.astype(np.uint8))
        assert ok
        write_atomic(out / "masks" / f"{name}.png", png.tobytes())
        summary[view.name] = {"file": f"masks/{name}.png", "lights": vm.lights,
                              "area_frac": vm.area_frac,
                              "unknown_frac": float(vm.unknown.mean()),
                              "unseen_frac": float(vm.unseen.mean())}
    return summary


def _registration_doc(reg: Registration, scan_path: Path, units: str, strays: int,
                      faces: int) -> dict[str, Any]:
    pose = reg.pose
    nearest = min(UNITS, key=lambda k: abs(np.log(pose.s / UNITS[k])))
    return {
        "format_version": FORMAT_VERSION, "written_by": "lumirig register",
        "software": {"lumirig": __version__}, "scan": str(Path(scan_path).resolve()),
        "units": units, "units_nearest": nearest,
        "object_from_scan": pose.matrix().tolist(),
        "scale_m_per_unit": pose.s,
        "std": {"rotation_deg": reg.rotation_std_deg.tolist(),
                "translation_mm": reg.translation_std_mm.tolist(),
                "scale_rel": reg.scale_std_rel},
        "scan_accuracy_mm": reg.scan_accuracy_mm,
        "residual_rms_px": reg.rms_px, "outline_points": reg.points,
        "scan_faces": faces, "stray_faces_removed": strays,
        "views": [{"name": a.name, "iou": a.iou, "contour_mean_px": a.contour_mean_px,
                   "contour_max_px": a.contour_max_px, "inside_share": a.inside_share}
                  for a in reg.views],
    }


def _overlays(out: Path, capture_dir: Path, camera: Camera, views: list[SilhouetteView],
              masks: list[ViewMask], mesh: trimesh.Trimesh, object_from_mesh: np.ndarray) -> None:
    """Per view, the object image (its first LED, tone-mapped) with the mask's border in
    green and the mesh's silhouette border in magenta."""
    import cv2
    from scipy import ndimage

    from rig.exr import read_exr

    silhouettes = MeshSilhouettes(camera, mesh)
    (out / "overlays").mkdir(parents=True, exist_ok=True)
    for view, vm in zip(views, masks, strict=True):
        angle = view.name.split("/a")[1]
        rgb = read_exr(capture_dir / "hdr" / "object" / f"a{angle}_l{vm.lights[0]:02d}.exr")[0][
            "RGB"]
        grey = rgb.mean(axis=2)
        grey = np.clip(grey / max(float(np.percentile(grey, 99.5)), 1e-12), 0, 1) ** (1 / 2.2)
        image = np.repeat((grey * 255).astype(np.uint8)[..., None], 3, axis=2)
        drawn = silhouettes.mask(view.cam_from_object, object_from_mesh)
        for mask, colour in ((vm.mask, (0, 255, 0)), (drawn, (255, 0, 255))):
            border = mask & ~ndimage.binary_erosion(mask)
            image[border] = colour
        ok, png = cv2.imencode(".png", image)
        assert ok
        write_atomic(out / "overlays" / f"{view.name.replace('/', '_')}.png", png.tobytes())
