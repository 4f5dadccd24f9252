"""Does a mesh agree with the images? Its silhouette against the object's mask in every
calibrated object view, before reconstruction trusts it.

The masks are those ``lumirig register`` wrote (``DIR/geometry``), or made afresh from the
capture's empty part; a capture without one cannot be checked, which is said, not hidden.
The mesh ``lumirig register`` wrote was checked there, against the same masks and the views
of the same calibration: its figures are taken from ``registration.json`` rather than measured
again, when the mesh's content is that file's and the calibration is the one its masks were
stamped with.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from reconstruct.camera import Camera
from reconstruct.registration import ACCEPT_INSIDE, Pose, agreement
from reconstruct.silhouette import MaskField, MeshSilhouettes
from reconstruct.visual_hull import SilhouetteView
from rig.errors import LumirigError

log = logging.getLogger("lumirig.reconstruct")
MIN_IOU = 0.95  # a mesh whose silhouette overlaps a view's mask less than this is refused
MAX_INSIDE = ACCEPT_INSIDE  # a mesh showing its inside in more of a silhouette is warned of


def _saved_masks(capture_dir: Path, names: set[str]
                 ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The masks ``lumirig register`` left in ``DIR/geometry`` for this capture, by view:
    (mask, pixels whose side the images cannot tell)."""
    import cv2

    from reconstruct.masks import UNKNOWN_GREY, UNSEEN_GREY

    doc_path = capture_dir / "geometry" / "masks.json"
    if not doc_path.is_file():
        return {}
    try:
        doc = json.loads(doc_path.read_text())
        if Path(doc["capture"]) != capture_dir.resolve():
            return {}
        views = doc["views"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    out = {}
    for name, entry in views.items():
        image = cv2.imread(str(capture_dir / "geometry" / entry["file"]), cv2.IMREAD_GRAYSCALE)
        if name in names and image is not None:
            out[name] = (image > 127, (image == UNKNOWN_GREY) | (image == UNSEEN_GREY))
    return out


def view_masks(capture_dir: Path, views: list[tuple[str, np.ndarray]]
               ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The object's mask (H, W) bool of every calibrated object view that has one, with its
    undecided pixels (H, W) bool (unknown or unseen: :mod:`reconstruct.masks`)."""
    from reconstruct.masks import hdr_pairs, view_mask

    names = {name for name, _ in views}
    saved = _saved_masks(capture_dir, names)
    if saved:
        return saved
    if not (capture_dir / "hdr" / "empty").is_dir():
        return {}
    out = {}
    for angle, pairs in hdr_pairs(capture_dir).items():
        name = f"object/a{angle:03d}"
        if name in names:
            vm = view_mask(pairs)
            out[name] = (vm.mask, vm.undecided)
    return out


def check_mesh(mesh: trimesh.Trimesh, mesh_path: Path, capture_dir: Path, camera: Camera,
               views: list[tuple[str, np.ndarray]], cal_path: Path) -> dict[str, Any]:
    """Per view IoU and contour distance (px) of ``mesh`` (object frame, metres) against the
    masks, the views posed by the calibration ``cal_path``; raises naming the worst view when
    it does not match, and says when there is nothing to check against."""
    recorded = _registered(Path(capture_dir), Path(mesh_path), Path(cal_path))
    if recorded is not None:
        return _verdict(recorded, mesh_path, "registration.json")
    masks = view_masks(Path(capture_dir), views)
    if not masks:
        log.warning("reconstruct: %s has no empty part, so the mesh is not checked against "
                    "the images", capture_dir)
        return {"checked": False, "why": "the capture has no empty part (no object masks)"}
    posed = [(name, pose) for name, pose in views if name in masks]
    sil_views = [SilhouetteView(name, pose, MaskField.of(masks[name][0], None, masks[name][1]))
                 for name, pose in posed]
    agree = agreement(MeshSilhouettes(camera, mesh), sil_views,
                      Pose(1.0, np.eye(3), np.zeros(3)), [masks[n][0] for n, _ in posed])
    return _verdict([{"name": a.name, "iou": a.iou, "contour_mean_px": a.contour_mean_px,
                      "contour_max_px": a.contour_max_px, "inside_share": a.inside_share}
                     for a in agree], mesh_path, "measured")


def _registered(capture_dir: Path, mesh_path: Path, cal_path: Path) -> list[dict] | None:
    """The per-view agreement ``lumirig register`` recorded for ``mesh_path``, when that is
    the mesh it wrote (same content) and its masks were made with ``cal_path``; else None."""
    from rig.atomic import sha256_file

    geometry = capture_dir / "geometry"
    try:
        reg = json.loads((geometry / "registration.json").read_text())
        stamp = json.loads((geometry / "masks.json").read_text()).get("stamp") or {}
        same = (reg.get("written_by") == "lumirig register" and reg.get("stamp") == stamp
                and reg.get("registered_sha256") == sha256_file(mesh_path)
                and stamp.get("calibration_sha256") == sha256_file(cal_path))
        return list(reg["views"]) if same else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _verdict(views: list[dict], mesh_path: Path, source: str) -> dict[str, Any]:
    """Refuse a mesh whose worst view overlaps its mask less than ``MIN_IOU``, warn of one
    that shows its inside; the check's record (``source``: measured, or registration.json)."""
    worst = min(views, key=lambda a: a["iou"])
    if worst["iou"] < MIN_IOU:
        raise LumirigError(
            f"{mesh_path}: does not match the images: in {worst['name']} its silhouette "
            f"overlaps the object's mask by IoU {worst['iou']:.3f} (mean contour distance "
            f"{worst['contour_mean_px']:.1f} px, needs IoU >= {MIN_IOU}); register a scan "
            "with lumirig register DIR --scan SCAN, or use the visual hull it writes")
    holed = max(views, key=lambda a: a["inside_share"])
    if holed["inside_share"] > MAX_INSIDE:
        log.warning("reconstruct: %s shows its inside through a hole in %s (%.1f%% of its "
                    "silhouette): no lumitexel there sees the object's surface; fill the "
                    "scan's holes, or register it again if it lies upside down", mesh_path,
                    holed["name"], 100 * holed["inside_share"])
    return {"checked": True, "source": source, "iou_min": worst["iou"],
            "worst_view": worst["name"], "inside_share_max": holed["inside_share"],
            "views": views}
