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
    components, axis, LED coordinates, radiometric scale) at least 97% of the components lie
    within 3 reported sigmas, and the z-scores' RMS over every draw is at most 2 (the bias
    the scene puts in every draw alike counts, as it does for a user) and at least 0.2 (a
    sigma inflated five times past the error fails). Measured RMS: focal 0.57, principal
    point 0.34, rotation 0.50, centre 0.78, axis 0.26, LEDs 0.55, radiometric scale 0.62,
    every component within 3 sigma: the sigmas cover, and are 1.3-4x larger than the errors
    (the LEDs' were 1.5x too small, 91% within 3 sigma, before the light solve corrected the
    poses under their priors)."""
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
    z = {kind: np.abs(np.concatenate(parts)) for kind, parts in pooled.items()}
    rms = {kind: float(np.sqrt(np.mean(v**2))) for kind, v in z.items()}
    within = {kind: float((v < 3).mean()) for kind, v in z.items()}
    print(json.dumps({"rms": rms, "within_3_sigma": within}))
    for kind in z:
        assert within[kind] >= 0.97 and 0.2 < rms[kind] < 2.0, (kind, rms, within)
