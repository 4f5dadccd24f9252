"""Object masks with holes: the plate seen through a figurine stays out of its mask, the
object's own pixels that one LED shows as bright as the plate stay in, and pixels no LED
lights are marked unknown (synthetic HDR pairs, two LEDs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruct.masks import view_mask
from rig.exr import write_exr

H = W = 200
SIGMA = 1e-3
PLATE = 0.5


def _pairs(tmp: Path, objects: list[np.ndarray], empty: np.ndarray | None = None
           ) -> list[tuple[int, Path, Path]]:
    plate = np.full((H, W), PLATE, np.float32) if empty is None else empty
    out = []
    for light, image in enumerate(objects):
        o, e = tmp / f"o{light}.exr", tmp / f"e{light}.exr"
        sigma = np.full((H, W), SIGMA, np.float32)
        write_exr(o, {"RGB": np.repeat(image[..., None], 3, axis=2).astype(np.float32),
                      "sigma": sigma}, {})
        write_exr(e, {"RGB": np.repeat(plate[..., None], 3, axis=2).astype(np.float32),
                      "sigma": sigma}, {})
        out.append((light, o, e))
    return out


def test_a_hole_that_shows_the_plate_stays_open_and_unlit_pixels_are_unknown(
        tmp_path: Path) -> None:
    """A ring of object (radii 25 to 80 px) around the plate: under both LEDs the plate in
    the ring's opening is unchanged but for a pocket in the ring's shadow under both, black;
    six pixels of the ring itself happen to match the plate under one LED and are darker
    under the other. The opening is out of the mask, the pocket in it and unknown, the six
    pixels in it and known."""
    yy, xx = np.mgrid[:H, :W]
    r = np.hypot(yy - 100, xx - 100)
    ring = (r >= 25) & (r <= 80)
    pocket = (r < 25) & (yy > 110)
    rng = np.random.default_rng(0)
    lit0 = np.where(ring, 0.3 + 0.01 * (xx % 7), PLATE)
    lit1 = np.where(ring, 0.8, PLATE)
    for image in (lit0, lit1):
        image[pocket] = 0.0
    coincidence = (yy == 100) & (xx >= 40) & (xx < 46)
    lit0[coincidence] = PLATE
    lit1[coincidence] = 0.3
    images = [im + SIGMA * rng.normal(size=im.shape) for im in (lit0, lit1)]
    mask = view_mask(_pairs(tmp_path, images))
    opening = (r < 22) & (yy < 107)
    assert not mask.mask[opening].any()
    assert mask.mask[pocket].all() and mask.unknown[pocket].all()
    assert mask.mask[coincidence].all() and not mask.unknown[coincidence].any()
    inner = ring & (r > 28) & (r < 77)
    assert mask.mask[inner].all() and not mask.unknown[inner].any()


def test_beyond_the_lit_plate_an_unchanged_pixel_is_unseen_not_background(
        tmp_path: Path) -> None:
    """The frame's top 60 rows lie beyond the plate's edge, dark in the empty views. A square
    object crosses that edge; its top, where it rises over the dark, is bright under one LED
    on its left half and dark under both on its right. The bright part is in the mask; the
    dark part, unchanged, is out of it and unseen, and so is the rest of the dark; the plate
    beside the object is neither."""
    yy, xx = np.mgrid[:H, :W]
    empty = np.where(yy < 60, 0.0, PLATE).astype(np.float32)
    square = (yy >= 30) & (yy < 150) & (xx >= 50) & (xx < 150)
    rng = np.random.default_rng(1)
    lit0 = np.where(square, 0.3, empty)
    lit1 = np.where(square, 0.25, empty)
    dark_top = square & (yy < 60) & (xx >= 100)
    lit0[dark_top] = lit1[dark_top] = 0.0
    lit1[square & (yy < 60)] = 0.0
    images = [im + SIGMA * rng.normal(size=im.shape) for im in (lit0, lit1)]
    mask = view_mask(_pairs(tmp_path, images, empty))
    assert mask.mask[square & (yy >= 32) & (yy < 148) & (xx >= 52) & (xx < 98)].all()
    assert not mask.mask[dark_top].any() and mask.unseen[dark_top].all()
    assert mask.unseen[(yy < 60) & ~square].all()
    plate = (yy >= 60) & ~square
    assert not mask.unseen[plate].any() and not mask.mask[plate & (yy > 155)].any()
    assert not (mask.unseen & mask.mask).any() and not mask.unknown[dark_top].any()


def test_a_border_by_unknown_pixels_weighs_nothing_and_is_left_out_of_agreement() -> None:
    """Outline points on a mask's border beside unknown pixels (and two pixels about them)
    get no weight and count as not known; elsewhere the border weighs as the pixel grid."""
    from reconstruct.silhouette import UNKNOWN_REACH_PX, MaskField

    mask = np.zeros((40, 40), bool)
    mask[10:30, 10:30] = True
    unknown = np.zeros_like(mask)
    unknown[25:30, 10:30] = True  # the square's lower band: the plate in its shadow, or not
    field = MaskField.of(mask, None, unknown)
    np.testing.assert_array_equal(field.sdf, MaskField.of(mask).sdf)
    uv = np.array([[20.0, 29.5], [20.0, 25.0 - UNKNOWN_REACH_PX], [20.0, 9.5], [9.5, 15.0]])
    weight = field.border_weight(uv, 0.2)
    assert (weight[:2] < 1e-3).all() and np.allclose(weight[2:], 1.0)
    np.testing.assert_array_equal(field.known(uv), [False, False, True, True])
    assert MaskField.of(mask, None, np.zeros_like(mask)).unknown is None


def test_saved_masks_keep_unknown_and_unseen_pixels_apart(tmp_path: Path) -> None:
    """``lumirig register`` saves object 255, unknown 128, unseen 64, background 0; the mesh
    check reads them back as the mask and the pixels it leaves out."""
    import json
    from types import SimpleNamespace

    from reconstruct.geometry import _write_masks
    from reconstruct.masks import ViewMask
    from reconstruct.mesh_check import _saved_masks

    mask = np.zeros((H, W), bool)
    mask[50:150, 50:150] = True
    unknown, unseen = np.zeros_like(mask), np.zeros_like(mask)
    unknown[140:150, 50:150] = True
    unseen[:40] = True
    vm = ViewMask(mask, mask.astype(np.float32), np.zeros((H, W), np.float32), [0, 1],
                  float(mask.mean()), unknown, unseen)
    out = tmp_path / "geometry"
    summary = _write_masks(out, [SimpleNamespace(name="object/a000")], [vm])
    assert summary["object/a000"]["unseen_frac"] == 0.2
    (out / "masks.json").write_text(json.dumps({"capture": str(tmp_path.resolve()),
                                                "views": summary}))
    back, left_out = _saved_masks(tmp_path, {"object/a000"})["object/a000"]
    np.testing.assert_array_equal(back, mask)
    np.testing.assert_array_equal(left_out, unknown | unseen)
