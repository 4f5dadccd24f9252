"""The compiled merge and demosaic against the array formulas they replace, term for term."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import convolve

from rig.hdr import Frame, NoiseModel, demosaic, merge


def _reference_merge(frames: list[Frame], times: np.ndarray, noise: NoiseModel,
                     margin: float, shutter_rel: float) -> tuple[np.ndarray, ...]:
    """The merge as array expressions over the whole bracket (lumirig's before the kernel)."""
    g, r2 = noise.gain_dn_per_e, noise.read_noise_dn**2
    signal = np.stack([f.mosaic - f.black for f in frames])
    t = times[:, None, None]
    ok = signal < np.stack([(f.white - f.black) * (1 - margin) for f in frames])
    counts = np.where(ok, signal, 0.0).sum(axis=0)
    time_sum = np.where(ok, t, 0.0).sum(axis=0)
    saturated = ~ok.any(axis=0)
    x0 = np.maximum(np.where(time_sum > 0, counts / np.maximum(time_sum, 1e-30), 0.0), 0.0)
    w = np.where(ok, t**2 / (g * x0[None] * t + r2), 0.0)
    wsum = w.sum(axis=0)
    rate = np.where(wsum > 0, (w * signal / t).sum(axis=0) / np.maximum(wsum, 1e-300), 0.0)
    shortest = int(np.argmin(times))
    rate = np.where(saturated, signal[shortest] / t[shortest], rate)
    scale = shutter_rel / np.sqrt(len(frames))
    sigma = np.where(wsum > 0, np.sqrt(1.0 / np.maximum(wsum, 1e-300) + (rate * scale)**2),
                     np.inf)
    return rate, sigma, ok.sum(axis=0), saturated


def _bracket(h: int, w: int, seed: int) -> tuple[list[Frame], np.ndarray]:
    """Four frames of a scene from dark to far past saturation, per-channel black levels."""
    rng = np.random.default_rng(seed)
    cfa = np.ones((h, w), dtype=np.int64)
    cfa[0::2, 0::2], cfa[1::2, 1::2] = 0, 2
    black = np.array([510.0, 512.0, 514.0])[cfa]
    rate = np.exp(rng.uniform(np.log(20.0), np.log(5e6), (h, w)))
    rate[:3, :3] = 1e9  # saturated in every frame
    frames = []
    for e in (0.001, 0.004, 0.016, 0.064):
        dn = black + rate * e + rng.normal(0, 3, (h, w))
        frames.append(Frame(np.minimum(np.round(dn), 16383.0), e, black, 16383.0, cfa))
    return frames, cfa


@pytest.mark.parametrize("shutter_rel", [0.0, 0.003])
def test_the_compiled_merge_is_the_array_formula(shutter_rel: float) -> None:
    """Rate, sigma, valid frames and the saturated mask equal the array formulas (to 1e-14
    relative: the same terms, summed in the same order), saturated photosites included."""
    frames, _ = _bracket(37, 53, seed=3)
    noise = NoiseModel(0.55, 2.0)
    merged = merge(frames, noise, shutter_rel=shutter_rel, measure=False)
    rate, sigma, valid, saturated = _reference_merge(
        frames, np.array([f.exposure_s for f in frames]), noise, 0.02, shutter_rel)
    assert saturated[:3, :3].all() and (valid == 4).any() and (valid == 1).any()
    np.testing.assert_allclose(merged.rate, rate, rtol=1e-14)
    np.testing.assert_allclose(merged.sigma, sigma, rtol=1e-14)
    assert (merged.valid == valid).all() and (merged.saturated == saturated).all()
    measured = merge(frames, noise, shutter_rel=shutter_rel)
    np.testing.assert_allclose(
        measured.rate, _reference_merge(frames, measured.exposures_s, noise, 0.02,
                                        shutter_rel)[0], rtol=1e-14)


def test_the_compiled_demosaic_is_scipys_convolution() -> None:
    """Each missing channel the kernel-weighted mean of its neighbours of that channel,
    borders mirrored as scipy.ndimage does, to 1e-14; the photosite's own channel kept."""
    frames, cfa = _bracket(24, 31, seed=4)
    mosaic = frames[1].mosaic - frames[1].black
    kernel = np.array([[0.25, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 0.25]])
    expected = np.empty((*mosaic.shape, 3))
    for c in range(3):
        mask = (cfa == c).astype(np.float64)
        num = convolve(mosaic * mask, kernel, mode="mirror")
        den = convolve(mask, kernel, mode="mirror")
        expected[..., c] = np.where(mask > 0, mosaic, num / den)
    np.testing.assert_allclose(demosaic(mosaic, cfa), expected, rtol=1e-14, atol=1e-12)


def test_measured_exposures_are_the_array_formula() -> None:
    """The frames' times from their pixels equal the array formula's (pair sums over the
    photosites well exposed in both), to 1e-12: summed in another order, nothing else."""
    from rig.hdr import MIN_RATIO_PHOTOSITES, measured_exposures

    frames, _ = _bracket(64, 80, seed=5)
    shutter = np.array([1.004, 0.997, 1.002, 0.999])
    frames = [Frame(f.black + (f.mosaic - f.black) * k, f.exposure_s, f.black, f.white, f.cfa)
              for f, k in zip(frames, shutter, strict=True)]
    noise = NoiseModel(0.55, 2.0)
    nominal = np.array([f.exposure_s for f in frames])
    log_t = np.log(nominal)
    floor = 50.0 * noise.read_noise_dn
    for a, b in zip(range(3), range(1, 4), strict=True):
        sa, sb = frames[a].mosaic - frames[a].black, frames[b].mosaic - frames[b].black
        mean_rate = (sa / nominal[a] + sb / nominal[b]) / 2
        both = (mean_rate * nominal[a] > floor) & (
            mean_rate * nominal[b] < 0.8 * (frames[b].white - frames[b].black) * 0.98) & (
            mean_rate * nominal[a] < 0.8 * (frames[a].white - frames[a].black) * 0.98)
        assert both.sum() >= MIN_RATIO_PHOTOSITES
        log_t[b] = log_t[a] + np.log(sb[both].sum() / sa[both].sum())
    log_t += np.log(nominal).mean() - log_t.mean()
    np.testing.assert_allclose(measured_exposures(frames, noise), np.exp(log_t), rtol=1e-12)
