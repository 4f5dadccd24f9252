"""Deliberately hard photographs of AprilTags, with the true corner positions.

A sheet of 36h11 tags is warped by a strong perspective so that tags come out about 30 px
wide, lit by a gradient with a dark corner, blurred, given shot and read noise and saved as a
low-quality JPEG: what a phone photo of a print on a bench looks like.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

TAG_CELLS = 8
SHEET_TAGS = (6, 4)
PX_PER_CELL = 12


@dataclass(frozen=True)
class HardImage:
    """``image`` (H, W) uint8 as decoded from the JPEG, ``ids`` (T,) of the tags on it and
    ``corners`` (T, 4, 2) their true corners in OpenCV's order and pixel convention."""

    image: np.ndarray
    ids: np.ndarray
    corners: np.ndarray


def sheet(first_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A white sheet with a grid of tags: image (uint8), ids (T,), corners (T, 4, 2) in sheet
    pixels (edges of the black border, pixel-centre convention)."""
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    side = TAG_CELLS * PX_PER_CELL
    gap = side // 2
    nx, ny = SHEET_TAGS
    img = np.full((ny * (side + gap) + gap, nx * (side + gap) + gap), 255, np.uint8)
    ids, corners = [], []
    for j in range(ny):
        for i in range(nx):
            tag = first_id + j * nx + i
            x0, y0 = gap + i * (side + gap), gap + j * (side + gap)
            img[y0:y0 + side, x0:x0 + side] = cv2.aruco.generateImageMarker(d, tag, side, 1)
            ids.append(tag)
            e0, e1 = x0 - 0.5, x0 + side - 0.5
            f0, f1 = y0 - 0.5, y0 + side - 0.5
            corners.append([[e0, f0], [e1, f0], [e1, f1], [e0, f1]])
    return img, np.array(ids), np.array(corners, dtype=np.float64)


def hard_image(seed: int, size: tuple[int, int] = (640, 480)) -> HardImage:
    """One hard photograph (seeded)."""
    rng = np.random.default_rng(seed)
    src, ids, corners = sheet(first_id=int(rng.integers(0, 500)))
    w, h = size
    hs, ws = src.shape
    # Perspective: the sheet's far edge shrinks, tags end up 25-45 px wide.
    width = rng.uniform(0.45, 0.6) * w
    far = width * rng.uniform(0.55, 0.75)
    top = rng.uniform(0.1, 0.2) * h
    bottom = top + width * hs / ws * rng.uniform(0.55, 0.8)
    cx = w / 2 + rng.uniform(-0.1, 0.1) * w
    skew = rng.uniform(-0.08, 0.08) * w
    dst = np.array([[cx - far / 2 + skew, top], [cx + far / 2 + skew, top],
                    [cx + width / 2, bottom], [cx - width / 2, bottom]], np.float32)
    src_quad = np.array([[-0.5, -0.5], [ws - 0.5, -0.5], [ws - 0.5, hs - 0.5], [-0.5, hs - 0.5]],
                        np.float32)
    H = cv2.getPerspectiveTransform(src_quad, dst)
    # Render at 4x and average down so edges are antialiased like optics would.
    S = np.array([[4.0, 0, 1.5], [0, 4.0, 1.5], [0, 0, 1]]) @ H
    big = cv2.warpPerspective(src.astype(np.float32) / 255, S, (4 * w, 4 * h),
                              flags=cv2.INTER_LINEAR, borderValue=0.55)
    img = big.reshape(h, 4, w, 4).mean(axis=(1, 3))
    yy, xx = np.mgrid[0:h, 0:w] / max(w, h)
    gx, gy = rng.uniform(-1, 1, 2)
    light = 0.25 + 0.75 * np.clip(0.6 + gx * (xx - 0.5) + gy * (yy - 0.5), 0.05, 1.0)
    img = img * light
    img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.6, 1.1))
    electrons = rng.poisson(img * 900.0) + rng.normal(0, 6.0, img.shape)
    img = np.clip(electrons / 900.0, 0, 1) ** (1 / 2.2)
    ok, buf = cv2.imencode(".jpg", np.rint(img * 255).astype(np.uint8),
                           [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(40, 70))])
    assert ok
    decoded = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
    pts = cv2.perspectiveTransform(corners.reshape(-1, 1, 2).astype(np.float64), H)
    return HardImage(decoded, ids, pts.reshape(-1, 4, 2))
