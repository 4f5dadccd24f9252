"""A frame held as a sum of images reads at each photosite what the summed image holds."""

from __future__ import annotations

import numpy as np

from sim.radiance_sum import RadianceSum
from sim.scene_config import Sensor
from sim.sensor import SensorModel


def test_sites_and_rows_of_a_sum_are_the_summed_image_to_the_bit() -> None:
    rng = np.random.default_rng(8)
    h, w = 37, 23  # odd sizes: the last CFA row and column are partial
    terms = ((0.7, rng.random((h, w, 3)).astype(np.float32)),
             (1.3, rng.random((h, w, 3)).astype(np.float32)),
             (0.05, rng.random((h, w, 3))))
    total = RadianceSum(terms, (h, w))
    image = total.image()
    want = np.zeros((h, w, 3))
    for scale, term in terms:
        want += scale * term
    assert np.array_equal(image, want)
    for dy in (0, 1):
        for dx in (0, 1):
            for c in range(3):
                assert np.array_equal(total.sites(dy, dx, c), image[dy::2, dx::2, c])
    part = total.rows(slice(10, 24))
    assert part.shape == (14, w)
    assert np.array_equal(part.image(), image[10:24])
    sensor = SensorModel(Sensor(read_noise_e=3.0))
    assert np.array_equal(sensor.mean_electrons(total, 0.01),
                          sensor.mean_electrons(image, 0.01))
    assert np.array_equal(sensor.expose(total, 0.01, 100, np.random.default_rng(2)),
                          sensor.expose(image, 0.01, 100, np.random.default_rng(2)))


def test_mean_electrons_are_each_photosites_own_channel_times_its_efficiency() -> None:
    rng = np.random.default_rng(9)
    image = rng.random((9, 13, 3))
    sensor = SensorModel(Sensor())
    ch = sensor.channel_map(9, 13)
    q = np.asarray(sensor.config.quantum_colour)[ch]
    own = np.take_along_axis(image, ch[..., None], axis=2)[..., 0]
    want = own * q * sensor.config.electrons_per_radiance_s * 0.02
    assert np.array_equal(sensor.mean_electrons(RadianceSum.of(image), 0.02), want)
