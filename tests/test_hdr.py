"""HDR merge accuracy against the simulator's noise-free radiance, within the noise model."""

from __future__ import annotations

import numpy as np

from rig.hdr import Frame, NoiseModel, demosaic, merge
from sim.render import SceneRenderer
from sim.sensor import SensorModel
from tests.scenes import scene

ISO = 100


def bracket(exposures: list[float], seed: int):
    sc = scene(spheres=[{"position_m": [0.08, -0.08]}],
               sensor={"read_noise_e": 3.0, "full_well_e": 20000.0, "bits": 14})
    with SceneRenderer(sc) as renderer:
        radiance = renderer.radiance(30.0, {2: 0.5})
    sensor = SensorModel(sc.config.sensor)
    rng = np.random.default_rng(seed)
    h, w = radiance.shape[:2]
    cfa = sensor.channel_map(h, w)
    frames = []
    for e in exposures:
        actual = sensor.actual_exposure(e, rng)
        dn = sensor.expose(radiance, actual, ISO, rng).astype(np.float64)
        frames.append(Frame(dn, actual, np.full((h, w), float(sensor.config.black_level)),
                            float(sensor.white_level), cfa))
    gain = sensor.gain(ISO)
    truth = sensor.mean_electrons(radiance, 1.0) * gain  # DN/s
    noise = NoiseModel(gain, np.sqrt((sensor.config.read_noise_e * gain) ** 2 + 1 / 12))
    return frames, truth, noise, sensor


def test_merge_error_matches_the_predicted_noise() -> None:
    """Bound: per photosite the merge's error is Gaussian with the standard deviation
    1/sqrt(sum w) that the noise model predicts (shot noise g*x*t + read noise + 1/12 DN^2
    quantisation, per unsaturated frame, inverse-variance weights). So the normalised error
    z = (merged - truth) / sigma must have mean ~0 and std ~1 over pixels not saturated in
    every frame, and |z| < 5 everywhere but a handful of photosites."""
    frames, truth, noise, _ = bracket([0.002, 0.008, 0.032, 0.128], seed=4)
    merged = merge(frames, noise)
    usable = ~merged.saturated & (truth > 0)
    z = (merged.rate - truth)[usable] / merged.sigma[usable]
    assert usable.sum() > 20_000
    assert abs(z.mean()) < 0.02
    assert 0.95 < z.std() < 1.05
    assert (np.abs(z) > 5).mean() < 1e-4
    rel = np.abs(merged.rate - truth)[usable] / truth[usable]
    bright = truth[usable] * 0.002 > 200  # well exposed even in the shortest frame
    assert np.median(rel[bright]) < 0.01


def test_saturated_everywhere_is_flagged() -> None:
    frames, truth, noise, sensor = bracket([0.05, 0.2], seed=1)
    merged = merge(frames, noise)
    limit = (sensor.white_level - sensor.config.black_level) * 0.98
    clipped_in_all = truth * 0.05 * (1 - 3 * 0.002) > limit * 1.05
    assert clipped_in_all.sum() > 0
    assert np.all(merged.saturated[clipped_in_all])
    assert not np.any(merged.saturated[truth * 0.05 < limit * 0.5])


def test_demosaic_keeps_measured_photosites_and_interpolates_flat_fields() -> None:
    cfa = SensorModel(scene().config.sensor).channel_map(8, 10)
    flat = np.array([1.0, 2.0, 3.0])[cfa]
    rgb = demosaic(flat, cfa)
    np.testing.assert_allclose(rgb, np.broadcast_to([1.0, 2.0, 3.0], (8, 10, 3)))
