"""HDR merge accuracy against the simulator's noise-free radiance, within the noise model."""

from __future__ import annotations

import numpy as np

from rig.hdr import Frame, NoiseModel, demosaic, measured_exposures, merge
from sim.render import SceneRenderer
from sim.sensor import SensorModel
from tests.scenes import scene

ISO = 100


def bracket(exposures: list[float], seed: int, size: tuple[int, int] = (320, 240)):
    w, h = size
    sc = scene(spheres=[{"position_m": [0.08, -0.08]}],
               camera={"width": w, "height": h, "fx": 550.0 * w / 320, "fy": 550.0 * w / 320},
               sensor={"read_noise_e": 3.0, "full_well_e": 20000.0, "bits": 14})
    with SceneRenderer(sc) as renderer:
        radiance = renderer.radiance(30.0, {2: 0.5})
    sensor = SensorModel(sc.config.sensor)
    rng = np.random.default_rng(seed)
    h, w = radiance.shape[:2]
    cfa = sensor.channel_map(h, w)
    frames, actual = [], []
    for e in exposures:
        actual.append(sensor.actual_exposure(e, rng))
        dn = sensor.expose(radiance, actual[-1], ISO, rng).astype(np.float64)
        # A camera reports the nominal time only.
        frames.append(Frame(dn, e, np.full((h, w), float(sensor.config.black_level)),
                            float(sensor.white_level), cfa))
    gain = sensor.gain(ISO)
    truth = sensor.mean_electrons(radiance, 1.0) * gain  # DN/s
    noise = NoiseModel(gain, np.sqrt((sensor.config.read_noise_e * gain) ** 2 + 1 / 12))
    return frames, truth, noise, sensor, np.array(actual)


def test_merge_error_matches_the_predicted_noise() -> None:
    """Bound: per photosite the merge's error is Gaussian with the standard deviation
    1/sqrt(sum w) that the noise model predicts (shot noise g*x*t + read noise + 1/12 DN^2
    quantisation, per unsaturated frame, inverse-variance weights). So the normalised error
    z = (merged - truth) / sigma must have mean ~0 and std ~1 over pixels not saturated in
    every frame, and |z| < 5 everywhere but a handful of photosites. The frames get their
    true times and the merge takes them as exact, so this tests the noise part alone (the
    measured times and the shutter's share of sigma are tested below)."""
    frames, truth, noise, _, actual = bracket([0.002, 0.008, 0.032, 0.128], seed=4)
    exact = [Frame(f.mosaic, t, f.black, f.white, f.cfa) for f, t in zip(frames, actual,
                                                                           strict=True)]
    merged = merge(exact, noise, measure=False)
    usable = ~merged.saturated & (truth > 0)
    z = (merged.rate - truth)[usable] / merged.sigma[usable]
    assert usable.sum() > 20_000
    assert abs(z.mean()) < 0.02
    assert 0.95 < z.std() < 1.05
    assert (np.abs(z) > 5).mean() < 1e-4
    rel = np.abs(merged.rate - truth)[usable] / truth[usable]
    bright = truth[usable] * 0.002 > 200  # well exposed even in the shortest frame
    assert np.median(rel[bright]) < 0.01


def test_relative_exposures_are_recovered_from_the_pixels() -> None:
    """With nominal times only, the frames' ratios come back within 0.05% of the true ones
    (the simulator's shutter is off by 0.2% RMS), and the nominal ratios would not. The
    precision is the photon count of the frames' overlap: about 1.5e-4 per frame pair at
    640x480 (3e-4 at 320x240, which missed 0.05% at the end of a 4-frame chain)."""
    for seed in range(3):
        frames, _, noise, _, actual = bracket([0.002, 0.008, 0.032, 0.128], seed=seed,
                                              size=(640, 480))
        measured = measured_exposures(frames, noise)
        nominal = np.array([f.exposure_s for f in frames])
        err = (measured / measured[0]) / (actual / actual[0]) - 1
        assert np.abs(err).max() < 5e-4, err
        assert np.abs((nominal / nominal[0]) / (actual / actual[0]) - 1).max() > 5e-4


def test_sigma_carries_the_shutter_scale_that_anchoring_leaves() -> None:
    """Over 200 flat-field brackets of 4 frames with shutters off by 0.2% RMS, the error of the
    view's mean (1024 photosites) has the standard deviation that sigma predicts for it, the
    shot noise of the mean and the 0.2% / sqrt(4) that anchoring leaves in quadrature; without
    the shutter term the prediction is six times too small (an average over many photosites,
    as a BRDF fit takes, would trust the view far too much)."""
    rng = np.random.default_rng(11)
    jitter, n = 0.002, 4
    g, read = 0.53, 2.0
    errors, noise_of_mean = [], []
    for _ in range(200):
        rate = 2.0e5  # DN/s
        t = np.array([0.002, 0.008, 0.032, 0.05])
        actual = t * (1 + jitter * rng.standard_normal(n))
        cfa = np.zeros((32, 32), int)
        frames = [Frame(512 + rng.poisson(rate * a / g, (32, 32)) * g, nominal,
                        np.full((32, 32), 512.0), 16383.0, cfa)
                  for a, nominal in zip(actual, t, strict=True)]
        merged = merge(frames, NoiseModel(g, read), shutter_rel=jitter)
        errors.append(merged.rate.mean() / rate - 1)
        bare = merge(frames, NoiseModel(g, read), shutter_rel=0.0)
        noise_of_mean.append(np.sqrt((bare.sigma**2).sum()) / bare.sigma.size / rate)
        np.testing.assert_allclose(merged.sigma**2, bare.sigma**2
                                   + (merged.rate * jitter / np.sqrt(n))**2, rtol=1e-9)
    predicted = np.hypot(np.array(noise_of_mean), jitter / np.sqrt(n))
    z = np.array(errors) / predicted
    assert 0.8 < z.std() < 1.2 and abs(z.mean()) < 0.3
    assert (np.array(errors) / np.array(noise_of_mean)).std() > 4


def test_saturated_everywhere_is_flagged() -> None:
    frames, truth, noise, sensor, _ = bracket([0.05, 0.2], seed=1)
    merged = merge(frames, noise)
    limit = (sensor.white_level - sensor.config.black_level) * 0.98
    clipped_in_all = truth * 0.05 * (1 - 3 * 0.002) > limit * 1.05
    assert clipped_in_all.sum() > 0
    assert np.all(merged.saturated[clipped_in_all])
    assert not np.any(merged.saturated[truth * 0.05 < limit * 0.5])
    # There the value is the shortest frame's clipped rate: a lower bound, with no sigma.
    clipped_rate = (sensor.white_level - sensor.config.black_level) / 0.05
    np.testing.assert_allclose(merged.rate[clipped_in_all], clipped_rate, rtol=0.01)
    assert np.all(merged.rate[clipped_in_all] < truth[clipped_in_all])
    assert np.all(np.isinf(merged.sigma[clipped_in_all]))


def test_demosaic_keeps_measured_photosites_and_interpolates_flat_fields() -> None:
    cfa = SensorModel(scene().config.sensor).channel_map(8, 10)
    flat = np.array([1.0, 2.0, 3.0])[cfa]
    rgb = demosaic(flat, cfa)
    np.testing.assert_allclose(rgb, np.broadcast_to([1.0, 2.0, 3.0], (8, 10, 3)))
