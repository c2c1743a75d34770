"""Noise levels and weights of a run: matched S/N of the mean galaxy, zero-noise weights.

One sky noise level serves the whole run: the one at which the *mean, round* galaxy
(``T = T_mean``, ``flux = flux_mean``, ``g = 0``, centred), convolved with the PSF and
rendered by the run's backend on the run's stamp, has the requested matched S/N,

    sigma^2 = sum(image^2) / (S/N)^2.

Galaxies brighter or larger than the mean then have a higher S/N, as in the paper.

With ``s2n = inf`` no noise is added, but the weight map must stay finite for the fits: it
is ``1 / sigma_ref^2`` with ``sigma_ref`` the noise level at S/N =
:data:`ZERO_NOISE_REFERENCE_S2N` (1000, the top of the paper's grid).

The PSF image is noise-free; its weight is uniform, ``1 / (PSF_NOISE_FRACTION * peak)^2``
with ``PSF_NOISE_FRACTION = 1e-4`` of the PSF image's peak (a formal S/N of about 2e4), so
that a PSF fit is well conditioned and its formal errors tiny.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..observation import Observation
from .backends import backend_from_key, backend_key

__all__ = ["ZERO_NOISE_REFERENCE_S2N", "PSF_NOISE_FRACTION", "mean_galaxy_image",
           "noise_sigma", "weight_sigma", "psf_observation"]

#: the S/N whose noise level sets the weights of noise-free (s2n = inf) runs
ZERO_NOISE_REFERENCE_S2N = 1000.0

#: r.m.s. of the nominal noise of the PSF image, as a fraction of its peak
PSF_NOISE_FRACTION = 1.0e-4


@functools.lru_cache(maxsize=64)
def _mean_image(key, T_mean, flux_mean):
    image = backend_from_key(key).galaxy(0.0, 0.0, T_mean, flux_mean)
    image.setflags(write=False)
    return image


def mean_galaxy_image(spec) -> np.ndarray:
    """Noise-free image of the mean round galaxy of ``spec`` (read-only, cached).

    ``T = T_mean`` (round, so trace and area size agree), ``flux = flux_mean``, ``g = 0``,
    no offset, convolved with the PSF and rendered by ``spec``'s backend.
    """
    return _mean_image(backend_key(spec), spec.T_mean, spec.flux_mean)


def _sigma_at(spec, s2n: float) -> float:
    image = mean_galaxy_image(spec)
    return math.sqrt(float(np.sum(image * image))) / s2n


def noise_sigma(spec) -> float:
    """Standard deviation of the pixel noise of the run; 0 for ``s2n = inf``.

    ``sigma = sqrt(sum(I^2)) / s2n`` with ``I`` :func:`mean_galaxy_image`.
    """
    if not spec.noisy:
        return 0.0
    return _sigma_at(spec, spec.s2n)


def weight_sigma(spec) -> float:
    """The noise level the weight maps use: :func:`noise_sigma`, or for ``s2n = inf`` the
    level at :data:`ZERO_NOISE_REFERENCE_S2N`."""
    if not spec.noisy:
        return _sigma_at(spec, ZERO_NOISE_REFERENCE_S2N)
    return noise_sigma(spec)


@functools.lru_cache(maxsize=64)
def _psf_image(key):
    image = backend_from_key(key).psf()
    image.setflags(write=False)
    return image


def noisy_psf_observation(psf_obs: Observation, level: float, rng) -> Observation:
    """``psf_obs`` (unit sum) with Gaussian pixel noise of ``level`` and the matching weight."""
    image = psf_obs.image + level * rng.standard_normal(psf_obs.shape)
    return Observation(image, np.full(psf_obs.shape, 1.0 / (level * level)), psf_obs.jacobian,
                       meta=dict(psf_obs.meta))


def psf_observation(spec) -> Observation:
    """The PSF image of the run as an :class:`~pqrshear.Observation` (no PSF of its own).

    Noise-free, unit sum, rendered like the galaxies (mixture: one Gaussian of ``T =
    psf_T`` on ``nsub`` sub-pixels; GalSim: the Gaussian convolved with the pixel), on the
    run's stamp and Jacobian, with the uniform weight described in the module docstring.
    It is meant to be fitted; the true PSF ``T`` is in each pair's truth.
    """
    image = _psf_image(backend_key(spec))
    sigma = PSF_NOISE_FRACTION * float(image.max())
    weight = np.full(image.shape, 1.0 / (sigma * sigma))
    return Observation(image, weight, spec.jacobian, meta={"kind": "psf"})
