"""The HDR merge and demosaic per photosite, compiled (numba) and run on every core.

In numpy the merge took a dozen passes over the bracket with as many (F, H, W) temporaries:
1.2 s for four 2048x1536 frames, the demosaic 0.6 s more (scipy's convolutions, six of
them). Here each photosite is merged in one pass over its frames, each pixel demosaiced from
its 3 x 3 neighbours, rows split between cores. The arithmetic is the array formulas' it
replaced, term for term (``tests/test_hdr_kernel.py`` holds them side by side); the module
docstring of :mod:`rig.hdr` gives the model.
"""

from __future__ import annotations

import numba
import numpy as np

from rig.cores import cores

# Bilinear weights of the 3 x 3 neighbourhood (centre 1, edges 1/2, corners 1/4).
_KERNEL = np.array([[0.25, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 0.25]])


def _threads() -> int:
    """Threads for a kernel: this process's cores, within numba's pool."""
    return min(cores(), numba.config.NUMBA_NUM_THREADS)


@numba.njit(parallel=True, cache=True)
def _merge(mosaic: np.ndarray, black: np.ndarray, times: np.ndarray, white: np.ndarray,
           keep: float, g: float, r2: float, scale_rel: float, shortest: int, rate: np.ndarray,
           sigma: np.ndarray, valid: np.ndarray, saturated: np.ndarray) -> None:
    frames, h, w = mosaic.shape
    for y in numba.prange(h):
        for x in range(w):
            counts = 0.0
            time_sum = 0.0
            n = 0
            for f in range(frames):
                s = mosaic[f, y, x] - black[f, y, x]
                if s < (white[f] - black[f, y, x]) * keep:
                    counts += s
                    time_sum += times[f]
                    n += 1
            x0 = counts / max(time_sum, 1e-30) if time_sum > 0 else 0.0
            x0 = max(x0, 0.0)
            wsum = 0.0
            num = 0.0
            for f in range(frames):
                s = mosaic[f, y, x] - black[f, y, x]
                if s < (white[f] - black[f, y, x]) * keep:
                    t = times[f]
                    wf = t**2 / (g * x0 * t + r2)
                    wsum += wf
                    num += wf * s / t
            value = num / max(wsum, 1e-300) if wsum > 0 else 0.0
            if n == 0:  # every frame saturated: the shortest one's clipped rate, a bound
                value = (mosaic[shortest, y, x] - black[shortest, y, x]) / times[shortest]
            rate[y, x] = value
            if wsum > 0:
                sigma[y, x] = np.sqrt(1.0 / max(wsum, 1e-300) + (value * scale_rel) ** 2)
            else:
                sigma[y, x] = np.inf
            valid[y, x] = n
            saturated[y, x] = n == 0


def merge_photosites(mosaic: np.ndarray, black: np.ndarray, times: np.ndarray,
                     white: np.ndarray, saturation_margin: float, gain_dn_per_e: float,
                     read_noise_dn: float, scale_rel: float) -> tuple[np.ndarray, ...]:
    """Inverse-variance merge of frames ``mosaic`` (F, H, W) DN above ``black`` (F, H, W) DN
    at exposure ``times`` (F,) s, each frame's photosites within ``saturation_margin`` of
    its ``white`` (F,) level left out (``rig.hdr``'s module docstring gives the weights;
    ``scale_rel`` the relative error common to the view, added to ``sigma``). Returns
    ``rate`` (H, W) DN/s, ``sigma`` (H, W) (inf where every frame was saturated),
    ``valid`` (H, W) frames used and ``saturated`` (H, W) bool."""
    _, h, w = mosaic.shape
    rate, sigma = np.empty((h, w)), np.empty((h, w))
    valid, saturated = np.empty((h, w), np.int64), np.empty((h, w), np.bool_)
    times = np.ascontiguousarray(times, dtype=np.float64)
    numba.set_num_threads(_threads())
    _merge(np.ascontiguousarray(mosaic), np.ascontiguousarray(black), times,
           np.ascontiguousarray(white, dtype=np.float64), 1.0 - saturation_margin,
           float(gain_dn_per_e),
           float(read_noise_dn) ** 2, float(scale_rel), int(np.argmin(times)), rate, sigma,
           valid, saturated)
    return rate, sigma, valid, saturated


@numba.njit(cache=True, inline="always")
def _mirror(i: int, n: int) -> int:
    """scipy.ndimage's "mirror" boundary: reflected about the edge sample, not repeating it."""
    if i < 0:
        return -i
    if i >= n:
        return 2 * n - 2 - i
    return i


@numba.njit(parallel=True, cache=True)
def _demosaic(mosaic: np.ndarray, cfa: np.ndarray, kernel: np.ndarray, out: np.ndarray
              ) -> None:
    h, w = mosaic.shape
    for y in numba.prange(h):
        for x in range(w):
            own = cfa[y, x]
            for c in range(3):
                if own == c:
                    out[y, x, c] = mosaic[y, x]
                    continue
                num = 0.0
                den = 0.0
                for dy in range(3):
                    yy = _mirror(y + dy - 1, h)
                    for dx in range(3):
                        xx = _mirror(x + dx - 1, w)
                        if cfa[yy, xx] == c:
                            num += kernel[dy, dx] * mosaic[yy, xx]
                            den += kernel[dy, dx]
                out[y, x, c] = num / den


def demosaic_bilinear(mosaic: np.ndarray, cfa: np.ndarray) -> np.ndarray:
    """Bilinear demosaic (H, W, 3) of a float mosaic (H, W) with channel map ``cfa`` (H, W)
    of 0 R, 1 G, 2 B: each missing channel the weighted mean of its 3 x 3 neighbours of
    that channel, boundaries mirrored."""
    out = np.empty((*mosaic.shape, 3))
    numba.set_num_threads(_threads())
    _demosaic(np.ascontiguousarray(mosaic, dtype=np.float64),
              np.ascontiguousarray(cfa, dtype=np.int64), _KERNEL, out)
    return out


@numba.njit(parallel=True, cache=True)
def _pair_sums(mosaic: np.ndarray, black: np.ndarray, a: int, b: int, ta: float, tb: float,
               white_a: float, white_b: float, keep: float, floor: float,
               rows: np.ndarray) -> None:
    _, h, w = mosaic.shape
    for y in numba.prange(h):
        sa_sum = 0.0
        sb_sum = 0.0
        n = 0.0
        for x in range(w):
            sa = mosaic[a, y, x] - black[a, y, x]
            sb = mosaic[b, y, x] - black[b, y, x]
            mean_rate = (sa / ta + sb / tb) / 2
            limit_a = (white_a - black[a, y, x]) * keep
            limit_b = (white_b - black[b, y, x]) * keep
            if mean_rate * ta > floor and mean_rate * tb < 0.8 * limit_b and \
                    mean_rate * ta < 0.8 * limit_a:
                sa_sum += sa
                sb_sum += sb
                n += 1.0
        rows[y, 0] = sa_sum
        rows[y, 1] = sb_sum
        rows[y, 2] = n


def well_exposed_sums(mosaic: np.ndarray, black: np.ndarray, a: int, b: int,
                      nominal: np.ndarray, white: np.ndarray, saturation_margin: float,
                      floor: float) -> tuple[float, float, int]:
    """Summed signal (DN above black) of frames ``a`` and ``b`` of ``mosaic`` (F, H, W) over
    the photosites well exposed in both: their mean rate over the two ``nominal`` (F,) times
    puts frame ``a`` above ``floor`` DN and both below 0.8 of their range (``white`` (F,)
    less black, less ``saturation_margin``); and how many photosites that is."""
    rows = np.empty((mosaic.shape[1], 3))
    numba.set_num_threads(_threads())
    _pair_sums(mosaic, black, a, b, float(nominal[a]), float(nominal[b]), float(white[a]),
               float(white[b]), 1.0 - saturation_margin, float(floor), rows)
    total = rows.sum(axis=0)
    return float(total[0]), float(total[1]), int(total[2])
