"""The true material map beside the recovered one, seen through a calibrated view.

Evaluation only: every pixel on the reconstructed mesh takes the true region at its surface
point and the material its nearest lumitexel's cluster maps to (the majority mapping of
:func:`sim.reconstruction_errors.cluster_errors`), in one colour per material; a third panel
marks the pixels where they differ.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.picture import png_bytes
from rig.atomic import write_atomic
from sim.svbrdf import MaterialField

COLOURS = np.array([[200, 200, 200], [40, 90, 220], [230, 60, 40], [60, 190, 80],
                    [240, 200, 40], [150, 70, 200], [40, 200, 210], [250, 140, 30]], np.uint8)


def material_maps(source, view: str, mapping: np.ndarray, field: MaterialField
                  ) -> tuple[np.ndarray, np.ndarray, float]:
    """True and recovered material maps (H, W, 3) uint8 of view ``view`` (``object/aAAA``)
    of a loaded reconstruction ``source`` (:class:`reconstruct.relit_views.Relightable`),
    with each cluster's material ``mapping`` (C,); and the share of the view's object pixels
    whose two materials agree."""
    pixel, point, _ = source.surface_hits(view)
    _, label = source.rec.nearest(point)
    known = label >= 0
    recovered = np.where(known, np.asarray(mapping)[np.maximum(label, 0)], -1)
    true = field.region(point)
    h, w = source.rays.camera.height, source.rays.camera.width
    maps = []
    for values in (true, recovered):
        image = np.zeros((h * w, 3), dtype=np.uint8)
        image[pixel[values >= 0]] = COLOURS[values[values >= 0] % len(COLOURS)]
        maps.append(image.reshape(h, w, 3))
    agree = float(np.mean(true[known] == recovered[known])) if known.any() else 0.0
    return maps[0], maps[1], agree


def write_material_maps(source, view: str, mapping: np.ndarray, field: MaterialField,
                        path: Path) -> float:
    """PNG at ``path``: true | recovered | differing pixels (white), cropped to the object;
    returns the agreeing share (as :func:`material_maps`)."""
    true, recovered, agree = material_maps(source, view, mapping, field)
    on = true.any(axis=2)
    differ = (np.any(true != recovered, axis=2) & on)[..., None] * np.uint8(255)
    rows, cols = np.nonzero(on)
    if len(rows):
        pad = 8
        r0, r1 = max(rows.min() - pad, 0), rows.max() + pad + 1
        c0, c1 = max(cols.min() - pad, 0), cols.max() + pad + 1
        true, recovered, differ = (a[r0:r1, c0:c1] for a in (true, recovered, differ))
    panel = np.concatenate([true, recovered, np.repeat(differ, 3, axis=2)], axis=1)
    write_atomic(Path(path), png_bytes(panel))
    return agree
