"""Tag and ChArUco corner detection with OpenCV's aruco (DICT_APRILTAG_36h11).

Pixel convention everywhere: OpenCV's, pixel centres at integer coordinates. Tag corners are
kept internally in OpenCV's order (top-left, top-right, bottom-right, bottom-left of the marker
image) and given out in the AprilTag reference implementation's order (``APRILTAG_ORDER``).

Board corners are found by OpenCV's ChArUco interpolation from the detected markers, refined
with ``cornerSubPix`` on the float image with a window that stays clear of the markers (from
the board's local scale), and kept only where the image shows a chessboard saddle there: the
two diagonal pairs of squares around the corner alike within a pair and unlike across, which
rejects corners hidden by the object, cut by the plate's edge or lost in a shadow. OpenCV
drops every corner of a view when one marker fails its board check (a tag the object cuts,
decoded with its corners astray: the bust's view at 45 deg, seed 1); the view is then tried
again without the tags the board's homography does not place within ``TAG_PLACED_PX``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibration.config import Detection as DetectionConfig
from calibration.images import DetectionImage
from calibration.targets import Target

APRILTAG_ORDER = [1, 0, 3, 2]  # OpenCV corner k of AprilTag corner i: apriltag[i] = cv[ORDER[i]]
SUBPIX_CRITERIA = (3, 100, 1e-4)  # cv2.TERM_CRITERIA_EPS | COUNT, iterations, epsilon (px)
EDGE_MATCH_PX = 3.0  # an edge-refined tag is the same tag when its centre lies this close
TAG_PLACED_PX = 3.0  # a tag whose corner lies farther from the board's homography is dropped


@dataclass(frozen=True)
class Tags:
    """Detected tags: ``ids`` (T,) and ``corners`` (T, 4, 2) px in OpenCV's corner order."""

    ids: np.ndarray
    corners: np.ndarray

    @classmethod
    def empty(cls) -> Tags:
        """No tags."""
        return cls(np.zeros(0, np.int64), np.zeros((0, 4, 2)))

    def apriltag_corners(self) -> np.ndarray:
        """Corners (T, 4, 2) in the AprilTag reference order (counter-clockwise on screen,
        starting at the tag image's top-right corner)."""
        return self.corners[:, APRILTAG_ORDER]


@dataclass(frozen=True)
class BoardCorners:
    """ChArUco corners of one target: ``ids`` (C,) OpenCV corner ids, ``uv`` (C, 2) px."""

    target: str
    ids: np.ndarray
    uv: np.ndarray

    @classmethod
    def empty(cls, target: str) -> BoardCorners:
        """No corners."""
        return cls(target, np.zeros(0, np.int64), np.zeros((0, 2)))


@dataclass(frozen=True)
class Detection:
    """Everything found in one image: ``tags`` one per id (what locates the targets),
    ``found`` every tag with ``kept`` (T,) marking those in ``tags``."""

    width: int
    height: int
    tags: Tags
    boards: dict[str, BoardCorners] = field(default_factory=dict)
    found: Tags | None = None
    kept: np.ndarray | None = None

    @property
    def every_tag(self) -> Tags:
        """Every tag found, an id repeated as often as the image shows it; ``tags`` holds the
        one per id that locates the targets (``kept`` marks them here)."""
        return self.tags if self.found is None else self.found


def detector_parameters(config: DetectionConfig):
    """OpenCV aruco detector parameters tuned for small, blurred, unevenly lit tags
    (docs/decisions/0008-plate-target.md gives the measurements behind each choice)."""
    import cv2

    p = cv2.aruco.DetectorParameters()
    p.adaptiveThreshWinSizeMin = 3
    p.adaptiveThreshWinSizeMax = config.threshold_window_max_px
    p.adaptiveThreshWinSizeStep = 10
    p.adaptiveThreshConstant = 3
    p.minMarkerPerimeterRate = config.min_perimeter_rate
    p.polygonalApproxAccuracyRate = 0.05
    p.perspectiveRemovePixelPerCell = 12
    p.perspectiveRemoveIgnoredMarginPerCell = 0.3
    p.errorCorrectionRate = 0.8
    methods = {"subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
               "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
               "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
               "none": cv2.aruco.CORNER_REFINE_NONE}
    p.cornerRefinementMethod = methods[config.corner_refinement]
    return p


def all_tags(image: DetectionImage, config: DetectionConfig) -> Tags:
    """Every 36h11 tag in ``image``, ids repeated where the image shows one id more than once
    (photos of several printed tags of one id)."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.dictionary))
    detector = cv2.aruco.ArucoDetector(dictionary, detector_parameters(config))
    corners, ids, _ = detector.detectMarkers(image.gray8)
    if ids is None or len(ids) == 0:
        return Tags.empty()
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    if config.corner_refinement == "apriltag":
        corners -= 0.5  # its corners come in the pixel-corner convention
    return Tags(ids.ravel().astype(np.int64), corners)


def kept_per_id(tags: Tags) -> np.ndarray:
    """Indices of the tags calibration keeps: one per id, the largest where an id repeats
    (a target's ids are unique, so a repeat is another print or a false detection)."""
    if len(tags.ids) == 0:
        return np.zeros(0, np.int64)
    d1 = tags.corners[:, 2] - tags.corners[:, 0]
    d2 = tags.corners[:, 3] - tags.corners[:, 1]
    area = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / 2
    order = np.lexsort((-area, tags.ids))
    return order[np.r_[True, tags.ids[order][1:] != tags.ids[order][:-1]]]


def detect_tags(image: DetectionImage, config: DetectionConfig) -> Tags:
    """The 36h11 tags of ``image`` that calibration uses: one per id (:func:`kept_per_id`)."""
    tags = all_tags(image, config)
    keep = kept_per_id(tags)
    return Tags(tags.ids[keep], tags.corners[keep])


def detect_board(image: DetectionImage, tags: Tags, target: Target,
                 config: DetectionConfig) -> BoardCorners:
    """The ChArUco corners of ``target`` that the tags in ``image`` locate and the image
    confirms (see the module docstring)."""
    import cv2

    mine = np.isin(tags.ids, target.marker_ids)
    if mine.sum() < config.min_tags_per_view:
        return BoardCorners.empty(target.name)
    detector = cv2.aruco.CharucoDetector(target.board())
    homography = _board_homography(tags, mine, target)
    corners, ids = _interpolated(detector, image, tags, mine)
    if (ids is None or len(ids) == 0) and homography is not None:
        # OpenCV drops every corner of a view when one marker fails its check (a tag the
        # object cuts, decoded with a corner off): try again without the tags the board's
        # homography does not place.
        placed = mine & _placed(tags, target, homography)
        if config.min_tags_per_view <= placed.sum() < mine.sum():
            corners, ids = _interpolated(detector, image, tags, placed)
    if ids is None or len(ids) == 0 or homography is None:
        return BoardCorners.empty(target.name)
    ids = ids.ravel().astype(np.int64)
    uv = corners.reshape(-1, 2).astype(np.float64)
    uv = _refine(image, uv, target.corners[ids, :2], homography, target)
    finite = np.isfinite(uv).all(axis=1)
    uv, ids = uv[finite], ids[finite]
    ok = _is_saddle(image, uv, target.corners[ids, :2], homography, target, config)
    return BoardCorners(target.name, ids[ok], uv[ok])


def edge_refined(image: DetectionImage, tags: Tags, config: DetectionConfig) -> Tags:
    """``tags`` with their corners moved onto the tag's edges where the AprilTag refinement
    (a line fit to each edge) finds the same tag: OpenCV's contour corners sit about 0.6 px
    inside the edges, the AprilTag ones 0.03 px (``tests/test_detect.py``)."""
    if config.corner_refinement == "apriltag" or len(tags.ids) == 0:
        return tags
    edges = all_tags(image, config.model_copy(update={"corner_refinement": "apriltag"}))
    corners = tags.corners.copy()
    if len(edges.ids):
        centres, theirs = tags.corners.mean(axis=1), edges.corners.mean(axis=1)
        dist = np.linalg.norm(centres[:, None] - theirs[None], axis=2)
        dist[tags.ids[:, None] != edges.ids[None]] = np.inf
        best = dist.argmin(axis=1)
        close = dist[np.arange(len(best)), best] < EDGE_MATCH_PX
        corners[close] = edges.corners[best[close]]
    return Tags(tags.ids, corners)


def detect(image: DetectionImage, targets: list[Target], config: DetectionConfig) -> Detection:
    """Every tag (corners on its edges), and the corners of every target located by one tag
    per id."""
    found = edge_refined(image, all_tags(image, config), config)
    keep = kept_per_id(found)
    tags = Tags(found.ids[keep], found.corners[keep])
    boards = {t.name: detect_board(image, tags, t, config) for t in targets}
    kept = np.zeros(len(found.ids), bool)
    kept[keep] = True
    return Detection(image.width, image.height, tags, boards, found, kept)


def _board_homography(tags: Tags, mine: np.ndarray, target: Target) -> np.ndarray | None:
    """Homography (3, 3) from the target plane (x, y in metres) to pixels, from its tags."""
    import cv2

    index = {int(i): k for k, i in enumerate(target.marker_ids)}
    plane = np.concatenate([target.marker_corners[index[int(i)], :, :2] for i in tags.ids[mine]])
    pixels = tags.corners[mine].reshape(-1, 2)
    h, _ = cv2.findHomography(plane, pixels, cv2.RANSAC, 3.0)
    return h


def _interpolated(detector, image: DetectionImage, tags: Tags, use: np.ndarray):
    """OpenCV's ChArUco corners (N, 1, 2) and ids (N, 1), or None, from the tags ``use``."""
    marker_corners = [c.reshape(1, 4, 2).astype(np.float32) for c in tags.corners[use]]
    marker_ids = tags.ids[use].reshape(-1, 1).astype(np.int32)
    corners, ids, _, _ = detector.detectBoard(image.gray8, markerCorners=marker_corners,
                                              markerIds=marker_ids)
    return corners, ids


def _placed(tags: Tags, target: Target, h: np.ndarray) -> np.ndarray:
    """Which tags (T,) of ``target`` have every corner within ``TAG_PLACED_PX`` of where the
    homography ``h`` puts it (tags of other targets: False)."""
    index = {int(i): k for k, i in enumerate(target.marker_ids)}
    out = np.zeros(len(tags.ids), bool)
    for t, i in enumerate(tags.ids):
        if int(i) in index:
            plane = target.marker_corners[index[int(i)], :, :2]
            out[t] = np.linalg.norm(_apply(h, plane) - tags.corners[t], axis=1).max() \
                <= TAG_PLACED_PX
    return out


def _apply(h: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = np.c_[xy, np.ones(len(xy))] @ h.T
    return p[:, :2] / p[:, 2:3]


def _refine(image: DetectionImage, uv: np.ndarray, plane: np.ndarray, h: np.ndarray,
            target: Target) -> np.ndarray:
    """cornerSubPix on the float image, each corner with the largest window that keeps a
    margin from the markers at the board's local scale there."""
    import cv2

    margin = target.corner_margin_m() / np.sqrt(2.0)
    reach = np.full(len(uv), np.inf)
    centre = _apply(h, plane)
    for dx, dy in ((margin, 0), (0, margin), (-margin, 0), (0, -margin)):
        moved = _apply(h, plane + np.array([dx, dy]))
        reach = np.minimum(reach, np.abs(moved - centre).max(axis=1))
    half = np.clip(np.floor(reach * 0.7), 2, 12).astype(int)
    out = uv.copy()
    criteria = SUBPIX_CRITERIA
    for w in np.unique(half):
        sel = half == w
        pts = uv[sel].reshape(-1, 1, 2).astype(np.float32)
        refined = cv2.cornerSubPix(image.gray, pts, (int(w), int(w)), (-1, -1), criteria)
        moved = np.linalg.norm(refined.reshape(-1, 2) - uv[sel], axis=1)
        res = refined.reshape(-1, 2).astype(np.float64)
        res[moved > w] = np.nan  # ran off to another feature
        out[sel] = res
    return out


def _is_saddle(image: DetectionImage, uv: np.ndarray, plane: np.ndarray, h: np.ndarray,
               target: Target, config: DetectionConfig) -> np.ndarray:
    """Whether the four squares around each corner read as a chessboard saddle."""
    q = 0.25 * (target.config.square_m - target.config.marker_m)  # inside the white margin
    offsets = np.array([[q, q], [-q, -q], [q, -q], [-q, q]])
    centre = _apply(h, plane)
    values = []
    for off in offsets:
        p = _apply(h, plane + off) - centre + uv
        values.append(bilinear(image.gray, p[:, 0], p[:, 1]))
    a1, a2, b1, b2 = values
    contrast = np.abs((a1 + a2) - (b1 + b2)) / 2
    alike = np.maximum(np.abs(a1 - a2), np.abs(b1 - b2))
    return (contrast > config.min_saddle_contrast) & (alike < 0.5 * contrast)


def bilinear(gray: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``gray`` (H, W) at points (``x``, ``y``) (n,) px, pixel-centre coordinates, bilinear,
    the border extended beyond the image (as scipy's ``map_coordinates(order=1,
    mode="nearest")``, whose import alone costs `calibrate detect` 0.4 s)."""
    h, w = gray.shape
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.intp), max(w - 2, 0))
    y0 = np.minimum(np.floor(y).astype(np.intp), max(h - 2, 0))
    fx, fy = x - x0, y - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    top = gray[y0, x0] * (1 - fx) + gray[y0, x1] * fx
    bottom = gray[y1, x0] * (1 - fx) + gray[y1, x1] * fx
    return top * (1 - fy) + bottom * fy
