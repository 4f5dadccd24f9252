"""Object silhouettes from the images alone: each object view against the empty plate.

The capture's ``empty`` part shows the plate without the object at the object part's angles
and LEDs. Under one LED a pixel that differs from its empty image is object or the object's
cast shadow; a shadow only darkens and moves with the LED, the object changes a pixel under
every LED. So a pixel is background when some LED shows it as the lit, unchanged plate and
no LED shows it brighter than the plate; otherwise it is object when any LED changed it. The
largest connected region is the object, its holes filled but for those that show the plate: a
hole none of whose pixels (under 1%) any LED shows brighter than the plate, and that shows the
plate lit and unchanged under 1.5 LEDs on average or covers ``HOLE_SHARE`` of the object,
stays open (the plate between a figurine's legs or wings). The holes filled are the object's
own pixels that one LED happens to show as bright as the plate beside them.

Where no LED lights a pixel of that region (under every LED it holds at most ``DARK_SHARE``
of the lit empty plate's radiance, noise allowed), the images cannot tell a plate in the
object's shadow under every LED (between a figurine's legs, under its body) from an object
surface no LED lights: such pixels are ``unknown``. They stay in the mask (a visual hull
must not carve them away) and are left out wherever a silhouette is judged against it.
Outside the mask, where no LED shows the plate lit (beyond the plate's edge, against the dark
room, as a tall object's top is seen), an unchanged pixel does not show that nothing is there:
an object part no LED lights looks the same. Such pixels are ``unseen``: background for the
visual hull (it carves them), left out where a silhouette is judged, as the unknown ones are.

Along the border, where a pixel holds both, the mask takes the pixels the object covers by
at least half: the object's share of a mixed pixel is the projection of its change
(``O - E``) onto the change of the object pixels beside it (``R - E``), over every LED and
channel. The lens blurs the object's edge over the plate beside it, so the changed region
reaches past the edge and the object pixels just inside it are mixed too; the share is
therefore estimated twice: about the changed region, then about the first estimate's
half-covered line, whose inner pixels are the object's alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from rig.errors import LumirigError
from rig.exr import read_exr

CHANGED_SIGMA = 5.0  # a change above this many standard deviations is real
LIT_SIGMA = 20.0  # the plate is seen lit where its empty image is this far above noise
RELATIVE_NOISE = 0.02  # unmodelled change between two takes (shutter, LED, interreflection)
BAND_PX = 2  # the border band in which coverage is estimated
PASSES = 2  # border estimates: about the changed region, then about the first's mask
RIDGE = 0.05  # pulls the plane's slope towards none where few pixels hold it
WINDOW_PX = 7  # where a border pixel's object and plate references are taken
HOLE_SHARE = 0.001  # a hole of this share of the object's area, never brighter, is the plate
HOLE_QUIET = 1.5  # ... as is a smaller one the plate shows through under this many LEDs
UNKNOWN_GREY = 128  # an unknown pixel in a saved mask (object 255, background 0)
UNSEEN_GREY = 64  # ... and an unseen one
DARK_SHARE = 0.03  # at most this share of the lit plate's radiance: no LED lights the pixel


@dataclass(frozen=True)
class ViewMask:
    """The object's mask of one object view: ``mask`` (H, W) bool, ``coverage`` (H, W) float32
    in [0, 1] (the object's estimated share of each border pixel; 0 or 1 elsewhere) and its
    standard deviation ``coverage_sigma`` (H, W) float32 (0 off the border), the lights
    compared, the fraction of the frame that is object, ``unknown`` (H, W) bool: the
    pixels of the mask no LED lights, and ``unseen`` (H, W) bool: the pixels outside it where
    no LED shows the lit plate (module docstring)."""

    mask: np.ndarray
    coverage: np.ndarray
    coverage_sigma: np.ndarray
    lights: list[int]
    area_frac: float
    unknown: np.ndarray
    unseen: np.ndarray

    @property
    def undecided(self) -> np.ndarray:
        """(H, W) bool pixels whose side the images cannot tell: unknown or unseen."""
        return self.unknown | self.unseen


def _image(path: Path) -> tuple[np.ndarray, np.ndarray]:
    channels, _ = read_exr(path)
    rgb = np.asarray(channels["RGB"], dtype=np.float64)
    sigma = np.asarray(channels["sigma"], dtype=np.float64)
    sigma = np.where(sigma < 0, np.inf, sigma)
    return rgb, sigma


def hdr_pairs(capture_dir: Path) -> dict[int, list[tuple[int, Path, Path]]]:
    """Per angle index, the (light index, object EXR, empty EXR) pairs both parts hold."""
    hdr = Path(capture_dir) / "hdr"
    pairs: dict[int, list[tuple[int, Path, Path]]] = {}
    for obj in sorted((hdr / "object").glob("a*_l*.exr")):
        empty = hdr / "empty" / obj.name
        if empty.is_file():
            angle, light = int(obj.stem[1:4]), int(obj.stem.split("_l")[1])
            pairs.setdefault(angle, []).append((light, obj, empty))
    if not pairs:
        raise LumirigError(f"{hdr}: no object view has an empty view beside it (hdr/object/ "
                           "and hdr/empty/ at the same angle and light): capture the plan's "
                           "'empty' part, then run lumirig hdr")
    return pairs


def view_mask(pairs: list[tuple[int, Path, Path]]) -> ViewMask:
    """The object's mask from one angle's (light, object EXR, empty EXR) pairs."""
    obs, emp, variances, unchanged_lit = [], [], [], []
    brighter = background = changed_any = unlit = lit_any = None
    for _, obj_path, empty_path in pairs:
        o, so = _image(obj_path)
        e, se = _image(empty_path)
        if o.shape != e.shape:
            raise LumirigError(f"{obj_path}: {o.shape[1]}x{o.shape[0]} px, but its empty view "
                               f"{empty_path} is {e.shape[1]}x{e.shape[0]}")
        d = o - e
        e_max = _channels(np.maximum, e)
        var = so**2 + se**2 + (RELATIVE_NOISE * e_max) ** 2
        z = np.nan_to_num(_channels(np.maximum, np.abs(d)) / np.sqrt(var), nan=0.0)
        changed = z > CHANGED_SIGMA
        lit = _channels(np.add, e) / (np.sqrt(3) * se) > LIT_SIGMA
        up = changed & (_channels(np.add, d) > 0)
        quiet = ~changed & lit
        dark = ~lit | (_channels(np.maximum, o) <= DARK_SHARE * e_max
                       + CHANGED_SIGMA * np.nan_to_num(so, posinf=0.0))
        if brighter is None:
            brighter, background, changed_any = up, quiet.copy(), changed
            unlit, lit_any = dark, lit.copy()
        else:
            brighter |= up
            background |= quiet
            changed_any |= changed
            unlit &= dark
            lit_any |= lit
        obs.append(o.astype(np.float32))
        emp.append(e.astype(np.float32))
        variances.append(np.nan_to_num(var, nan=np.inf, posinf=np.inf).astype(np.float32))
        unchanged_lit.append(quiet)
    mask, plate = _largest_region(changed_any & ~(background & ~brighter), None, brighter,
                                  np.sum(unchanged_lit, axis=0))
    coverage = mask.astype(np.float32)
    sigma = np.zeros(mask.shape, np.float32)
    rows, cols = np.nonzero(mask)
    if len(rows):
        m = BAND_PX + WINDOW_PX + 2
        box = (slice(max(rows.min() - m, 0), rows.max() + m + 1),
               slice(max(cols.min() - m, 0), cols.max() + m + 1))
        stacks = [np.stack([a[box] for a in arrays])
                  for arrays in (obs, emp, variances, unchanged_lit)]
        for _ in range(PASSES):
            coverage[box], sigma[box] = _border_coverage(mask[box], *stacks)
            mask, _ = _largest_region(coverage >= 0.5, plate)
    return ViewMask(mask, coverage, sigma, [p[0] for p in pairs], float(mask.mean()),
                    mask & unlit & lit_any, ~mask & ~lit_any)


def _channels(op: np.ufunc, image: np.ndarray) -> np.ndarray:
    """``op`` of an image's (H, W, 3) three channels (H, W), as ``op.reduce`` over the last
    axis gives it: numpy reduces a length-3 axis several times slower than it combines the
    three planes."""
    return op(op(image[..., 0], image[..., 1]), image[..., 2])


def _largest_region(mask: np.ndarray, plate: np.ndarray | None = None,
                    brighter: np.ndarray | None = None, quiet_count: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The largest connected region of ``mask`` (H, W) with its holes filled but for those
    that show the plate, and those holes (H, W) bool. A hole shows the plate where it meets
    ``plate`` (holes judged before), or by the module docstring's rule with ``brighter``
    (H, W: some LED shows a pixel brighter than the plate) and ``quiet_count`` (H, W: under
    how many LEDs it shows the lit plate unchanged)."""
    labels, n = ndimage.label(mask)
    if n == 0:
        return mask, np.zeros_like(mask)
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    region = labels == sizes.argmax()
    filled = ndimage.binary_fill_holes(region)
    holes, count = ndimage.label(filled & ~region)
    if count == 0:
        return filled, np.zeros_like(mask)
    index = np.arange(1, count + 1)
    if plate is not None:
        shows = ndimage.maximum(plate, holes, index).astype(bool)
    else:
        size = np.bincount(holes.ravel(), minlength=count + 1)[1:]
        bright = ndimage.mean(brighter, holes, index)
        quiet = ndimage.mean(quiet_count, holes, index)
        shows = (bright < 0.01) & ((quiet >= HOLE_QUIET) | (size >= HOLE_SHARE * filled.sum()))
    open_holes = np.r_[False, shows][holes]
    return filled & ~open_holes, open_holes


def _border_coverage(mask: np.ndarray, obj: np.ndarray, emp: np.ndarray, var: np.ndarray,
                     unchanged_lit: np.ndarray) -> np.ndarray:
    """The object's share of every pixel (H, W): 1 inside the mask, 0 outside, estimated in
    a band of ``BAND_PX`` around its border. ``obj``, ``emp`` (L, H, W, 3) object and empty
    images, ``var`` (L, H, W) their difference's noise variance, ``unchanged_lit`` (L, H, W)
    where each light shows the plate lit and unchanged.

    A border pixel is ``O = a X + (1 - a) B``: ``X`` the object's radiance, taken as ``R``
    from the object pixels beside it (:func:`_object_reference`), ``B`` the background,
    taken as the empty image ``E``. So ``O - E = a (R - E)`` plus errors, and ``a`` is their
    least-squares solution over every light and channel, each weighted by its variance: the
    pixel noise; ``X``'s spread about ``R`` (times a^2 ~ 1/4); and where the plate behind is
    not seen lit and unchanged, a shadow of the object that may darken ``B`` anywhere from
    ``E`` to 0, ``(E / 2)^2``. A light that leaves the border dark adds nothing; the dark sky
    above a plate is known background under every light.

    Returns the coverage and its standard deviation (H, W) float32 (0 off the band, at most
    1): the noise's, and a shadow's, which darkens every channel and every light that leaves
    the plate unconfirmed alike, so its error does not average out (where the object stands
    on the plate, its foot, every LED shadows the plate behind the border)."""
    inner = ndimage.binary_erosion(mask, iterations=BAND_PX)
    outer = ndimage.binary_dilation(mask, iterations=BAND_PX)
    band = outer & ~inner
    coverage = mask.astype(np.float32)
    w = WINDOW_PX
    have = ndimage.uniform_filter(inner.astype(np.float32), w)
    rows, cols = np.nonzero(band & (have > 0.5 / w**2))
    if len(rows) == 0:
        return coverage, np.zeros(mask.shape, np.float32)
    R, spread = _object_reference(inner, obj, rows, cols)
    plate = ndimage.uniform_filter((unchanged_lit & ~outer).astype(np.float32), (1, w, w)) / \
        np.maximum(ndimage.uniform_filter((~outer).astype(np.float32), w), 1e-6)[None]
    e = emp[:, rows, cols]
    r = R - e
    d = obj[:, rows, cols] - e
    shade = np.where(plate[:, rows, cols] > 0.5, 0.0, 1.0)[..., None] * 0.5 * e
    weight = 1.0 / (var[:, rows, cols, None] + 0.25 * spread + shade**2)
    information = np.maximum((weight * r * r).sum(axis=(0, 2)), 1e-300)
    coverage[rows, cols] = np.clip((weight * d * r).sum(axis=(0, 2)) / information, 0.0, 1.0)
    shadow_error = (weight * r * shade).sum(axis=(0, 2)) / information
    sigma = np.zeros(mask.shape, np.float32)
    sigma[rows, cols] = np.minimum(np.sqrt(1.0 / information + shadow_error**2), 1.0)
    return coverage, sigma


def _object_reference(inner: np.ndarray, obj: np.ndarray, rows: np.ndarray, cols: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The object's radiance (L, N, 3) at border pixels ``rows``, ``cols`` (N,), from the
    object pixels ``inner`` (H, W) bool within ``WINDOW_PX`` of each: a plane in the image
    fitted to them and carried to the border pixel, since the radiance runs steeply towards
    a silhouette (grazing normals); and the pixels' variance about that plane (L, N, 3).
    ``obj`` (L, H, W, 3)."""
    h, w = inner.shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    x, y = x - cols.mean(), y - rows.mean()  # small moments, no cancellation
    m = inner.astype(np.float64)

    def window_sum(a: np.ndarray) -> np.ndarray:
        size = (WINDOW_PX,) * 2 if a.ndim == 2 else (1, WINDOW_PX, WINDOW_PX, 1)
        total = ndimage.uniform_filter(a, size) * WINDOW_PX**2
        return total[rows, cols] if a.ndim == 2 else total[:, rows, cols]

    px, py = x[rows, cols], y[rows, cols]
    n, sx, sy = window_sum(m), window_sum(m * x), window_sum(m * y)
    sxx, sxy, syy = window_sum(m * x * x), window_sum(m * x * y), window_sum(m * y * y)
    mx, my = sx - n * px, sy - n * py
    mxx = sxx - 2 * px * sx + n * px**2 + RIDGE * n
    myy = syy - 2 * py * sy + n * py**2 + RIDGE * n
    mxy = sxy - px * sy - py * sx + n * px * py
    normal = np.stack([np.stack([n, mx, my], -1), np.stack([mx, mxx, mxy], -1),
                       np.stack([my, mxy, myy], -1)], -2)
    mm = m[None, :, :, None]
    v = window_sum(obj * mm)
    moments = np.stack([v, window_sum(obj * mm * x[None, :, :, None]) - px[None, :, None] * v,
                        window_sum(obj * mm * y[None, :, :, None]) - py[None, :, None] * v], -1)
    plane = np.einsum("nij,lncj->lnci", np.linalg.inv(normal), moments)
    residual = window_sum(obj**2 * mm) - (plane * moments).sum(-1)
    return plane[..., 0], np.maximum(residual, 0.0) / np.maximum(n - 3, 1.0)[None, :, None]
