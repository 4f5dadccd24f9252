"""The simulated sensor: RGGB Bayer mosaic, shot and read noise, full well, levels, ADC."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.threads import thread_map
from sim.radiance_sum import RadianceSum
from sim.scene_config import Sensor

# CFA colour of each photosite in a 2x2 tile: R G / G B.
RGGB = np.array([[0, 1], [1, 2]])
# Row bands of a frame that draw their noise from their own streams, on the cores. A fixed
# number, not one per core: the same shot gives the same raw file on any machine.
NOISE_BANDS = 4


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

    def mean_electrons(self, radiance: np.ndarray | RadianceSum,
                       exposure_s: float) -> np.ndarray:
        """Expected electrons (height, width) per photosite for radiance (height, width, 3),
        given as an image or as a sum of images."""
        rad = RadianceSum.of(radiance)
        out = np.empty(rad.shape)
        q = self.config.quantum_colour
        for dy in (0, 1):
            for dx in (0, 1):
                c = RGGB[dy, dx]
                site = rad.sites(dy, dx, c)
                site *= q[c]
                site *= self.config.electrons_per_radiance_s
                site *= exposure_s
                out[dy::2, dx::2] = site
        return out

    def expose(
        self, radiance: np.ndarray | RadianceSum, exposure_s: float, iso: int,
        rng: np.random.Generator | None,
    ) -> np.ndarray:
        """Raw mosaic (height, width) uint16 in DN of radiance (height, width, 3), an image or
        a sum of images; ``rng`` None gives the noise-free mean.

        Shot and read noise come from :data:`NOISE_BANDS` row bands, each with its own
        generator seeded from ``rng``, so that the bands run on the cores; each band turns
        its own rows into electrons (bands of whole 2x2 tiles, so that the mosaic's phase
        is the frame's)."""
        rad = RadianceSum.of(radiance)
        h = rad.shape[0]
        out = np.empty(rad.shape, dtype=np.uint16)
        seeds = None if rng is None else rng.integers(0, 2**63, NOISE_BANDS)
        cuts = 2 * np.linspace(0, (h + 1) // 2, NOISE_BANDS + 1).astype(int)
        cuts[-1] = h

        def band(k: int) -> None:
            rows = slice(cuts[k], cuts[k + 1])
            electrons = self.mean_electrons(rad.rows(rows), exposure_s)
            self._digitise(electrons, iso,
                           None if seeds is None else np.random.default_rng(seeds[k]), out[rows])

        thread_map(band, range(NOISE_BANDS))
        return out

    def _digitise(self, electrons: np.ndarray, iso: int, rng: np.random.Generator | None,
                  out: np.ndarray) -> None:
        """Expected ``electrons`` (rows, width) to DN in ``out`` (rows, width) uint16: shot
        noise, the full well, read noise, gain, black level and the ADC's range."""
        c = self.config
        if rng is None:
            e = np.minimum(electrons, c.full_well_e)
        else:
            e = rng.poisson(np.minimum(electrons, 1e9)).astype(np.float64)
            np.minimum(e, c.full_well_e, out=e)
            if c.read_noise_e > 0:
                e += rng.normal(0.0, c.read_noise_e, e.shape)
        e *= self.gain(iso)
        e += c.black_level
        np.rint(e, out=e)
        np.clip(e, 0, self.white_level, out=out, casting="unsafe")

    def actual_exposure(self, nominal_s: float, rng: np.random.Generator | None) -> float:
        """The exposure a shot really gets: the nominal one with the shutter's random error."""
        if rng is None:
            return nominal_s
        return float(nominal_s * (1.0 + self.config.shutter_jitter * rng.standard_normal()))
