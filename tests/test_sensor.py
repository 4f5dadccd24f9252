"""Photon transfer on a simulated sensor part: gain and read noise against the sensor's truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tests.rigs import plan_file, sim_rig_file, small_scene_file

SENSOR = ('[sensor]\nexposures_s = [0.002, 0.006, 0.018, 0.054, 0.16]\n'
          'light_channels = [2, 4, 6]\ncurrent_a = 0.5\ndark_exposure_s = 0.01\n')


def test_sensor_part_measures_gain_and_read_noise_within_3_percent(cli, tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=1, channels=(2,), exposures=(0.008,),
                     parts=("sensor", "object"), extra=SENSOR)
    out = tmp_path / "out"
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(out))
    assert code == 0, err
    code, text, err = cli("calibrate", "sensor", str(out))
    assert code == 0, err
    fit = json.loads((out / "calibration" / "sensor.json").read_text())
    truth = json.loads((out / "truth" / "truth.json").read_text())["scene"]["sensor"]
    gain = (2 ** truth["bits"] - 1 - truth["black_level"]) / truth["full_well_e"]  # ISO 100
    read = np.hypot(truth["read_noise_e"] * gain, np.sqrt(1 / 12))  # with quantisation
    assert abs(fit["gain_dn_per_e"] / gain - 1) < 0.03, (fit["gain_dn_per_e"], gain)
    assert abs(fit["read_noise_dn"] / read - 1) < 0.03, (fit["read_noise_dn"], read)
    assert abs(fit["gain_dn_per_e"] - gain) < 4 * fit["gain_std"] + 1e-3
    assert np.allclose(fit["black_dn"], truth["black_level"], atol=0.2)
    # hdr now weighs with the measured model, and says so.
    code, text, err = cli("hdr", str(out))
    assert code == 0 and "measured" in text
    from rig.exr import read_exr

    _, meta = read_exr(out / "hdr" / "object" / "a000_l00.exr")
    assert meta["noise_model"]["gain_dn_per_e"] == fit["gain_dn_per_e"]
    assert not (out / "hdr" / "sensor").exists()


def test_sensor_measurement_refuses_a_capture_without_a_sensor_part(cli, tmp_path: Path) -> None:
    rig = sim_rig_file(tmp_path, time_scale=100.0, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path, angles=1, channels=(2,), exposures=(0.008,))
    out = tmp_path / "out"
    assert cli("capture", str(rig), str(plan), "--out", str(out))[0] == 0
    code, _, err = cli("calibrate", "sensor", str(out))
    assert code == 2 and "no sensor part" in err
