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


def _pairs(tmp: Path, objects: list[np.ndarray]) -> list[tuple[int, Path, Path]]:
    out = []
    for light, image in enumerate(objects):
        o, e = tmp / f"o{light}.exr", tmp / f"e{light}.exr"
        sigma = np.full((H, W), SIGMA, np.float32)
        write_exr(o, {"RGB": np.repeat(image[..., None], 3, axis=2).astype(np.float32),
                      "sigma": sigma}, {})
        write_exr(e, {"RGB": np.full((H, W, 3), PLATE, np.float32), "sigma": sigma}, {})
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
