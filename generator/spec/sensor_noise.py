"""The sensor between Cycles' linear radiance and the encoded image (pure numpy, seeded per view).

Order, as in a camera: the exposure scales the light collected (x 2^ev); the pixel turns it into electrons
(linear 1.0 = full_well_e / gain electrons) with Poisson shot noise, the readout adds Gaussian read noise, the
gain maps electrons back to linear values; then the white balance multiplies red and blue (a digital gain, after
the noise). Encoding (sRGB, clipping to [0, 1]) is the caller's.
"""

from __future__ import annotations

import numpy as np

from common import fixedmath as fm

from .view_optics import ViewOptics

POISSON_BELOW_E = 50.0  # above, shot noise is drawn as its Gaussian limit N(n, n) (a tenth of the time)


def _electrons(rng: np.random.Generator, mean_e: np.ndarray, read_noise_e: float) -> np.ndarray:
    """Electrons read out of pixels collecting ``mean_e`` on average: Poisson shot noise (exact below
    POISSON_BELOW_E, its Gaussian limit above, same mean and variance) plus Gaussian read noise."""
    z = rng.standard_normal(mean_e.shape)
    out = mean_e + np.sqrt(mean_e + read_noise_e**2) * z  # shot and read noise together
    low = mean_e < POISSON_BELOW_E
    if low.any():
        n = low.sum()
        out[low] = rng.poisson(mean_e[low]) + read_noise_e * rng.standard_normal(n)
    return out


def apply_sensor(linear_rgb: np.ndarray, optics: ViewOptics) -> np.ndarray:
    """The linear RGB (H, W, 3) as the view's sensor records it: exposure, noise, gain and white balance from
    ``optics`` (each skipped where None), random draws from ``optics.noise_seed``. Returns float64 (H, W, 3),
    not clipped."""
    x = np.asarray(linear_rgb, dtype=np.float64)
    if optics.ev is not None:
        x = x * fm.power(2.0, optics.ev)
    if optics.full_well_e is not None:
        assert optics.read_noise_e is not None and optics.gain is not None
        rng = np.random.default_rng(optics.noise_seed)
        e_per_unit = optics.full_well_e / optics.gain
        x = _electrons(rng, np.clip(x, 0.0, None) * e_per_unit, optics.read_noise_e) / e_per_unit
    if optics.wb_gains is not None:
        x = x * np.asarray(optics.wb_gains, dtype=np.float64)
    return x
