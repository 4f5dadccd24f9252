"""Cross-check of the tag-based poses with COLMAP's features (pycolmap, CPU): the one module
that talks to pycolmap.

SIFT features (pycolmap) of each turntable view, masked to the plate and the space above it
(a static background would match itself and break the check), matched between views at most
``max_step_deg`` apart (mutual nearest neighbours with Lowe's ratio test) and chained into
tracks. Tracks are triangulated with the calibrated poses (pycolmap's multi-view
triangulation) and kept where they reproject within ``max_error_px``; the survivors are the
sparse object and plate points. Then every view's pose is estimated again from the points
triangulated without it (PnP with RANSAC), and its difference from the tag-based pose is the
disagreement reported per view: features that the tags never saw, an independent estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from calibration.images import DetectionImage
from calibration.projection import bearings, project, rays

RATIO = 0.8
MIN_TRACK_POINTS = 12


@dataclass(frozen=True)
class CrossCheck:
    """Per view: the rotation (deg) and camera-centre (m) differences between the pose from
    features and the tag-based one (NaN where too few points); the sparse points (P, 3) in the
    object frame with their track lengths; the reprojection RMS (px) of the tracks under the
    tag-based poses; matches and tracks counted."""

    views: list[str]
    rotation_diff_deg: np.ndarray
    centre_diff_m: np.ndarray
    points_object_m: np.ndarray
    track_length: np.ndarray
    reprojection_rms_px: float
    matches: int
    tracks: int


def _mask(pose: np.ndarray, K: np.ndarray, dist: np.ndarray, uv: np.ndarray, radius: float,
          height: float) -> np.ndarray:
    """Keypoints whose ray meets the cylinder over the plate (radius, z in [0, height])."""
    directions = rays(uv, K, dist) @ pose[:3, :3]
    o = -pose[:3, :3].T @ pose[:3, 3]
    a = directions[:, 0] ** 2 + directions[:, 1] ** 2
    b = 2 * (o[0] * directions[:, 0] + o[1] * directions[:, 1])
    c = o[0] ** 2 + o[1] ** 2 - radius**2
    disc = b**2 - 4 * a * c
    ok = disc > 0
    root = np.sqrt(np.maximum(disc, 0))
    t0, t1 = (-b - root) / (2 * a), (-b + root) / (2 * a)
    z0, z1 = o[2] + t0 * directions[:, 2], o[2] + t1 * directions[:, 2]
    zmin, zmax = np.minimum(z0, z1), np.maximum(z0, z1)
    return ok & (zmax >= 0) & (zmin <= height)


def _match(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Mutual nearest neighbours passing the ratio test: (M, 2) index pairs."""
    if len(d0) < 2 or len(d1) < 2:
        return np.zeros((0, 2), np.int64)
    sim = d0 @ d1.T
    nn = sim.argmax(axis=1)
    part = np.partition(-sim, 1, axis=1)
    best, second = -part[:, 0], -part[:, 1]
    dist1 = np.sqrt(np.maximum(2 - 2 * best, 0))
    dist2 = np.sqrt(np.maximum(2 - 2 * second, 0))
    mutual = sim.argmax(axis=0)[nn] == np.arange(len(nn))
    keep = mutual & (dist1 < RATIO * dist2)
    return np.c_[np.nonzero(keep)[0], nn[keep]]


def cross_check(names: list[str], angles_deg: list[float], images: list[DetectionImage],
                poses: list[np.ndarray], K: np.ndarray, dist: np.ndarray, plate_radius_m: float,
                height_m: float, max_step_deg: float = 30.0,
                max_error_px: float = 2.0) -> CrossCheck | None:
    """The cross-check of views with tag-based ``poses`` (cam_from_object 4x4); None when
    no two views are within ``max_step_deg`` of each other."""
    import cv2
    import pycolmap

    extractor = pycolmap.FeatureExtractor.create()
    keypoints, descriptors = [], []
    for image, pose in zip(images, poses, strict=True):
        k, d = extractor.extract_from_float32_array(
            np.ascontiguousarray(image.gray, dtype=np.float32))
        # COLMAP puts pixel centres at +0.5.
        uv = np.asarray(pycolmap.keypoints_to_matrix(k), dtype=np.float64)[:, :2] - 0.5
        desc = np.array(d.to_float().data, dtype=np.float32)
        desc /= np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)
        keep = _mask(pose, K, dist, uv, plate_radius_m, height_m)
        keypoints.append(uv[keep])
        descriptors.append(desc[keep])
    offsets = np.cumsum([0, *[len(k) for k in keypoints]])
    edges = []
    order = np.argsort(angles_deg)
    for a, b in zip(order, np.roll(order, -1), strict=True):
        step = (angles_deg[b] - angles_deg[a]) % 360.0
        if a == b or step > max_step_deg:
            continue
        m = _match(descriptors[a], descriptors[b])
        edges.append(np.c_[m[:, 0] + offsets[a], m[:, 1] + offsets[b]])
    if not edges:
        return None
    pairs = np.concatenate(edges)
    n = int(offsets[-1])
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    view_of = np.repeat(np.arange(len(images)), np.diff(offsets))
    used = np.zeros(n, bool)
    used[pairs.ravel()] = True
    nodes = np.nonzero(used)[0]
    tracks: dict[int, list[int]] = {}
    for node in nodes:
        tracks.setdefault(int(label[node]), []).append(int(node))
    good = [t for t in tracks.values() if len({view_of[x] for x in t}) == len(t) >= 2]
    uv_all = np.concatenate(keypoints)
    rays_all = np.concatenate([bearings(k, K, dist) for k in keypoints])
    cams = [p[:3, :] for p in poses]

    def triangulate(track: list[int], skip: int = -1) -> np.ndarray | None:
        members = [x for x in track if view_of[x] != skip]
        if len(members) < 2:
            return None
        point = pycolmap.triangulate_multi_view_point([cams[view_of[x]] for x in members],
                                                      rays_all[members])
        return None if point is None else np.asarray(point).ravel()

    points, lengths, kept, errors = [], [], [], []
    for track in good:
        p = triangulate(track)
        if p is None:
            continue
        err = [np.linalg.norm(project(poses[view_of[x]][:3, :3] @ p + poses[view_of[x]][:3, 3],
                                      K, dist)[0] - uv_all[x]) for x in track]
        if max(err) <= max_error_px:
            points.append(p)
            lengths.append(len(track))
            kept.append(track)
            errors += err
    rot = np.full(len(images), np.nan)
    centre = np.full(len(images), np.nan)
    for v in range(len(images)):
        obj, img = [], []
        for track in kept:
            mine = [x for x in track if view_of[x] == v]
            if not mine or len(track) < 3:
                continue
            p = triangulate(track, skip=v)
            if p is not None:
                obj.append(p)
                img.append(uv_all[mine[0]])
        if len(obj) < MIN_TRACK_POINTS:
            continue
        ok, rvec, tvec, _ = cv2.solvePnPRansac(np.asarray(obj), np.asarray(img), K, dist,
                                               reprojectionError=max_error_px)
        if not ok:
            continue
        R = cv2.Rodrigues(rvec)[0]
        dR = R @ poses[v][:3, :3].T
        rot[v] = np.degrees(np.linalg.norm(cv2.Rodrigues(dR)[0]))
        centre[v] = np.linalg.norm(-R.T @ tvec.ravel() + poses[v][:3, :3].T @ poses[v][:3, 3])
    return CrossCheck(names, rot, centre, np.asarray(points).reshape(-1, 3),
                      np.asarray(lengths, dtype=np.int64),
                      float(np.sqrt(np.mean(np.square(errors)))) if errors else float("nan"),
                      len(pairs), len(kept))
