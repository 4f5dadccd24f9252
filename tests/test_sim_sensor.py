"""Sensor model and DNG files: rawpy decodes what was written; noise matches the model."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import rawpy

from sim.dng import read_exposure, write_dng
from sim.render import SceneRenderer
from sim.scene_config import Sensor
from sim.sensor import NOISE_BANDS, SensorModel
from tests.scenes import scene


def decode(path: Path) -> tuple[np.ndarray, rawpy.RawPy]:
    raw = rawpy.imread(str(path))
    return raw.raw_image_visible.astype(np.float64), raw


@pytest.mark.parametrize("bits", [12, 14])
def test_noise_free_dng_reproduces_the_radiance(tmp_path: Path, bits: int) -> None:
    sc = scene()
    with SceneRenderer(sc) as renderer:
        radiance = renderer.radiance(15.0, {3: 0.5})
    sensor = SensorModel(Sensor(bits=bits, black_level=256))
    exposure, iso = 0.01, 200
    mosaic = sensor.expose(radiance, exposure, iso, rng=None)
    path = tmp_path / "shot.dng"
    write_dng(path, mosaic, black_level=256, white_level=sensor.white_level,
              exposure_s=exposure, iso=iso, camera_model="lumirig sim")
    data, raw = decode(path)
    assert np.array_equal(data, mosaic)
    assert raw.black_level_per_channel == [256] * 4
    assert raw.white_level == sensor.white_level
    assert raw.color_desc == b"RGBG"
    assert raw.raw_pattern.tolist() == [[0, 1], [3, 2]]
    assert read_exposure(path) == pytest.approx(exposure, rel=1e-9)

    h, w = mosaic.shape
    ch = sensor.channel_map(h, w)
    q = np.asarray(sensor.config.quantum_colour)[ch]
    scale = sensor.gain(iso) * q * sensor.config.electrons_per_radiance_s * exposure
    recovered = (data - 256) / scale
    truth = np.take_along_axis(radiance, ch[..., None], axis=2)[..., 0]
    unclipped = data < sensor.white_level
    assert unclipped.mean() > 0.95
    err = np.abs(recovered - truth)[unclipped]
    assert np.all(err <= 0.5 / scale[unclipped] + 1e-12)


def test_flat_patch_noise_matches_the_model() -> None:
    """Mean and variance per CFA channel of a flat patch agree with the model within 3 sigma."""
    config = Sensor(bits=14, black_level=512, full_well_e=30000.0, read_noise_e=3.0)
    sensor = SensorModel(config)
    radiance = np.broadcast_to(np.array([0.0025, 0.0015, 0.004]), (200, 200, 3)).copy()
    exposure, iso = 0.5, 400
    dn = sensor.expose(radiance, exposure, iso, np.random.default_rng(7)).astype(np.float64)
    mean_e = sensor.mean_electrons(radiance, exposure)
    gain = sensor.gain(iso)
    ch = sensor.channel_map(200, 200)
    for c in range(3):
        sel = ch == c
        n = sel.sum()
        e = mean_e[sel][0]
        assert 100 < e * gain < 16383 - 512 - 1000, "patch must be neither dark nor clipped"
        mean_pred = 512 + e * gain
        var_pred = gain**2 * (e + config.read_noise_e**2) + 1 / 12
        mean, var = dn[sel].mean(), dn[sel].var(ddof=1)
        assert abs(mean - mean_pred) < 3 * np.sqrt(var_pred / n)
        assert abs(var - var_pred) < 3 * var_pred * np.sqrt(2 / (n - 1))


def test_clipping_and_black_level() -> None:
    sensor = SensorModel(Sensor(bits=12, black_level=200))
    bright = np.full((4, 4, 3), 1e3)
    dark = np.zeros((4, 4, 3))
    assert np.all(sensor.expose(bright, 1.0, 100, None) == 4095)
    assert np.all(sensor.expose(dark, 1.0, 100, None) == 200)


def test_actual_exposure_differs_slightly_from_nominal() -> None:
    sensor = SensorModel(Sensor(shutter_jitter=0.002))
    rng = np.random.default_rng(1)
    actual = np.array([sensor.actual_exposure(0.01, rng) for _ in range(2000)])
    assert np.all(actual != 0.01)
    assert abs(actual.std() / 0.01 - 0.002) < 0.0003


def test_a_shot_draws_the_same_noise_on_one_core_as_on_several(monkeypatch) -> None:
    """The noise bands run on the cores, but how many there are does not change the file."""
    sensor = SensorModel(Sensor(read_noise_e=3.0))
    radiance = np.full((96, 64, 3), 2e-3)
    several = sensor.expose(radiance, 0.01, 100, np.random.default_rng(3))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    one = sensor.expose(radiance, 0.01, 100, np.random.default_rng(3))
    assert np.array_equal(one, several)


def test_the_noise_bands_are_independent() -> None:
    """Each row band has its own stream: a flat patch's noise in one band is uncorrelated
    with the next band's (a shared seed would repeat it, correlation 1)."""
    sensor = SensorModel(Sensor(read_noise_e=3.0))
    bands = NOISE_BANDS
    radiance = np.full((bands * 50, 200, 3), 2e-3)
    dn = sensor.expose(radiance, 0.01, 100, np.random.default_rng(5)).astype(np.float64)
    green = dn[:, 1::2][0::2]  # the G sites of the even rows: one expected value
    parts = np.split(green - green.mean(), bands)
    n = parts[0].size
    for a, b in itertools.pairwise(parts):
        r = np.corrcoef(a.ravel(), b.ravel())[0, 1]
        assert abs(r) < 4 / np.sqrt(n)
