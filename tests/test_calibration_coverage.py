"""The calibration's standard deviations against its errors over repeated noise draws of
one scene: each kind of quantity's z-scores (error / reported sigma) have about unit spread."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rig.cli.main import main
from sim.calibration_errors import calibration_z_scores
from tests.rigs import calibration_session

DRAWS = 5


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_reported_sigmas_cover_the_errors_of_repeated_noise_draws(tmp_path: Path) -> None:
    """Five captures of the 640x480 calibration scene that differ only in the sensor's noise,
    each calibrated: per kind (focal length, principal point, pose rotation and centre
    components, axis, LED coordinates, radiometric scale), the z-scores' RMS over every draw
    lies within 0.3-2.0 (the bias the scene puts in every draw alike counts, as it does for
    a user; a sigma inflated past use gives a small RMS)."""
    pooled: dict[str, list[np.ndarray]] = {}
    for seed in range(DRAWS):
        tmp = tmp_path / f"draw{seed}"
        tmp.mkdir()
        rig, plan = calibration_session(tmp, seed=seed)
        out = tmp / "capture"
        assert main(["capture", str(rig), str(plan), "--out", str(out)]) == 0
        assert main(["hdr", str(out)]) == 0
        assert main(["calibrate", str(out), "--config", str(tmp / "calibration.toml")]) == 0
        calib = json.loads((out / "calibration" / "calibration.json").read_text())
        truth = json.loads((out / "truth" / "truth.json").read_text())
        for kind, z in calibration_z_scores(calib, truth).items():
            pooled.setdefault(kind, []).append(z)
    rms = {kind: float(np.sqrt(np.mean(np.concatenate(z) ** 2))) for kind, z in pooled.items()}
    print(json.dumps(rms))
    for kind, value in rms.items():
        assert 0.3 < value < 2.0, (kind, rms)
