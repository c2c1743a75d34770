"""Rendering backends: the paper's Gaussian mixtures, or GalSim's true Sersic profiles.

Both backends describe a galaxy by its sheared shape ``g`` (reduced shear), its
shear-invariant size ``T_round = 2 sqrt(det C)`` (the ``T`` of the round galaxy of equal
area), its total flux and its centre ``(v, u)``, and render it convolved with the round
Gaussian PSF, as flux per pixel on the run's stamp.

Sizes.  The population's ``T`` (:attr:`~pqrshear.sim.spec.SimSpec.T_mean`) is the trace
of the *intrinsic* covariance of the mixture model, ``T = T_round / sqrt(1 - |e0|^2)``; a
shear keeps the area, so ``T_round`` is unchanged by it and the sheared mixture has trace
``T_round / sqrt(1 - |e|^2)``.  GalSim's ``shear()`` keeps the area too, so the GalSim
galaxy is the round profile with half-light radius ``r50 = sqrt(T_round / (T/r50^2))``,
using the round mixture's ``T/r50^2`` (:data:`~pqrshear.gmix.models.T_OVER_R50_SQ`; for the
Gaussian the exact ``1/ln 2``), then ``.shear(g1=, g2=)``.  For the Gaussian the two
backends draw the same galaxy; for exp and dev the same half-light radius and shape (the
mixtures approximate the profiles: 5e-4 of the peak for exp, about 2 % for dev, whose
mixture lacks the far wings).

Pixels.  ``"mixture"`` integrates the convolved mixture over each pixel with the
``nsub x nsub`` midpoint rule (:mod:`._kernels`; leading error
``h^2/24 * laplacian`` with ``h = 1/nsub``: 8e-5 of the peak for the mean galaxy at
``nsub = 16``); ``"galsim"`` uses ``drawImage(method="auto")``, an exact convolution with
the pixel by FFT.

GalSim accuracy and cost.  All GalSim profiles use :data:`GALSIM_GSPARAMS`:
``maxk_threshold = 1e-5`` and ``kvalue_accuracy = xvalue_accuracy = 1e-8`` (GalSim's
defaults, 1e-3 and 1e-5, leave errors of 2e-7 of the peak and 2e-6 of the flux, enough
to shift the shape of a large galaxy by 3e-5), ``folding_threshold = 1e-3`` (default
5e-3) and ``maximum_fft_size = 16384``.  Against a drawing with every tolerance at 1e-6 or
tighter, a sheared, offset galaxy of the default population then differs by 2e-10
(gauss), 6e-8 (exp) and 4e-7 (dev) of its peak.  The k-range is set by the
``sigma = sqrt(2)`` px PSF, and a default dev galaxy has ``r50 = 0.8`` px, so even the
untruncated de Vaucouleurs profile needs only small FFTs: measured 0.3 ms per stamp for
gauss and exp, 0.6 ms for dev at ``T = 4`` and 1.7 ms at ``T = 20`` (a tighter
``folding_threshold`` of 3e-4 doubles the latter and changes the stamp by < 1e-8 of the
peak).  The dev profile is therefore *not* truncated: the GalSim backend is the true
profile, wings included; about 2 % of a mean dev galaxy's flux falls outside a 21-pixel
stamp.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..errors import check_name
from ..gmix import GMix
from ..gmix.models import BULGE_R50_RATIO, T_OVER_R50_SQ, bulge_disk_name, model_table
from ..shapes import g_to_e
from ._kernels import render_subpixel
from .spec import PSF_PROFILES, SIM_MODELS

#: the bulge + disk of SimSpec.model, drawn from its two profiles
BULGE_DISK = "bd"

__all__ = ["GALSIM_GSPARAMS", "MixtureBackend", "GalSimBackend", "get_backend",
           "fwhm_ratio"]

#: GalSim accuracy settings used by the "galsim" backend (keyword arguments of GSParams)
GALSIM_GSPARAMS = {"folding_threshold": 1.0e-3, "maxk_threshold": 1.0e-5,
                   "kvalue_accuracy": 1.0e-8, "xvalue_accuracy": 1.0e-8,
                   "maximum_fft_size": 16384}

#: T / r50^2 of the round profiles as used to size GalSim's profiles
_T_OVER_R50_SQ = dict(T_OVER_R50_SQ, gauss=1.0 / math.log(2.0))


def trace_from_round(T_round: float, g1: float, g2: float) -> float:
    """Trace ``T`` of the covariance with shape ``g`` and area-equivalent size ``T_round``.

    ``T = T_round / sqrt(1 - |e|^2)`` with ``e`` the distortion of ``g``.
    """
    e1, e2 = g_to_e(g1, g2)
    return float(T_round / math.sqrt(1.0 - float(e1 * e1 + e2 * e2)))


class MixtureBackend:
    """Gaussian-mixture models convolved with the Gaussian PSF, ``nsub`` sub-pixels.

    Parameters
    ----------
    model : str
        Mixture model name.
    psf_T : float
        ``T`` of the round Gaussian PSF.
    shape : (int, int)
        Stamp shape.
    jacobian : Jacobian
        Stamp Jacobian.
    nsub : int
        Sub-pixels per side.
    """

    name = "mixture"

    def __init__(self, model, psf_T, shape, jacobian, nsub, psf=("gauss", 3.5, (0.0, 0.0)),
                 bulge_fraction=0.3):
        # the bulge + disk as its mixture (gmix.models.bulge_disk_table)
        self.model = bulge_disk_name(bulge_fraction) if model == "bd" else model
        self.shape = tuple(shape)
        self.jacobian = jacobian
        self.nsub = int(nsub)
        kind, _, psf_shape = psf
        check_name("PSF profile of the mixture backend", kind, ("gauss",))
        model_table(self.model)  # an unknown model is named here, not at the first draw
        self.psf_gmix = (GMix.gaussian(psf_T) if tuple(psf_shape) == (0.0, 0.0) else
                         GMix.from_model("gauss", (0.0, 0.0, *psf_shape, psf_T, 1.0)))
        self._jac = jacobian.asarray()

    def _render(self, gm: GMix) -> np.ndarray:
        image = np.zeros(self.shape)
        render_subpixel(gm.data, self._jac, self.nsub, image)
        return image

    def galaxy_gmix(self, g1, g2, T_round, flux, v=0.0, u=0.0) -> GMix:
        """The (pre-PSF) mixture of the galaxy."""
        T = trace_from_round(T_round, g1, g2)
        return GMix.from_model(self.model, (v, u, g1, g2, T, flux))

    def galaxy(self, g1, g2, T_round, flux, v=0.0, u=0.0) -> np.ndarray:
        """Noise-free image of the galaxy convolved with the PSF (flux per pixel).

        Parameters
        ----------
        g1, g2 : float
            Sheared shape (reduced shear).
        T_round : float
            Area-equivalent size ``2 sqrt(det C)``.
        flux : float
            Total flux.
        v, u : float
            Centre in sky coordinates relative to the stamp centre.
        """
        gm = self.galaxy_gmix(g1, g2, T_round, flux, v, u).convolve(self.psf_gmix)
        return self._render(gm)

    def psf(self) -> np.ndarray:
        """Noise-free PSF image (pixel-integrated), normalised to unit sum."""
        image = self._render(self.psf_gmix)
        return image / image.sum()


class GalSimBackend:
    """GalSim's Gaussian, Exponential, DeVaucouleurs or bulge + disk (``bd``), convolved
    with the PSF.

    Drawn with ``method="auto"`` (exact pixel convolution) on an ``ImageD`` whose WCS is
    the stamp Jacobian; the centre offset is passed as ``offset`` in pixels from the stamp
    centre.  Same parameters as :class:`MixtureBackend` (``nsub`` is not used).
    """

    name = "galsim"

    def __init__(self, model, psf_T, shape, jacobian, nsub=None,
                 psf=("gauss", 3.5, (0.0, 0.0)), bulge_fraction=0.3):
        import galsim

        self.bulge_fraction = float(bulge_fraction)
        check_name("galaxy model of the GalSim backend", model, SIM_MODELS)

        self._galsim = galsim
        self.model = model
        self.shape = tuple(shape)
        self.jacobian = jacobian
        self.gsparams = galsim.GSParams(**GALSIM_GSPARAMS)
        kind, beta, psf_shape = psf
        check_name("PSF profile", kind, tuple(_GALSIM_PSFS))
        prof = _GALSIM_PSFS[kind](galsim, psf_T, float(beta), self.gsparams)
        if tuple(psf_shape) != (0.0, 0.0):
            prof = prof.shear(g1=float(psf_shape[0]), g2=float(psf_shape[1]))
        self.psf_profile = prof
        self._wcs = jacobian.to_galsim()

    def galaxy_profile(self, g1, g2, T_round, flux):
        """The (pre-PSF, centred) GalSim profile of the galaxy."""
        galsim = self._galsim
        if self.model == BULGE_DISK:
            # T = f_b T_bulge + (1 - f_b) T_disk, the bulge's r50 half the disk's
            fb = self.bulge_fraction
            r50 = math.sqrt(T_round / (fb * BULGE_R50_RATIO**2 * _T_OVER_R50_SQ["dev"]
                                       + (1.0 - fb) * _T_OVER_R50_SQ["exp"]))
            parts = [galsim.Exponential(half_light_radius=r50, flux=(1.0 - fb) * flux,
                                        gsparams=self.gsparams)]
            if fb > 0:
                parts.append(galsim.DeVaucouleurs(half_light_radius=BULGE_R50_RATIO * r50,
                                                  flux=fb * flux, gsparams=self.gsparams))
            prof = galsim.Add(parts, gsparams=self.gsparams)
            return prof.shear(g1=float(g1), g2=float(g2))
        prof = _GALSIM_GALAXIES[self.model](galsim, T_round, flux, self.gsparams)
        return prof.shear(g1=float(g1), g2=float(g2))

    def _draw(self, prof, v=0.0, u=0.0) -> np.ndarray:
        galsim = self._galsim
        nrow, ncol = self.shape
        image = galsim.ImageD(ncol, nrow, wcs=self._wcs)
        jac = self.jacobian
        row, col = jac.sky_to_pixel(v, u)
        # the Jacobian origin of the run's stamps is GalSim's true centre; allow any origin
        offset = galsim.PositionD(float(col) - 0.5 * (ncol - 1), float(row) - 0.5 * (nrow - 1))
        prof.drawImage(image, method="auto", offset=offset)
        return np.array(image.array, dtype=np.float64)

    def galaxy(self, g1, g2, T_round, flux, v=0.0, u=0.0) -> np.ndarray:
        """Noise-free image of the galaxy convolved with the PSF; see
        :meth:`MixtureBackend.galaxy`."""
        prof = self._galsim.Convolve([self.galaxy_profile(g1, g2, T_round, flux),
                                      self.psf_profile], gsparams=self.gsparams)
        return self._draw(prof, v, u)

    def psf(self) -> np.ndarray:
        """Noise-free PSF image (pixel-convolved), normalised to unit sum."""
        image = self._draw(self.psf_profile)
        return image / image.sum()


def _fwhm(psf_T: float) -> float:
    return 2.0 * math.sqrt(2.0 * math.log(2.0)) * math.sqrt(0.5 * psf_T)


#: GalSim PSF profile of each SimSpec.psf: ``f(galsim, psf_T, beta, gsparams)``, all of
#: the FWHM of the Gaussian of ``T = psf_T``
_GALSIM_PSFS = {
    "gauss": lambda gs, T, beta, gsp: gs.Gaussian(sigma=math.sqrt(0.5 * T), gsparams=gsp),
    "moffat": lambda gs, T, beta, gsp: gs.Moffat(beta=beta, fwhm=_fwhm(T), gsparams=gsp),
    "kolmogorov": lambda gs, T, beta, gsp: gs.Kolmogorov(fwhm=_fwhm(T), gsparams=gsp),
}


def _r50(model, T_round):
    return math.sqrt(T_round / _T_OVER_R50_SQ[model])


#: GalSim profile of each single-profile SimSpec.model: ``f(galsim, T_round, flux,
#: gsparams)``, round and centred
_GALSIM_GALAXIES = {
    "gauss": lambda gs, T, flux, gsp: gs.Gaussian(sigma=math.sqrt(0.5 * T), flux=flux,
                                                  gsparams=gsp),
    "exp": lambda gs, T, flux, gsp: gs.Exponential(half_light_radius=_r50("exp", T),
                                                   flux=flux, gsparams=gsp),
    "dev": lambda gs, T, flux, gsp: gs.DeVaucouleurs(half_light_radius=_r50("dev", T),
                                                     flux=flux, gsparams=gsp),
}
if (set(_GALSIM_PSFS) != set(PSF_PROFILES)
        or set(_GALSIM_GALAXIES) | {BULGE_DISK} != set(SIM_MODELS)):  # pragma: no cover
    raise ImportError("sim.backends: the GalSim profiles and sim.spec's lists differ")


@functools.lru_cache(maxsize=32)
def _backend(backend, model, psf_T, shape, jacobian, nsub, psf=("gauss", 3.5, (0.0, 0.0)),
             bulge_fraction=0.3):
    if backend == "mixture":
        return MixtureBackend(model, psf_T, shape, jacobian, nsub, psf, bulge_fraction)
    return GalSimBackend(model, psf_T, shape, jacobian, nsub, psf, bulge_fraction)


def backend_key(spec) -> tuple:
    """The fields of ``spec`` that fix its backend (hashable; keys the caches)."""
    return (spec.backend, spec.model, spec.psf_T, spec.shape, spec.jacobian, spec.nsub,
            (spec.psf, spec.psf_beta, tuple(spec.psf_shape)), spec.bulge_fraction)


def backend_from_key(key: tuple) -> MixtureBackend | GalSimBackend:
    """The (cached) backend of a :func:`backend_key`."""
    return _backend(*key)


def get_backend(spec) -> MixtureBackend | GalSimBackend:
    """The (cached) backend that renders the galaxies and PSF of ``spec``."""
    return _backend(*backend_key(spec))


def fwhm_ratio(spec) -> float:
    """Post-PSF FWHM of the mean round galaxy over the PSF FWHM (no pixel).

    The mixture backend solves for the half-maximum radius of the analytic radial profile;
    the GalSim backend uses ``calculateFWHM`` of the convolved profile drawn at 1/50 pixel.
    """
    psf_fwhm = 2.0 * math.sqrt(2.0 * math.log(2.0)) * math.sqrt(0.5 * spec.psf_T)
    be = get_backend(spec)
    if be.name == "mixture":
        from scipy.optimize import brentq

        gm = be.galaxy_gmix(0.0, 0.0, spec.T_mean, 1.0).convolve(be.psf_gmix)
        p = gm.data[:, 0]
        var = gm.data[:, 3]  # round: irr = icc = sigma^2

        def profile(r):
            return float(np.sum(p / var * np.exp(-0.5 * r * r / var)))

        half = 0.5 * profile(0.0)
        rmax = 10.0 * math.sqrt(var.max())
        fwhm = 2.0 * brentq(lambda r: profile(r) - half, 0.0, rmax, xtol=1e-12)
    else:
        prof = be._galsim.Convolve([be.galaxy_profile(0.0, 0.0, spec.T_mean, 1.0),
                                    be.psf_profile])
        step = psf_fwhm / 150.0
        fwhm = prof.calculateFWHM(scale=step, size=int(20 * psf_fwhm / step))
    return fwhm / psf_fwhm
