"""The simulated sensor: RGGB Bayer mosaic, shot and read noise, full well, levels, ADC."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.scene_config import Sensor

# CFA colour of each photosite in a 2x2 tile: R G / G B.
RGGB = np.array([[0, 1], [1, 2]])


@dataclass(frozen=True)
class SensorModel:
    """Turns a radiance image into raw digital numbers (DN) as a camera would."""

    config: Sensor

    @property
    def white_level(self) -> int:
        """Largest raw value, DN."""
        return 2**self.config.bits - 1

    def gain(self, iso: int) -> float:
        """DN per electron at ``iso``: full well spans black to white at the base ISO."""
        c = self.config
        return (self.white_level - c.black_level) / c.full_well_e * iso / c.base_iso

    def channel_map(self, height: int, width: int) -> np.ndarray:
        """CFA channel index (height, width) of every photosite (0 R, 1 G, 2 B)."""
        return np.tile(RGGB, (height // 2 + 1, width // 2 + 1))[:height, :width]

    def mean_electrons(self, radiance: np.ndarray, exposure_s: float) -> np.ndarray:
        """Expected electrons (height, width) per photosite for radiance (height, width, 3)."""
        h, w = radiance.shape[:2]
        ch = self.channel_map(h, w)
        q = np.asarray(self.config.quantum_colour)[ch]
        mosaic = np.take_along_axis(radiance, ch[..., None], axis=2)[..., 0]
        return mosaic * q * self.config.electrons_per_radiance_s * exposure_s

    def expose(
        self, radiance: np.ndarray, exposure_s: float, iso: int, rng: np.random.Generator | None
    ) -> np.ndarray:
        """Raw mosaic (height, width) uint16 in DN; ``rng`` None gives the noise-free mean."""
        c = self.config
        electrons = self.mean_electrons(radiance, exposure_s)
        if rng is not None:
            electrons = rng.poisson(np.minimum(electrons, 1e9)).astype(np.float64)
        electrons = np.minimum(electrons, c.full_well_e)
        if rng is not None and c.read_noise_e > 0:
            electrons = electrons + rng.normal(0.0, c.read_noise_e, electrons.shape)
        dn = np.rint(c.black_level + electrons * self.gain(iso))
        return np.clip(dn, 0, self.white_level).astype(np.uint16)

    def actual_exposure(self, nominal_s: float, rng: np.random.Generator | None) -> float:
        """The exposure a shot really gets: the nominal one with the shutter's random error."""
        if rng is None:
            return nominal_s
        return float(nominal_s * (1.0 + self.config.shutter_jitter * rng.standard_normal()))
