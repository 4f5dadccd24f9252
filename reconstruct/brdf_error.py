"""The seed's approximation error of a lumitexel by a BRDF: intensity and colour terms.

For a sample with measured ``r`` (3,) and predicted ``m = f_r(u, v) u_z`` (3,), both in 1/sr,
and their difference ``d = m - r``:

- intensity difference ``I = 3 (mean_c d_c)^2``: the squared difference of the grey values
  (channel means), times 3;
- colour difference ``D = |d - mean_c(d_c) (1, 1, 1)|^2``: what is left of the squared
  difference once the grey part is taken out;
- the sample's error is ``s I + D``, so ``s = 1`` gives the plain squared RGB distance and a
  smaller ``s`` trusts intensity less than colour (the seed's weight for noisy data).

A lumitexel's error ``E_f(L)`` is the mean of its samples' errors. In fitting and cluster
assignment ``d`` is first divided, per channel, by the sample's standard deviation (the
HDR sigma, with a relative floor for the radiometric calibration), which makes the fit
maximum-likelihood; the RMS figures use the plain ``d`` (1/sr): ``RMS = sqrt(sum (s I + D) /
(3 S))`` over all S samples, and ``relative RMS`` is RMS divided by the samples' own RMS
value ``sqrt(sum |r|^2 / (3 S))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruct.lumitexels import Samples


@dataclass(frozen=True)
class ErrorMetric:
    """``intensity_weight`` s, and ``sigma_floor_rel``: a relative standard deviation added
    (in quadrature) to every sample's own, for what the radiometric scale leaves."""

    intensity_weight: float = 1.0
    sigma_floor_rel: float = 0.01

    def weights(self, samples: Samples) -> np.ndarray:
        """1 / standard deviation (S, 3) of every sample and channel."""
        var = samples.sigma**2 + (self.sigma_floor_rel * np.abs(samples.value)) ** 2
        return 1.0 / np.sqrt(np.maximum(var, 1e-30))

    def mix(self, d: np.ndarray, axis: int = -1) -> np.ndarray:
        """In place, the residual vectors whose squared norm is ``s I + D`` of differences
        ``d`` (channels along ``axis``): ``d + (sqrt(s) - 1) mean(d)`` along (1, 1, 1)."""
        if self.intensity_weight != 1.0:
            d += (np.sqrt(self.intensity_weight) - 1.0) * d.mean(axis=axis, keepdims=True)
        return d

    def sample_errors(self, d: np.ndarray) -> np.ndarray:
        """``s I + D`` (S,) of differences ``d`` (S, 3)."""
        grey = d.mean(axis=1)
        return self.intensity_weight * 3.0 * grey**2 + ((d - grey[:, None]) ** 2).sum(axis=1)


def rms(predicted: np.ndarray, samples: Samples, metric: ErrorMetric) -> tuple[float, float]:
    """RMS (1/sr) and relative RMS of predictions (S, 3) against ``samples``."""
    e = metric.sample_errors(predicted - samples.value).sum()
    n = 3 * max(len(samples), 1)
    scale = np.sqrt((samples.value**2).sum() / n)
    value = float(np.sqrt(e / n))
    return value, value / scale if scale > 0 else float("nan")
